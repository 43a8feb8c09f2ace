"""Trials fixed by a seed: every method meets the same starts, goals and conditions.

Per scenario and difficulty, ``trials`` trials: a start and goal on the paths whose route length
lies in the difficulty band (scaled with the world), wheel slip always on, and in fixed shares of
the trials one challenge each: a lighting preset the data never saw, novel obstacles on the route,
or a start off the mapped paths beside the route's start ("active initialization").

Trial spec versions (``TRIAL_SPEC_VERSION``, written into ``trials_spec.json``): 1, any goal on
the paths; 2, a goal is a place the data saw (a frame within ``eval.goal_seen_m`` and
``eval.goal_seen_rad`` of the goal pose): a route whose goal the data never saw is drawn again
with the next seed of that trial, so a map built from the data can serve every trial. The start
keeps its condition (active initialization stays off the paths); a trial whose first draw already
meets the rule is the same as in version 1.
"""

from __future__ import annotations

import json
import math
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scaleframe.evaluation.config import EvalConfig
from scaleframe.interfaces import EvaluationWorld

CONDITIONS = ("nominal", "unseen_lighting", "obstacles", "active_init")
TRIAL_SPEC_VERSION = 2
#: draws of a route per trial before giving up on a goal the data saw
GOAL_DRAWS = 50


@dataclass(frozen=True)
class TrialSpec:
    trial_id: str  # "<scenario>/<difficulty>/<index>"
    scenario: str
    difficulty: str
    index: int
    seed: int
    condition: str
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    route_length_m: float
    lighting: str | None  # None: the world's own default
    slip: float
    obstacles: int
    max_steps: int

    def reset_options(self) -> dict[str, Any]:
        """The world's reset options, the trial's time limit among them (the world truncates there)."""
        options: dict[str, Any] = {"start": self.start, "goal": self.goal, "slip": self.slip}
        if self.lighting is not None:
            options["lighting"] = self.lighting
        if self.obstacles:
            options["obstacles"] = self.obstacles
        options["max_steps"] = self.max_steps
        return options

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrialSpec:
        return cls(**{**d, "start": tuple(d["start"]), "goal": tuple(d["goal"])})


def read_trial_spec(path: Path) -> dict[str, Any]:
    """A ``trials_spec.json``: version 2 (an object) or version 1 (a bare list of trials)."""
    doc = json.loads(path.read_text())
    return doc if isinstance(doc, dict) else {"version": 1, "trials": doc}


def condition_schedule(n: int, cfg: EvalConfig, rng: np.random.Generator) -> list[str]:
    """Exactly round(share * n) trials of each challenge, the rest nominal, in a seeded order."""
    counts = [round(cfg.share_unseen_lighting * n), round(cfg.share_obstacles * n), round(cfg.share_active_init * n)]
    while sum(counts) > n:
        counts[int(np.argmax(counts))] -= 1
    schedule = (["unseen_lighting"] * counts[0] + ["obstacles"] * counts[1] + ["active_init"] * counts[2])
    schedule += ["nominal"] * (n - len(schedule))
    return [schedule[i] for i in rng.permutation(n)]


def off_path_cells(world: EvaluationWorld) -> np.ndarray:
    """World xy [N, 2] of the grid's free cells that are not on a path."""
    grid = world.grid
    rows, cols = np.nonzero(grid.free & ~grid.paths)
    return grid.to_world(rows, cols)


def pose_beside(world: EvaluationWorld, start: tuple[float, float, float], lo: float, hi: float,
                rng: np.random.Generator) -> tuple[float, float, float]:
    """A free pose off the paths, ``lo``-``hi`` m from ``start``, facing a random way."""
    xy = off_path_cells(world)
    d = np.hypot(*(xy - np.asarray(start[:2])).T)
    ok = np.flatnonzero((d >= lo) & (d <= hi))
    if len(ok) == 0:  # a cramped scenario: the nearest off-path free cell
        ok = np.array([int(np.argmin(np.where(d >= 1.0, d, np.inf)))])
    x, y = xy[int(rng.choice(ok))]
    return float(x), float(y), float(rng.uniform(-math.pi, math.pi))


def seen(poses: np.ndarray, goal: tuple[float, float, float], within_m: float, within_rad: float) -> bool:
    """Whether some pose of ``poses`` [N, 3] lies within ``within_m`` and ``within_rad`` of ``goal``."""
    near = np.hypot(poses[:, 0] - goal[0], poses[:, 1] - goal[1]) <= within_m
    return bool(np.any(np.abs(np.angle(np.exp(1j * (poses[near, 2] - goal[2])))) <= within_rad))


def make_trials(world: EvaluationWorld, scenario: str, cfg: EvalConfig, difficulty: str,
                data_poses: np.ndarray | None = None) -> list[TrialSpec]:
    """The fixed trials of one scenario and difficulty.

    ``world`` samples the routes: ``reset(seed, options={"difficulty": d})`` leaves the sampled
    route in ``world.route`` (start, goal, length); the time limit is in its control steps.
    ``data_poses`` [N, 3]: the ground-truth poses of the data's frames; with them (and
    ``cfg.goal_seen_m`` > 0) every goal is a place the data saw (spec version 2).
    """
    rate_hz = float(world.control_rate_hz)
    base = [cfg.seed, CONDITIONS_SEED, _stable(scenario), _stable(difficulty)]
    schedule = condition_schedule(cfg.trials, cfg, np.random.default_rng(base))
    check = data_poses is not None and cfg.goal_seen_m > 0
    trials = []
    for i, condition in enumerate(schedule):
        for draw in range(GOAL_DRAWS if check else 1):
            seq = [*base, i] if draw == 0 else [*base, i, draw]  # the first draw is version 1's
            seed = int(np.random.default_rng(seq).integers(0, 2**31 - 1))
            world.reset(seed=seed, options={"difficulty": difficulty})
            route = world.route
            if route is None:
                raise ValueError(f"world {scenario!r} did not sample a route; it cannot run the evaluation")
            if not check or seen(data_poses, tuple(route.goal), cfg.goal_seen_m, cfg.goal_seen_rad):
                break
        else:
            raise ValueError(f"{scenario} {difficulty} trial {i}: the data saw none of {GOAL_DRAWS} goals drawn "
                             f"(within {cfg.goal_seen_m} m and {cfg.goal_seen_rad} rad); collect more data or set "
                             "eval.goal_seen_m=0 (any goal)")
        rng = np.random.default_rng([seed, 1])
        start, goal, length = tuple(route.start), tuple(route.goal), float(route.length)
        lighting, obstacles = None, 0
        if condition == "unseen_lighting":
            lighting = str(rng.choice(cfg.unseen_lighting))
        elif condition == "obstacles":
            obstacles = cfg.obstacles
        elif condition == "active_init":
            start = pose_beside(world, start, *cfg.active_init_offset_m, rng)
        max_steps = int(math.ceil((cfg.time_per_metre_s * length + cfg.time_slack_s) * rate_hz))
        trials.append(TrialSpec(f"{scenario}/{difficulty}/{i:02d}", scenario, difficulty, i, seed, condition,
                                start, goal, length, lighting, cfg.slip, obstacles, max_steps))
    return trials


CONDITIONS_SEED = 0x7E57


def _stable(name: str) -> int:
    """A number for a name that does not change between runs (unlike ``hash``)."""
    return zlib.crc32(name.encode()) % (2**31)
