"""Control steps per second of the MuJoCo Scout-mini world, against a bare MuJoCo loop.

The bare loop is what any wrapper must pay: ``mj_step`` x substeps + one camera frame, on the
same compiled model, camera and render settings. The ratio world / bare is the wrapper's
efficiency (goal >= 0.8). The frame budget splits a world step into physics, rendering and
Python (world step minus bare step: action checks, slip, odometry, moving bodies, observation).

    python benchmarks/bench_world.py [--scenario garden] [--scale 1.0] [--steps 300]

Writes ``benchmarks/results/bench_world.json`` and prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv  # noqa: E402
from scaleframe_worlds.mujoco_scout.rendering import make_renderer, render  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def _timed(fn, steps: int) -> float:
    """Seconds per call of ``fn`` over ``steps`` calls (after a short warm-up)."""
    for _ in range(min(10, steps)):
        fn()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - t0) / steps


def bench(scenario: str, scale: float, steps: int, image_size: int) -> dict:
    env = ScoutMiniEnv(scenario, scale=scale, image_size=image_size)
    env.reset(seed=0)
    model = env.model
    action = np.array([0.0, 0.6], np.float32)  # turning in place: never leaves the scene

    def world_step() -> None:
        env.step(action)

    world = _timed(world_step, steps)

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

    bare = _timed(bare_step, steps)
    physics_s = _timed(physics, steps)
    render_s = _timed(frame, steps)
    renderer.close()
    env.close()
    return {
        "scenario": scenario,
        "scale": scale,
        "image_size": image_size,
        "physics_substeps": env.n_substeps,
        "geoms": int(model.ngeom),
        "steps": steps,
        "world_steps_per_s": round(1.0 / world, 1),
        "bare_steps_per_s": round(1.0 / bare, 1),
        "ratio": round(bare / world, 3),
        "ms_per_step": {
            "world": round(world * 1e3, 3),
            "physics": round(physics_s * 1e3, 3),
            "render": round(render_s * 1e3, 3),
            # what the world adds to the bare loop; measured as a difference, so noise can
            # make it read 0 on a busy machine
            "python": round(max(0.0, world - bare) * 1e3, 3),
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
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--image-size", type=int, default=64)
    args = parser.parse_args()
    result = bench(args.scenario, args.scale, args.steps, args.image_size)
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "bench_world.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
