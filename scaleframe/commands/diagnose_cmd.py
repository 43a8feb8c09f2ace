"""``scaleframe diagnose``: a bundle's value, affordance (and novelty) figures on a dataset."""

from __future__ import annotations

import argparse
import json

from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("diagnose", help="value ranking, negatives and affordance figures of a bundle")
    parser.add_argument("--bundle", required=True, metavar="DIR")
    parser.add_argument("--dataset", required=True, metavar="PATH")
    parser.add_argument("--all-trajectories", action="store_true",
                        help="use every trajectory, not only those the bundle held out from training")
    parser.add_argument("--unseen", metavar="PATH",
                        help="a dataset of unseen conditions: adds the novelty AUROC against --dataset")
    parser.add_argument("--anchors", type=int, default=300, help="anchor frames sampled (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.set_defaults(handler=run_diagnose)


def run_diagnose(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.bundle import load_bundle
    from scaleframe.data import OfflineDataset
    from scaleframe.diagnostics import diagnose, novelty_auroc, verdicts

    bundle = load_bundle(args.bundle, pm=pm)
    dataset = OfflineDataset.open(args.dataset, image_size=bundle.image_size)
    held = set(bundle.dataset_info.get("heldout_trajectories", []))
    ids = [i for i, t in enumerate(dataset.trajectories) if t.name in held]
    same = dataset.fingerprint() == bundle.dataset_info.get("fingerprint")
    if same and ids and not args.all_trajectories:
        data, what = dataset.subset(ids), f"{len(ids)} held-out trajectories"
    else:
        data, what = dataset, f"all {len(dataset.trajectories)} trajectories"
    out = diagnose(bundle, data, seed=args.seed, anchors=args.anchors)
    if args.unseen:
        unseen = OfflineDataset.open(args.unseen, image_size=bundle.image_size)
        out["novelty_auroc"] = novelty_auroc(bundle, data.rgb, unseen.rgb)
    print(json.dumps({"data": what, "metrics": out, "pass": verdicts(out)}, indent=2))
    return 0
