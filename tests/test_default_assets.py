"""The default garden bundle and map shipped in the package load and fit each other."""

from scaleframe.bundle import load_bundle
from scaleframe.deployment import default_assets
from scaleframe.navigation.topological_map import TopologicalMap


def test_packaged_bundle_and_map_load_and_fit_each_other():
    bundle_path, map_path = default_assets(None, None)
    bundle = load_bundle(bundle_path, image_size=64)
    tmap = TopologicalMap.load(map_path)
    assert tmap.latents.shape[1] == bundle.latent_dim and tmap.num_nodes > 1000
    assert bundle.config["method"].name == "scale" and bundle.config["world"].name == "garden"
    shipped = sum(p.stat().st_size for p in bundle_path.iterdir()) + map_path.stat().st_size
    # the package ships at most 26 MB of them (25.5 since the place recognizer's second branch, 528 KB)
    assert shipped < 26e6
