"""``scaleframe map``: build the topological map of a dataset with a bundle's encoder and value;
``scaleframe map info MAP [--trials SPEC]``: what a map is worth for routing."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scaleframe.commands.options import add_config_options, check_output, config_from_args
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager

if TYPE_CHECKING:  # the map's module imports torch: `scaleframe --help` must not
    from scaleframe.navigation.topological_map import TopologicalMap

#: a trial route longer than this many times the shortest drive ground truth knows is stretched
STRETCHED = 1.25


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("map", help="build a topological map from a dataset and a bundle (map info: inspect one)",
                            description="scaleframe map --dataset DATA --bundle BUNDLE --out MAP builds a map; "
                                        "scaleframe map info MAP [--trials SPEC] [--json] says what it is worth")
    parser.add_argument("--dataset", help="dataset folder (scaleframe collect)")
    parser.add_argument("--bundle", help="trained bundle folder (scaleframe train)")
    parser.add_argument("--out", help="map file to write (HDF5)")
    add_config_options(parser, kinds=())
    parser.set_defaults(handler=run_map)
    actions = parser.add_subparsers(dest="map_action", metavar="ACTION", required=False, parser_class=type(parser))
    info = actions.add_parser("info", help="nodes, edges, routable pairs; with ground truth, wormholes and "
                                           "trial routes")
    info.add_argument("path", help="map file (scaleframe map)")
    info.add_argument("--trials", help="a trials_spec.json (scaleframe eval): count the trial routes with a hop "
                                       "over 5 m (topological_map.FAR_M) by ground truth")
    info.add_argument("--json", action="store_true", help="print the numbers as JSON")
    info.set_defaults(handler=run_info)


def run_map(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.bundle import load_bundle
    from scaleframe.data import OfflineDataset
    from scaleframe.navigation.topological_map import build_map

    missing = [f"--{k}" for k in ("dataset", "bundle", "out") if getattr(args, k) is None]
    if missing:
        raise ConfigError(f"scaleframe map needs {', '.join(missing)}: scaleframe map --dataset DATA --bundle BUNDLE "
                          "--out MAP (or scaleframe map info MAP)")
    check_output(args.out)
    config = config_from_args(args, pm)
    bundle = load_bundle(args.bundle, pm=pm)
    dataset = OfflineDataset.open(args.dataset, image_size=bundle.image_size)
    from scaleframe.world_record import bundle_record, refuse_another_dataset_world

    refuse_another_dataset_world(f"bundle {args.bundle}", bundle_record(args.bundle), args.dataset, dataset.attrs)
    start = time.time()
    # ground truth goes into the map for plots and evaluation only; nothing in navigation reads it
    tmap = build_map(dataset, bundle, config.core.map, gt_pose=dataset.load_gt_pose(),
                     attrs={"bundle": str(args.bundle), "dataset": str(args.dataset),
                            "scenario": str(dataset.attrs.get("scenario", "")),
                            "world_seed": int(dataset.attrs.get("world_seed", 0)),
                            "scale": float(dataset.attrs.get("scale", 1.0))})
    tmap.save(args.out)
    degree = len(tmap.edges) / max(tmap.num_nodes, 1)
    print(f"{args.out}: {tmap.num_nodes} nodes, {len(tmap.edges)} edges ({degree:.1f} per node), "
          f"built in {time.time() - start:.1f} s")
    for line in info_lines(map_info(tmap)):
        print(f"  {line}")
    return 0


def map_info(tmap: TopologicalMap, trials: list[dict[str, Any]] | None = None,
             spec_worlds: dict[str, dict[str, Any]] | None = None, spec: str = "the trial spec") -> dict[str, Any]:
    """The numbers ``map info`` prints (see :func:`scaleframe.navigation.topological_map.map_quality`).

    ``spec_worlds``: the world each scenario's ``trials`` were drawn in, as the trial spec ``spec``
    records it (:func:`scaleframe.world_record.spec_worlds`; empty for a spec written before specs
    recorded it). Trials drawn in another world than the map's are refused in one line, since
    their routes would be figures of places the map never saw; what either side does not record
    is reported as unknown."""
    from scaleframe.evaluation.oracles import trial_routes
    from scaleframe.navigation.topological_map import CROSS, map_quality
    from scaleframe.world_record import recorded_layout

    kinds = tmap.kinds
    world = recorded_layout(tmap.attrs)
    out: dict[str, Any] = {
        "format_version": int(tmap.attrs.get("format_version", 2 if kinds is not None else 1)),
        "cost_unit": str(tmap.attrs.get("cost_unit", "m" if kinds is not None else "steps (-V)")),
        "world": world,
        "nodes": tmap.num_nodes, "edges": int(len(tmap.edges)), "trajectories": int(len(set(tmap.trajectory.tolist())))}
    if kinds is not None:
        out["cross_edges"] = int((kinds == CROSS).sum())
        out["step_edges"] = int(len(kinds) - out["cross_edges"])
    out.update(map_quality(tmap))
    out.update(pose_quality(tmap))
    closures = {k[len("closures_"):]: int(v) for k, v in tmap.attrs.items() if k.startswith("closures_")}
    if closures:
        out["closures"] = closures
    if trials is not None:
        if tmap.gt_pose is None:
            raise ConfigError("--trials needs a map with ground-truth poses (built from a simulated dataset)")
        scenario = str(tmap.attrs.get("scenario", ""))  # a spec of several worlds: this map's trials only
        held = sorted({str(t.get("scenario")) for t in trials if t.get("scenario")})
        trials = [t for t in trials if not scenario or t.get("scenario", scenario) == scenario]
        if not trials and held:
            raise ConfigError(f"--trials {spec} holds no trial of {scenario} (the spec holds trials of: "
                              f"{', '.join(held)}); give the trial spec of an evaluation in the map's world")
        drawn = trials_world(tmap, trials, spec_worlds or {}, spec)
        routes = trial_routes(tmap, trials)
        out["trials"] = {"count": len(routes), "far_hop": sum(r["far_hop"] for r in routes),
                         "unroutable": sum(not r["routable"] for r in routes),
                         "goal_node_over_1m": sum(r["goal_node_m"] > 1.0 for r in routes),
                         "stretched": sum((r.get("stretch") or 0.0) > STRETCHED for r in routes), **drawn,
                         "routes": routes}
    return out


def trials_world(tmap: TopologicalMap, trials: list[dict[str, Any]], spec_worlds: dict[str, dict[str, Any]],
                 spec: str) -> dict[str, Any]:
    """The world the trials were drawn in (``world``: what the spec records, ``{}`` when it does
    not) and, when either side does not record it, ``world_unknown``: a line saying what is
    unknown. Refuses, in one line, trials drawn in another world than the map's."""
    from scaleframe.world_record import describe, difference, label, recorded_layout, show, unknown_keys

    mine = recorded_layout(tmap.attrs)
    scenarios = {str(t["scenario"]) for t in trials if t.get("scenario")} or set(spec_worlds)
    scenario = mine.get("scenario") or (next(iter(scenarios)) if len(scenarios) == 1 else None)
    theirs = dict(spec_worlds.get(scenario, {})) if scenario else {}
    found = difference(theirs, mine)
    if found is not None:
        key, was, now = found
        raise ConfigError(f"--trials {spec} was drawn with {label(key)} = {show(was)}, but the map was built in a "
                          f"world with {show(now)} ({describe(mine)}); its routes would be figures of another "
                          "layout: give the trials_spec.json of an evaluation in the map's world "
                          f"(scaleframe eval --set world.{key}={show(now)})")
    out: dict[str, Any] = {"world": theirs}
    gaps = []
    if not spec_worlds:
        gaps.append(f"{spec} records no world settings (written before trial specs did)")
    elif missing := [k.replace("_", " ") for k in ("world_seed", "scale") if k not in theirs]:
        gaps.append(f"{spec} does not record the {' and '.join(missing)} of {scenario or 'its world'}")
    if unknown_keys(mine):
        gaps.append(f"the map does not record its {' and '.join(k.replace('_', ' ') for k in unknown_keys(mine))}")
    if gaps:
        out["world_unknown"] = (f"{'; '.join(gaps)}: whether the trials were drawn in the map's world is unknown; "
                                "the figures assume they were")
    return out


def pose_quality(tmap: TopologicalMap) -> dict[str, Any]:
    """With ground truth, the pose graph's node poses after one rigid alignment of its largest part
    to the truth: the error's median and 90th percentile (m), and that part's share of the nodes."""
    from scaleframe.navigation.pose_graph import FRAME_JUMP_M, rigid_alignment_error

    if tmap.gt_pose is None or tmap.metric_pose is None:
        return {}
    part = metric_parts(tmap, FRAME_JUMP_M)
    largest = np.flatnonzero(part == np.bincount(part).argmax())
    error = rigid_alignment_error(tmap.metric_pose[largest], tmap.gt_pose[largest])
    return {"pose_error_median_m": float(np.median(error)), "pose_error_p90_m": float(np.percentile(error, 90)),
            "pose_largest_part_share": float(len(largest) / tmap.num_nodes),
            "pose_parts": int(part.max()) + 1}


def metric_parts(tmap: TopologicalMap, jump_m: float) -> np.ndarray:
    """The pose graph's parts (one frame each): nodes joined by an edge whose two poses lie within
    ``jump_m`` of each other in the pose graph."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    assert tmap.metric_pose is not None
    e = tmap.edges
    apart = np.linalg.norm(tmap.metric_pose[e[:, 0], :2] - tmap.metric_pose[e[:, 1], :2], axis=1)
    e = e[apart <= jump_m]
    m = tmap.num_nodes
    return connected_components(sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(m, m)),
                                directed=False)[1]


def info_lines(info: dict[str, Any]) -> list[str]:
    """``map info``'s summary as lines of text."""
    from scaleframe.navigation.topological_map import FAR_M
    from scaleframe.world_record import describe, unknown_keys

    world = info.get("world") or {}
    lines = [f"world: {describe(world)}" + (" (not recorded: a map built before maps recorded it)"
                                             if unknown_keys(world) else ""),
             f"{info['nodes']} nodes, {info['edges']} edges"
             + (f" ({info['step_edges']} driven steps, {info['cross_edges']} verified cross edges)"
                if "cross_edges" in info else " (format 1: edges where V vouched)") + f"; costs in {info['cost_unit']}",
             f"node pairs with a route: {100 * info['routable_share']:.1f} %"]
    if "wormhole_share" in info:
        lines.append(f"edges joining places > {FAR_M:g} m apart (ground truth): {100 * info['wormhole_share']:.2f} %, "
                     f"median edge {info['median_edge_m']:.2f} m")
        lines.append(f"node pairs ground truth can drive: {100 * info['truth_connected_share']:.1f} %, of which the "
                     f"map routes {100 * info['routable_of_truth_connected']:.1f} %")
    if "pose_error_median_m" in info:
        lines.append(f"node poses after one rigid alignment to ground truth: median "
                     f"{info['pose_error_median_m']:.2f} m, 90th percentile {info['pose_error_p90_m']:.2f} m "
                     "(its largest part: "
                     f"{100 * info['pose_largest_part_share']:.1f} % of the nodes, of {info['pose_parts']} parts)")
    if "closures" in info:
        c = info["closures"]
        lines.append(f"loop closures: {c.get('verified', 0)} verified matches in {c.get('hypotheses', 0)} stretches; "
                     f"rejected {c.get('rejected_odometry', 0)} by their own recording's odometry, "
                     f"{c.get('rejected_pairwise', 0)} pairwise, {c.get('rejected_cycles', 0)} around cycles, "
                     f"{c.get('rejected_solve', 0)} by the solve; {c.get('kept', 0)} kept")
    if "trials" in info:
        t = info["trials"]
        lines.append(f"trial routes: {t['far_hop']} of {t['count']} with a hop over {FAR_M:g} m, {t['unroutable']} "
                     f"without a route, {t['goal_node_over_1m']} whose goal node is over 1 m from the goal")
        lines.append(f"trial routes over {STRETCHED:g} times the shortest drive ground truth knows between their "
                     f"nodes: {t['stretched']} of {t['count']}")
        if "world_unknown" in t:
            lines.append(f"note: {t['world_unknown']}")
    return lines


def read_trials(path: str) -> list[dict[str, Any]]:
    """The trials of a ``trials_spec.json`` (a list, or a versioned object with ``trials``)."""
    return read_trial_spec_file(path)[0]


def read_trial_spec_file(path: str) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """The trials of a ``trials_spec.json`` and the world each scenario's were drawn in
    (:func:`scaleframe.world_record.spec_worlds`: ``{}`` for a spec that does not record it)."""
    from scaleframe.world_record import spec_worlds

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--trials {p}: no such file; give the trials_spec.json an evaluation wrote")
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"--trials {p}: not JSON ({exc.msg} at line {exc.lineno}); give a trials_spec.json") from None
    trials = data.get("trials") if isinstance(data, dict) else data
    if not isinstance(trials, list) or not all(isinstance(t, dict) and "start" in t and "goal" in t for t in trials):
        raise ConfigError(f"--trials {p}: not a trials_spec.json (a list of trials with start and goal poses)")
    return trials, spec_worlds(data) if isinstance(data, dict) else {}


def run_info(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.navigation.topological_map import TopologicalMap

    trials, worlds = read_trial_spec_file(args.trials) if args.trials else (None, None)
    tmap = TopologicalMap.load(args.path)
    info = map_info(tmap, trials, worlds, str(args.trials))
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"{args.path}:")
        for line in info_lines(info):
            print(f"  {line}")
    return 0
