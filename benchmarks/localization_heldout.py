"""How often is a robot driving a recorded trajectory localized at the right place?

Each of ``--trajectories`` trajectories of the dataset (the bundle's held-out ones first) is driven
frame by frame through a localizer on the map **without that trajectory's own nodes**: the share of
frames whose localized node is truly within ``--near`` m and 0.6 rad (ground truth) is the figure,
beside the share that has such a node at all (the ceiling) and the share of frames the robot itself
counts as localized (V >= V_loc; with the place likelihood, its best match above the calibrated
threshold). Settings are
compared with ``--set`` (repeatable; one variant per ``--variant NAME=KEY=VALUE,KEY=VALUE``).

    python benchmarks/localization_heldout.py --bundle bundles/garden-scale --dataset data/garden \\
        --map maps/garden-scale.h5 --variant value= --variant latent=navigation.belief_likelihood=latent
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from scaleframe.bundle import load_bundle
from scaleframe.config import load_config
from scaleframe.data.reader import OfflineDataset
from scaleframe.diagnostics import localization_along
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.plugins import load_plugins

OUT = Path(__file__).parent / "results" / "localization_heldout.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bundle", required=True)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--map", required=True)
    parser.add_argument("--trajectories", type=int, default=6)
    parser.add_argument("--near", type=float, default=3.0)
    parser.add_argument("--skip", type=int, default=0,
                        help="leave out this many of the trajectories first in line (--skip 18 --trajectories 18: "
                             "18 training trajectories of the shipped garden bundle, to choose settings on)")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=KEY=VALUE,...")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    torch.set_num_threads(1)
    pm = load_plugins()
    bundle = load_bundle(Path(args.bundle), pm=pm)
    tmap = TopologicalMap.load(args.map)
    ds = OfflineDataset.open(args.dataset)
    gt = ds.load_gt_pose()
    names = [t.name for t in ds.trajectories]
    held = json.loads((Path(args.bundle) / "dataset.json").read_text()).get("heldout_trajectories", [])
    order = [names.index(n) for n in held if n in names] + [i for i in range(len(names)) if names[i] not in held]
    trajs = order[args.skip: args.skip + args.trajectories]
    variants = args.variant or ["default="]
    node_places = None  # the place descriptors of every node, described once
    results: dict[str, object] = {"bundle": args.bundle, "map": args.map, "trajectories": [names[t] for t in trajs]}
    for spec in variants:
        name, _, sets = spec.partition("=")
        config = load_config(pm, overrides=[s for s in sets.split(",") if s])
        nav_cfg = config.core.navigation
        uses_place = nav_cfg.belief_likelihood == "place"
        if uses_place and node_places is None:
            node_places = bundle.describe(tmap.rgb)
        start = time.time()
        out = localization_along(bundle, tmap, ds, gt, trajs, nav_cfg, args.near, node_places)
        results[name] = {"set": sets, "frames": int(out["localization_frames"]),
                         "near_share": round(out["localization_share"], 3),
                         "ceiling": round(out["localization_ceiling"], 3),
                         "localized_share": round(out["localization_localized_share"], 3),
                         "switch_share": round(out["localization_switch_share"], 3),
                         "median_error_m": round(out["localization_error_m"], 2),
                         "wall_s": round(time.time() - start, 1)}
        print(name, results[name], flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
