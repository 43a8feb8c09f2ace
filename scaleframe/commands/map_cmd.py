"""``scaleframe map``: build the topological map of a dataset with a bundle's encoder and value."""

from __future__ import annotations

import argparse
import time

from scaleframe.commands.options import add_config_options, check_output, config_from_args
from scaleframe.data import OfflineDataset
from scaleframe.navigation.topological_map import build_map, map_quality
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("map", help="build a topological map from a dataset and a bundle")
    parser.add_argument("--dataset", required=True, help="HDF5 dataset (scaleframe collect)")
    parser.add_argument("--bundle", required=True, help="trained bundle folder (scaleframe train)")
    parser.add_argument("--out", required=True, help="map file to write (HDF5)")
    add_config_options(parser, kinds=())
    parser.set_defaults(handler=run_map)


def run_map(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.bundle import load_bundle

    check_output(args.out)
    config = config_from_args(args, pm)
    bundle = load_bundle(args.bundle, pm=pm)
    dataset = OfflineDataset.open(args.dataset, image_size=bundle.image_size)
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
    quality = map_quality(tmap)
    line = f"  node pairs with a route: {100 * quality['routable_share']:.0f} %"
    if "wormhole_share" in quality:
        line += (f"; edges joining places > 5 m apart (ground truth): {100 * quality['wormhole_share']:.1f} %, "
                 f"median edge {quality['median_edge_m']:.1f} m")
    print(line)
    return 0
