"""Does recovery bring a robot started off the mapped paths back to a localized state?

For each of ``--seeds`` fixed seeds the robot starts off the paths 2-6 m beside the start of a
sampled easy route, facing a random way, with that route's goal (as ``scaleframe run
--start-off-path`` and the evaluation's active-initialization trials do); with ``--off-map LO HI``
it starts instead LO-HI m from every node of the map (ground truth), where no frame was recorded. It drives for
``--steps`` control steps with recovery and, from the same start, without (a method without
recovery takes its best node anyway). Reported per mode: the share of starts localized (V >= V_loc)
within the steps, the share whose localized node is truly near the robot (ground truth within
``--near`` m: diagnostics only), the median step of the first localization, and collisions.

    python benchmarks/recovery_localization.py --bundle bundles/garden --map maps/garden.h5 --seeds 20
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from scaleframe.config import load_config
from scaleframe.deployment import build_navigator
from scaleframe.evaluation.trials import off_path_cells, pose_beside
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.plugins import load_plugins

OUT = Path(__file__).parent / "results" / "recovery_localization.json"


def off_map_cells(world, tmap: TopologicalMap, lo: float, hi: float) -> np.ndarray:
    """Free cells off the paths whose nearest map node (ground truth) is lo-hi m away."""
    xy = off_path_cells(world)
    nearest, _ = cKDTree(tmap.gt_pose[:, :2]).query(xy)
    return xy[(nearest >= lo) & (nearest <= hi)]


def trial(world, navigator, seed: int, steps: int, near_m: float, off_map: np.ndarray | None) -> dict:
    world.reset(seed=seed, options={"difficulty": "easy"})
    goal, route_start = tuple(world.route.goal), tuple(world.route.start)
    rng = np.random.default_rng([seed, 1])
    if off_map is None:
        start = pose_beside(world, route_start, 2.0, 6.0, rng)
    else:
        x, y = off_map[int(rng.integers(len(off_map)))]
        start = (float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
    obs, info = world.reset(seed=seed, options={"start": start, "goal": goal})
    navigator.reset()
    navigator.set_goal(world.render_at(goal))
    first, first_near, collided, lost_steps = None, None, False, 0
    for t in range(steps):
        d = navigator.decide(obs["rgb"])
        if d.localization.lost:
            lost_steps += 1
        elif first is None:
            first = t
        if not d.localization.lost and first_near is None and navigator.map.gt_pose is not None:
            node_xy = navigator.map.gt_pose[d.localization.node][:2]
            if math.dist(node_xy, info["pose"][:2]) <= near_m:
                first_near = t
        obs, _, _, _, info = world.step(d.action)
        if info["collision"]:
            collided = True
            break
    return {"seed": seed, "localized_at": first, "correctly_localized_at": first_near, "collision": collided,
            "lost_steps": lost_steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--bundle", required=True)
    parser.add_argument("--map", required=True)
    parser.add_argument("--world", default="garden")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--near", type=float, default=3.0)
    parser.add_argument("--off-map", type=float, nargs=2, metavar=("LO", "HI"),
                        help="start LO-HI m from every map node instead of beside a route's start")
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    torch.set_num_threads(1)
    pm = load_plugins()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    results: dict[str, object] = {"bundle": args.bundle, "map": args.map, "world": args.world,
                                  "steps": args.steps, "seeds": seeds, "off_map": args.off_map,
                                  "set": args.set}
    off_map = None
    for mode in ("recovery", "no_recovery"):
        overrides = [*args.set, f"recovery.enabled={'true' if mode == 'recovery' else 'false'}"]
        config = load_config(pm, overrides=overrides, selections={"world": args.world})
        world = config.build("world")
        navigator, _, tmap = build_navigator(config, Path(args.bundle), Path(args.map), pm)
        if args.off_map and off_map is None:
            off_map = off_map_cells(world, tmap, *args.off_map)
            if len(off_map) == 0:
                parser.error(f"no free cell lies {args.off_map[0]}-{args.off_map[1]} m from the map's nodes")
        start = time.time()
        rows = [trial(world, navigator, s, args.steps, args.near, off_map) for s in seeds]
        world.close()
        localized = [r["localized_at"] for r in rows if r["localized_at"] is not None]
        correct = [r for r in rows if r["correctly_localized_at"] is not None]
        results[mode] = {
            "localized_share": len(localized) / len(rows),
            "correctly_localized_share": len(correct) / len(rows),
            "median_first_localized_step": float(np.median(localized)) if localized else None,
            "collisions": sum(r["collision"] for r in rows),
            "wall_s": round(time.time() - start, 1),
            "trials": rows,
        }
        print(mode, {k: v for k, v in results[mode].items() if k != "trials"}, flush=True)  # type: ignore[union-attr]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
