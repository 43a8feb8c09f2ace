"""Join the place recognizers of two bundles trained on the same data into one (their branches side by side).

Two recognizers trained apart, each with its own normalization (``place.normalize_colour``), join
into one whose descriptor holds both and whose similarity is the mean of theirs. Stage 5 makes the
same recognizer by itself when the config names both normalizations (its branches learn apart:
the same weights, bit for bit); this tool joins recognizers already
trained, e.g. a bundle's one-branch recognizer and a ``local`` one trained after it:

    cp -rL bundles/garden-gain bundles/garden-local && scaleframe train --dataset data/garden \\
        --method scale --out bundles/garden-local --stage 5 --set place.normalize_colour=local   # branch "local"
    python examples/join_place_branches.py bundles/garden-gain bundles/garden-local --out bundles/garden-joined

``--out`` is a copy of the first bundle with the joined recognizer (its config's ``[place]`` and
``place.safetensors``) and a new manifest; the two bundles are left as they are.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
from pathlib import Path

from scaleframe_plugins.place.contrastive import ContrastivePlace, join_recognizers

from scaleframe.bundle import load_bundle, write_manifest, write_weights
from scaleframe.errors import ScaleframeError


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("first", type=Path, help="the bundle whose other weights the joined one keeps")
    parser.add_argument("second", type=Path, help="a bundle trained on the same dataset")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    try:
        first, second = load_bundle(args.first), load_bundle(args.second)
    except ScaleframeError as err:
        print(f"join_place_branches: {err}", file=sys.stderr)
        return 2
    for path, bundle in ((args.first, first), (args.second, second)):
        if not isinstance(bundle.place, ContrastivePlace):
            print(f"join_place_branches: {path} has no contrastive place recognizer; train one with "
                  "`scaleframe train --stage 5`", file=sys.stderr)
            return 2
    if first.dataset_info.get("fingerprint") != second.dataset_info.get("fingerprint"):
        print(f"join_place_branches: {args.first} and {args.second} were trained on different datasets; "
              "join recognizers of one dataset", file=sys.stderr)
        return 2
    if args.out.exists():
        print(f"join_place_branches: {args.out} exists; give another --out", file=sys.stderr)
        return 2
    try:
        joined = join_recognizers(first.place, second.place)
    except ValueError as err:
        print(f"join_place_branches: {err}", file=sys.stderr)
        return 2
    place = dataclasses.replace(first.config.components["place"], config=joined.config)
    config = dataclasses.replace(first.config, components={**first.config.components, "place": place})
    shutil.copytree(args.first, args.out)
    (args.out / "config.toml").write_text(config.to_toml())
    write_weights(args.out / "place.safetensors", joined)
    state_path = args.out / "state.json"  # the training record, so that a later stage run compares right
    if state_path.is_file():
        state = json.loads(state_path.read_text())
        state.setdefault("config", {})["place"] = config.to_dict()["place"]
        state_path.write_text(json.dumps(state, indent=2) + "\n")
    write_manifest(args.out)
    print(json.dumps({"out": str(args.out), "branches": list(joined.config.normalize_colour),
                      "widths": list(joined.config.widths), "descriptor_dim": joined.descriptor_dim}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
