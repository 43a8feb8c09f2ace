"""Where does each trial's goal image localize on the map?

For every trial of an evaluation's ``trials_spec.json`` (one scenario), the goal image is rendered
as the evaluation renders it (the trial's own reset: lighting, obstacles) and localized once,
globally, as ``Navigator.set_goal`` does: V picks the node among the k latent nearest nodes. The
figure is the share of goals whose node is truly within ``--near`` m and 0.6 rad (ground truth), for
each k of ``--k`` (256 is the localizer's default prefilter; 1 is the plain latent nearest node),
for a bundle with a place recognizer, for the node whose descriptor is the most similar
(``place``), and for the node the configured navigation takes as its goal (``navigator``:
``navigation.goal_lookup``, the method's; ``--set`` overrides a field).

    python benchmarks/goal_localization.py --bundle bundles/garden-scale --map maps/garden-scale.h5 \\
        --spec results/table1/trials_spec.json --scenario garden
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from scaleframe.config import load_config
from scaleframe.deployment import build_navigator
from scaleframe.diagnostics import same_place
from scaleframe.evaluation.trials import TrialSpec
from scaleframe.plugins import load_plugins

OUT = Path(__file__).parent / "results" / "goal_localization.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bundle", required=True)
    parser.add_argument("--map", required=True)
    parser.add_argument("--spec", required=True, type=Path)
    parser.add_argument("--scenario", default="garden")
    parser.add_argument("--k", default="1,4,16,256")
    parser.add_argument("--near", type=float, default=3.0)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config field, e.g. --set navigation.prefilter=128")
    args = parser.parse_args()
    torch.set_num_threads(1)
    pm = load_plugins()
    config = load_config(pm, overrides=args.set, selections={"world": args.scenario})
    world = config.build("world")
    navigator, bundle, tmap = build_navigator(config, Path(args.bundle), Path(args.map), pm)
    if tmap.gt_pose is None:
        parser.error(f"{args.map} holds no ground-truth poses; build it from a simulated dataset")
    raw = json.loads(args.spec.read_text())
    raw = raw["trials"] if isinstance(raw, dict) else raw  # spec version 2 wraps the trials
    specs = [TrialSpec.from_dict(d) for d in raw if d["scenario"] == args.scenario]
    if not specs:
        parser.error(f"{args.spec} holds no trial of scenario {args.scenario!r}")
    ks = [int(k) for k in args.k.split(",")]
    places = None
    if bundle.place is not None and tmap.rgb is not None:
        places = bundle.describe(tmap.rgb)
    rows = []
    for spec in specs:
        world.reset(seed=spec.seed, options=spec.reset_options())
        goal = world.render_at(spec.goal)[None]
        z = bundle.encode(goal)[0]
        row = {"trial_id": spec.trial_id, "condition": spec.condition}
        found = {f"k{k}": navigator.localizer.localize(z, None, k).node for k in ks}
        if places is not None:
            found["place"] = int(torch.argmax(places @ bundle.describe(goal)[0]))
        found["navigator"] = navigator.set_goal(goal[0]).node  # what the navigation takes (goal_lookup)
        for key, node in found.items():
            err = math.dist(tmap.gt_pose[node, :2], spec.goal[:2])
            right = bool(same_place(tmap.gt_pose[node], np.asarray(spec.goal), args.near))
            row[key] = {"error_m": round(err, 2), "right": right}
        rows.append(row)
    world.close()
    summary = {key: {"right_share": round(float(np.mean([r[key]["right"] for r in rows])), 3),
                     "right": int(sum(r[key]["right"] for r in rows)), "of": len(rows),
                     "median_error_m": round(float(np.median([r[key]["error_m"] for r in rows])), 1)}
               for key in rows[0] if key not in ("trial_id", "condition")}
    print(json.dumps(summary))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"bundle": args.bundle, "map": args.map, "spec": str(args.spec),
                                    "scenario": args.scenario, "summary": summary, "trials": rows}, indent=2))


if __name__ == "__main__":
    main()
