"""Deployment timings on one thread at 64 x 64 with the default network sizes (untrained weights:
the arithmetic is the same): a navigation step (encode, localize on a 2,000-node map, the local
controller: the pose controller, SCALE's default, against the value function's policy), the
controller's own step, a recovery step (planner over the affordance, value and novelty), localization on maps of 1k,
10k and 100k nodes (synthetic latents), and place recognition (describing a frame, matching it among 1k, 10k
and 100k nodes' descriptors: the exact product against :class:`PlaceIndex`'s search, and the belief's
whole step with the place likelihood). Also the official code's recovery sizes for comparison.

Each pair of variants (belief / window navigation, global / belief localization, default / official
recovery sizes) is timed in short interleaved blocks (``paired.py``): its ms figures are medians over
blocks, and ``comparisons`` holds the median ratio per pair of blocks with its interquartile range,
so a shared machine's changing load does not decide which variant looks faster.

    python benchmarks/bench_deploy.py [--pairs 20] [--block 5]

Goals: navigation <= 5 ms (the controller's step within it), localization <= 10 ms at 100k nodes,
recovery <= 50 ms, describing a frame <= 2 ms, matching it among 100k nodes <= 5 ms and the place
belief's step on 100k nodes <= 5 ms.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from paired import block_seconds, describe, interleaved

from scaleframe.bundle import Bundle
from scaleframe.config import load_config
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.localization import BeliefTracker, Localizer
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.place_index import PlaceIndex
from scaleframe.navigation.recovery import Recovery
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.plugins import load_plugins

OUT = Path(__file__).parent / "results" / "bench_deploy.json"


def compare(results: dict[str, object], comparisons: dict[str, object], a: tuple[str, Callable[[], object]],
            b: tuple[str, Callable[[], object]], pairs: int, block: int) -> None:
    """Time ``a`` and ``b`` (name, function) in interleaved blocks: their median ms per call into
    ``results``, the median ratio b / a per pair of blocks into ``comparisons``."""
    timing = interleaved(a[1], b[1], pairs, block, warmup=1)
    results[a[0]], results[b[0]] = timing.median_ms("a"), timing.median_ms("b")
    comparisons[f"{b[0]} / {a[0]}"] = timing.ratio_summary()


def synthetic_map(n: int, d: int, rng: np.random.Generator, rgb: bool = False) -> TopologicalMap:
    """A chain of n nodes with random latents (and random node images, for the place recognizer),
    its trajectories of 200 nodes a metre apart side by side 5 m apart in the pose graph's frame."""
    lat = torch.from_numpy(rng.standard_normal((n, d)).astype(np.float32))
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], 1)
    images = rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8) if rgb else None
    i = np.arange(n)
    metric = np.stack([i % 200, 5.0 * (i // 200), np.zeros(n)], 1).astype(np.float32)
    return TopologicalMap(lat, i, i // 200, np.zeros((n, 3), np.float32), None,
                          edges, np.ones(n - 1, np.float32), rgb=images, metric_pose=metric)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pairs", type=int, default=20, help="pairs of blocks per comparison")
    parser.add_argument("--block", type=int, default=5, help="calls per block (recovery: 1)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    pm = load_plugins(autoload=False)
    config = load_config(pm, selections={"method": "scale"})
    bundle = Bundle(config, {k: config.build(k) for k in ("encoder", "value", "affordance", "novelty", "place")})
    d = bundle.latent_dim
    frame = rng.integers(0, 256, (1, 64, 64, 3), dtype=np.uint8)
    results: dict[str, object] = {"threads": 1, "image_size": 64, "latent_dim": d, "pairs": args.pairs,
                                  "calls_per_block": args.block}
    comparisons: dict[str, object] = {}

    # navigation step: encode + localize on 2,000 nodes + policy, with the belief (default) and with
    # the window (then global search when the window fails)
    from scaleframe.navigation.routing import route_field

    tmap = synthetic_map(2000, d, rng, rgb=True)
    pose = config.build("controller")  # the pose controller, untrained: the same arithmetic
    pose.eval()
    steps = {}
    # scale's default (the belief weighing place similarity) against V's belief (scale-vloc) and
    # without the ground gate (lost where the ground ahead is unlike the data's: scale's default)
    variants = {"bayes": {}, "value": {"belief_likelihood": "value"}, "no_ground": {"lost_ground_quantile": None}}
    for mode, update in variants.items():
        nav = Navigator(bundle, tmap, config.core.navigation.model_copy(update=update), None, pose)
        nav.z_goal = tmap.latents[1999]
        nav.field, nav.goal_node = route_field(tmap, 1999), 1999
        nav.last_node = 1000
        nav.decide(frame[0], (0.0, 0.0, 0.0))  # the belief's first frame is a global one
        steps[mode] = lambda nav=nav: nav.decide(frame[0], (0.0, 0.0, 0.0))
    compare(results, comparisons, ("navigation_step_ms", steps["bayes"]),
            ("navigation_step_value_belief_ms", steps["value"]), args.pairs, args.block)
    compare(results, comparisons, ("navigation_step_ms", steps["bayes"]),
            ("navigation_step_no_ground_gate_ms", steps["no_ground"]), args.pairs, args.block)
    # the same step with the paper's controller (the AWR policy toward a waypoint V picks)
    from scaleframe_plugins.controllers.policy import PolicyController

    # the place belief; the policy models no ground, so no ground gate
    nav = Navigator(bundle, tmap, config.core.navigation.model_copy(update={"lost_ground_quantile": None}), None,
                    PolicyController())
    nav.z_goal = tmap.latents[1999]
    nav.field, nav.goal_node = route_field(tmap, 1999), 1999
    nav.decide(frame[0])
    compare(results, comparisons, ("navigation_step_ms", steps["bayes"]),
            ("navigation_step_policy_controller_ms", lambda: nav.decide(frame[0])), args.pairs, args.block)
    # the pose controller's own step: 8 route nodes, the patch novelty of the frame and the way round
    # (blocked points in front, so the field, and where it finds none the arcs and the window, are searched)
    from scaleframe.interfaces import ControlInput

    ids = np.arange(1000, 1008)
    step = ControlInput(frame[0], tmap.latents[999], (0.0, 0.0, 0.0), tmap.latents[ids], ids, tmap.odom[ids],
                        tmap.trajectory[ids], tmap.latents[1999], 1999, False, bundle, -3.0, 3)
    pose.obstacles.scale.fill_(1e-3)  # untrained: every patch novel, the worst case for the search
    pose.reset()

    results["controller_step_ms"] = round(1e3 * statistics.median(
        block_seconds(lambda: pose.act(step), args.block) for _ in range(args.pairs)), 3)
    # the same under lighting unlike the data's: the frame is normalized to the data's colours and
    # encoded again before the network and the obstacle check read it (statistics set so that it is)
    for name, value in (("rgb_mean", [230.0, 60.0, 60.0]), ("rgb_std", [50.0, 50.0, 50.0]),
                        ("rgb_far", [0.1, 0.2, 0.3, 0.4])):
        getattr(pose, name).copy_(torch.tensor(value))
    assert pose.normalized(frame[0]) is not None
    pose.reset()
    results["controller_step_unseen_lighting_ms"] = round(1e3 * statistics.median(
        block_seconds(lambda: pose.act(step), args.block) for _ in range(args.pairs)), 3)
    results["navigation_step_unseen_lighting_ms"] = round(1e3 * statistics.median(
        block_seconds(steps["bayes"], args.block) for _ in range(args.pairs)), 3)
    pose.rgb_std.zero_()  # no statistics: never normalized, as before
    z = bundle.encode(frame)[0]
    results["encode_ms"] = round(1e3 * statistics.median(block_seconds(lambda: bundle.encode(frame), args.block)
                                                         for _ in range(args.pairs)), 3)

    # place recognition: describe one frame (the default recognizer), and its best match among n
    # nodes' descriptors (one matrix-vector product and an argmax)
    results["describe_ms"] = round(1e3 * statistics.median(block_seconds(lambda: bundle.describe(frame), args.block)
                                                           for _ in range(args.pairs)), 3)
    query = bundle.describe(frame)[0]
    place_cfg = NavigationConfig(belief_likelihood="place")
    for n in (1_000, 10_000, 100_000):
        nodes = torch.nn.functional.normalize(torch.randn(n, len(query)), dim=1)
        index = PlaceIndex(nodes, np.arange(n) // 500, place_cfg.exact_prefilter_below, place_cfg.prefilter_dims)
        # the exact product against the index's search (from 20k nodes: in 32 principal components)
        compare(results, comparisons,
                (f"place_match_exact_{n}_ms", lambda nodes=nodes: int(torch.argmax(nodes @ query))),
                (f"place_match_{n}_ms", lambda index=index: index.search(query, 1)), args.pairs, args.block)
        # the belief's whole step with the place likelihood (its V at the mode included): the poses
        # carried by odometry, against the search for the frame's best matches alone
        tmap_n = synthetic_map(n, d, rng)
        tracker = BeliefTracker(Localizer(tmap_n, bundle, place_cfg, index))
        odom = np.zeros(3)
        tracker.localize(z, query, odom)
        compare(results, comparisons,
                (f"localize_place_{n}_ms", lambda t=tracker, o=odom: t.localize(z, query, o)),
                (f"localize_place_search_only_{n}_ms", lambda index=index: index.search(query, 64)),
                args.pairs, args.block)

    # localization alone, global search (the window fails), on growing maps, against the belief
    for n in (1_000, 10_000, 100_000):
        loc = Localizer(synthetic_map(n, d, rng), bundle, NavigationConfig())
        tracker = BeliefTracker(loc)
        tracker.localize(z)
        compare(results, comparisons, (f"localize_global_{n}_ms", lambda loc=loc: loc.localize(z, None)),
                (f"localize_belief_{n}_ms", lambda t=tracker: t.localize(z)), args.pairs, args.block)

    # recovery step with the default planner, and with the official code's sizes
    history = torch.randn(bundle.history_len, d)
    recoveries = {}
    for label, planner_set in (("default", []), ("official_sizes", [
            "planner.samples=1024", "planner.iterations=5", "planner.noise=[1.0, 0.5, 0.2, 0.1, 0.1]"])):
        cfg = load_config(pm, overrides=planner_set, selections={"method": "scale", "planner": "mppi"})
        recovery = Recovery(bundle, cfg.build("planner"), cfg.core.recovery, cfg.core.navigation.v_loc)
        recoveries[label] = lambda r=recovery: r.step(z, history, None)
        results[f"recovery_{label}_planner"] = cfg["planner"].config.model_dump()
    compare(results, comparisons, ("recovery_step_default_ms", recoveries["default"]),
            ("recovery_step_official_sizes_ms", recoveries["official_sizes"]), max(4, args.pairs // 2), 1)
    results["comparisons"] = comparisons
    results["goals_ms"] = {"navigation_step": 5, "controller_step": 5, "localize_global_100000": 10,
                           "localize_belief_100000": 10, "recovery_step_default": 50, "describe": 2,
                           "place_match_100000": 5, "localize_place_100000": 5}
    results["machine"] = platform.machine()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))
    for name, summary in comparisons.items():
        print(describe(name, summary))


if __name__ == "__main__":
    main()
