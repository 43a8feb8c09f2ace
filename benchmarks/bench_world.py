"""Control steps per second of the MuJoCo Scout-mini world, against a bare MuJoCo loop.

The bare loop is what any wrapper must pay: ``mj_step`` x substeps + one camera frame, on the
same compiled model, camera and render settings. The ratio bare / world (time per step) is the
wrapper's efficiency (goal >= 0.8). The frame budget splits a world step into physics, rendering
and Python (world step minus bare step: action checks, slip, odometry, moving bodies, observation).

The world and the bare loop run in short interleaved blocks (``paired.py``): the ratio is the
median over pairs of blocks, with its interquartile range, so a shared machine's load changes
spoil single pairs instead of the comparison.

    python benchmarks/bench_world.py [--scenario garden] [--scale 1.0] [--pairs 150] [--block 20]

Writes ``benchmarks/results/bench_world.json`` and prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from paired import describe, interleaved  # noqa: E402
from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv  # noqa: E402
from scaleframe_worlds.mujoco_scout.rendering import make_renderer, render  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def bench(scenario: str, scale: float, pairs: int, block: int, image_size: int) -> dict:
    # no truncation: the world keeps stepping for as many blocks as asked
    env = ScoutMiniEnv(scenario, scale=scale, image_size=image_size, max_steps=10**9)
    env.reset(seed=0)
    model = env.model
    action = np.array([0.0, 0.6], np.float32)  # turning in place: never leaves the scene

    def world_step() -> None:
        env.step(action)

    data = mujoco.MjData(model)
    data.qpos[:] = env.data.qpos
    data.mocap_pos[:] = env.data.mocap_pos
    data.ctrl[:] = (0.0, 0.0, 0.6)
    renderer = make_renderer(model, image_size)
    option = mujoco.MjvOption()
    camera = env._camera

    def physics() -> None:
        for _ in range(env.n_substeps):
            mujoco.mj_step(model, data)

    def frame() -> None:
        render(renderer, data, camera, option)

    def bare_step() -> None:
        physics()
        frame()

    steps = interleaved(world_step, bare_step, pairs, block)
    budget = interleaved(physics, frame, max(10, pairs // 3), block)
    renderer.close()
    env.close()
    world_ms, bare_ms = steps.median_ms("a"), steps.median_ms("b")
    return {
        "scenario": scenario,
        "scale": scale,
        "image_size": image_size,
        "physics_substeps": env.n_substeps,
        "geoms": int(model.ngeom),
        "pairs": pairs,
        "steps_per_block": block,
        "world_steps_per_s": round(1e3 / world_ms, 1),
        "bare_steps_per_s": round(1e3 / bare_ms, 1),
        # bare / world time per step, per pair of blocks: median, interquartile range, range, pairs
        "ratio": steps.ratio_summary(),
        "ms_per_step": {
            "world": world_ms,
            "bare": bare_ms,
            "physics": budget.median_ms("a"),
            "render": budget.median_ms("b"),
            # what the world adds to the bare loop: the median of the per-pair differences
            "python": round(max(0.0, 1e3 * float(np.median(np.subtract(steps.a, steps.b)))), 3),
        },
        "gl": os.environ.get("MUJOCO_GL"),
        "machine": platform.machine(),
        "mujoco": mujoco.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="garden",
                        choices=["garden", "office_park", "plaza"])
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--pairs", type=int, default=150, help="pairs of blocks (world, bare)")
    parser.add_argument("--block", type=int, default=20, help="steps per block")
    parser.add_argument("--image-size", type=int, default=64)
    args = parser.parse_args()
    result = bench(args.scenario, args.scale, args.pairs, args.block, args.image_size)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "bench_world.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    print(describe("bare / world time per step", result["ratio"]))


if __name__ == "__main__":
    main()
