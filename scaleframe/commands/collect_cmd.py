"""``scaleframe collect``: drive a world with its behaviour policy into a dataset folder (one
continuous recording per data lighting, written in chunks: :mod:`scaleframe.data.collect`)."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from scaleframe.commands.options import add_config_options, config_from_args
from scaleframe.data.collect import collect, collection_world
from scaleframe.data.writer import Trajectory, check_dataset_path
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("collect", help="collect an offline dataset in a world")
    parser.add_argument("--out", required=True, help="dataset folder to write (resumed if it exists)")
    parser.add_argument("--minutes", type=float,
                        help="simulated minutes, shared equally among the recordings (collect.minutes, default 35; "
                             "what each simulated scenario needs to cover its paths is in the README)")
    parser.add_argument("--workers", type=int,
                        help="parallel worker processes, one recording each (collect.workers)")
    parser.add_argument("--seed", type=int, help="seed of the collection (the config's seed)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--teleop", action="store_true",
                        help="drive the world from the keyboard and record (worlds with teleoperation, "
                             "e.g. scout-real); label lighting with --set collect.lighting=morning|afternoon")
    add_config_options(parser, kinds=("world",))
    parser.set_defaults(handler=run_collect)


def run_collect(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.components import preflight_world

    check_dataset_path(Path(args.out))  # the writer's own check, before any work
    for flag, key in (("minutes", "collect.minutes"), ("workers", "collect.workers"), ("seed", "seed")):
        value = getattr(args, flag)
        if value is not None:
            args.set.append(f"{key}={value}")
    if args.teleop:
        return run_teleop(args, pm)
    config = config_from_args(args, pm)
    world_sel = config["world"]
    preflight_world(world_sel.info.component.factory, world_sel.config)  # e.g. no GL library
    world = collection_world(world_sel.name, world_sel.config.model_dump(), config.to_toml(),
                             tuple(args.disable_plugin))
    rate_hz = float(world.attrs["rate_hz"])

    cfg = config.core.collect
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=cfg.minutes, unit="min", desc=f"collect {world_sel.name}", file=sys.stderr,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim min [{elapsed}<{remaining}] {postfix}")

    def progress(traj: Trajectory, done: int, total: int) -> None:
        if bar is not None:
            # the last trajectory may run past the planned minutes; the bar stops at its total
            bar.update(min(traj.length / rate_hz / 60.0, max(0.0, bar.total - bar.n)))
            bar.set_postfix_str(f"trajectory {done}/{total}")

    start = time.time()
    try:
        counts = collect(world, args.out, cfg, config.core.seed, progress)
    finally:
        if bar is not None:
            bar.close()
    print(f"{args.out}: {counts['written']} trajectories written, {counts['already_there']} were already "
          f"there, {counts['planned']} planned in {counts['recordings']} recording(s) ({time.time() - start:.0f} s)")
    return 0


@runtime_checkable
class KeyboardDrivenWorld(Protocol):
    """A world that drives itself from the keyboard and records what it drives (``collect --teleop``;
    the real Scout's)."""

    def teleop(self, out: str | Path, attrs: Mapping[str, Any], *, lighting: str | None = None) -> dict[str, int]:
        """Record trajectories into ``out`` with the root attributes ``attrs``; the counts written."""
        ...

    def dataset_attrs(self) -> dict[str, Any]: ...


@runtime_checkable
class Closable(Protocol):
    """What ``collect --teleop`` asks of any built world: to be closed at the end."""

    def close(self) -> None: ...


def run_teleop(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    """``collect --teleop``: the world drives itself from the keyboard through its ``teleop`` method."""
    config = config_from_args(args, pm)
    lighting = config.core.collect.lighting
    world = config.build("world")
    try:
        if not isinstance(world, KeyboardDrivenWorld):
            raise ConfigError(f"world {config['world'].name!r} has no teleoperation; use scout-real")
        attrs = {**world.dataset_attrs(), "collect_config": config.to_toml()}
        counts = world.teleop(args.out, attrs, lighting=lighting)
    finally:
        if isinstance(world, Closable):  # a world without teleoperation may be no World at all
            world.close()
    print(f"{args.out}: {counts['written']} trajectories written ({counts['frames']} frames), "
          f"{counts['already_there']} were already there")
    return 0
