"""``scaleframe collect``: drive a world with its behaviour policy and write the dataset.

The collection is planned up front from the seed: trajectory i has its own seed, lighting
(alternating the world's ``data_lighting``, e.g. ``morning`` / ``afternoon``), duration, and whether
it ends in a collision. How the world drives itself is the world's own setting (the simulated
Scout's ``world.behaviour``). Planned
trajectories missing from the output dataset are driven (by ``workers`` processes) and written one
whole trajectory at a time by this process alone, so a re-run resumes with what is missing and the
same seed always gives the same dataset contents, whatever the number of workers.
"""

from __future__ import annotations

import functools
import inspect
import math
import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from scaleframe.data.format import DatasetError
from scaleframe.data.writer import DatasetWriter, Trajectory
from scaleframe.errors import ConfigError

if TYPE_CHECKING:  # the protocols import torch; a collection does not need it
    from scaleframe.interfaces import CollectingWorld


class CollectConfig(BaseModel):
    """Settings of ``scaleframe collect``; the ``[collect]`` section of the config."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    minutes: float = Field(35.0, gt=0, description="simulated minutes to collect (the paper's 35)")
    trajectory_seconds: tuple[float, float] = (40.0, 110.0)
    collision_share: float = Field(0.1, ge=0, le=1,
                                   description="share of trajectories that end in a collision")
    workers: int = Field(1, ge=1)
    # the label of teleoperated trajectories (a simulated collection alternates the world's presets)
    lighting: Literal["morning", "afternoon"] | None = None


@dataclass(frozen=True)
class TrajectoryPlan:
    """One planned trajectory. ``offset_s``: the planned seconds of the earlier trajectories of
    the same lighting that do not end in a collision; a world's behaviour policy may use it to give
    each trajectory its own share of one drive over the world (the simulated Scout's tour of its
    paths), so that a collection's trajectories, driven apart, together cover the world."""

    index: int
    seed: int
    lighting: str
    duration_s: float
    collide: bool
    offset_s: float = 0.0


def plan_collection(config: CollectConfig, seed: int, lighting: Sequence[str], start: int = 0,
                    seconds: float | None = None) -> list[TrajectoryPlan]:
    """Trajectories ``start, start+1, ...`` until their planned durations cover ``seconds``
    (default: the config's minutes), from the config and seed alone; trajectory i has the
    lighting ``lighting[i % len(lighting)]`` (the world's ``data_lighting``).

    Trajectory i depends only on (seed, i), never on how many there are, so collecting more
    minutes into an existing dataset extends it without changing what is already there (its
    ``offset_s`` sums the trajectories before it, each of which depends only on (seed, its index)).
    """
    lo, hi = config.trajectory_seconds
    if not 0 < lo <= hi:
        raise ConfigError(f"collect.trajectory_seconds = {[lo, hi]}: expected 0 < min <= max")
    budget = config.minutes * 60.0 if seconds is None else seconds
    # an exact share of collision trajectories in every prefix, at a phase set by the seed
    phase = float(np.random.default_rng([seed, 0xC011]).random())
    share = config.collision_share

    def draw(i: int) -> tuple[float, int, bool]:
        rng = np.random.default_rng([seed, i])
        duration = float(rng.uniform(lo, hi))
        collide = math.floor((i + 1) * share + phase) > math.floor(i * share + phase)
        return duration, int(rng.integers(0, 2**31 - 1)), collide

    # each lighting's schedule so far: what the trajectories before ``start`` were planned to drive
    offsets = [0.0] * len(lighting)
    for i in range(start):
        duration, _, collide = draw(i)
        if not collide:
            offsets[i % len(lighting)] += duration
    plans: list[TrajectoryPlan] = []
    total = 0.0
    while total < budget:
        i = start + len(plans)
        duration, traj_seed, collide = draw(i)
        slot = i % len(lighting)
        plans.append(TrajectoryPlan(i, traj_seed, lighting[slot], duration, collide, offsets[slot]))
        if not collide:
            offsets[slot] += duration
        total += duration
    return plans


def drive_trajectory(world: CollectingWorld, plan: TrajectoryPlan) -> Trajectory:
    """Drive one planned trajectory with the world's behaviour policy and record it."""
    rng = np.random.default_rng(plan.seed)
    if _takes_offset(world):
        policy = world.behaviour_policy(rng, plan.collide, plan.duration_s, offset_s=plan.offset_s)
    else:  # a world written before the schedule offset
        policy = world.behaviour_policy(rng, plan.collide, plan.duration_s)
    obs, info = world.reset(seed=plan.seed, options={"lighting": plan.lighting,
                                                     "start": policy.start_pose()})
    steps = max(2, int(round(plan.duration_s * world.control_rate_hz)))
    rows: dict[str, list[Any]] = {k: [] for k in ("rgb", "odom", "action", "collision", "time", "gt_pose")}
    for t in range(steps):
        action = policy.act(obs, info)
        rows["rgb"].append(obs["rgb"])
        rows["odom"].append(obs["odom"])
        rows["gt_pose"].append(info["pose"])
        rows["time"].append(t / world.control_rate_hz)
        obs, _, _, _, info = world.step(action)
        rows["action"].append(np.asarray(action, np.float32))
        rows["collision"].append(bool(info["collision"]))
        if info["collision"]:
            break  # the paper's collision is terminal: the trajectory ends with it
    return Trajectory(index=plan.index, rgb=np.stack(rows["rgb"]), odom=np.stack(rows["odom"]),
                      action=np.stack(rows["action"]), collision=np.array(rows["collision"]),
                      time=np.array(rows["time"]), gt_pose=np.stack(rows["gt_pose"]),
                      lighting=plan.lighting, seed=plan.seed,
                      attrs={"planned_collision": plan.collide, "planned_seconds": plan.duration_s})


def _takes_offset(world: Any) -> bool:
    try:
        params = inspect.signature(world.behaviour_policy).parameters
    except (TypeError, ValueError):
        return False
    return "offset_s" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


def build_world(name: str, fields: dict[str, Any], disabled: tuple[str, ...] = ()) -> Any:
    """Build a world component from plain values (in a worker process, too)."""
    from scaleframe.plugins import load_plugins

    info = load_plugins(disabled=disabled).get("world", name)
    return info.build(info.component.config(**fields))


@dataclass(frozen=True)
class CollectionWorld:
    """What a collection needs of its world: a picklable builder (one world per worker), the
    dataset's root attributes, and the lighting presets the trajectories alternate over."""

    make: Callable[[], Any]
    attrs: dict[str, Any]
    lighting: tuple[str, ...]


def collection_world(name: str, fields: dict[str, Any], config_toml: str, disabled: tuple[str, ...] = ()
                     ) -> CollectionWorld:
    """The world ``name`` for a collection, once it is known to drive itself
    (:class:`scaleframe.interfaces.CollectingWorld`)."""
    from scaleframe.interfaces import CollectingWorld

    make_world = functools.partial(build_world, name, fields, tuple(disabled))
    probe = make_world()
    try:
        if not isinstance(probe, CollectingWorld):
            raise ConfigError(f"world {name!r} cannot drive itself to collect data; "
                              "use a simulated world such as garden")
        return CollectionWorld(make_world, {**probe.dataset_attrs(), "collect_config": config_toml},
                               tuple(probe.data_lighting))
    finally:
        probe.close()


# -- workers ----------------------------------------------------------------------------------

_worker_world: Any = None
_parent_pid = 0


def _init_worker(make_world: Callable[[], Any], parent: int) -> None:
    global _worker_world, _parent_pid
    os.environ.setdefault("LP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    _worker_world, _parent_pid = make_world(), parent


def _work(plan: TrajectoryPlan) -> Trajectory:
    if os.getppid() != _parent_pid:  # the collector was killed: do not drive on alone
        os._exit(1)
    return drive_trajectory(_worker_world, plan)


def _driven(make_world: Callable[[], Any], todo: list[TrajectoryPlan], config: CollectConfig
            ) -> Iterator[Trajectory]:
    if not todo:  # a complete dataset: no world to build
        return
    if config.workers == 1 or len(todo) <= 1:
        world = make_world()
        try:
            for plan in todo:
                yield drive_trajectory(world, plan)
        finally:
            world.close()
        return
    ctx = mp.get_context("spawn")  # no inherited GL contexts or threads in the workers
    with ctx.Pool(min(config.workers, len(todo)), _init_worker,
                  (make_world, os.getpid())) as pool:
        yield from pool.imap_unordered(_work, todo)


def collect(world: CollectionWorld, out: str | Path, config: CollectConfig, seed: int,
            progress: Callable[[Trajectory, int, int], None] | None = None) -> dict[str, int]:
    """Collect every planned trajectory missing from ``out``; returns counts.

    world: from :func:`collection_world`; its builder is called once per worker process, and its
           attrs (scenario, world seed, rate, image size, field of view, robot limits) must be
           those of a resumed dataset.
    """
    make_world, attrs = world.make, world.attrs
    target_s = config.minutes * 60.0
    with DatasetWriter(out, attrs) as writer:
        previous = writer.attrs.get("collect_seed")
        if previous is not None and int(previous) != seed:
            raise DatasetError(f"{out} was collected with --seed {int(previous)}, not {seed}; use the same "
                               "seed to resume, or another --out")
        writer.set_attr("collect_seed", seed)
        lengths = writer.lengths()
        already = len(lengths)
        plans = plan_collection(config, seed, world.lighting)
        written = 0
        while True:
            todo = [p for p in plans if p.index not in lengths]
            for traj in _driven(make_world, todo, config):
                writer.write(traj)
                lengths[traj.index] = traj.length
                written += 1
                if progress is not None:
                    progress(traj, len(lengths), len(plans))
            # collisions end trajectories early: plan more until the frames cover the minutes
            driven_s = sum(lengths[p.index] for p in plans) / float(attrs["rate_hz"])
            if driven_s >= target_s:
                break
            plans += plan_collection(config, seed, world.lighting, start=len(plans), seconds=target_s - driven_s)
    return {"planned": len(plans), "already_there": already, "written": written}

