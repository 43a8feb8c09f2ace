"""The ``pose`` controller's ``particles`` estimate: Monte Carlo localization over the pose graph."""

import math

import numpy as np
import pytest
from scaleframe_plugins.controllers.tracking import ParticlePoseTracker, ParticleSettings

from scaleframe.navigation.pose_graph import compose, compose_rows, inverse

NODES = np.array([[1.0, 0.0, 0.0], [2.0, 0.3, 0.1], [3.0, -0.2, 0.0], [2.5, 0.8, -0.1]])


def _seen(robot: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """What an exact pose network would say: each node's pose in the robot's frame."""
    return compose(inverse(robot), nodes)


def test_row_wise_compose_matches_the_single_pose_one():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    many = compose_rows(a, b)
    for k in range(5):
        assert many[k] == pytest.approx(compose(a[k], b[k]))


def test_exact_measurements_pull_the_cloud_onto_the_robot_from_a_node_a_metre_off():
    robot = np.array([0.2, 0.1, 0.05])
    at = np.array([1.0, 0.0, 0.0])  # localized at the nearest node, 0.8 m ahead
    tracker = ParticlePoseTracker()
    assert not tracker.update(NODES, _seen(robot, NODES))  # nothing localized: no estimate
    tracker.predict((0.0, 0.0, 0.0))
    for _ in range(6):
        tracker.predict((0.0, 0.0, 0.0))
        assert tracker.update(NODES, _seen(robot, NODES), at=at)
    assert math.dist(tracker.pose[:2], robot[:2]) < 0.1 and abs(tracker.pose[2] - robot[2]) < 0.05


def test_one_node_saying_nonsense_frame_after_frame_is_outvoted_not_adopted():
    robot = np.zeros(3)
    tracker = ParticlePoseTracker()
    tracker.predict((0.0, 0.0, 0.0))
    for _ in range(10):
        seen = _seen(robot, NODES)
        seen[1] = [0.5, 0.0, 0.0]  # node 1 "half a metre ahead": the robot 1.5 m off by it
        tracker.predict((0.0, 0.0, 0.0))
        tracker.update(NODES, seen, at=NODES[0])
    assert math.dist(tracker.pose[:2], robot[:2]) < 0.15


def test_odometry_carries_the_cloud_where_nothing_measures():
    robot = np.zeros(3)
    tracker = ParticlePoseTracker()
    tracker.predict((4.0, 4.0, 1.0))  # the odometry's own frame is another
    for _ in range(6):
        tracker.update(NODES, _seen(robot, NODES), at=NODES[0])
    for k in range(1, 5):  # a turn on the spot of 2.4 rad: every estimate faces away, none measures
        tracker.predict((4.0, 4.0, 1.0 + 0.6 * k))
        assert tracker.update(NODES, np.tile([2.0, 0.0, 2.0], (len(NODES), 1)))
    assert tracker.pose[:2] == pytest.approx([0.0, 0.0], abs=0.1)
    assert tracker.pose[2] == pytest.approx(2.4, abs=0.1)


def test_the_same_frames_give_the_same_estimate_after_reset():
    tracker = ParticlePoseTracker(ParticleSettings(count=64))

    def run() -> np.ndarray:
        tracker.reset()
        for k in range(4):
            tracker.predict((0.1 * k, 0.0, 0.0))
            tracker.update(NODES, _seen(np.array([0.1 * k, 0.0, 0.0]), NODES), at=NODES[0])
        return tracker.pose.copy()

    assert np.array_equal(run(), run())


def test_the_controller_on_particles_turns_toward_a_node_behind_that_the_network_cannot_see():
    # as the track test in test_controllers: nodes 0 and 1 ahead place the robot; nodes 2-4 face
    # back, the network puts them 3-4 m straight ahead, the map puts node 3 1.5 m behind
    import torch
    from scaleframe_plugins.controllers.pose import PoseController, PoseControllerConfig

    from scaleframe.interfaces import ControlInput

    class Preset(PoseController):
        def forward(self, z: torch.Tensor, z_node: torch.Tensor) -> torch.Tensor:
            n = len(z_node)
            return torch.cat([z_node[:, :2], torch.zeros(n, 1), torch.ones(n, 1)], -1)

    d = 8
    poses = np.array([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, math.pi], [-1.5, 0.0, math.pi],
                      [-2.5, 0.0, math.pi]])
    targets = torch.zeros(5, d)
    targets[:, 0] = torch.tensor([0.5, 1.0, 3.0, 3.5, 4.0])
    ids = np.arange(5)
    ctl = Preset(PoseControllerConfig(latent_dim=d, estimate="particles", fuse=1.0, avoid_obstacles=False))
    ctl.reset()
    for _ in range(6):
        out = ctl.act(ControlInput(np.zeros((64, 64, 3), np.uint8), torch.zeros(d), (0.0, 0.0, 0.0), targets, ids,
                                   np.zeros((5, 3)), ids, None, None, False, None, -3.0, 3,  # type: ignore[arg-type]
                                   poses))
    assert out.info["tracked"] == 1.0
    # node 3 or 4 (1.5 m is the lookahead: which of them is a matter of centimetres), straight behind
    assert out.info["target_dx"] < -1.2 and abs(out.info["target_dy"]) < 0.3
    assert out.action[0] == 0.0 and abs(out.action[1]) > 1.0  # it turns on the spot
