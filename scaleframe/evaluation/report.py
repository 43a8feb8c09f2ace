"""The tables and plots of an evaluation: Table I (methods x scenarios x difficulty) and Table II
(ablations), success rates with Wilson intervals, and top-down trajectories."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from scaleframe.evaluation.metrics import wilson

NAMES = {"ving": "ViNG", "revind": "ReViND", "scale-norecovery": "SCALE w/o recovery", "scale": "SCALE w/ recovery",
         "scale-awr": "SCALE w/ recovery, AWR policy", "scale-vloc": "SCALE w/ recovery, goal looked up by V",
         "scale-no-affordance": "w/o affordance", "scale-no-rnn-rnd": "w/o RNN and RND", "scale-no-rnd": "w/o RND",
         "scale-no-rnn": "w/o RNN", "oracle-drive": "oracle-drive (diagnostic: the map)",
         "oracle-localize": "oracle-localize (diagnostic: the controller)",
         "oracle-localize-awr": "oracle-localize (diagnostic: the controller), AWR policy",
         "oracle-pose": "oracle-pose (diagnostic: the controller's driving, on true target poses)",
         "oracle-pose-map": "oracle-pose-map (diagnostic: the pose graph, the true pose among its nodes)",
         "oracle-goal": "oracle-goal (diagnostic: goal localization)"}

#: methods that never recover (their rows need no "recovery off")
NO_RECOVERY = ("ving", "revind", "scale-norecovery", "scale-no-affordance")

#: what heads the block of diagnostic rows in every table that has them
DIAGNOSTICS_TITLE = "Diagnostics: uses the simulator's ground truth; not a method"
DIAGNOSTICS_NOTE = ("Each replaces one part of a method with the simulator's ground truth; never averaged or paired "
                    "with the methods. Read from the bottom up: if oracle-drive (true localization, a geometric "
                    "driver on the map's route) fails, the map is the problem; if oracle-pose (the method's "
                    "controller on the true poses of its targets) fails, the controller's driving; if "
                    "oracle-localize (true localization, the method's controller) fails, the controller's "
                    "estimates; if oracle-goal (the true goal node) fails, localization.")

#: the title of each sweep's table (``scaleframe eval``, ``scaleframe ablate``)
TITLES = {"eval": "Table I: navigation in simulation", "ablate": "Table II: ablations in simulation"}


def display_name(method: str, summary: dict[str, Any] | None = None) -> str:
    """A row's name in a table: the method's, or ``label (method)`` for a labelled one, with the
    local controller it drove with (rows made before the controller kind existed name none), and
    "recovery off" where a method with recovery ran without (``recovery.enabled = false``)."""
    component = (summary or {}).get("component") or method
    name = f"{method} ({component})" if component != method else NAMES.get(method, method)
    if (summary or {}).get("recovery") is False:
        name = name.replace("w/ recovery", "w/o recovery") if "w/ recovery" in name else \
            name if "w/o recovery" in name or method in NO_RECOVERY else f"{name}, recovery off"
    controller = (summary or {}).get("controller")
    return f"{name} [controller {controller}]" if controller else name


def _conditions(summary: dict[str, Any], names: list[str]) -> list[str]:
    from scaleframe.evaluation.trials import CONDITIONS

    seen = {c for m in names for c in summary[m].get("conditions", {})}
    return [c for c in CONDITIONS if c in seen] + sorted(seen - set(CONDITIONS))


def _number(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def _by_difficulty(summary: dict[str, Any], names: list[str], scenarios: list[str], difficulties: list[str],
                   first: str, average: str) -> list[str]:
    head = [first] + [f"{s} {d}" for s in scenarios for d in difficulties] + [
        average, "Avg. dist. until interv. (m)", "SPL"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in names:
        s = summary[m]
        cells = []
        for sc in scenarios:
            for d in difficulties:
                c = s["cells"].get(f"{sc}/{d}")
                cells.append(f"{c['success']}/{c['trials']}" if c else "-")
        lines.append("| " + " | ".join([display_name(m, s), *cells, f"{s['success_rate']:.2f}",
                                        f"{s['distance_until_intervention_m']:.1f}", f"{s['spl']:.2f}"]) + " |")
    return lines


def _by_condition(summary: dict[str, Any], names: list[str], first: str) -> list[str]:
    """Success k/n per condition, the map diagnostics, and how the trials ended."""
    conditions = _conditions(summary, names)
    head = [first, *conditions, "Right place", "Longest hop (m)", "Goal node (m)", "No route", "Endings"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in names:
        s = summary[m]
        cells = []
        for c in conditions:
            cell = s.get("conditions", {}).get(c)
            cells.append(f"{cell['success']}/{cell['trials']}" if cell else "-")
        hits = ", ".join(f"{what} {n}" for what, n in s.get("collided_with", {}).items())
        endings = ", ".join(f"{reason} {n}" + (f" ({hits})" if reason == "collision" and hits else "")
                            for reason, n in s.get("reasons", {}).items())
        lines.append("| " + " | ".join([display_name(m, s), *cells, _number(s.get("right_place_share"), ".2f"),
                                        _number(s.get("route_longest_hop_m"), ".1f"),
                                        _number(s.get("goal_node_m"), ".1f"),
                                        "-" if s.get("no_route") is None else str(s["no_route"]),
                                        endings or "-"]) + " |")
    return lines


def _lost_table(summary: dict[str, Any], names: list[str]) -> list[str]:
    """Per method and condition: when it said it was lost, and where its lost spells ended."""
    head = ["Method", "Condition", "Lost off the map", "Lost on the map", "Lost spells", "Ended at the right place",
            "Median time lost (s)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    def share(value: float | None, count: int, of: int) -> str:
        return "-" if value is None else f"{value:.2f} ({count}/{of})"

    for m in names:
        for condition, f in (summary[m].get("lost") or {}).items():
            lines.append("| " + " | ".join([
                display_name(m, summary[m]), condition,
                share(f["off_map_lost_share"], f["off_map_lost"], f["off_map_frames"]),
                share(f["on_map_lost_share"], f["on_map_lost"], f["on_map_frames"]),
                str(f["lost_spells"]),
                share(f["right_place_share"], f["lost_spells_right_place"], f["lost_spells"]),
                _number(f["median_lost_s"], ".1f")]) + " |")
    return lines


def table_markdown(summary: dict[str, Any], methods: list[str], scenarios: list[str], difficulties: list[str],
                   title: str, spec_version: int | None = None,
                   worlds: dict[str, dict[str, Any]] | None = None) -> str:
    """Success counts per cell, then average success, distance until intervention and SPL; the
    same rows by condition (with the map diagnostics and the endings, so that a miss can be read
    by its cause); then, below a rule, the diagnostic rows (``summary[m]["diagnostic"]`` set:
    oracles) in tables of their own, titled as what they are. ``worlds``: the world seed and scale
    of each scenario's world (None: a table of an evaluation that did not record them)."""
    present = [m for m in methods if m in summary]
    ordinary = [m for m in present if not summary[m].get("diagnostic")]
    diagnostic = [m for m in present if summary[m].get("diagnostic")]
    lines = [f"# {title}", "", world_line(scenarios, worlds), ""]
    if spec_version is not None:
        goals = "every goal is a place the data saw" if spec_version >= 2 else "goals anywhere on the paths"
        lines += [f"Trial spec version {spec_version} (trials_spec.json; {goals}).", ""]
    if ordinary:
        lines += _by_difficulty(summary, ordinary, scenarios, difficulties, "Method", "Avg. success")
        lines += ["", "## By condition", "",
                  "Success per condition; right place: the mean share of frames localized within 3 m of the robot "
                  "(ground truth); longest hop: the median longest edge of the route planned at the start; goal "
                  "node: the median distance of the goal node from the goal; no route: trials whose start route "
                  "does not reach the goal node.", ""]
        lines += _by_condition(summary, ordinary, "Method")
        if any(summary[m].get("lost") for m in ordinary):
            lines += ["", "## Lost and recovered, by condition", "",
                      "Lost off the map: the share of frames called lost (recovering, or driving on from a doubted "
                      "node) among those taken more than 3 m from every map node (ground truth); on the map: among "
                      "the others. A lost spell is a run of lost frames; it ended at the right place when its first "
                      "localized frame's node lies within 3 m of the robot (a spell the trial ended in counts as "
                      "not).", ""]
            lines += _lost_table(summary, [m for m in ordinary if summary[m].get("lost")])
    if diagnostic:
        lines += ["", "---", "", f"## {DIAGNOSTICS_TITLE}", "", DIAGNOSTICS_NOTE, ""]
        lines += _by_difficulty(summary, diagnostic, scenarios, difficulties, "Diagnostic (ground truth)", "Success")
        lines += ["", f"### By condition ({DIAGNOSTICS_TITLE.split(': ', 1)[1]})", ""]
        lines += _by_condition(summary, diagnostic, "Diagnostic (ground truth)")
    return "\n".join(lines) + "\n"


def world_line(scenarios: list[str], worlds: dict[str, dict[str, Any]] | None) -> str:
    """``World: garden, world seed 0, scale 1.``: which world each scenario's rows ran in."""
    from scaleframe.world_record import describe, recorded_layout

    shown = [f"{sc}, world seed and scale not recorded" if sc not in (worlds or {})
             else describe({**recorded_layout(worlds[sc]), "scenario": sc}) for sc in scenarios]
    return f"World{'s' if len(shown) != 1 else ''}: {'; '.join(shown)}."


def success_plot(rows: list[dict[str, Any]], methods: list[str], difficulties: list[str], path: Path) -> None:
    """Success rate per difficulty and method, with 95 % Wilson intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=120)
    width = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        rates, lo, hi = [], [], []
        for d in difficulties:
            rs = [r for r in rows if r["method"] == m and r["difficulty"] == d]
            k, n = sum(r["success"] for r in rs), len(rs)
            p = k / n if n else 0.0
            a, b = wilson(k, n)
            rates.append(p)
            lo.append(p - a)
            hi.append(b - p)
        x = np.arange(len(difficulties)) + (i - (len(methods) - 1) / 2) * width
        ax.bar(x, rates, width, yerr=[lo, hi], capsize=3, label=NAMES.get(m, m))
    ax.set_xticks(np.arange(len(difficulties)), difficulties)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("Success per difficulty (95 % Wilson intervals)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


PALETTE = [(255, 80, 0), (0, 200, 255), (0, 0, 255), (0, 200, 0), (255, 0, 255), (0, 128, 255), (128, 0, 255),
           (255, 255, 0)]  # BGR


def trajectory_plots(rows: list[dict[str, Any]], methods: list[str], scenarios: list[str], world_configs: dict,
                     pm: Any, out: Path) -> list[Path]:
    """Top-down pictures per scenario with every method's paths (one colour per method)."""
    import cv2

    from scaleframe.components import TrajectoryDrawingWorldFactory

    written = []
    for sc in scenarios:
        info = pm.get("world", sc)
        factory = info.component.factory
        if not isinstance(factory, TrajectoryDrawingWorldFactory):
            continue
        paths, colors = [], []
        for i, m in enumerate(methods):
            for r in rows:
                if r["method"] == m and r["scenario"] == sc:
                    paths.append(r["path"])
                    colors.append(PALETTE[i % len(PALETTE)])
        img = factory.top_down_trajectories(world_configs[sc], paths, colors)
        for i, m in enumerate(methods):  # a legend
            cv2.putText(img, NAMES.get(m, m), (8, 18 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                        PALETTE[i % len(PALETTE)], 1, cv2.LINE_AA)
        path = out / f"trajectories_{sc}.png"
        cv2.imwrite(str(path), img)
        written.append(path)
    return written


def rerender_table(out: Path, title: str) -> str:
    """``table.md`` of an evaluation folder again, from its ``trials.jsonl``, ``summary.json`` and
    ``trials_spec.json`` alone (methods in the order the summary lists them, diagnostics after),
    so that a table made by an earlier version of this report reads as today's do."""
    import json

    from scaleframe.evaluation.metrics import summarize
    from scaleframe.evaluation.trials import read_trial_spec

    rows = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines() if line.strip()]
    old = json.loads((out / "summary.json").read_text())
    methods = [*old.get("methods", {}), *old.get("diagnostics", {})]
    spec = out / "trials_spec.json"
    doc = read_trial_spec(spec) if spec.is_file() else None
    version = doc["version"] if doc is not None else None
    worlds = old.get("worlds") or (doc or {}).get("worlds")  # an evaluation that recorded its worlds
    text = table_markdown(summarize(rows), methods, old["scenarios"], old["difficulties"], TITLES[title], version,
                          worlds)
    (out / "table.md").write_text(text)
    return text


if __name__ == "__main__":  # python -m scaleframe.evaluation.report OUT_DIR {eval|ablate}
    import sys

    if len(sys.argv) != 3 or sys.argv[2] not in ("eval", "ablate"):
        sys.exit("usage: python -m scaleframe.evaluation.report OUT_DIR {eval|ablate}")
    print(rerender_table(Path(sys.argv[1]), sys.argv[2]))
