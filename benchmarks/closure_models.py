"""What limits a map's node poses: the loop closures' relative pose, by model, on the map's true closures.

The map builder's pose graph (:mod:`scaleframe.navigation.pose_graph`) takes a loop closure to say
"these two nodes are at the same place, facing the same way" (relative pose 0, with a standard
deviation). This solves the map's own odometry with the map's cross edges that ground truth confirms
(ends within 3 m), once per model of the closures' relative pose, by plain Levenberg-Marquardt from
the true poses (nothing is rejected, so only the model differs), and prints the node pose error after
one rigid alignment to ground truth (median, 90th percentile) for each:

- ``truth``: the true relative pose (x, y, yaw), the floor this set of closures allows;
- ``truth-yaw``: the true relative yaw, position 0 (loose along the drive);
- ``zero``: relative pose 0, as the map builder models it;
- ``pose-net``: the bundle's pose controller on the two nodes' latents (both ways, averaged);
- ``image-shift``: the relative yaw from the horizontal shift between the two nodes' images
  (vertical edges above the ground, correlated over +-12 pixels), position 0.

It prints each model's errors against the true relative pose too (median |error|, and the slope of
the estimate on the truth: 1 is unbiased, 0 sees nothing). Ground truth is read for measuring only.

    python benchmarks/closure_models.py MAP DATASET BUNDLE [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np


def solve_with(odom: np.ndarray, links: np.ndarray, gt: np.ndarray, pairs: np.ndarray, rel: np.ndarray,
               sigma: tuple[float, float, float]) -> tuple[float, float]:
    """Median and 90th percentile node pose error (m, after rigid alignment) of the pose graph of
    the odometry ``links`` and the closures ``pairs`` at relative poses ``rel`` (std ``sigma``)."""
    import gtsam

    from scaleframe.navigation import pose_graph as pg

    cfg = pg.PoseGraphConfig()
    graph = gtsam.NonlinearFactorGraph()
    z = pg.relative_rows(odom[links[:, 0]], odom[links[:, 1]])
    length = np.linalg.norm(z[:, :2], axis=1)
    for (i, j), zk, m, turn in zip(links.tolist(), z, length, np.abs(z[:, 2]), strict=True):
        s = np.array([cfg.step_xy_m + cfg.step_xy_per_m * m] * 2 + [cfg.step_yaw_rad + cfg.step_yaw_per_rad * turn])
        graph.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(*zk), gtsam.noiseModel.Diagonal.Sigmas(s)))
    anchor = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-4]))
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*gt[0]), anchor))
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigma, np.float64))
    for (i, j), r in zip(pairs.tolist(), rel, strict=True):
        graph.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(*r), noise))
    initial = gtsam.Values()
    for k, p in enumerate(gt):
        initial.insert(k, gtsam.Pose2(*p))
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial).optimize()
    pose = np.array([[result.atPose2(k).x(), result.atPose2(k).y(), result.atPose2(k).theta()] for k in range(len(gt))])
    err = pg.rigid_alignment_error(pose, gt)
    return float(np.median(err)), float(np.percentile(err, 90))


def image_shift_yaw(rgb: np.ndarray, pairs: np.ndarray, fov_deg: float, max_shift: int = 12) -> np.ndarray:
    """Relative yaw of each pair's second image seen from the first, from the horizontal shift that
    best aligns their vertical-edge profiles (above the near ground), to a tenth of a pixel."""
    width = rgb.shape[2]
    focal = (width / 2) / math.tan(math.radians(fov_deg) / 2)
    grey = rgb.astype(np.float32).mean(-1)[:, : rgb.shape[1] * 2 // 3]
    profile = np.abs(np.diff(grey, axis=2)).mean(1)
    profile -= profile.mean(1, keepdims=True)
    profile /= np.linalg.norm(profile, axis=1, keepdims=True) + 1e-9
    a, b = profile[pairs[:, 0]], profile[pairs[:, 1]]
    n = width - 1
    shifts = np.arange(-max_shift, max_shift + 1)
    score = np.stack([(a[:, s:] * b[:, :n - s]).sum(1) / (n - s) if s >= 0 else
                      (a[:, :n + s] * b[:, -s:]).sum(1) / (n + s) for s in shifts], 1)
    k = np.clip(score.argmax(1), 1, len(shifts) - 2)
    rows = np.arange(len(k))
    y0, y1, y2 = score[rows, k - 1], score[rows, k], score[rows, k + 1]
    sub = np.clip(0.5 * (y0 - y2) / (y0 - 2 * y1 + y2 - 1e-9), -0.5, 0.5)
    # content moving right in the image (positive shift of b against a) is a turn to the right
    return -np.arctan((shifts[k] + sub) / focal)


def pose_net(bundle_path: str, latents: Any, pairs: np.ndarray) -> np.ndarray:
    """The bundle's pose controller's relative pose of each pair, both ways averaged."""
    import torch

    from scaleframe.bundle import load_bundle
    from scaleframe.navigation import pose_graph as pg

    controller = load_bundle(bundle_path).controller
    if controller is None or not callable(controller):
        raise SystemExit(f"error: bundle {bundle_path} has no pose controller network")
    with torch.no_grad():
        ij = controller(latents[pairs[:, 0]], latents[pairs[:, 1]]).double().numpy()
        ji = controller(latents[pairs[:, 1]], latents[pairs[:, 0]]).double().numpy()
    as_pose = [np.stack([p[:, 0], p[:, 1], np.arctan2(p[:, 2], p[:, 3])], -1) for p in (ij, ji)]
    back = pg.inverse_rows(as_pose[1])
    out = as_pose[0].copy()
    out[:, :2] = (as_pose[0][:, :2] + back[:, :2]) / 2
    out[:, 2] = np.angle(np.exp(1j * as_pose[0][:, 2]) + np.exp(1j * back[:, 2]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("map")
    ap.add_argument("dataset")
    ap.add_argument("bundle")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)

    from scaleframe.data import OfflineDataset
    from scaleframe.navigation import pose_graph as pg
    from scaleframe.navigation.topological_map import CROSS, TopologicalMap

    tmap = TopologicalMap.load(args.map)
    data = OfflineDataset.open(args.dataset)
    if tmap.gt_pose is None or tmap.kinds is None:
        raise SystemExit(f"error: map {args.map} has no ground-truth poses or edge kinds; "
                         "build it from a simulated collection")
    gt, odom = tmap.gt_pose.astype(np.float64), tmap.odom.astype(np.float64)
    recording = data.traj_recording[tmap.trajectory]
    along = np.flatnonzero(recording[1:] == recording[:-1])
    links = np.stack([along, along + 1], 1)
    cross = np.unique(np.sort(tmap.edges[tmap.kinds == CROSS], 1), axis=0)
    true = pg.relative_rows(gt[cross[:, 0]], gt[cross[:, 1]])
    ok = np.linalg.norm(true[:, :2], axis=1) < 3.0
    pairs, true = cross[ok], true[ok]
    rgb = tmap.rgb if tmap.rgb is not None else data.rgb[tmap.frames]
    zero = np.zeros_like(true)
    net = pose_net(args.bundle, tmap.latents, pairs)
    shift = zero.copy()
    shift[:, 2] = image_shift_yaw(rgb, pairs, float(data.attrs.get("camera_fov_deg", 69.0)))
    truth_yaw = zero.copy()
    truth_yaw[:, 2] = true[:, 2]
    out: dict[str, Any] = {"map": args.map, "nodes": int(len(gt)), "closures_true": int(len(pairs)),
                           "closures_cross": int(len(cross)), "models": {}}
    for name, est in (("zero", zero), ("pose-net", net), ("image-shift", shift)):
        e = est - true
        e[:, 2] = pg.wrap(e[:, 2])
        out["models"][name] = {f"{axis}_abs_error_median": round(float(np.median(np.abs(e[:, k]))), 3)
                               for k, axis in enumerate(("x", "y", "yaw"))}
        for k, axis in enumerate(("x", "y", "yaw")):
            if np.ptp(est[:, k]) > 0:
                out["models"][name][f"{axis}_slope"] = round(float(np.polyfit(true[:, k], est[:, k], 1)[0]), 3)
    runs = (("truth", true, (0.1, 0.1, 0.05)), ("truth-yaw", truth_yaw, (3.0, 0.4, 0.05)),
            ("zero", zero, (0.7, 0.7, 0.25)), ("zero", zero, (3.0, 0.4, 0.15)),
            ("pose-net", net, (1.0, 0.4, 0.1)), ("image-shift", shift, (3.0, 0.4, 0.1)))
    out["solves"] = []
    for name, rel, sigma in runs:
        median, p90 = solve_with(odom, links, gt, pairs, rel, sigma)
        out["solves"].append({"model": name, "sigma": list(sigma), "pose_error_median_m": round(median, 2),
                              "pose_error_p90_m": round(p90, 2)})
        print(f"{name:12s} sigma (along, across, yaw) {sigma}: node pose error median {median:.2f} m, p90 {p90:.2f} m",
              flush=True)
    for name, m in out["models"].items():
        print(f"{name:12s} against the true relative pose: {m}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
