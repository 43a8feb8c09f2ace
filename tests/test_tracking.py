"""The ``pose`` controller's ``track`` estimate: the robot's pose in the map's metric frame."""

import math

import numpy as np
import pytest
from scaleframe_plugins.controllers.tracking import MapPoseTracker, TrackerSettings, consensus

from scaleframe.navigation.pose_graph import compose, inverse


def _seen(robot: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """What an exact pose network would say: each node's pose in the robot's frame."""
    return compose(inverse(robot), nodes)


def test_compose_and_inverse_undo_each_other():
    a, b = np.array([1.0, -2.0, 0.7]), np.array([[3.0, 0.5, -2.0], [0.0, 0.0, 3.0]])
    back = compose(inverse(a), compose(a, b))
    assert back[:, :2] == pytest.approx(b[:, :2])
    assert np.cos(back[:, 2] - b[:, 2]) == pytest.approx(np.ones(2))


def test_consensus_takes_the_group_that_weighs_most_not_the_mean_of_all():
    poses = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.05], [0.1, 0.1, -0.05], [6.0, 3.0, 1.0]])
    pose, support = consensus(poses, np.array([1.0, 1.0, 1.0, 2.5]), 1.0, 0.6)
    assert pose[:2] == pytest.approx([0.1, 1 / 30], abs=1e-9) and support == pytest.approx(3.0)


def test_odometry_carries_the_pose_through_a_turn_on_the_spot_where_no_node_measures_it():
    # the route turns around on the spot: node 0 1 m ahead facing the robot's way, node 1 at the
    # same place facing back, node 2 3 m behind the robot facing back; node 3, 2 m ahead on
    # another trajectory, faces the robot's way too (a pose is taken up where two nodes agree)
    nodes = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, math.pi], [-2.0, 0.0, math.pi], [2.0, 0.2, 0.1]])
    tracker = MapPoseTracker(TrackerSettings(gain=1.0, confirm_frames=1))
    robot = np.array([0.0, 0.0, 0.0])
    tracker.predict((5.0, 5.0, 1.0))  # the odometry's own frame is another
    assert tracker.update(nodes, _seen(robot, nodes))
    assert tracker.pose == pytest.approx(robot)
    # turning on the spot by 2.4 rad, the network sees nothing it knows: its estimates are
    # nonsense, each frame another (a node straight ahead, facing the robot's way), and no node
    # faces the robot's way by the held pose; odometry alone carries the pose
    rng = np.random.default_rng(0)
    for k in range(1, 4):  # 0.8 rad a frame: no node faces the robot's way within 0.6 rad
        tracker.predict((5.0, 5.0, 1.0 + 0.8 * k))
        garbage = np.stack([rng.uniform(1.0, 5.0, 4), rng.uniform(-0.5, 0.5, 4), np.zeros(4)], -1)
        tracker.update(nodes, garbage)
    assert tracker.pose == pytest.approx([0.0, 0.0, 2.4])
    ahead = tracker.in_robot_frame(nodes)
    assert ahead[2, :2] == pytest.approx([2 * math.cos(math.pi - 2.4), 2 * math.sin(math.pi - 2.4)])
    assert ahead[2, 0] > 1.4  # node 2, behind when the turn began, is ahead on the left


def test_disagreeing_measurements_move_the_pose_only_after_reset_frames():
    nodes = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    tracker = MapPoseTracker(TrackerSettings(gain=0.5, reset_frames=3, confirm_frames=1))
    tracker.predict((0.0, 0.0, 0.0))
    tracker.update(nodes, _seen(np.zeros(3), nodes))
    elsewhere = _seen(np.array([-2.5, 0.0, 0.0]), nodes)  # the robot 2.5 m back: beyond the 2 m gate
    for _ in range(2):
        tracker.predict((0.0, 0.0, 0.0))
        tracker.update(nodes, elsewhere)
        assert tracker.pose == pytest.approx(np.zeros(3))  # one bad frame does not move it
    tracker.predict((0.0, 0.0, 0.0))
    tracker.update(nodes, elsewhere)
    assert tracker.pose == pytest.approx([-2.5, 0.0, 0.0])
    # agreeing measurements pull it by the gain
    tracker.update(nodes, _seen(np.array([-1.5, 0.0, 0.0]), nodes))
    assert tracker.pose == pytest.approx([-2.0, 0.0, 0.0])


def test_a_pose_is_taken_up_only_where_two_nodes_agree_on_it_frame_after_frame():
    nodes = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    tracker = MapPoseTracker(TrackerSettings(confirm_frames=3))
    one = _seen(np.zeros(3), nodes)
    one[1] = [1.0, 3.0, 0.0]  # the second node's estimate puts the robot 3 m to the side
    assert not tracker.update(nodes, one) and tracker.candidate is None
    for turn in (0.0, 0.1):  # agreeing, not yet for three frames
        tracker.predict((0.0, 0.0, turn))
        assert not tracker.update(nodes, _seen(np.array([0.0, 0.0, turn]), nodes))
        assert tracker.candidate == pytest.approx([0.0, 0.0, turn])
    tracker.predict((0.0, 0.0, 0.2))
    assert tracker.update(nodes, _seen(np.array([0.0, 0.0, 0.2]), nodes))
    assert tracker.pose == pytest.approx([0.0, 0.0, 0.2])
    # nonsense that does not turn with the robot (both nodes "2 m straight ahead" while it turns
    # on the spot) is never confirmed
    tracker = MapPoseTracker(TrackerSettings(confirm_frames=3))
    for k in range(8):
        tracker.predict((0.0, 0.0, 0.35 * k))
        assert not tracker.update(nodes, np.tile([2.0, 0.0, 0.0], (2, 1)))
