"""``scaleframe collect``: drive a world with its behaviour policy and write the dataset.

A collection is a few long **recordings**, as a robot makes them: one continuous drive per
recording lighting (the world's ``data_lighting``, e.g. ``morning`` / ``afternoon``), each taking
its share of the minutes (minutes / number of lightings). The world is reset once, at the start of
a recording, and never between its parts: the wheel odometry (``obs["odom"]``) and the ground truth
run on unbroken to its end. How the world drives itself is the world's own setting (the simulated
Scout's ``world.behaviour``); one behaviour policy drives a whole recording.

A recording is written as consecutive **chunks**, each one dataset trajectory (one file, written
whole), of lengths drawn from ``collect.trajectory_seconds``, so a killed collection loses at most
the chunk in progress of each recording and training still sees episodes. A planned share of the
chunks (``collect.collision_share``) ends in a collision: the driver heads for the nearest obstacle
at a planned time in the chunk, and the collision frame ends it (training treats it as terminal).
The drive then goes on: the driver backs off and returns to where it left its drive, and the next
chunk begins with the first frame the chassis is clear again (the frames still in contact are not
recorded).

Every chunk's attributes say where it lies in its recording: ``recording`` (its number),
``recording_chunk`` (0-based order within it) and ``continues`` (its first frame is the one a control
step after the previous chunk's last, nothing left out: False for chunk 0 and after a collision's
back-off). Chunk c of recording r is trajectory ``c * R + r`` (R recordings), an index that does not
depend on the minutes asked: collecting more minutes into a dataset drives its recordings on, and
what is there stays as it was.

Everything is fixed by the seed: each recording's drive, and each chunk's length and collision.
Recordings are driven in parallel (one per worker process) and their chunks written as they come
by this process alone, so the same seed gives the same dataset contents whatever the number of
workers. A re-run drives each unfinished recording again from its start to reach its missing chunks
and writes only those; a world that can step without rendering (``render_frames``, ``observe``)
skips the camera for the chunks already written.
"""

from __future__ import annotations

import functools
import inspect
import math
import multiprocessing as mp
import os
import pickle
import queue
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from scaleframe.data.config import CollectConfig
from scaleframe.data.format import DatasetError, group_name
from scaleframe.data.writer import DatasetWriter, Trajectory
from scaleframe.errors import ConfigError, ScaleframeError

if TYPE_CHECKING:  # the protocols import torch; a collection does not need it
    from scaleframe.interfaces import CollectingWorld

#: a back-off that leaves the chassis in contact for this long means the robot is stuck
BACKOFF_LIMIT_S = 30.0
#: a collision chunk may run this much past its planned length while the driver gets to its obstacle
CRASH_GRACE_S = 30.0


@dataclass(frozen=True)
class RecordingPlan:
    """One recording: a continuous drive under ``lighting`` until its chunks hold at least
    ``seconds`` of frames; the world is reset with ``seed`` at its start."""

    recording: int
    recordings: int  # R, how many the collection has
    seed: int
    lighting: str
    seconds: float

    def index(self, chunk: int) -> int:
        """The trajectory index of chunk ``chunk``: independent of the minutes asked."""
        return chunk * self.recordings + self.recording


@dataclass(frozen=True)
class ChunkPlan:
    """One chunk of a recording (one dataset trajectory). ``crash_after_s``: seconds into the
    chunk when the driver heads for the nearest obstacle (None: not a collision chunk)."""

    index: int
    recording: int
    chunk: int
    duration_s: float
    collide: bool
    crash_after_s: float | None


def plan_recordings(config: CollectConfig, seed: int, lighting: Sequence[str]) -> list[RecordingPlan]:
    """One recording per lighting (the world's ``data_lighting``), each a share of the minutes."""
    if not lighting:
        raise ConfigError("the world has no data lighting to record in")
    share = config.minutes * 60.0 / len(lighting)
    return [RecordingPlan(r, len(lighting), int(np.random.default_rng([seed, 0x5EC, r]).integers(0, 2**31 - 1)),
                          str(name), share) for r, name in enumerate(lighting)]


def plan_chunk(config: CollectConfig, seed: int, recording: RecordingPlan, chunk: int) -> ChunkPlan:
    """Chunk ``chunk`` of ``recording``, from (seed, its trajectory index) alone.

    Collisions are spread over the trajectory indices so that every prefix of them holds the
    share ``collision_share`` (to within one), at a phase set by the seed.
    """
    lo, hi = config.trajectory_seconds
    if not 0 < lo <= hi:
        raise ConfigError(f"collect.trajectory_seconds = {[lo, hi]}: expected 0 < min <= max")
    i = recording.index(chunk)
    phase = float(np.random.default_rng([seed, 0xC011]).random())
    share = config.collision_share
    collide = math.floor((i + 1) * share + phase) > math.floor(i * share + phase)
    rng = np.random.default_rng([seed, i])
    duration = float(rng.uniform(lo, hi))
    crash = float(rng.uniform(0.3, 0.7)) * duration if collide else None
    return ChunkPlan(i, recording.recording, chunk, duration, collide, crash)


def drive_recording(world: CollectingWorld, plan: RecordingPlan, config: CollectConfig, seed: int,
                    have: Mapping[int, int] | None = None) -> Iterator[Trajectory]:
    """Drive one recording from its start and yield its chunks, in order, as they are driven.

    have: trajectory index -> frames of the chunks already written; they are driven again (to
          reach the chunks after them) but not yielded, and their lengths must come out the same.
    """
    have = dict(have or {})
    _check_behaviour_signature(world)
    rate = float(world.control_rate_hz)
    rng = np.random.default_rng(plan.seed)
    policy = world.behaviour_policy(rng)
    skip = _can_skip_rendering(world)
    try:
        obs, info = world.reset(seed=plan.seed, options={"lighting": plan.lighting,
                                                         "start": policy.start_pose()})
        rendered = True  # whether obs["rgb"] shows the current state
        recorded, chunk, continues = 0, 0, False
        while recorded < plan.seconds * rate:
            cp = plan_chunk(config, seed, plan, chunk)
            keep = cp.index not in have
            if skip:
                world.render_frames = keep  # type: ignore[attr-defined]
                if keep and not rendered:
                    obs = world.observe()  # type: ignore[attr-defined]
                rendered = keep
            policy.crash_after(cp.crash_after_s)
            rows: dict[str, list[Any]] = {k: [] for k in ("rgb", "odom", "action", "collision", "time", "gt_pose")}
            steps, n = max(2, int(round(cp.duration_s * rate))), 0
            if cp.collide:  # a collision chunk ends with its collision, a little later than planned if need be
                steps += int(CRASH_GRACE_S * rate)
            collided = False
            while n < steps and not collided:
                action = policy.act(obs, info)
                if keep:
                    rows["rgb"].append(obs["rgb"])
                    rows["odom"].append(obs["odom"])
                    rows["gt_pose"].append(info["pose"])
                    rows["time"].append(n / rate)
                obs, _, _, _, info = world.step(action)
                collided = bool(info["collision"])  # the paper's collision is terminal: it ends the chunk
                if keep:
                    rows["action"].append(np.asarray(action, np.float32))
                    rows["collision"].append(collided)
                n += 1
            if cp.collide:
                policy.crash_after(None)  # a crash that did not come in its chunk is called off
            if keep:
                yield Trajectory(index=cp.index, rgb=np.stack(rows["rgb"]), odom=np.stack(rows["odom"]),
                                 action=np.stack(rows["action"]), collision=np.array(rows["collision"]),
                                 time=np.array(rows["time"]), gt_pose=np.stack(rows["gt_pose"]),
                                 lighting=plan.lighting, seed=plan.seed,
                                 attrs={"recording": plan.recording, "recording_chunk": chunk,
                                        "continues": continues, "planned_collision": cp.collide,
                                        "planned_seconds": cp.duration_s})
            elif have[cp.index] != n:
                raise DatasetError(f"{group_name(cp.index)} holds {have[cp.index]} frames but recording "
                                   f"{plan.recording} drives {n} there now: the dataset was collected with "
                                   "other settings (collect.trajectory_seconds, world.behaviour) or another "
                                   "scaleframe; collect into another --out")
            recorded += n
            chunk += 1
            continues = not collided
            if collided and recorded < plan.seconds * rate:  # more chunks to come: back off first
                if skip:  # the frames in contact are never recorded
                    world.render_frames = False  # type: ignore[attr-defined]
                    rendered = False
                obs, info = _back_off(world, policy, obs, info, rate, plan)
    finally:
        if skip:
            world.render_frames = True  # type: ignore[attr-defined]


def _back_off(world: Any, policy: Any, obs: dict[str, Any], info: dict[str, Any], rate: float,
              plan: RecordingPlan) -> tuple[dict[str, Any], dict[str, Any]]:
    """Step the backing-off driver until a step ends with the chassis clear of everything."""
    for _ in range(int(BACKOFF_LIMIT_S * rate)):
        obs, _, _, _, info = world.step(policy.act(obs, info))
        if not info["collision"]:
            return obs, info
    pose = ", ".join(f"{v:.1f}" for v in np.asarray(info["pose"])[:3])
    raise ScaleframeError(f"recording {plan.recording}: the behaviour policy could not back off an obstacle "
                          f"in {BACKOFF_LIMIT_S:g} s (at {pose}); collect with another --seed")


@runtime_checkable
class SkipsRendering(Protocol):
    """A collecting world that can step without rendering (see
    :class:`scaleframe.interfaces.CollectingWorld`): while ``render_frames`` is False, step and
    reset leave ``obs["rgb"]`` as it was; ``observe()`` renders the current observation now.
    Declared here, not among the protocols, as a collection does not import torch."""

    render_frames: bool

    def observe(self) -> dict[str, np.ndarray]: ...


def _can_skip_rendering(world: Any) -> bool:
    return isinstance(world, SkipsRendering)


def _check_behaviour_signature(world: Any) -> None:
    """A world whose behaviour policy drives one trajectory (rng, collide, duration_s) is refused."""
    try:
        params = inspect.signature(world.behaviour_policy).parameters.values()
    except (TypeError, ValueError):
        return
    required = [p for p in params if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    if len(required) > 1:
        raise ConfigError(f"{type(world).__name__}.behaviour_policy takes ({', '.join(p.name for p in required)}): "
                          "a collection now drives whole recordings; give it behaviour_policy(rng) returning a "
                          "policy with start_pose, act and crash_after (scaleframe.interfaces.BehaviourPolicy)")


def build_world(name: str, fields: dict[str, Any], disabled: tuple[str, ...] = ()) -> Any:
    """Build a world component from plain values (in a worker process, too)."""
    from scaleframe.plugins import load_plugins

    info = load_plugins(disabled=disabled).get("world", name)
    return info.build(info.component.config(**fields))


@dataclass(frozen=True)
class CollectionWorld:
    """What a collection needs of its world: a picklable builder (one world per worker), the
    dataset's root attributes, and the lighting presets it records one recording in each."""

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


# -- what is there ------------------------------------------------------------------------------


def _chunks_there(out: Path, stored: Mapping[int, Mapping[str, Any]], plans: Sequence[RecordingPlan]
                  ) -> dict[int, dict[int, int]]:
    """Per recording: trajectory index -> frames of its chunks already written; DatasetError for a
    trajectory that is no chunk of these recordings (an older collection, other lighting presets)."""
    have: dict[int, dict[int, int]] = {p.recording: {} for p in plans}
    by_number = {p.recording: p for p in plans}
    for index, attrs in sorted(stored.items()):
        name = group_name(index)
        if "recording" not in attrs or "recording_chunk" not in attrs:
            raise DatasetError(f"{out} holds trajectories driven one by one, not recordings ({name} has no "
                               "recording attribute); collect into another --out")
        plan = by_number.get(int(attrs["recording"]))
        if plan is None or plan.index(int(attrs["recording_chunk"])) != index or attrs.get("lighting") != plan.lighting:
            lighting = ", ".join(p.lighting for p in plans)
            raise DatasetError(f"{out}: {name} is chunk {attrs['recording_chunk']} of recording {attrs['recording']} "
                               f"({attrs.get('lighting')}), which is not one of this collection's recordings "
                               f"({lighting}); collect into another --out")
        have[plan.recording][index] = int(attrs["length"])
    return have


def _needed(plan: RecordingPlan, config: CollectConfig, seed: int, have: Mapping[int, int], rate: float
            ) -> tuple[bool, int]:
    """(whether the chunks written complete the recording, how many chunks it is expected to have:
    the written ones' frames, then the planned lengths of the rest)."""
    target, frames, chunk = plan.seconds * rate, 0.0, 0
    complete = True
    while frames < target:
        index = plan.index(chunk)
        if index in have:
            frames += have[index]
        else:
            complete = False
            frames += max(2, round(plan_chunk(config, seed, plan, chunk).duration_s * rate))
        chunk += 1
    return complete, chunk


# -- workers ----------------------------------------------------------------------------------


def _worker(make_world: Callable[[], Any], jobs: Any, results: Any, parent: int) -> None:
    """A worker process: drive the recordings it is given, sending each chunk as it is driven."""
    os.environ.setdefault("LP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    world = None
    try:
        while (job := jobs.get()) is not None:
            plan, config, seed, have = job
            try:
                if world is None:
                    world = make_world()
                for traj in drive_recording(world, plan, config, seed, have):
                    if os.getppid() != parent:  # the collector was killed: do not drive on alone
                        os._exit(1)
                    results.put(("chunk", traj))
                results.put(("done", plan.recording))
            except BaseException as exc:  # noqa: BLE001 - sent to the collector, which raises it
                try:
                    payload = pickle.dumps(exc)
                except Exception:  # noqa: BLE001 - an error that cannot travel goes as its message
                    payload = pickle.dumps(ScaleframeError(f"{type(exc).__name__}: {exc}"))
                results.put(("error", payload))
                return
    finally:
        if world is not None:
            world.close()


def _driven(make_world: Callable[[], Any], todo: list[tuple[RecordingPlan, dict[int, int]]],
            config: CollectConfig, seed: int) -> Iterator[Trajectory]:
    """The missing chunks of the recordings ``todo``, as they are driven."""
    if not todo:  # a complete dataset: no world to build
        return
    if config.workers == 1 or len(todo) == 1:
        world = make_world()
        try:
            for plan, have in todo:
                yield from drive_recording(world, plan, config, seed, have)
        finally:
            world.close()
        return
    ctx = mp.get_context("spawn")  # no inherited GL contexts or threads in the workers
    jobs, results = ctx.Queue(), ctx.Queue()
    count = min(config.workers, len(todo))
    for plan, have in todo:
        jobs.put((plan, config, seed, have))
    for _ in range(count):
        jobs.put(None)
    procs = [ctx.Process(target=_worker, args=(make_world, jobs, results, os.getpid()), daemon=True)
             for _ in range(count)]
    for p in procs:
        p.start()
    try:
        pending = len(todo)
        while pending:
            try:
                what, payload = results.get(timeout=1.0)
            except queue.Empty:
                if all(p.exitcode is not None for p in procs):
                    codes = sorted({p.exitcode for p in procs})
                    raise ScaleframeError(f"the collection's worker processes ended (exit code "
                                          f"{', '.join(map(str, codes))}) with {pending} recording(s) unfinished; "
                                          "run the same command again to resume") from None
                continue
            if what == "chunk":
                yield payload
            elif what == "done":
                pending -= 1
            else:
                raise pickle.loads(payload)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join()


def collect(world: CollectionWorld, out: str | Path, config: CollectConfig, seed: int,
            progress: Callable[[Trajectory, int, int], None] | None = None) -> dict[str, int]:
    """Collect every chunk of the planned recordings missing from ``out``; returns counts.

    world:    from :func:`collection_world`; its builder is called once per worker process, and its
              attrs (scenario, world seed, rate, image size, field of view, robot limits) must be
              those of a resumed dataset.
    progress: called with each chunk written, the chunks the recordings have now, and how many
              they are expected to have in the end.
    """
    make_world, attrs = world.make, world.attrs
    rate = float(attrs["rate_hz"])
    with DatasetWriter(out, attrs) as writer:
        previous = writer.attrs.get("collect_seed")
        if previous is not None and int(previous) != seed:
            raise DatasetError(f"{out} was collected with --seed {int(previous)}, not {seed}; use the same "
                               "seed to resume, or another --out")
        plans = plan_recordings(config, seed, world.lighting)
        stored = writer.trajectory_attrs()
        if stored and all("recording" not in a for a in stored.values()):
            frames = sum(int(a["length"]) for a in stored.values())
            if frames >= config.minutes * 60.0 * rate:  # a finished collection of the older kind stays as it is
                return {"planned": len(stored), "already_there": len(stored), "written": 0,
                        "recordings": len(stored)}
            raise DatasetError(f"{out} holds {frames / rate / 60.0:.1f} minutes of trajectories driven one by one "
                               f"(an older collection), not the {config.minutes:g} asked, and recordings cannot be "
                               "added to them; collect into another --out")
        have = _chunks_there(Path(out), stored, plans)
        writer.set_attr("collect_seed", seed)
        already = sum(len(h) for h in have.values())
        expected = {p.recording: _needed(p, config, seed, have[p.recording], rate) for p in plans}
        todo = [(p, have[p.recording]) for p in plans if not expected[p.recording][0]]
        total = sum(n for _, n in expected.values())
        # chunks of the planned recordings there so far (a dataset collected with more minutes has more)
        done = sum(sum(1 for c in range(expected[p.recording][1]) if p.index(c) in have[p.recording])
                   for p in plans)
        written = 0
        for traj in _driven(make_world, todo, config, seed):
            writer.write(traj)
            written += 1
            done += 1
            if progress is not None:
                progress(traj, done, max(total, done))
        lengths = writer.lengths()
        planned = sum(_needed(p, config, seed, {i: n for i, n in lengths.items() if i % p.recordings == p.recording},
                              rate)[1] for p in plans)
    return {"planned": planned, "already_there": already, "written": written, "recordings": len(plans)}
