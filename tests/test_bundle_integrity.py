"""A bundle that was changed, is incomplete or is of another image size is refused in one line."""

from __future__ import annotations

import shutil

import pytest
import torch

from scaleframe.bundle import Bundle, BundleError, load_bundle, write_manifest, write_weights
from scaleframe.config import load_config
from scaleframe.errors import ScaleframeError
from scaleframe.plugins import load_plugins
from scaleframe.training.driver import build_components


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory):
    """An untrained but complete bundle: what matters here is the files, not the weights."""
    out = tmp_path_factory.mktemp("bundles") / "tiny"
    out.mkdir()
    config = load_config(load_plugins(), overrides=["encoder.image_size=32", "encoder.codebook_size=16"])
    for kind, component in build_components(config).items():
        write_weights(out / f"{kind}.safetensors", component)
    (out / "config.toml").write_text(config.to_toml())
    (out / "dataset.json").write_text('{"fingerprint": "x"}\n')
    write_manifest(out)
    return out


@pytest.fixture
def copy(bundle_dir, tmp_path):
    target = tmp_path / "bundle"
    shutil.copytree(bundle_dir, target)
    return target


def test_an_untouched_bundle_loads(bundle_dir):
    bundle = load_bundle(bundle_dir, image_size=32)
    assert isinstance(bundle, Bundle) and bundle.image_size == 32 and bundle.latent_dim == 128


def test_a_tampered_weight_file_is_refused_naming_it(copy):
    path = copy / "value.safetensors"
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(BundleError) as err:
        load_bundle(copy)
    message = str(err.value)
    assert "value.safetensors" in message and "changed" in message and "\n" not in message
    assert isinstance(err.value, ScaleframeError)


def test_a_missing_file_is_refused_naming_it(copy):
    (copy / "novelty.safetensors").unlink()
    with pytest.raises(BundleError, match=r"novelty\.safetensors is missing"):
        load_bundle(copy)


def test_a_bundle_without_manifest_is_refused(copy):
    (copy / "manifest.json").unlink()
    with pytest.raises(BundleError, match=r"manifest\.json is missing"):
        load_bundle(copy)


def test_a_bundle_of_another_image_size_is_refused_naming_the_config(bundle_dir):
    with pytest.raises(BundleError, match=r"config\.toml: trained on 32x32 images, but 64x64 were asked"):
        load_bundle(bundle_dir, image_size=64)


def test_encode_refuses_frames_of_the_wrong_size(bundle_dir):
    with pytest.raises(BundleError, match=r"uint8 \[B, 32, 32, 3\]"):
        load_bundle(bundle_dir).encode(torch.zeros(1, 64, 64, 3, dtype=torch.uint8))


def test_weights_are_safetensors_not_pickle(bundle_dir):
    for path in bundle_dir.glob("*.safetensors"):
        assert not path.read_bytes().startswith(b"\x80")  # a pickle stream starts with PROTO 0x80
