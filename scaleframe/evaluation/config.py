"""The ``[eval]`` section (how trials are drawn and judged), and the settings of a diagnostic
method (an oracle row: ground truth in place of one part of a method)."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from scaleframe.components import MethodConfig


class EvalConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    seed: int = 0  # every trial (start, goal, conditions) derives from this
    trials: int = Field(10, ge=1)  # per scenario and difficulty
    difficulties: list[str] = ["easy", "medium", "hard"]
    slip: float = Field(0.1, ge=0, le=1)  # wheel slip in every trial, moderate
    # shares of trials with one challenge each; the rest are nominal
    share_unseen_lighting: float = Field(0.2, ge=0, le=1)
    share_obstacles: float = Field(0.2, ge=0, le=1)
    share_active_init: float = Field(0.2, ge=0, le=1)
    unseen_lighting: list[str] = ["noon", "dusk", "overcast"]
    obstacles: int = Field(3, ge=1)  # novel obstacles placed on the route in an obstacle trial
    active_init_offset_m: tuple[float, float] = (2.0, 6.0)  # start this far beside the route's start
    time_per_metre_s: float = Field(3.0, gt=0)  # time limit: this per metre of route, plus slack
    time_slack_s: float = Field(60.0, ge=0)
    bootstrap: int = Field(2000, ge=100)  # resamples of the paired intervals
    # trial spec 2: a goal is a place the data saw, a frame within this distance and heading of the
    # goal pose (a route is drawn again until its goal is); 0: any goal on the paths (spec 1)
    goal_seen_m: float = Field(1.0, ge=0)
    goal_seen_rad: float = Field(0.5, gt=0)


#: what each diagnostic puts in from the simulator's ground truth, and what it reads of the world
#: (names of ``scaleframe.interfaces.GROUND_TRUTH``)
DIAGNOSTICS: dict[str, tuple[str, frozenset[str]]] = {
    "drive": ("true localization and goal node, a geometric driver on the map's route to the goal node's "
              "true position (not on to the goal pose), giving way to the moving things by their true paths "
              "where the world declares them",
              frozenset({"pose", "occupancy"})),
    "localize": ("true localization and goal node, the method's own controller", frozenset({"pose"})),
    "pose": ("true localization and goal node, the method's controller driving on the true relative poses of "
             "its targets", frozenset({"pose"})),
    "goal": ("true goal node, the method's own localization and controller", frozenset({"pose"})),
}


class DiagnosticMethodConfig(MethodConfig):
    """A diagnostic row (``oracle-*``): a method's bundle and map with one part replaced by the
    simulator's ground truth (``diagnostic``, see :data:`DIAGNOSTICS`), for evaluation only.

    True nodes are the map nodes nearest a ground-truth pose (``gt_pose``): of those facing within
    ``heading_tolerance_rad`` of the pose's heading, the nearest, unless a node facing elsewhere is
    more than ``heading_slack_m`` nearer. The ``drive`` settings are its geometric driver's: pure
    pursuit at ``speed_m_s`` toward a point ``lookahead_m`` ahead on a path planned between
    consecutive route nodes on the episode's free cells within ``corridor_m`` of the straight
    segment joining them, ``margin_m`` clear of what is blocked where it can be. The corridor is
    tested on the layout's grid; where the episode's novel obstacles block a leg the layout allows,
    the leg goes around them within ``detour_m`` of the segment.
    """

    diagnostic: Literal["drive", "localize", "pose", "goal"]
    heading_tolerance_rad: float = Field(0.7, gt=0, le=math.pi)
    heading_slack_m: float = Field(1.0, ge=0)
    corridor_m: float = Field(3.0, gt=0)
    detour_m: float = Field(8.0, gt=0)  # around novel obstacles where the layout has a path in the corridor
    margin_m: float = Field(0.25, ge=0)
    speed_m_s: float = Field(1.0, gt=0)
    lookahead_m: float = Field(1.0, gt=0)
    heading_gain: float = Field(1.8, gt=0)  # rad/s per rad of heading error
