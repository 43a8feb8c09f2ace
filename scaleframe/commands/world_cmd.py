"""``scaleframe world show NAME --out FILE.png [--trials SPEC]``: a top-down picture of a world's layout.

The picture has axes in metres (the world frame: origin at the centre of the layout, x to the right,
y up), so a ``--start x,y`` or ``--goal x,y`` can be read off it; with ``--trials`` it also shows the
starts and goals of an evaluation's trials (``<out>/trials_spec.json`` of ``scaleframe eval``).
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
from pathlib import Path
from typing import Any

from scaleframe.commands.options import add_config_options, check_output, config_from_args
from scaleframe.components import DrawnWorldFactory
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager

#: a trial spec entry needs these to be drawn (the rest of ``TrialSpec`` is not read here)
SPEC_FIELDS = ("trial_id", "scenario", "difficulty", "index", "start", "goal")


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("world", help="inspect a world")
    actions = parser.add_subparsers(dest="world_action", metavar="ACTION", required=True,
                                    parser_class=type(parser))
    show = actions.add_parser("show", help="write a top-down picture of a world's layout")
    show.add_argument("name", nargs="?", help="the world (default: the configured one)")
    show.add_argument("--out", required=True, metavar="FILE.png", help="where to write it")
    show.add_argument("--px-per-m", type=float, default=None, help="resolution (pixels per m)")
    show.add_argument("--trials", metavar="SPEC", default=None,
                      help="draw the starts and goals of this trial spec (trials_spec.json of `scaleframe eval`)")
    add_config_options(show)
    show.set_defaults(handler=show_world)


def read_trial_marks(path: str | Path, scenario: str,
                     layout: dict[str, Any] | None = None) -> list[tuple[str, list[float], list[float]]]:
    """The (label, start, goal) of each trial of ``scenario`` in a trial spec file; label ``e3`` is easy/03.

    A file that is not a spec, holds no trial of ``scenario``, or records that its trials were drawn
    in another world than ``layout`` (:func:`scaleframe.world_record.world_layout`), is a one-line
    ConfigError."""
    path = Path(path)
    hint = "give the trials_spec.json that `scaleframe eval --out DIR` writes into DIR"
    try:
        spec = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"--trials {path}: no such file; {hint}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"--trials {path}: not a trial spec ({reason}); {hint}") from None
    if isinstance(spec, dict) and isinstance(spec.get("trials"), list):  # trial spec 2 and later
        _refuse_another_world(path, spec, scenario, layout)
        spec = spec["trials"]
    if not isinstance(spec, list):
        raise ConfigError(f"--trials {path}: not a trial spec (a JSON list of trials is expected); {hint}")
    marks, scenarios = [], set()
    for i, trial in enumerate(spec):
        missing = [k for k in SPEC_FIELDS if not isinstance(trial, dict) or k not in trial]
        if missing:
            raise ConfigError(f"--trials {path}: entry {i} is not a trial (no {missing[0]!r}); {hint}")
        scenarios.add(str(trial["scenario"]))
        if trial["scenario"] != scenario:
            continue
        try:
            start, goal = [float(v) for v in trial["start"]], [float(v) for v in trial["goal"]]
        except (TypeError, ValueError):
            raise ConfigError(f"--trials {path}: trial {trial['trial_id']}: start and goal must be lists of "
                              "numbers (x, y, yaw)") from None
        if len(start) < 2 or len(goal) < 2:
            raise ConfigError(f"--trials {path}: trial {trial['trial_id']}: start and goal need x and y")
        marks.append((f"{str(trial['difficulty'])[:1]}{trial['index']}", start, goal))
    if not marks:
        held = ", ".join(sorted(scenarios)) or "none"
        raise ConfigError(f"--trials {path}: no trial of {scenario!r} (the spec holds trials of: {held}); "
                          "draw one of those worlds or give the spec of this one")
    return marks


def _refuse_another_world(path: Path, doc: dict[str, Any], scenario: str, layout: dict[str, Any] | None) -> None:
    from scaleframe.world_record import difference, fix, label, show, spec_worlds

    found = difference(spec_worlds(doc).get(scenario, {}), layout or {})
    if found is not None:
        key, theirs, mine = found
        raise ConfigError(f"--trials {path} was drawn with {label(key)} = {show(theirs)}, but this world has "
                          f"{show(mine)}; pass {fix(key, theirs)} or the trial spec of this world")


def trial_spec_world_note(path: str | Path, scenario: str) -> str | None:
    """A line saying what a trial spec does not record of the world ``scenario``'s trials were
    drawn in (None when it records the world seed and scale)."""
    from scaleframe.world_record import spec_worlds

    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    recorded = spec_worlds(doc) if isinstance(doc, dict) else {}
    missing = [k.replace("_", " ") for k in ("world_seed", "scale") if k not in recorded.get(scenario, {})]
    if not missing:
        return None
    what = "no world settings (written before trial specs did)" if not recorded else \
        f"no {' and '.join(missing)} for {scenario}"
    return f"note: {path} records {what}: whether its trials were drawn in this world is unknown"


def show_world(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    check_output(args.out)
    if args.px_per_m is not None and not args.px_per_m > 0:
        raise ConfigError(f"--px-per-m {args.px_per_m:g}: give a resolution above 0 (pixels per metre)")
    if args.name is not None:
        args.select_world = args.name
    selection = config_from_args(args, pm)["world"]
    # a world that can be drawn offers top_down(config) on its factory (no model is built)
    factory = selection.info.component.factory
    if not isinstance(factory, DrawnWorldFactory):
        raise ConfigError(f"world {selection.name!r} has no top-down view; pick a simulated "
                          "world (see `scaleframe plugins`)")
    extra: dict[str, Any] = {}
    if args.trials is not None:
        if "trials" not in inspect.signature(factory.top_down).parameters:
            raise ConfigError(f"world {selection.name!r} cannot draw trials on its top-down view; leave out --trials")
        from scaleframe.world_record import world_layout

        extra["trials"] = read_trial_marks(args.trials, selection.name, world_layout(selection.name, selection.config))
    import cv2  # only this command needs OpenCV

    out = Path(args.out)
    image = factory.top_down(selection.config, args.px_per_m, **extra)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), image):
        raise ConfigError(f"cannot write {out}; use a path ending in .png in a writable folder")
    drawn = f", {len(extra['trials'])} trials" if extra else ""
    note = trial_spec_world_note(args.trials, selection.name) if args.trials is not None else None
    if note is not None:  # said once the picture is drawn: a refusal stays one line
        print(note, file=sys.stderr)
    print(f"wrote {out} ({image.shape[1]} x {image.shape[0]} px{drawn})")
    return 0
