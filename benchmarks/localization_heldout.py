"""How often is a robot driving a recorded trajectory localized at the right place?

Each of ``--trajectories`` trajectories of the dataset (the bundle's held-out ones first) is driven
frame by frame through a localizer on the map **without that trajectory's own nodes**: the share of
frames whose localized node is truly within ``--near`` m and 0.6 rad (ground truth) is the figure,
beside the share of frames the robot itself counts as localized (V >= V_loc). Settings are
compared with ``--set`` (repeatable; one variant per ``--variant NAME=KEY=VALUE,KEY=VALUE``).

    python benchmarks/localization_heldout.py --bundle bundles/garden-scale --dataset data/garden \\
        --map maps/garden-scale.h5 --variant value= --variant latent=navigation.belief_likelihood=latent
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from scaleframe.bundle import load_bundle
from scaleframe.config import load_config
from scaleframe.data.reader import OfflineDataset
from scaleframe.diagnostics import same_place
from scaleframe.navigation.localization import BeliefTracker, Localizer
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.plugins import load_plugins

OUT = Path(__file__).parent / "results" / "localization_heldout.json"


def without_trajectory(tmap: TopologicalMap, traj: int) -> TopologicalMap:
    """The map less one trajectory's nodes (and the edges that touch them), renumbered."""
    keep = tmap.trajectory != traj
    new_id = np.cumsum(keep) - 1
    ok = keep[tmap.edges[:, 0]] & keep[tmap.edges[:, 1]]
    return replace(tmap, latents=tmap.latents[torch.from_numpy(keep)], frames=tmap.frames[keep],
                   trajectory=tmap.trajectory[keep], odom=tmap.odom[keep],
                   gt_pose=None if tmap.gt_pose is None else tmap.gt_pose[keep],
                   edges=new_id[tmap.edges[ok]], weights=tmap.weights[ok],
                   rgb=None if tmap.rgb is None else tmap.rgb[keep])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bundle", required=True)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--map", required=True)
    parser.add_argument("--trajectories", type=int, default=6)
    parser.add_argument("--near", type=float, default=3.0)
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
    trajs = order[: args.trajectories]
    variants = args.variant or ["default="]
    results: dict[str, object] = {"bundle": args.bundle, "map": args.map, "trajectories": [names[t] for t in trajs]}
    for spec in variants:
        name, _, sets = spec.partition("=")
        config = load_config(pm, overrides=[s for s in sets.split(",") if s])
        nav_cfg = config.core.navigation
        near = localized = frames = 0
        start = time.time()
        for t in trajs:
            sub = without_trajectory(tmap, t)
            localizer = Localizer(sub, bundle, nav_cfg)
            tracker = BeliefTracker(localizer) if nav_cfg.localization == "bayes" else None
            info = ds.trajectories[t]
            z_all = bundle.encode(ds.rgb[info.start:info.start + info.length])
            last = None
            for k in range(info.length):
                loc = tracker.localize(z_all[k]) if tracker is not None else localizer.localize(z_all[k], last)
                last = loc.node
                f = info.start + k
                near += bool(same_place(sub.gt_pose[loc.node], gt[f], args.near))
                localized += not loc.lost
                frames += 1
        results[name] = {"set": sets, "frames": frames, "near_share": round(near / frames, 3),
                         "localized_share": round(localized / frames, 3), "wall_s": round(time.time() - start, 1)}
        print(name, results[name], flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
