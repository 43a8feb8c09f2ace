"""Payloads of the event hooks: what the deployment loop and the evaluation tell observers.

Each event is a frozen dataclass so that observers cannot change the loop's state, and new fields
can be added later without breaking an observer that ignores them. Poses are ``(x, y, yaw)`` in
metres and radians; ``pose`` is ground truth and exists only in simulation (``None`` on a robot).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class TrialStart:
    """A navigation trial is about to start (the world has been reset)."""

    trial_id: str
    method: str
    world: str  # component name of the world, e.g. "garden"
    start_pose: tuple[float, float, float] | None
    goal_pose: tuple[float, float, float] | None
    goal_rgb: np.ndarray | None  # uint8 [H, W, 3]
    conditions: dict[str, Any] = field(default_factory=dict)  # lighting, slip, obstacles, ...
    world_object: Any = None  # the World, for observers that draw it (the visualizer)
    map_object: Any = None  # the topological map, if the method uses one
    route: tuple[int, ...] = ()  # node ids from the start node to the goal node


@dataclass(frozen=True)
class StepEvent:
    """One control step has been executed."""

    trial_id: str
    t: int  # control step index, from 0
    time_s: float  # simulated (or wall-clock, on a robot) seconds since the trial started
    rgb: np.ndarray  # uint8 [H, W, 3], the frame the action was computed from
    odom: np.ndarray  # float32 [3], wheel-odometry pose
    action: np.ndarray  # float32 [2], (v m/s, w rad/s) as sent
    pose: tuple[float, float, float] | None  # ground truth, simulation only
    node: int | None  # localized node id, None when lost
    mode: str  # "navigate", "recover" or "arrived"
    route: tuple[int, ...] = ()  # remaining route, node ids
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class LocalizedEvent:
    """The robot has been localized to a node (also after a recovery: ``recovered=True``)."""

    trial_id: str
    t: int
    node: int
    value: float  # V(z_t, z_node) of the best node
    recovered: bool = False
    # the signal the localization is decided by: "value" (V >= V_loc), "place" (the recent frames'
    # mean best place match ``place`` >= ``place_threshold``) or "truth" (a diagnostic reading the
    # simulator's pose); the gates' values where they are on
    by: str = "value"
    v_loc: float | None = None
    place: float | None = None
    place_threshold: float | None = None
    novelty: float | None = None
    novelty_threshold: float | None = None
    ground: float | None = None
    ground_threshold: float | None = None


@dataclass(frozen=True)
class LostEvent:
    """Localization failed: the best node's value is below the threshold V_loc (or the place
    match below its threshold), or (with ``navigation.lost_ground_quantile``) the ground just ahead
    is unlike the data's."""

    trial_id: str
    t: int
    best_node: int
    best_value: float
    threshold: float
    novelty: float | None = None  # set when the novelty gate, not V, found the robot lost
    novelty_threshold: float | None = None
    # set when the ground gate (navigation.lost_ground_quantile) found the robot lost
    ground: float | None = None
    ground_threshold: float | None = None
    # the signals that found the robot lost ("value", "place", "novelty", "ground"), and the place
    # likelihood's recent mean best match and its threshold (``navigation.belief_likelihood = "place"``)
    lost_by: tuple[str, ...] = ()
    place: float | None = None
    place_threshold: float | None = None


@dataclass(frozen=True)
class PlanChosenEvent:
    """The recovery planner has chosen a plan over affordance codes u_{1:K}.

    codes:           float32 [K, U], the chosen plan.
    subgoals:        float32 [K, D], the latents it imagines (psi rolled out).
    cost:            its total cost; ``cost_terms`` splits it by term.
    candidate_codes: float32 [N, K, U] and ``candidate_costs`` float32 [N]: what was weighed.
    candidate_subgoals: float32 [N, K, D] or None.
    """

    trial_id: str
    t: int
    codes: np.ndarray
    subgoals: np.ndarray
    cost: float
    cost_terms: dict[str, float]
    candidate_codes: np.ndarray
    candidate_costs: np.ndarray
    candidate_subgoals: np.ndarray | None = None


@dataclass(frozen=True)
class TrialEnd:
    """A trial has ended (goal reached, intervention, or the operator stopped it).

    ``reason`` (:mod:`scaleframe.navigation.judge`): ``goal`` (within the world's goal radius, a
    success), ``arrived`` (the navigator's own word where there is no ground truth, a success),
    ``arrived_elsewhere`` (the navigator stopped, but outside the goal radius), ``collision``,
    ``no_progress``, ``left_world``, ``time_limit`` (``navigation.max_steps`` or the world's own
    limit), ``terminated`` (the world ended the episode for a reason of its own) and ``stopped``
    (Ctrl-C or an error ended it).
    """

    trial_id: str
    success: bool
    reason: str
    steps: int
    distance_m: float  # path length driven
    metrics: dict[str, Any] = field(default_factory=dict)
