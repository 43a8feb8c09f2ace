"""Training speed: seconds per stage and updates per second for the default config on a dataset.

    python benchmarks/bench_train.py data/garden [--stage1-steps 200] [--stage2-steps 2000]
        [--set KEY=VALUE ...]

The networks are the default config's; only the step counts are cut so the run stays short (the
rates are what matter). Writes benchmarks/results/bench_train.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import torch

from scaleframe.config import load_config
from scaleframe.data import OfflineDataset
from scaleframe.plugins import load_plugins
from scaleframe.training.driver import train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--stage1-steps", type=int, default=200)
    parser.add_argument("--stage2-steps", type=int, default=2000)
    parser.add_argument("--novelty-steps", type=int, default=1000)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_train.json"))
    args = parser.parse_args()

    pm = load_plugins()
    overrides = [f"train.stage1_steps={args.stage1_steps}", f"train.stage2_steps={args.stage2_steps}",
                 f"novelty.steps={args.novelty_steps}", "train.tensorboard=false", *args.set]
    config = load_config(pm, overrides=overrides)
    began = time.perf_counter()
    dataset = OfflineDataset.open(args.dataset, image_size=config["encoder"].config.image_size)
    load_s = time.perf_counter() - began
    with tempfile.TemporaryDirectory() as out:
        began = time.perf_counter()
        metrics = train(config, dataset, Path(out) / "bundle", show_progress=False)
        total_s = time.perf_counter() - began
    result = {
        "dataset": args.dataset, "frames": dataset.num_frames, "trajectories": len(dataset.trajectories),
        "image_size": list(dataset.image_size), "batch_size": config.core.train.batch_size,
        "threads": torch.get_num_threads(), "machine": platform.processor() or platform.machine(),
        "torch": torch.__version__, "load_s": load_s, "total_s": total_s,
        "stages": metrics["timings"], "diagnostics": metrics.get("diagnostics", {}),
    }
    for stage, t in result["stages"].items():
        print(f"{stage}: {t['steps']:.0f} updates in {t['seconds']:.1f} s = {t['steps_per_s']:.1f} updates/s")
    print(f"total {total_s:.1f} s (dataset load {load_s:.1f} s)")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
