"""``scaleframe data info | sheet | export-vint | convert``: look at a dataset, hand it to other
tools, and turn a single-file dataset (format 1) into a dataset folder."""

from __future__ import annotations

import argparse
import json

from scaleframe.commands.options import check_output
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("data", help="inspect and export datasets")
    actions = parser.add_subparsers(dest="data_action", metavar="ACTION", required=True,
                                    parser_class=type(parser))
    info = actions.add_parser("info", help="trajectories, frames, minutes, lighting, collisions")
    info.add_argument("path")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.add_argument("--no-coverage", action="store_true",
                      help="skip the coverage of the world's paths (each way, per lighting; simulated worlds)")
    info.set_defaults(handler=_info)
    sheet = actions.add_parser("sheet", help="a contact sheet of frames, as a PNG")
    sheet.add_argument("path")
    sheet.add_argument("--out", required=True, help="PNG file to write")
    sheet.add_argument("--columns", type=int, default=10)
    sheet.add_argument("--rows", type=int, default=8)
    sheet.set_defaults(handler=_sheet)
    export = actions.add_parser("export-vint", help="export to the visualnav-transformer folder layout")
    export.add_argument("path")
    export.add_argument("out_dir")
    export.set_defaults(handler=_export)
    convert = actions.add_parser("convert", help="copy a single-file dataset (format 1, .h5) into a "
                                                 "dataset folder")
    convert.add_argument("path", help="the old .h5 file (only read)")
    convert.add_argument("new_dir", help="the dataset folder to write (resumed if a conversion stopped)")
    convert.set_defaults(handler=_convert)


def _info(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.data import OfflineDataset, tools  # OpenCV and h5py: not for --help

    dataset = OfflineDataset.open(args.path)
    summary = tools.summary(dataset)
    if not args.no_coverage:
        from scaleframe.data.coverage import dataset_coverage

        coverage = dataset_coverage(dataset, pm)
        if coverage is not None:
            summary["coverage"] = coverage
    print(json.dumps(summary, indent=2) if args.json else tools.format_summary(summary))
    return 0


def _sheet(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.data import OfflineDataset, tools

    check_output(args.out)
    ds = OfflineDataset.open(args.path)
    tools.write_png(args.out, tools.contact_sheet(ds, args.columns, args.rows))
    print(f"wrote {args.out}")
    return 0


def _export(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.data import OfflineDataset, tools

    check_output(args.out_dir, "OUT_DIR", folder=True)
    folders = tools.export_vint(OfflineDataset.open(args.path), args.out_dir)
    print(f"wrote {len(folders)} trajectories to {args.out_dir}")
    return 0


def _convert(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.data.convert import convert_single_file

    counts = convert_single_file(args.path, args.new_dir)
    line = (f"{args.new_dir}: {counts['copied']} trajectories copied ({counts['frames']} frames) from "
            f"{args.path}, {counts['already_there']} were already there; {args.path} is unchanged")
    if counts["interrupted"]:
        line += f"; left out, cut short mid-write: {', '.join(counts['interrupted'])}"
    if counts["unreadable"]:
        line += f"; left out, unreadable: {', '.join(counts['unreadable'])}"
    print(line)
    return 1 if counts["unreadable"] else 0
