"""``scaleframe diagnose``: a bundle's value, affordance (and novelty) figures on a dataset."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from scaleframe.commands.options import add_config_options, config_from_args
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("diagnose", help="value ranking, negatives and affordance figures of a bundle")
    parser.add_argument("--bundle", required=True, metavar="DIR")
    parser.add_argument("--dataset", required=True, metavar="PATH")
    parser.add_argument("--all-trajectories", action="store_true",
                        help="use every trajectory, not only those the bundle held out from training")
    parser.add_argument("--unseen", metavar="PATH",
                        help="a dataset of unseen conditions: adds the novelty AUROC against --dataset")
    parser.add_argument("--render-unseen", type=int, default=100, metavar="N",
                        help="frames per unseen set (unseen lighting, obstacles, unvisited places) the "
                             "dataset's simulated world renders for the novelty AUROC (0: skip; default 100)")
    parser.add_argument("--novelty-plugins", action="store_true",
                        help="also fit every other novelty estimator on the bundle's training latents "
                             "and report its AUROC on the same sets")
    parser.add_argument("--novelty-steps", type=int, metavar="N",
                        help="fitting steps of the other novelty estimators (default: their own)")
    parser.add_argument("--map", metavar="PATH",
                        help="a map built from --dataset (with ground truth): adds place recognition")
    parser.add_argument("--anchors", type=int, default=300, help="anchor frames sampled (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", nargs="?", const="-", metavar="FILE",
                        help="the report is JSON on stdout (as by default); with FILE, written there as well")
    add_config_options(parser, kinds=())  # navigation.v_loc judges the negatives, as in run
    parser.set_defaults(handler=run_diagnose)


def run_diagnose(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.bundle import load_bundle
    from scaleframe.data import OfflineDataset
    from scaleframe.diagnostics import (
        diagnose,
        novelty_auroc,
        novelty_diagnostics,
        novelty_plugin_comparison,
        render_unseen_sets,
        verdicts,
    )
    from scaleframe.errors import ScaleframeError

    if args.json not in (None, "-") and not Path(args.json).parent.is_dir():
        raise ConfigError(f"--json {args.json}: the folder {Path(args.json).parent} does not exist; create it "
                          "or give a file in one that does")
    config = config_from_args(args, pm)
    bundle = load_bundle(args.bundle, pm=pm)
    dataset = OfflineDataset.open(args.dataset, image_size=bundle.image_size)
    from scaleframe.world_record import bundle_record, map_record, refuse_another_dataset_world

    refuse_another_dataset_world(f"bundle {args.bundle}", bundle_record(args.bundle), args.dataset, dataset.attrs)
    if args.map and Path(args.map).is_file():
        refuse_another_dataset_world(f"map {args.map}", map_record(args.map), args.dataset, dataset.attrs)
    held = set(bundle.dataset_info.get("heldout_trajectories", []))
    ids = [i for i, t in enumerate(dataset.trajectories) if t.name in held]
    same = dataset.fingerprint() == bundle.dataset_info.get("fingerprint")
    if same and ids and not args.all_trajectories:
        data, what = dataset.subset(ids), f"{len(ids)} held-out trajectories"
    else:
        data, what = dataset, f"all {len(dataset.trajectories)} trajectories"
    v_loc = config.core.navigation.v_loc
    out = diagnose(bundle, data, seed=args.seed, anchors=args.anchors, v_loc=v_loc)
    report: dict = {"data": what, "v_loc": v_loc}
    if args.unseen:
        unseen = OfflineDataset.open(args.unseen, image_size=bundle.image_size)
        out["novelty_auroc_dataset"] = out["novelty_auroc"] = novelty_auroc(bundle, data.rgb, unseen.rgb)
    elif args.render_unseen:
        try:
            sets = render_unseen_sets(dataset, args.render_unseen, args.seed, pm=pm)
        except (ScaleframeError, ImportError, KeyError, ValueError) as exc:
            report["novelty_skipped"] = f"{type(exc).__name__}: {exc}"
        else:
            rng = np.random.default_rng([args.seed, 4])
            pick = np.sort(rng.choice(data.num_frames, size=min(3 * args.render_unseen, data.num_frames),
                                      replace=False))
            seen = data.rgb[pick]
            out.update(novelty_diagnostics(bundle.novelty, seen, sets, bundle.encode))
            if args.novelty_plugins:
                train_ids = [i for i, t in enumerate(dataset.trajectories) if t.name not in held] or \
                    list(range(len(dataset.trajectories)))
                report["novelty_plugins"] = novelty_plugin_comparison(
                    pm, bundle.config, bundle, dataset.subset(train_ids).rgb, seen, sets, args.seed,
                    steps=args.novelty_steps)
    if args.map:
        from scaleframe.diagnostics import place_recognition
        from scaleframe.navigation.topological_map import TopologicalMap, map_quality

        tmap = TopologicalMap.load(args.map)
        if tmap.attrs.get("dataset_fingerprint") not in (None, dataset.fingerprint()):
            raise ConfigError(f"map {args.map} was built from another dataset than {args.dataset}; "
                              "pass the dataset it was built from")
        if tmap.gt_pose is None:
            raise ConfigError(f"map {args.map} holds no ground-truth poses; place recognition needs them")
        gt = dataset.load_gt_pose()
        out.update(place_recognition(bundle, tmap, dataset, gt, count=args.anchors, seed=args.seed))
        if bundle.place is None:
            report["place_skipped"] = "the bundle has no place recognizer (trained before stage 5)"
        elif tmap.rgb is None:
            report["place_skipped"] = f"map {args.map} holds no node images"
        else:
            from scaleframe.diagnostics import place_descriptor_recall

            held_ids = ids if same and not args.all_trajectories else None
            out.update(place_descriptor_recall(bundle, tmap, dataset, gt, held_ids, seed=args.seed))
            lost_skipped = None
            if args.render_unseen:
                from scaleframe.diagnostics import lost_detection
                from scaleframe.evaluation.world import dataset_world

                try:
                    world = dataset_world(dataset.attrs, bundle.image_size, pm)
                except (ScaleframeError, ImportError, KeyError, ValueError) as exc:
                    lost_skipped = f"{type(exc).__name__}: {exc}"
                else:
                    try:
                        seen = sorted({str(t.lighting) for t in dataset.trajectories})
                        out.update(lost_detection(bundle, tmap, world, seen, count=2 * args.render_unseen,
                                                  seed=args.seed,
                                                  quantile=config.core.navigation.lost_place_quantile,
                                                  ground_quantile=config.core.navigation.lost_ground_quantile))
                    except ValueError as exc:
                        lost_skipped = str(exc)
                    finally:
                        world.close()
            else:
                lost_skipped = "--render-unseen 0"
            if lost_skipped:
                report["lost_detection_skipped"] = lost_skipped
        nav = config.core.navigation
        by_place = nav.belief_likelihood == "place"
        if not (same and ids and not args.all_trajectories):
            report["localization_skipped"] = "no held-out trajectories of the bundle's dataset to drive"
        elif by_place and (bundle.place is None or tmap.rgb is None):
            report["localization_skipped"] = "the place likelihood needs the place recognizer and the node images"
        else:
            from scaleframe.diagnostics import localization_along

            # each held-out trajectory driven through the navigation's localizer (the method's)
            out.update(localization_along(bundle, tmap, dataset, gt, ids, nav))
            motion = ", moved by odometry" if by_place else ""
            report["localization"] = (f"bayes, {nav.belief_likelihood} likelihood{motion}, "
                                      f"{len(ids)} trajectories")
        out.update({f"map_{k}": v for k, v in map_quality(tmap).items()})
    report.update({"metrics": out, "pass": verdicts(out)})
    text = json.dumps(report, indent=2)
    if args.json not in (None, "-"):
        from scaleframe.data.writer import write_atomic

        try:  # whole or not at all: an older report there is never left half written
            write_atomic(Path(args.json), (text + "\n").encode())
        except OSError as exc:
            raise ConfigError(f"cannot write the report to --json {args.json}: {exc.strerror or exc}; "
                              "give a file in a folder that exists and can be written") from exc
    print(text)
    return 0
