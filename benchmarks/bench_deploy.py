"""Deployment timings on one thread at 64 x 64 with the default network sizes (untrained weights:
the arithmetic is the same): a navigation step (encode, localize on a 2,000-node map, policy), a
recovery step (planner over the affordance, value and novelty), and localization on maps of 1k,
10k and 100k nodes (synthetic latents). Also the official code's recovery sizes for comparison.

    python benchmarks/bench_deploy.py [--repeats 30]

Goals: navigation <= 5 ms, localization <= 10 ms at 100k nodes, recovery <= 50 ms.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from scaleframe.bundle import Bundle
from scaleframe.config import load_config
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.localization import BeliefTracker, Localizer
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.recovery import Recovery
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.plugins import load_plugins

OUT = Path(__file__).parent / "results" / "bench_deploy.json"


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000.0 * float(np.median(times))


def synthetic_map(n: int, d: int, rng: np.random.Generator) -> TopologicalMap:
    lat = torch.from_numpy(rng.standard_normal((n, d)).astype(np.float32))
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], 1)
    return TopologicalMap(lat, np.arange(n), np.zeros(n, np.int64), np.zeros((n, 3), np.float32), None,
                          edges, np.ones(n - 1, np.float32))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    pm = load_plugins(autoload=False)
    config = load_config(pm, selections={"method": "scale"})
    bundle = Bundle(config, {k: config.build(k) for k in ("encoder", "value", "affordance", "novelty")})
    d = bundle.latent_dim
    frame = rng.integers(0, 256, (1, 64, 64, 3), dtype=np.uint8)
    results: dict[str, object] = {"threads": 1, "image_size": 64, "latent_dim": d}

    # navigation step: encode + localize on 2,000 nodes + policy, with the belief (default) and with
    # the window (then global search when the window fails)
    from scaleframe.navigation.routing import route_field

    tmap = synthetic_map(2000, d, rng)
    for mode in ("bayes", "window"):
        nav = Navigator(bundle, tmap, config.core.navigation.model_copy(update={"localization": mode}), None)
        nav.z_goal = tmap.latents[1999]
        nav.field, nav.goal_node = route_field(tmap, 1999), 1999
        nav.last_node = 1000
        nav.decide(frame[0])  # the belief's first frame is a global one
        key = "navigation_step_ms" if mode == "bayes" else "navigation_step_window_ms"
        results[key] = timed(lambda nav=nav: nav.decide(frame[0]), args.repeats)
    z = bundle.encode(frame)[0]
    results["encode_ms"] = timed(lambda: bundle.encode(frame), args.repeats)

    # localization alone, global search (the window fails), on growing maps
    for n in (1_000, 10_000, 100_000):
        loc = Localizer(synthetic_map(n, d, rng), bundle, NavigationConfig())
        results[f"localize_global_{n}_ms"] = timed(lambda loc=loc: loc.localize(z, None), args.repeats)
        tracker = BeliefTracker(loc)
        tracker.localize(z)
        results[f"localize_belief_{n}_ms"] = timed(lambda t=tracker: t.localize(z), args.repeats)

    # recovery step with the default planner, and with the official code's sizes
    history = torch.randn(bundle.history_len, d)
    for label, planner_set in (("default", []), ("official_sizes", [
            "planner.samples=1024", "planner.iterations=5", "planner.noise=[1.0, 0.5, 0.2, 0.1, 0.1]"])):
        cfg = load_config(pm, overrides=planner_set, selections={"method": "scale", "planner": "mppi"})
        recovery = Recovery(bundle, cfg.build("planner"), cfg.core.recovery, cfg.core.navigation.v_loc)
        results[f"recovery_step_{label}_ms"] = timed(lambda r=recovery: r.step(z, history, None),
                                                     max(3, args.repeats // 5))
        results[f"recovery_{label}_planner"] = cfg["planner"].config.model_dump()
    results["goals_ms"] = {"navigation_step": 5, "localize_global_100000": 10, "localize_belief_100000": 10,
                           "recovery_step_default": 50}
    results["machine"] = platform.machine()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
