"""How well a map's node poses give one node's pose seen from another nearby: the local error.

A controller that takes its next targets from the map's node poses (relative to the node it is
at) needs the map right locally, not after one rigid alignment of the whole map. For node pairs
drawn at random whose true distance is within ``--within`` m (and in one part of the map's pose
graph), this compares the pair's relative pose in the map (``metric_pose``) with the truth
(``gt_pose``): the position of the second node in the first's frame, error in metres, by true
distance and by heading difference (a turn or a junction: over 0.6 rad). Ground truth is read
for measuring only.

    python benchmarks/local_pose_error.py MAP [MAP ...] [--pairs 20000] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np


def local_errors(metric: np.ndarray, truth: np.ndarray, component: np.ndarray | None, pairs: int, within: float,
                 seed: int = 0) -> dict[str, Any]:
    """Relative-position errors of random node pairs within ``within`` m of each other by truth."""
    from scipy.spatial import cKDTree

    from scaleframe.navigation.pose_graph import relative_rows, wrap

    near = cKDTree(truth[:, :2]).query_pairs(within, output_type="ndarray").reshape(-1, 2)
    if component is not None:
        near = near[component[near[:, 0]] == component[near[:, 1]]]
    rng = np.random.default_rng(seed)
    near = near[rng.choice(len(near), size=min(pairs, len(near)), replace=False)]
    rel_map = relative_rows(metric[near[:, 0]], metric[near[:, 1]])
    rel_true = relative_rows(truth[near[:, 0]], truth[near[:, 1]])
    err = np.linalg.norm(rel_map[:, :2] - rel_true[:, :2], axis=1)
    dist = np.linalg.norm(rel_true[:, :2], axis=1)
    turn = np.abs(wrap(rel_true[:, 2]))
    out: dict[str, Any] = {"pairs": int(len(near))}
    for name, mask in (("0-3 m", dist < 3), ("3-6 m", (dist >= 3) & (dist < 6)), ("6-10 m", dist >= 6),
                       ("heading within 0.6 rad", turn <= 0.6), ("heading over 0.6 rad", turn > 0.6)):
        if mask.any():
            out[name] = {"pairs": int(mask.sum()), "median_m": round(float(np.median(err[mask])), 2),
                         "p90_m": round(float(np.percentile(err[mask], 90)), 2)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("maps", nargs="+")
    ap.add_argument("--pairs", type=int, default=20000)
    ap.add_argument("--within", type=float, default=10.0, help="largest true distance of a pair (m)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)

    from scaleframe.commands.map_cmd import metric_parts
    from scaleframe.navigation.pose_graph import FRAME_JUMP_M
    from scaleframe.navigation.topological_map import TopologicalMap

    rows = {}
    for path in args.maps:
        tmap = TopologicalMap.load(path)
        if tmap.gt_pose is None or tmap.metric_pose is None:
            print(f"error: map {path} has no ground-truth or metric poses; build it from a simulated collection "
                  "with this version of `scaleframe map`", file=sys.stderr)
            return 2
        truth, metric = tmap.gt_pose.astype(np.float64), tmap.metric_pose.astype(np.float64)
        component = metric_parts(tmap, FRAME_JUMP_M)  # the pose graph's parts, one frame each (map info's)
        rows[path] = local_errors(metric, truth, component, args.pairs, args.within)
        print(path, json.dumps(rows[path]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
