"""The Table I baselines: ViNG's losses and controller, the conv encoder trained end to end by Q
(ReViND), their methods' resolution, and tiny bundles of each that load and drive one decision."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch
from scaleframe_plugins.encoders.conv import ConvEncoder, ConvEncoderConfig
from scaleframe_plugins.values.ving import (
    ViNG,
    ViNGConfig,
    distance_loss,
    distance_targets,
    relative_pose,
    relative_pose_loss,
    waypoint_controller,
)

from scaleframe.bundle import load_bundle
from scaleframe.config import load_config
from scaleframe.data import OfflineDataset
from scaleframe.deployment import build_navigator
from scaleframe.navigation.config import MapConfig, NavigationConfig
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.topological_map import build_map
from scaleframe.plugins import load_plugins
from scaleframe.training.driver import build_components, train
from scaleframe.training.run import TrainingRun

SIZE, LENGTH, TRAJECTORIES, STEP_M = 32, 40, 4, 0.2

TINY = ["train.stage1_steps=150", "train.stage2_steps=1500", "train.batch_size=32", "train.log_every=50",
        "train.checkpoint_every=500", "train.diagnostic_anchors=60", "train.novelty_frames=0",
        "train.tensorboard=false", "train.reconstructions=0", f"encoder.image_size={SIZE}", "value.hidden=64",
        "affordance.hidden=64", "affordance.gru_hidden=64", "novelty.hidden=64", "novelty.steps=200",
        "novelty.batch_size=64"]
TINY_VQVAE = ["encoder.channels=[16, 32]", "encoder.residual_blocks=1", "encoder.codebook_size=64",
              "encoder.dead_code_restart_every=50"]
TINY_CONV = ["encoder.channels=[8, 16]", "encoder.steps=300"]


def driving_dataset() -> OfflineDataset:
    """Each trajectory slides a window 2 px a step along its own panorama, driving 0.2 m a step straight."""
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(TRAJECTORIES):
        width = SIZE + 2 * LENGTH
        low = rng.random((SIZE // 4, width // 4, 3)).astype(np.float32)
        pano = np.clip(cv2.resize(low, (width, SIZE), interpolation=cv2.INTER_CUBIC), 0, 1)
        frames += [(pano[:, 2 * t:2 * t + SIZE] * 255).astype(np.uint8) for t in range(LENGTH)]
    n = len(frames)
    step = np.tile(np.arange(LENGTH, dtype=np.float32), TRAJECTORIES)
    odom = np.stack([STEP_M * step, np.zeros(n), np.zeros(n)], 1).astype(np.float32)
    return OfflineDataset.from_arrays(np.stack(frames), [LENGTH] * TRAJECTORIES,
                                      np.tile(np.float32([[1.0, 0.0]]), (n, 1)), np.zeros(n, bool), odom,
                                      ["morning"] * TRAJECTORIES)


def method_config(method: str, *extra: str):
    tiny = TINY_VQVAE if method in ("ving", "scale") else TINY_CONV
    return load_config(load_plugins(), overrides=[*TINY, *tiny, *extra], selections={"method": method})


@pytest.fixture(scope="module")
def dataset() -> OfflineDataset:
    return driving_dataset()


@pytest.fixture(scope="module")
def bundles(tmp_path_factory, dataset) -> dict[str, object]:
    root = tmp_path_factory.mktemp("baselines")
    for method in ("ving", "revind"):
        train(method_config(method), dataset, root / method, show_progress=False)
    return {m: root / m for m in ("ving", "revind")}


# --------------------------------------------------------------------------------------------
# ViNG: labels, losses, controller
# --------------------------------------------------------------------------------------------


def test_relative_pose_is_the_goal_in_the_robots_frame_from_odometry():
    t = np.float32([[1.0, 2.0, math.pi / 2], [1.0, 2.0, math.pi / 2]])
    g = np.float32([[1.0, 4.0, math.pi], [0.0, 2.0, math.pi / 2]])
    pose = relative_pose(t, g)
    # facing +y: 2 m further along +y is 2 m ahead; 1 m along -x is 1 m to the left
    assert torch.allclose(pose, torch.tensor([[2.0, 0.0, math.pi / 2], [0.0, 1.0, 0.0]]), atol=1e-5)


def test_negatives_are_labelled_with_the_maximum_distance():
    k = distance_targets(torch.tensor([3, -1, 0]), torch.tensor([False, True, False]), 30.0)
    assert k.tolist() == [3.0, 30.0, 0.0]


def test_ving_losses_match_hand_computed_values():
    # SmoothL1 (beta 1): 0.5 * 0.5^2 = 0.125 and 3 - 0.5 = 2.5, mean 1.3125
    assert distance_loss(torch.tensor([3.5, 27.0]), torch.tensor([3.0, 30.0])).item() == pytest.approx(1.3125)
    # only the positive counts: (1 - 0)^2 + (0 - 1)^2
    pose_hat, pose = torch.tensor([[1.0, 0.0, 0.0], [5.0, 5.0, 5.0]]), torch.tensor([[0.0, 1.0, 0.0], [0.0] * 3])
    assert relative_pose_loss(pose_hat, pose, torch.tensor([True, False])).item() == pytest.approx(2.0)

    model = ViNG(ViNGConfig(latent_dim=2, hidden=4, layers=1, pose_weight=0.5))
    last = model.net[-1]
    with torch.no_grad():  # a constant network: k_hat = 2, pose = (0, 0, 0)
        for p in model.parameters():
            p.zero_()
        last.bias.copy_(torch.tensor([2.0, 0.0, 0.0, 0.0]))
    z = torch.zeros(2, 2)
    total, metrics = model.loss(z, z, torch.tensor([2, -1]), torch.tensor([False, True]),
                                torch.tensor([[1.0, 0.0, 0.0], [9.0, 9.0, 9.0]]))
    # distance: (0 + (30 - 2 - 0.5)) / 2 = 13.75; pose: 1 on the positive; 13.75 + 0.5 * 1
    assert metrics["distance"] == pytest.approx(13.75) and metrics["pose"] == pytest.approx(1.0)
    assert total.item() == pytest.approx(14.25)
    assert model.value(z, z).tolist() == [-2.0, -2.0]  # V = -k_hat, on SCALE's scale of minus steps


def test_waypoint_controller_drives_straight_ahead_and_turns_toward_the_side_of_the_waypoint():
    cfg = ViNGConfig()  # k_v 0.8, k_w 1.5, v_max 1.0
    a = waypoint_controller(torch.tensor([[2.0, 0.0], [0.5, 0.5], [0.5, -0.5], [-1.0, 1e-3]]), cfg)
    assert a[0].tolist() == pytest.approx([1.0, 0.0])  # ahead: straight at v_max (0.8 * 2 clipped)
    assert a[1].tolist() == pytest.approx([0.4, 1.5 * math.pi / 4])  # left: positive w
    assert a[2].tolist() == pytest.approx([0.4, -1.5 * math.pi / 4])  # right: negative w
    assert a[3].tolist() == pytest.approx([0.0, 2.52])  # behind: turn in place, w at the robot's limit


# --------------------------------------------------------------------------------------------
# The conv encoder and who trains what in stage 2
# --------------------------------------------------------------------------------------------


def test_conv_encoder_maps_frames_to_layer_normed_latents_of_the_configured_size():
    enc = ConvEncoder(ConvEncoderConfig())
    z = enc.encode(torch.zeros(3, 64, 64, 3, dtype=torch.uint8))
    assert z.shape == (3, 128) and z.dtype == torch.float32
    assert enc.convs[-2].out_channels == 256  # 32-64-128-256, 64x64 down to 4x4
    small = ConvEncoder(ConvEncoderConfig(image_size=SIZE, channels=(8, 16), latent_dim=50))
    assert small.encode(np.zeros((2, SIZE, SIZE, 3), np.uint8)).shape == (2, 50)
    with pytest.raises(ValueError, match="uint8"):
        small.encode(torch.zeros(2, 64, 64, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="multiple of 16"):
        ConvEncoder(ConvEncoderConfig(image_size=40))


def _run(config, dataset: OfflineDataset, out) -> TrainingRun:  # noqa: ANN001
    return TrainingRun(config, build_components(config), dataset, None, out, show_progress=False)


@pytest.mark.slow
def test_revind_stage2_trains_the_conv_encoder_end_to_end_through_q(dataset, tmp_path):
    run = _run(method_config("revind", "encoder.steps=15"), dataset, tmp_path)
    encoder = run.components["encoder"]
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    metrics = encoder.train_stage(2, run)
    assert {"stage2_q", "stage2_v", "stage2_pi"} <= set(metrics)
    assert not torch.equal(before["convs.0.weight"], encoder.convs[0].weight)  # pixels to Q: all trained
    assert not torch.equal(before["head.0.weight"], encoder.head[0].weight)
    assert encoder.train_stage(1, run) is None  # no pretraining: stage 1 is left to the default


def test_scale_stage2_leaves_the_frozen_vqvae_trunk_untouched(dataset, tmp_path):
    from scaleframe.training.stage2 import train_stage2

    run = _run(method_config("scale", "train.stage2_steps=15"), dataset, tmp_path)
    encoder = run.components["encoder"]
    trunk = {k: v.clone() for k, v in encoder.trunk.state_dict().items()}
    head = encoder.head[0].weight.clone()
    train_stage2(run)
    assert all(torch.equal(v, encoder.trunk.state_dict()[k]) for k, v in trunk.items())
    assert not torch.equal(head, encoder.head[0].weight)  # while Q fine-tunes the head


# --------------------------------------------------------------------------------------------
# Methods
# --------------------------------------------------------------------------------------------


def test_revind_resolves_to_iql_with_the_absolute_goal_embedding_and_no_recovery():
    config = load_config(load_plugins(), selections={"method": "revind"})
    assert config["encoder"].name == "conv" and config["value"].name == "iql"
    assert config["value"].config.goal_embedding == "absolute"
    assert config["value"].config.expectile == 0.9 and config["value"].config.inverse_temperature == 1.0
    assert config.core.recovery.enabled is False
    mine = load_config(load_plugins(), overrides=["value.goal_embedding=relative"], selections={"method": "revind"})
    assert mine["value"].config.goal_embedding == "relative"  # the user's choice wins


def test_ving_resolves_to_the_distance_regressor_on_the_vqvae_encoder_without_recovery():
    config = load_config(load_plugins(), selections={"method": "ving"})
    assert (config["encoder"].name, config["value"].name) == ("vqvae", "ving")
    assert {config["affordance"].name, config["novelty"].name} == {"cvae-gru", "rnd"}  # complete bundle
    assert config.core.recovery.enabled is False


# --------------------------------------------------------------------------------------------
# Trained tiny bundles
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_briefly_trained_ving_ranks_a_near_frame_above_a_far_one(bundles, dataset):
    bundle = load_bundle(bundles["ving"])
    z = bundle.encode(dataset.rgb)
    starts = np.arange(0, len(dataset.rgb), LENGTH)
    near, far = bundle.value(z[starts], z[starts + 2]), bundle.value(z[starts], z[starts + 25])
    assert (near > far).all() and near.mean() > far.mean() + 5.0
    # and its controller heads straight on, as the data drove
    action = bundle.policy(z[starts], z[starts + 5])
    assert (action[:, 0] > 0.3).all() and (action[:, 1].abs() < 0.5).all()


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ving", "revind"])
def test_a_baseline_bundle_loads_and_drives_one_decision_on_a_tiny_map(bundles, dataset, method, tmp_path):
    bundle = load_bundle(bundles[method], image_size=SIZE)
    tmap = build_map(dataset, bundle, MapConfig())
    assert tmap.num_nodes == TRAJECTORIES * 8  # a node every 1 m of odometry
    navigator = Navigator(bundle, tmap, NavigationConfig(), None)
    navigator.set_goal(dataset.rgb[30])
    decision = navigator.decide(dataset.rgb[5])
    assert decision.action.shape == (2,) and np.isfinite(decision.action).all()
    assert decision.mode in ("navigate", "arrived")

    tmap.save(tmp_path / "map.h5")  # as `scaleframe run --method M` builds it: no recovery
    pm = load_plugins()
    config = load_config(pm, selections={"method": method})
    built, _, _ = build_navigator(config, bundles[method], tmp_path / "map.h5", pm)
    assert built.recovery is None
