"""CPU time of the command line's start: ``--help``, ``run --help``, and ``run`` to its first step.

Each command runs in a child process of its own (a fresh interpreter, as a user types it); its CPU
time (user + system, all its threads) comes from ``resource.getrusage(RUSAGE_CHILDREN)`` around
it, and its wall-clock time beside it. ``run --max-steps 1`` is the whole start-up (imports, the
world, the bundle, the map and what is derived from them) plus one control step; it runs twice:
with an empty cache folder (``SCALEFRAME_CACHE_DIR``: what a fresh machine meets, where the
shipped map's derived results come from the package) and with the one the first run filled. The
goals: ``--help`` within 1 s of CPU and without importing torch, ``run`` within 10 s.

    python benchmarks/bench_startup.py [--repeat 3]

Writes ``benchmarks/results/bench_startup.json`` and prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
CLI = [sys.executable, "-m", "scaleframe.cli"]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def measure(args: list[str], env: dict[str, str]) -> dict[str, float]:
    """One command's CPU and wall-clock seconds, and its exit code."""
    cpu, wall = _children_cpu(), time.perf_counter()
    proc = subprocess.run(CLI + args, capture_output=True, text=True, env=env)
    return {"cpu_s": round(_children_cpu() - cpu, 2), "wall_s": round(time.perf_counter() - wall, 2),
            "exit": proc.returncode}


def torch_after_help(env: dict[str, str]) -> bool:
    """Whether parsing ``--help`` imported torch."""
    code = ("import sys\nfrom scaleframe.cli import main\nmain(['--help'])\n"
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env).stdout
    return out.strip().splitlines()[-1] == "True"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of each --help (the median is reported)")
    args = parser.parse_args()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out: dict[str, object] = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                              "load_before": os.getloadavg()[0]}
    for name, argv in (("help", ["--help"]), ("run_help", ["run", "--help"])):
        runs = sorted((measure(argv, env) for _ in range(args.repeat)), key=lambda r: r["cpu_s"])
        out[name] = runs[len(runs) // 2]
    out["help_imports_torch"] = torch_after_help(env)
    with tempfile.TemporaryDirectory() as cache:
        env_cache = {**env, "SCALEFRAME_CACHE_DIR": cache}
        out["run_first_step_empty_cache"] = measure(["run", "--max-steps", "1", "--quiet"], env_cache)
        out["run_first_step_again"] = measure(["run", "--max-steps", "1", "--quiet"], env_cache)
    out["load_after"] = os.getloadavg()[0]
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "bench_startup.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
