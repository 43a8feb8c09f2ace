"""The quick preset trains a usable tiny bundle on a synthetic dataset, and an interrupted run resumes."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from scaleframe.bundle import load_bundle
from scaleframe.config import load_config
from scaleframe.data import OfflineDataset
from scaleframe.errors import ConfigError
from scaleframe.plugins import load_plugins
from scaleframe.training.driver import holdout_split, train

SIZE, LENGTH, TRAJECTORIES = 32, 40, 4


def moving_pattern_dataset(n_traj: int = TRAJECTORIES, length: int = LENGTH, seed: int = 0) -> OfflineDataset:
    """Each trajectory slides a window 2 px per step along its own smooth random panorama."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n_traj):
        width = SIZE + 2 * length
        low = rng.random((SIZE // 4, width // 4, 3)).astype(np.float32)
        pano = np.clip(cv2.resize(low, (width, SIZE), interpolation=cv2.INTER_CUBIC), 0, 1)
        gain = 1.0 if i % 2 == 0 else 0.8  # an "afternoon" is a little darker
        frames += [(pano[:, 2 * t:2 * t + SIZE] * gain * 255).astype(np.uint8) for t in range(length)]
    n = len(frames)
    return OfflineDataset.from_arrays(np.stack(frames), [length] * n_traj,
                                      np.tile(np.float32([[0.5, 0.0]]), (n, 1)), np.zeros(n, bool),
                                      np.zeros((n, 3), np.float32),
                                      ["morning" if i % 2 == 0 else "afternoon" for i in range(n_traj)])


def quick_config(*extra: str):
    pm = load_plugins()
    return load_config(pm, overrides=["preset=quick", f"encoder.image_size={SIZE}",
                                      "train.tensorboard=false", *extra])


@pytest.fixture(scope="module")
def dataset() -> OfflineDataset:
    return moving_pattern_dataset()


@pytest.fixture(scope="module")
def trained(tmp_path_factory, dataset):
    out = tmp_path_factory.mktemp("bundle") / "garden"
    metrics = train(quick_config(), dataset, out, show_progress=False)
    return out, metrics


def test_holdout_split_is_fixed_by_the_seed_and_keeps_training_data():
    assert holdout_split(10, 0.2, 0) == holdout_split(10, 0.2, 0)
    train_ids, held = holdout_split(10, 0.2, 0)
    assert len(held) == 2 and sorted(train_ids + held) == list(range(10))
    assert holdout_split(1, 0.5, 0) == ([0], [])


@pytest.mark.slow
def test_quick_preset_trains_a_bundle_that_loads_with_the_right_shapes(trained, dataset):
    out, metrics = trained
    for name in ("config.toml", "dataset.json", "metrics.json", "manifest.json", "reconstructions.png",
                 "encoder.safetensors", "value.safetensors", "affordance.safetensors", "novelty.safetensors"):
        assert (out / name).is_file(), name
    # stage 4: the pose controller, stage 5: the place recognizer (its second branch, trained apart,
    # times its own loop)
    assert set(metrics["timings"]) == {"stage1", "stage2", "stage3", "stage4", "stage5", "stage5_branch1"}
    assert (out / "place.safetensors").is_file() and metrics["stage5_closures"] >= 0
    assert "value_spearman" in metrics["diagnostics"]
    bundle = load_bundle(out, image_size=SIZE)
    z = bundle.encode(dataset.rgb[:6])
    assert z.shape == (6, 128) and z.dtype == torch.float32
    assert bundle.value(z, z.flip(0)).shape == (6,)
    assert bundle.policy(z, z.flip(0)).shape == (6, 2)
    assert bundle.novelty(z).shape == (6,)
    history = z[:4][None].expand(3, 4, 128)
    assert bundle.rollout(history, torch.zeros(3, 5, bundle.code_dim)).shape == (3, 5, 128)
    assert bundle.image_size == SIZE


@pytest.mark.slow
def test_value_ranks_a_near_frame_above_a_far_one(trained, dataset):
    bundle = load_bundle(trained[0])
    z = bundle.encode(dataset.rgb)
    starts = np.arange(0, len(dataset.rgb), LENGTH)  # the first frame of each trajectory
    near = bundle.value(z[starts], z[starts + 2])
    far = bundle.value(z[starts], z[starts + 25])
    assert (near > far).float().mean() >= 0.75 and near.mean() > far.mean() + 3.0


@pytest.mark.slow
def test_bundle_reproduces_the_training_run_from_its_files(trained, dataset):
    out, _ = trained
    a, b = load_bundle(out), load_bundle(out)
    z = a.encode(dataset.rgb[:8])
    assert torch.equal(z, b.encode(dataset.rgb[:8]))
    assert json.loads((out / "dataset.json").read_text())["fingerprint"] == dataset.fingerprint()


@pytest.mark.slow
def test_interrupted_training_resumes_from_its_checkpoint_to_the_same_weights(trained, dataset, tmp_path):
    out = tmp_path / "run"
    steps: list[tuple[int, int]] = []

    def stop_in_stage2(stage: int, step: int, metrics: dict[str, float]) -> None:
        steps.append((stage, step))
        if stage == 2 and step == 250:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(quick_config(), dataset, out, show_progress=False, callback=stop_in_stage2)
    ckpt = torch.load(out / "checkpoints" / "stage2.pt", weights_only=True)
    assert ckpt["step"] == 250
    with pytest.raises(ConfigError, match="--resume"):
        train(quick_config(), dataset, out, show_progress=False)

    with pytest.raises(ConfigError, match="differs from this run's config"):  # a network setting changed
        train(quick_config("value.expectile=0.8"), dataset, out, resume=True, show_progress=False)
    resumed: list[tuple[int, int]] = []
    # deployment settings are no part of training: changing them does not stop a resumption
    metrics = train(quick_config("navigation.v_loc=-8", "map.v_edge=-12"), dataset, out, resume=True,
                    show_progress=False, callback=lambda stage, step, m: resumed.append((stage, step)))
    stage2 = [s for s in resumed if s[0] == 2]
    assert resumed[0] == (2, 251) and stage2[-1] == (2, 1500)  # stage 1 was not redone
    assert metrics["timings"]["stage2"]["steps"] == 1250
    for name in ("encoder", "value", "affordance", "novelty", "controller"):
        mine = load_file(out / f"{name}.safetensors")
        reference = load_file(trained[0] / f"{name}.safetensors")
        assert all(torch.equal(mine[k], reference[k]) for k in reference), name


def test_a_dataset_of_another_image_size_is_refused_in_one_line(dataset, tmp_path):
    with pytest.raises(ConfigError, match=r"32x32 images but encoder.image_size = 64; pass --set "
                                          r"encoder.image_size=32"):
        train(load_config(load_plugins()), dataset, tmp_path / "x", show_progress=False)


@pytest.mark.slow
def test_a_bundle_trained_before_stages_4_and_5_gets_them_by_resuming(trained, dataset, tmp_path):
    """A bundle whose record knows no controller and no place recognizer (trained before stages 4
    and 5 existed) gets them by resuming those stages, the same weights a whole run gives; its
    other weights stay as they were."""
    import shutil

    old = tmp_path / "old"
    shutil.copytree(trained[0], old)
    state = json.loads((old / "state.json").read_text())
    state["completed"] = [1, 2, 3]
    for kind in ("controller", "place"):
        del state["config"][kind]
        state["config"]["method"]["components"].pop(kind)
        (old / f"{kind}.safetensors").unlink()
    (old / "state.json").write_text(json.dumps(state))
    before = {n: (old / f"{n}.safetensors").read_bytes() for n in ("encoder", "value", "affordance", "novelty")}
    with pytest.raises(ConfigError, match="differs from this run's config"):  # not stage 2's settings, though
        train(quick_config("value.expectile=0.8"), dataset, old, stages=(4,), resume=True, show_progress=False)
    train(quick_config(), dataset, old, stages=(4,), resume=True, show_progress=False)
    train(quick_config(), dataset, old, stages=(5,), resume=True, show_progress=False)
    assert all((old / f"{n}.safetensors").read_bytes() == b for n, b in before.items())
    for kind in ("controller", "place"):
        mine, reference = load_file(old / f"{kind}.safetensors"), load_file(trained[0] / f"{kind}.safetensors")
        assert all(torch.equal(mine[k], reference[k]) for k in reference), kind
    bundle = load_bundle(old, image_size=SIZE)
    # two branches of 32 (the quick preset's descriptor_dim)
    assert bundle.controller is not None and bundle.describe(dataset.rgb[:3]).shape == (3, 64)


def test_a_method_field_only_deployment_reads_does_not_stop_a_stage_run_again():
    """A bundle recorded before a method's deployment field existed (or with another value of it)
    compares equal to today's config, so its stages can be resumed or run again; a training field
    of the method still counts."""
    from scaleframe.training.driver import _comparable

    config = load_config(load_plugins(), selections={"method": "scale"})
    recorded = config.to_dict()
    recorded["method"] = {k: v for k, v in recorded["method"].items() if k != "lost_ground_quantile"}
    recorded["method"]["goal_lookup"] = "value"
    assert _comparable(recorded) == _comparable(config)
    recorded["method"]["components"] = {**recorded["method"]["components"], "value": "ving"}
    assert _comparable(recorded) != _comparable(config)
