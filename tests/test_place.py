"""Place recognition: a component kind like any other (by name, by a third party's entry point),
refused in one line where a bundle lacks it, and the ``contrastive`` recognizer's stage 5 learning
on a scaled-down garden to match places better than raw pixels do."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from plugin_fixtures import activate, deactivate, make_distribution
from scaleframe_plugins.place.colour import ColourPlace
from scaleframe_plugins.place.contrastive import (
    ContrastivePlace,
    ContrastivePlaceConfig,
    Trajectories,
    mine_closures,
    place_info_nce,
)

from scaleframe.bundle import Bundle, BundleError
from scaleframe.config import load_config
from scaleframe.data.reader import OfflineDataset
from scaleframe.interfaces import PlaceRecognizer
from scaleframe.plugins import AUTOLOAD_ENV, EXPLICIT_ENV, get_plugin_manager, load_plugins

MEAN_COLOUR = """
import torch
import torch.nn.functional as F
from scaleframe import Component, hookimpl
from scaleframe.components import ComponentConfig

class MeanColourConfig(ComponentConfig):
    cells: int = 4

class MeanColour(torch.nn.Module):
    def __init__(self, config):
        super().__init__()
        self.cells = config.cells
        self.descriptor_dim = 3 * config.cells * config.cells

    def describe(self, rgb):
        x = F.adaptive_avg_pool2d(rgb.permute(0, 3, 1, 2).float(), self.cells)
        return F.normalize(x.reshape(len(x), -1), dim=-1)

@hookimpl
def scaleframe_components():
    return [Component("place", "mean-colour", MeanColourConfig, MeanColour, "mean colour of a grid")]
"""


@pytest.fixture
def third_party(tmp_path, monkeypatch):
    monkeypatch.delenv(AUTOLOAD_ENV, raising=False)
    monkeypatch.delenv(EXPLICIT_ENV, raising=False)
    make_distribution(tmp_path, "scaleframe-mean-colour", {"mean-colour": "mean_colour_place"},
                      {"mean_colour_place": MEAN_COLOUR})
    entries = activate(tmp_path)
    yield tmp_path
    deactivate(entries, ("mean_colour_place",))


def test_methods_name_their_place_recognizer_and_a_third_party_one_swaps_in_by_name(third_party):
    pm = load_plugins()
    assert {"contrastive", "colour", "mean-colour"} <= set(pm.names("place"))
    assert load_config(pm, selections={"method": "scale"})["place"].name == "contrastive"
    assert load_config(pm, selections={"method": "scale-no-rnd"})["place"].name == "contrastive"
    assert load_config(pm, selections={"method": "ving"})["place"].name == "colour"  # it trains none
    config = load_config(pm, selections={"method": "scale", "place": "mean-colour"},
                         overrides=["place.cells=2"])
    place = config.build("place")
    assert config["place"].info.plugin == "mean-colour" and isinstance(place, PlaceRecognizer)
    d = place.describe(torch.zeros(3, 64, 64, 3, dtype=torch.uint8) + 100)
    assert d.shape == (3, 12) and torch.allclose(d.norm(dim=1), torch.ones(3))
    for built in (ContrastivePlace(), ColourPlace()):
        assert isinstance(built, PlaceRecognizer)


def test_a_bundle_without_a_place_recognizer_says_how_to_add_one():
    old = Bundle.__new__(Bundle)
    old.place, old.path = None, Path("bundles/old")
    with pytest.raises(BundleError) as err:
        old.describe(np.zeros((1, 64, 64, 3), np.uint8))
    message = str(err.value)
    assert "\n" not in message and "--stage 5 --resume" in message and "bundles/old" in message


def test_the_colour_descriptor_is_unit_norm_and_ignores_overall_light():
    rng = np.random.default_rng(0)
    rgb = rng.integers(20, 120, (4, 64, 64, 3), dtype=np.uint8)
    place = ColourPlace()
    d = place.describe(torch.from_numpy(rgb))
    brighter = place.describe(torch.from_numpy((rgb * 2).astype(np.uint8)))
    assert d.shape == (4, place.descriptor_dim) and torch.allclose(d.norm(dim=1), torch.ones(4))
    assert torch.allclose(d, brighter, atol=1e-4)
    assert (d @ d.T)[~torch.eye(4, dtype=torch.bool)].max() < 0.5  # other random frames are other places


def test_local_normalization_removes_light_that_changes_slowly_across_the_frame():
    # dusk's light is not one gain per channel: it is dimmer and redder towards one side
    rng = np.random.default_rng(0)
    rgb = rng.integers(40, 200, (2, 64, 64, 3)).astype(np.float32)
    ramp = np.linspace(0.45, 1.0, 64, dtype=np.float32)[None, None, :, None] * np.float32([1.0, 0.7, 0.5])
    lit = torch.from_numpy((rgb * ramp).round().astype(np.uint8))
    rgb = torch.from_numpy(rgb.astype(np.uint8))
    place = ContrastivePlace()

    def change(mode: str) -> float:
        a, b = (place._normalized(place._crop(x), mode) for x in (rgb, lit))
        return float((a - b).norm() / a.norm())

    assert change("local") < 0.05 and change("gain") > 0.5


def test_branches_join_into_one_unit_descriptor_and_one_normalization_is_one_branch():
    rgb = torch.from_numpy(np.random.default_rng(1).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8))
    both = ContrastivePlace(ContrastivePlaceConfig(normalize_colour=("gain", "local"), descriptor_dim=32))
    d = both.describe(rgb)
    assert d.shape == (3, 64) == (3, both.descriptor_dim) and torch.allclose(d.norm(dim=1), torch.ones(3))
    # the joined similarity is the mean of the branches' similarities
    parts = [F.normalize(p, dim=1) for p in (d[:, :32], d[:, 32:])]
    assert torch.allclose(d @ d.T, 0.5 * sum(p @ p.T for p in parts), atol=1e-5)
    one = ContrastivePlace(ContrastivePlaceConfig(normalize_colour="gain", descriptor_dim=32))
    assert one.descriptor_dim == 32 and not list(one.other_nets.parameters())  # a bundle's older weights load
    with pytest.raises(ValueError, match="at least one normalization"):
        ContrastivePlaceConfig(normalize_colour=())
    with pytest.raises(ValueError, match="place.local_px is no longer a setting: the local normalization reads"):
        ContrastivePlaceConfig(local_px=9)
    assert ContrastivePlaceConfig(local_px=7) == ContrastivePlaceConfig()  # an old bundle's value loads


def test_each_branch_may_have_its_own_width_and_a_width_per_branch_must_name_every_branch():
    rgb = torch.from_numpy(np.random.default_rng(1).integers(0, 255, (2, 64, 64, 3), dtype=np.uint8))
    mixed = ContrastivePlace(ContrastivePlaceConfig(normalize_colour=("gain", "local"), width=(8, 4),
                                                    descriptor_dim=16))
    assert [net.body[0].out_channels for _, net in mixed.branches] == [8, 4]
    assert mixed.describe(rgb).shape == (2, 32)
    assert ContrastivePlaceConfig(normalize_colour=("gain", "local"), width=6).widths == (6, 6)
    with pytest.raises(ValueError, match="width names 2 branches and normalize_colour 1"):
        ContrastivePlaceConfig(normalize_colour="gain", width=(8, 4))
    with pytest.raises(ValueError, match="at least one channel"):
        ContrastivePlaceConfig(normalize_colour=("gain", "local"), width=(8, 0))


def test_info_nce_counts_a_masked_negative_as_no_negative():
    a = torch.nn.functional.normalize(torch.tensor([[1.0, 0.0], [0.0, 1.0]]), dim=1)
    p = torch.nn.functional.normalize(torch.tensor([[1.0, 0.1], [1.0, 0.0]]), dim=1)  # the second: off
    none = torch.zeros(2, 2, dtype=torch.bool)
    masked = torch.ones(2, 2, dtype=torch.bool)
    assert place_info_nce(a, p, 0.1, (masked, masked)) < place_info_nce(a, p, 0.1, (none, none))


# -- stage 5 on a scaled-down garden ------------------------------------------------------------


def _runs(samples: np.ndarray, spacing: float, least: int) -> list[np.ndarray]:
    """Consecutive path samples (one footpath, no jump) as poses ``[n, 3]``."""
    gaps = np.hypot(*np.diff(samples[:, :2], axis=0).T) > 1.5 * spacing
    cuts = np.flatnonzero(gaps) + 1
    runs = [r for r in np.split(samples, cuts) if len(r) >= least]
    return [np.stack([r[:, 0], r[:, 1], np.arctan2(r[:, 3], r[:, 2])], 1) for r in runs]


@pytest.fixture(scope="module")
def tiny_garden():
    """The garden at 1/5 scale, its footpaths every 0.1 m: in the morning on the centre line, in the
    afternoon 0.3 m to the left, facing up to 0.35 rad off the path (as a robot weaves)."""
    return tiny_garden_data(spacing=0.1, paths=20, jitter_rad=0.35)


def tiny_garden_data(spacing: float = 0.4, paths: int = 4, scale: float = 0.2,
                     drives: tuple[tuple[str, float], ...] = (("morning", 0.0), ("afternoon", 0.3)),
                     jitter_rad: float = 0.1):
    """Each footpath of a garden at ``scale`` driven once per ``drives`` entry (lighting, metres to
    the left of the path's centre), the heading off by up to ``jitter_rad`` (none on the centre line).
    Odometry is the pose."""
    from scaleframe_worlds.mujoco_scout.config import ScoutWorldConfig
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv
    from scaleframe_worlds.mujoco_scout.plugin import ScoutWorldFactory

    from scaleframe.data.reader import OfflineDataset

    samples = ScoutWorldFactory("garden").path_samples(ScoutWorldConfig(scale=scale), spacing)
    runs = _runs(samples, spacing, int(4.0 / spacing))[:paths]
    env = ScoutMiniEnv("garden", scale=scale, image_size=64, pedestrians=0)
    rng = np.random.default_rng(3)
    rgb, poses, lengths, lighting = [], [], [], []
    try:
        for light, side in drives:
            env.reset(seed=0, options={"lighting": light})
            for run in runs:
                pose = run.copy()
                pose[:, 0] -= side * np.sin(run[:, 2])
                pose[:, 1] += side * np.cos(run[:, 2])
                pose[:, 2] += rng.uniform(-jitter_rad, jitter_rad, len(run)) if side else 0.0
                rgb += [env.render_at(tuple(p)) for p in pose]
                poses.append(pose)
                lengths.append(len(pose))
                lighting.append(light)
    finally:
        env.close()
    poses_all = np.concatenate(poses).astype(np.float32)
    n = len(poses_all)
    data = OfflineDataset.from_arrays(np.stack(rgb), lengths, np.zeros((n, 2), np.float32), np.zeros(n, bool),
                                      poses_all, lighting)
    return data, poses_all


def _recall(similarity: torch.Tensor, data, poses: np.ndarray, near_m: float) -> float:
    """Each afternoon frame matched to its most similar morning frame (``similarity`` [N, N]): within
    ``near_m`` and 0.6 rad."""
    light = np.array([data.trajectories[t].lighting for t in data.traj_id])
    q, db = np.flatnonzero(light != "morning"), np.flatnonzero(light == "morning")
    best = db[similarity[q][:, db].argmax(1).numpy()]
    near = np.hypot(*(poses[q, :2] - poses[best, :2]).T) <= near_m
    turn = np.abs(np.angle(np.exp(1j * (poses[q, 2] - poses[best, 2])))) <= 0.6
    return float((near & turn).mean())


#: the recognizer's distances scaled with the world (1/5): positives within 0.4 m, closures checked
#: 0.2-0.6 m along both trajectories
SCALED = ["place.positive_m=0.4", "place.negative_m=1.2", "place.closure_offsets_m=[0.2, 0.4, 0.6]",
          "place.closure_arc_tolerance_m=0.06", "place.closure_odometry_m=0.12"]


@pytest.mark.slow
def test_stage_5_learns_places_across_lighting_and_heading_better_than_raw_pixels(tiny_garden, tmp_path):

    data, poses = tiny_garden
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as training runs (train.threads): the same float sums on any machine
    try:
        _learn_and_compare(data, poses, tmp_path)
    finally:
        torch.set_num_threads(threads)


def _learn_and_compare(data, poses: np.ndarray, tmp_path: Path) -> None:
    from scaleframe.training.run import TrainingRun

    config = load_config(get_plugin_manager(), selections={"method": "scale"},
                         overrides=["place.width=8", "place.descriptor_dim=64", "place.steps=600",
                                    "place.closure_steps=300", "place.batch_size=32", "train.checkpoint_every=1000",
                                    *SCALED])
    torch.manual_seed(0)
    place = config.build("place")
    run = TrainingRun(config, {"place": place}, data, None, tmp_path, show_progress=False)
    metrics = place.train_stage(5, run)
    assert metrics is not None and metrics["stage5_closures"] > 0
    learned = place.describe_all(data.rgb)
    assert torch.allclose(learned.norm(dim=1), torch.ones(len(learned)), atol=1e-5)
    pixels = torch.from_numpy(data.rgb.reshape(len(data.rgb), -1)).float()  # raw pixels, nearest in L2
    raw = {m: _recall(-torch.cdist(pixels, pixels), data, poses, m) for m in (0.6, 1.0)}
    ours = {m: _recall(learned @ learned.T, data, poses, m) for m in (0.6, 1.0)}
    # 0.6 m here is the paper-scale 3 m; measured on one thread: 0.38 against 0.23, and 0.58
    # against 0.33 within 1 m (300 + 200 updates gave 0.22 and 0.36: too few for so small a net)
    assert ours[0.6] > raw[0.6] + 0.05 and ours[1.0] > raw[1.0] + 0.1, (ours, raw)


def test_the_stage_is_resumable_to_the_same_weights(tiny_garden, tmp_path):
    """Interrupted after the closures were mined, stage 5 continues to the weights of a run that was
    not (with two branches, so that each branch's weights are checkpointed)."""
    from scaleframe.training.run import TrainingRun

    data, _ = tiny_garden
    sets = ["place.width=4", "place.descriptor_dim=16", "place.steps=6", "place.closure_steps=6",
            "place.batch_size=8", "train.checkpoint_every=4", 'place.normalize_colour=["gain", "local"]']
    config = load_config(get_plugin_manager(), selections={"method": "scale"}, overrides=sets)

    def trained(out: Path, stop_at: int | None) -> dict[str, torch.Tensor]:
        torch.manual_seed(0)
        place = config.build("place")

        calls = []

        def stop(stage: int, step: int, metrics: dict[str, float]) -> None:
            calls.append(step)
            if len(calls) == stop_at:  # counted over the branches' loops, one after the other
                raise KeyboardInterrupt

        run = TrainingRun(config, {"place": place}, data, None, out, show_progress=False, callback=stop)
        try:
            place.train_stage(5, run)
        except KeyboardInterrupt:
            torch.manual_seed(0)
            place = config.build("place")
            run = TrainingRun(config, {"place": place}, data, None, out, resume=True, show_progress=False)
            place.train_stage(5, run)
        return place.state_dict()

    whole = trained(tmp_path / "whole", None)
    assert any(k.startswith("other_nets.0.") for k in whole)
    for stop_at in (9, 12 + 9):  # in the first branch's closure updates, and in the second's
        resumed = trained(tmp_path / f"resumed{stop_at}", stop_at)
        assert all(torch.equal(whole[k], resumed[k]) for k in whole), stop_at


def test_branches_trained_apart_are_two_recognizers_trained_alone_and_joined(tiny_garden, tmp_path):
    """Branches learn apart: the same weights as a one-branch recognizer of each normalization,
    built from the same seed and trained by itself, then joined (join_recognizers)."""
    from scaleframe_plugins.place.contrastive import join_recognizers

    from scaleframe.training.run import TrainingRun

    data, _ = tiny_garden
    sets = ["place.width=4", "place.descriptor_dim=16", "place.steps=5", "place.closure_steps=5",
            "place.batch_size=8", "train.checkpoint_every=100"]

    def trained(out: Path, *more: str) -> ContrastivePlace:
        config = load_config(get_plugin_manager(), selections={"method": "scale"}, overrides=[*sets, *more])
        torch.manual_seed(0)
        place = config.build("place")
        metrics = place.train_stage(5, TrainingRun(config, {"place": place}, data, None, out, show_progress=False))
        assert metrics is not None and "stage5_closures" in metrics
        return place

    both = trained(tmp_path / "both", 'place.normalize_colour=["gain", "local"]')
    joined = join_recognizers(trained(tmp_path / "gain", "place.normalize_colour=gain"),
                              trained(tmp_path / "local", "place.normalize_colour=local"))
    mine, theirs = both.state_dict(), joined.state_dict()
    assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in mine)


def test_an_odometry_sampler_without_motion_says_what_to_change():
    from scaleframe_plugins.place.contrastive import PairSampler

    still = SimpleNamespace(odom=np.zeros((10, 3)) + [[0.0, 0.0, 0.0]], traj_id=np.zeros(10, int),
                            traj_start=np.array([0]), traj_length=np.array([10]))
    still.odom[:, 2] = np.linspace(0, 9 * math.pi, 10)  # turning on the spot: never the same heading twice
    sampler = PairSampler(Trajectories(still), ContrastivePlaceConfig(positive_rad=0.1, positive_frames=1), 0)
    with pytest.raises(ValueError, match="positive"):
        sampler.odometry_pairs(8)


class _PositionPlaces:
    """A stand-in recognizer whose descriptor of frame i is where ``places[i]`` says it is."""

    def __init__(self, places: np.ndarray) -> None:
        self.places = places

    def eval(self) -> None: ...

    def train(self) -> None: ...

    def describe_all(self, rgb: np.ndarray) -> torch.Tensor:
        index = rgb[:, 0, 0, 0].astype(np.int64) + 256 * rgb[:, 0, 0, 1].astype(np.int64)
        p = torch.from_numpy(self.places[index]).float()
        d = torch.stack([torch.cos(p), torch.sin(p), torch.cos(p / 7), torch.sin(p / 7)], 1)
        return torch.nn.functional.normalize(d, dim=1)


def test_mined_closures_need_the_sequence_to_agree_so_a_planted_look_alike_is_not_one():
    """Two trajectories drive the same 6 m; a third drives elsewhere, but one of its frames looks
    exactly like a frame of the first. Only the true revisits are closures."""
    n = 30
    x = np.arange(n) * 0.2
    odom = np.concatenate([np.c_[x, np.zeros(n), np.zeros(n)]] * 3).astype(np.float32)
    places = np.concatenate([x, x + 0.05, x + 100.0])
    places[2 * n + 15] = places[15]  # the look-alike
    index = np.arange(3 * n)
    rgb = np.zeros((3 * n, 4, 4, 3), np.uint8)
    rgb[:, :, :, 0], rgb[:, :, :, 1] = (index % 256)[:, None, None], (index // 256)[:, None, None]
    data = OfflineDataset.from_arrays(rgb, [n] * 3, np.zeros((3 * n, 2), np.float32), np.zeros(3 * n, bool), odom,
                                      ["morning", "afternoon", "morning"])
    config = ContrastivePlaceConfig(closure_stride=1, closure_top_k=2, closure_offsets_m=(0.6, 1.2),
                                    closure_arc_tolerance_m=0.15, closure_odometry_m=0.3, closure_min_similarity=0.9)
    closures = mine_closures(_PositionPlaces(places), rgb, Trajectories(data), config)  # type: ignore[arg-type]
    traj = closures // n
    assert len(closures) > 10 and set(map(tuple, np.sort(traj, 1))) == {(0, 1)}
    assert np.abs(places[closures[:, 0]] - places[closures[:, 1]]).max() < 0.3
    # without the sequence check the look-alike would be proposed
    assert 2 * n + 15 in mine_closures(_PositionPlaces(places), rgb, Trajectories(data), config.model_copy(
        update={"closure_offsets_m": ()}))


def test_describe_folds_the_batch_norms_and_follows_every_change_of_the_weights():
    rgb = torch.from_numpy(np.random.default_rng(2).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8))
    place = ContrastivePlace(ContrastivePlaceConfig(normalize_colour=("gain", "local"), width=(8, 4),
                                                    descriptor_dim=16))
    with torch.no_grad():  # batch-norm statistics unlike their initial ones, as after training
        for _, net in place.branches:
            for bn in (m for m in net.body if isinstance(m, torch.nn.BatchNorm2d)):
                bn.running_mean.uniform_(-0.5, 0.5)
                bn.running_var.uniform_(0.5, 2.0)

    def unfolded() -> torch.Tensor:
        place.eval()
        with torch.no_grad():
            out = place._joined(place._descriptors(place._crop(rgb)))
        place.train()
        return out

    assert torch.allclose(place.describe(rgb), unfolded(), atol=1e-5)
    with torch.no_grad():
        place.other_nets[0].head.weight.mul_(-1.0)  # an update in place: the folded copy is made again
    assert torch.allclose(place.describe(rgb), unfolded(), atol=1e-5)
    place.load_state_dict(ContrastivePlace(place.config).state_dict())
    assert torch.allclose(place.describe(rgb), unfolded(), atol=1e-5)
    assert not any("folded" in k for k in place.state_dict())  # no weights of its own


def test_two_recognizers_trained_apart_join_into_one_with_both_branches():
    from scaleframe_plugins.place.contrastive import join_recognizers

    rgb = torch.from_numpy(np.random.default_rng(3).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8))
    torch.manual_seed(0)
    gain = ContrastivePlace(ContrastivePlaceConfig(normalize_colour="gain", width=8, descriptor_dim=16))
    local = ContrastivePlace(ContrastivePlaceConfig(normalize_colour="local", width=4, descriptor_dim=16))
    joined = join_recognizers(gain, local)
    assert joined.config.normalize_colour == ("gain", "local") and joined.config.widths == (8, 4)
    d = joined.describe(rgb)
    # the joined similarity is the mean of the two recognizers' own
    assert torch.allclose(d @ d.T, 0.5 * (gain.describe(rgb) @ gain.describe(rgb).T
                                          + local.describe(rgb) @ local.describe(rgb).T), atol=1e-5)
    with pytest.raises(ValueError, match="differ in place.descriptor_dim"):
        join_recognizers(gain, ContrastivePlace(ContrastivePlaceConfig(normalize_colour="local", descriptor_dim=32)))
