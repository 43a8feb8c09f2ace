"""The place likelihood's poses carried by odometry (``navigation.belief_likelihood = "place"``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from navigation_stubs import StubModel

from scaleframe.errors import ConfigError
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.localization import PARTICLE_GAP_SIMILARITY, BeliefTracker, Localizer, particle_settings
from scaleframe.navigation.particles import ParticleBelief, ParticleSettings
from scaleframe.navigation.place_index import PlaceIndex
from scaleframe.navigation.topological_map import TopologicalMap

GAP = (10.0, 17.0)  # no node of the path between these x (m)


def gap_map() -> tuple[TopologicalMap, torch.Tensor]:
    """A path along y = 0 (x = 0..27, one node a metre, none in GAP) and, 50 m away in a part of
    its own, a stretch whose nodes look a little like the gap's places; random unit descriptors."""
    xs = [x for x in range(28) if not GAP[0] <= x <= GAP[1]]
    path = np.array([[x, 0.0, 0.0] for x in xs])
    alike = np.array([[x, 50.0, 0.0] for x in range(int(GAP[0]), int(GAP[1]) + 1)])
    pose = np.concatenate([path, alike]).astype(np.float32)
    traj = np.array([0] * len(path) + [1] * len(alike))
    edges = np.array([[i, i + 1] for i in range(len(pose) - 1) if traj[i] == traj[i + 1]])
    m = len(pose)
    desc = torch.nn.functional.normalize(torch.randn(m, 64, generator=torch.Generator().manual_seed(0)), dim=1)
    tmap = TopologicalMap(torch.zeros(m, 2), np.arange(m), traj, pose.copy(), None, edges,
                          np.ones(len(edges), np.float32), metric_pose=pose)
    return tmap, desc


def frame_descriptor(x: float, tmap: TopologicalMap, desc: torch.Tensor) -> torch.Tensor:
    """What the robot at (x, 0) sees: the path's node there, or in the gap a view whose best match
    (0.7, a weak one) is the look-alike stretch's node of the same x."""
    pose = tmap.metric_pose
    on_path = np.flatnonzero((tmap.trajectory == 0) & (np.abs(pose[:, 0] - x) <= 0.5))
    if len(on_path):
        return desc[int(on_path[0])]
    alike = int(np.argmin(np.where(tmap.trajectory == 1, np.abs(pose[:, 0] - x), np.inf)))
    other = torch.nn.functional.normalize(torch.randn(64, generator=torch.Generator().manual_seed(int(x * 10))), dim=0)
    other = torch.nn.functional.normalize(other - (other @ desc[alike]) * desc[alike], dim=0)
    return 0.7 * desc[alike] + (1 - 0.7**2) ** 0.5 * other


def drive(step: object, tmap: TopologicalMap, desc: torch.Tensor) -> list[float]:
    """Drive x = 0 .. 27 at 0.5 m a frame; the distance of each frame's localized node from the robot."""
    errors = []
    for x in np.arange(0.0, 27.5, 0.5):
        node = step(frame_descriptor(float(x), tmap, desc), np.array([x, 0.0, 0.0]))  # type: ignore[operator]
        errors.append(float(np.hypot(*(tmap.metric_pose[node, :2] - (x, 0.0)))))
    return errors


def test_the_poses_hold_the_robots_place_through_a_gap_where_the_node_belief_takes_a_look_alike():
    tmap, desc = gap_map()
    index = PlaceIndex(desc, tmap.trajectory)
    xs = np.arange(0.0, 27.5, 0.5)
    in_gap = (xs > GAP[0]) & (xs < GAP[1])
    cfg = NavigationConfig()
    belief = ParticleBelief(tmap.metric_pose, tmap.graph(), PARTICLE_GAP_SIMILARITY, particle_settings(cfg))
    held = []  # the weight within 3 m of the robot, every frame

    def step(d: torch.Tensor, odom: np.ndarray) -> int:
        node = belief.step(index, d, odom)[0]
        assert belief.particles is not None
        held.append(float(belief.weights[np.hypot(*(belief.particles[:, :2] - odom[:2]).T) <= 3.0].sum()))
        return node

    errors = np.array(drive(step, tmap, desc))
    assert (errors[~in_gap] <= 1.0).all()  # on the path, its node; right after the gap too
    assert min(np.array(held)[in_gap]) > 0.8  # in the gap the weight stays with the robot, carried by odometry


def test_the_particle_belief_is_repeatable_starts_afresh_on_reset_and_finds_a_kidnapped_robot():
    tmap, desc = gap_map()
    index = PlaceIndex(desc, tmap.trajectory)
    cfg = NavigationConfig(belief_likelihood="place")
    tracker = BeliefTracker(Localizer(tmap, StubModel(), cfg, index))
    first = [tracker.localize(torch.zeros(2), desc[i], tmap.metric_pose[i]) for i in range(8)]
    assert [loc.node for loc in first] == list(range(8)) and {loc.searched for loc in first} == {"particles"}
    assert all(loc.place_similarity == pytest.approx(1.0, abs=1e-5) for loc in first)
    tracker.reset()
    again = [tracker.localize(torch.zeros(2), desc[i], tmap.metric_pose[i]) for i in range(8)]
    assert [loc.node for loc in again] == [loc.node for loc in first]
    # carried off 4 m without odometry (the poses only spread), the robot is found again within a few
    # frames: the poses drawn afresh at the best match outweigh the rest
    found = [tracker.localize(torch.zeros(2), desc[3], None).node for _ in range(10)]
    assert found[0] == 7 and found[-1] == 3


def test_the_place_likelihood_needs_the_maps_pose_graph_and_says_so_in_one_line():
    tmap, desc = gap_map()
    tmap.metric_pose = None
    with pytest.raises(ConfigError) as err:
        BeliefTracker(Localizer(tmap, StubModel(), NavigationConfig(belief_likelihood="place"),
                                PlaceIndex(desc, tmap.trajectory)))
    assert "\n" not in str(err.value) and "belief_likelihood=value" in str(err.value)
    with pytest.raises(ValueError, match="pose-graph pose"):
        ParticleBelief(np.full((3, 3), np.nan), tmap.graph(), 0.6, ParticleSettings())
