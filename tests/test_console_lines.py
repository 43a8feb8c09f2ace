"""The run's console: the lost and localized lines name the signal that decided."""

from __future__ import annotations

import io

import numpy as np
import torch
from navigation_stubs import frame_at
from test_place_localization import PlaceStub, line_map

from scaleframe.events import LocalizedEvent, LostEvent
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.console import ConsoleReporter
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.navigation.trial import _tell_decision


class FarValueStub(PlaceStub):
    """The place stub whose V says every node is far (V = -25 < V_loc = -10): only the place match
    can say where the robot is."""

    def value(self, z, z_goal):
        return torch.full((len(z),), -25.0)


class Relay:
    """A hook relay that hands the events to one console reporter."""

    def __init__(self, console: ConsoleReporter) -> None:
        self.scaleframe_lost, self.scaleframe_localized = console.scaleframe_lost, console.scaleframe_localized
        self.scaleframe_plan_chosen = console.scaleframe_plan_chosen


def test_lost_and_localized_again_name_the_place_match_when_it_decided_not_v():
    lat = line_map().latents
    tmap = line_map()
    tmap = TopologicalMap(tmap.latents, tmap.frames, tmap.trajectory, tmap.odom, None, tmap.edges, tmap.weights,
                          rgb=np.stack([frame_at(float(x), float(y)) for x, y in lat.tolist()]),
                          metric_pose=np.c_[tmap.latents.numpy(), np.zeros(len(tmap.latents))].astype(np.float32))
    cfg = NavigationConfig(belief_likelihood="place", lost_place_quantile=0.5)
    nav = Navigator(FarValueStub(), tmap, cfg, None)
    nav.set_goal(frame_at(9.0, 0.0), goal_node=9)
    nav.tracker.place_threshold = 0.9  # below the mapped places' own match (1), above a far frame's
    out = io.StringIO()
    relay = Relay(ConsoleReporter(stream=out, recovery=False))
    frames = [frame_at(20.0, 25.0)] * 3 + [frame_at(float(x), 0.0) for x in range(2, 9)]
    decisions = [nav.decide(rgb) for rgb in frames]
    for t, decision in enumerate(decisions):
        _tell_decision(relay, "run", t, decision, cfg.v_loc)
    assert decisions[0].localization.lost and decisions[0].localization.lost_by == ("place",)
    assert not decisions[-1].localization.lost and decisions[-1].localization.value < cfg.v_loc  # V alone: lost
    lost, again = out.getvalue().strip().splitlines()
    assert "LOST: the place match" in lost and "V =" not in lost, lost
    assert "localized again at node" in again and "the place match" in again and ">=" in again, again
    assert "V =" not in again, again


def test_lines_name_v_and_the_gates_when_they_decided():
    out = io.StringIO()
    console = ConsoleReporter(stream=out)
    console.scaleframe_lost(event=LostEvent("run", 3, 7, -24.9, -10.0, lost_by=("value",)))
    console.scaleframe_localized(event=LocalizedEvent("run", 8, 7, -4.0, True, "value", -10.0, novelty=1.5,
                                                      novelty_threshold=2.0))
    console.scaleframe_lost(event=LostEvent("run", 9, 7, -4.0, -10.0, ground=1.9, ground_threshold=1.2,
                                            lost_by=("ground",)))
    lines = out.getvalue().strip().splitlines()
    assert lines[0].endswith("LOST: V = -24.9 < V_loc = -10; best node 7")
    assert "RECOVERED: localized at node 7: V = -4.0 >= V_loc = -10, novelty 1.5 <= 2.0, after 5 steps" in lines[1]
    assert "LOST: the ground ahead is unlike the ground the data drove on (1.90 > 1.20); best node 7" in lines[2]
    assert "V =" not in lines[2]
