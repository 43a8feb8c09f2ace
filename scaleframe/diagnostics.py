"""Quality checks of a trained bundle on held-out trajectories (numbers a person can judge).

- value ranking: Spearman correlation between -V(z_t, z_{t+k}) and k, k in [0, d_max] (target >= 0.9);
- negatives: share of goals beyond d_max (or on another trajectory) with V < V_loc (target >= 0.95);
- affordance: distance of imagined subgoals (posterior code) to the true future latents, over the
  distance of prior samples' subgoals (target ratio <= 0.5), and the same for the best of 16 prior
  samples;
- novelty: AUROC of novelty scores between frames of seen and unseen conditions; with a
  simulated world, the unseen sets are rendered by the world itself (:func:`render_unseen_sets`):
  the data's places under an unseen lighting, unseen obstacles in view, and places off the data;
- place recognition (with a map and ground truth): the share of frames whose best node by V, among
  the nodes of the other trajectories, is truly within 3 m and 0.6 rad, beside the same share for
  the nearest node in latent space and in pixels, and the ceiling (a frame with no such node
  cannot be recognised).
  It tells whether a robot that localizes wrongly has V to blame or a world that looks alike.
- place descriptors (a bundle with a place recognizer, a map and ground truth,
  :func:`place_descriptor_recall`): recall@1 of the bundle's ``describe`` among the nodes of other
  trajectories (the same 3 m and 0.6 rad): from 600 of the map's own nodes (target >= 0.9), from
  frames of the held-out trajectories (>= 0.9), and from those against nodes recorded in another
  lighting only (>= 0.85), each beside its ceiling.
- localization along held-out trajectories (a map with ground truth, :func:`localization_along`):
  each trajectory is driven frame by frame through the navigation's localizer on the map less its
  own nodes; the share of frames localized within 3 m and 0.6 rad (target >= 0.95), beside the
  share that has such a node at all (the ceiling) and the share the robot counts as localized.
- lost detection (a bundle with a place recognizer, a map with ground truth and its simulated
  world, :func:`lost_detection`): the world renders frames 6 m or more from every node (facing
  anywhere) and frames within 1 m and 0.3 rad of a node; the AUROC of the best place similarity
  on the map telling them apart (target >= 0.95), the same with both rendered under the unseen
  ``dusk`` lighting (>= 0.90), and how many of each the calibrated threshold of the place
  likelihood (:meth:`scaleframe.navigation.place_index.PlaceIndex.lost_threshold`) calls lost.
  With a controller that models the ground the data drove on (the ``pose`` controller's patch
  novelty of the nearest ground, :func:`ground_novelty`), also the AUROC of that
  (``lost_ground_*``): a frame off the paths stands on ground the logs never drove over; and with
  ``navigation.lost_ground_quantile``, how many frames its calibrated threshold, and either gate,
  calls lost.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from scaleframe.interfaces import ModelsGround

if TYPE_CHECKING:
    from scaleframe.bundle import Bundle

#: the targets each figure is judged against
TARGETS = {"value_spearman": (">=", 0.9), "negatives_below_v_loc": (">=", 0.95),
           "affordance_ratio": ("<=", 0.5), "novelty_auroc": (">=", 0.95),
           "place_nodes_recall": (">=", 0.9), "place_heldout_recall": (">=", 0.9),
           "place_across_lighting_recall": (">=", 0.85), "lost_auroc": (">=", 0.95),
           "lost_auroc_dusk": (">=", 0.90), "lost_ground_auroc": (">=", 0.95),
           "lost_ground_auroc_dusk": (">=", 0.90), "localization_share": (">=", 0.95)}


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks from 1, ties given their average rank."""
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x), dtype=np.float64)
    sorted_x = x[order]
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and sorted_x[j + 1] == sorted_x[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def spearman(x: np.ndarray | torch.Tensor, y: np.ndarray | torch.Tensor) -> float:
    """Spearman's rank correlation (Pearson of the tie-averaged ranks)."""
    rx, ry = _ranks(np.asarray(x, dtype=np.float64)), _ranks(np.asarray(y, dtype=np.float64))
    rx, ry = rx - rx.mean(), ry - ry.mean()
    denom = np.sqrt((rx ** 2).sum() * (ry ** 2).sum())
    return float((rx * ry).sum() / denom) if denom > 0 else 0.0


def auroc(negative_scores: np.ndarray | torch.Tensor, positive_scores: np.ndarray | torch.Tensor) -> float:
    """P(score of a positive > score of a negative), ties counting half (Mann-Whitney U / n_pos n_neg)."""
    neg, pos = np.asarray(negative_scores, dtype=np.float64), np.asarray(positive_scores, dtype=np.float64)
    ranks = _ranks(np.concatenate([neg, pos]))
    u = ranks[len(neg):].sum() - len(pos) * (len(pos) + 1) / 2.0
    return float(u / (len(pos) * len(neg)))


def novelty_auroc(bundle: Any, seen_rgb: np.ndarray, unseen_rgb: np.ndarray) -> float:
    """How well novelty separates unseen-condition frames (positives) from seen ones (uint8 RGB)."""
    seen = bundle.novelty(bundle.encode(seen_rgb))
    unseen = bundle.novelty(bundle.encode(unseen_rgb))
    return auroc(seen.numpy(), unseen.numpy())


def render_unseen_sets(dataset: Any, count: int = 100, seed: int = 0, lighting: str = "dusk",
                       min_distance: float = 3.0, pm: Any = None) -> dict[str, np.ndarray]:
    """Frames of conditions the data never showed, rendered by the dataset's own simulated world
    (:meth:`scaleframe.interfaces.EvaluationWorld.unseen_condition_frames`): ``lighting`` (the
    data's places under that preset), ``obstacles`` (novel obstacles in view) and ``unvisited``
    (places at least ``min_distance`` m off the data). Needs the dataset's ground-truth poses and
    its world attributes; the world is built through the registry of ``pm``."""
    from scaleframe.evaluation.world import dataset_world

    poses = dataset.load_gt_pose()
    seen_lighting = sorted({str(t.lighting) for t in dataset.trajectories})
    # the layout must be the data's: same world seed and scale
    world = dataset_world(dataset.attrs, int(dataset.image_size[0]), pm)
    try:
        return world.unseen_condition_frames(poses, seen_lighting, count, seed, lighting, min_distance)
    finally:
        world.close()


def novelty_diagnostics(score: Any, seen_rgb: np.ndarray, unseen: dict[str, np.ndarray],
                        encode: Any) -> dict[str, float]:
    """AUROC of ``score(encode(frames))`` for each unseen set against the seen frames, and pooled."""
    seen = np.asarray(score(encode(seen_rgb)))
    out, pooled = {}, []
    for name, frames in unseen.items():
        scores = np.asarray(score(encode(frames)))
        out[f"novelty_auroc_{name}"] = auroc(seen, scores)
        pooled.append(scores)
    if pooled:
        out["novelty_auroc"] = auroc(seen, np.concatenate(pooled))
    return out


def world_novelty(bundle: Any, dataset: Any, seen: Any, count: int = 100, seed: int = 0
                  ) -> dict[str, float]:
    """Novelty AUROC of ``bundle`` with unseen sets rendered from ``dataset``'s world (seen: a dataset).

    ``seen`` frames are a random ``3 * count`` of its frames: held-out trajectories, so places and
    lightings the data has, in frames the estimator was not fitted on.
    """
    unseen = render_unseen_sets(dataset, count, seed)
    rng = np.random.default_rng([seed, 4])
    pick = np.sort(rng.choice(seen.num_frames, size=min(3 * count, seen.num_frames), replace=False))
    return novelty_diagnostics(bundle.novelty, seen.rgb[pick], unseen, bundle.encode)


def novelty_plugin_comparison(pm: Any, config: Any, bundle: Any, train_rgb: np.ndarray, seen_rgb: np.ndarray,
                              unseen: dict[str, np.ndarray], seed: int = 0, steps: int | None = None
                              ) -> dict[str, dict[str, float]]:
    """Each registered novelty estimator fitted on the bundle's training latents, then scored alike.

    The bundle's own estimator is taken as trained; the others are fitted here with their default
    settings (``steps`` overrides their fitting steps), so the figures compare estimators on one
    encoder.
    """
    z_train = bundle.encode(train_rgb)
    own = config["novelty"].name
    results = {own: novelty_diagnostics(bundle.novelty, seen_rgb, unseen, bundle.encode)}
    for info in pm.components("novelty"):
        component = info.component
        if component.name == own:
            continue
        fields = {"latent_dim": bundle.latent_dim}
        if steps is not None and "steps" in component.config.model_fields:
            fields["steps"] = steps
        cfg = component.config(**fields)
        torch.manual_seed(seed)
        estimator = component.factory(cfg)
        estimator.fit(z_train, generator=torch.Generator().manual_seed(seed))
        if isinstance(estimator, torch.nn.Module):
            estimator.eval()
        results[component.name] = novelty_diagnostics(estimator.novelty, seen_rgb, unseen, bundle.encode)
    return results


def _anchors(dataset: Any, count: int, rng: np.random.Generator) -> np.ndarray:
    return np.sort(rng.choice(dataset.num_frames, size=min(count, dataset.num_frames), replace=False))


@torch.no_grad()
def value_diagnostics(bundle: Any, dataset: Any, z: torch.Tensor, d_max: int, v_loc: float, anchors: int,
                      rng: np.random.Generator) -> dict[str, float]:
    """Spearman(-V, k) over positive pairs and the share of negatives with V < V_loc."""
    t_idx, g_idx, ks = [], [], []
    neg_t, neg_g = [], []
    traj_start, traj_len = dataset.traj_start, dataset.traj_length
    for t in _anchors(dataset, anchors, rng):
        tr = dataset.traj_id[t]
        start, last = traj_start[tr], traj_start[tr] + traj_len[tr] - 1
        for k in range(0, min(d_max, last - t) + 1):
            t_idx.append(t)
            g_idx.append(t + k)
            ks.append(k)
        # a negative: beyond d_max on the same trajectory, or on another one
        far = [g for g in (t - d_max - 1 - rng.integers(0, 10), t + d_max + 1 + rng.integers(0, 10))
               if start <= g <= last]
        others = np.flatnonzero(dataset.traj_id != tr)
        if len(others) and (not far or rng.random() < 0.5):
            far = [int(rng.choice(others))]
        if far:
            neg_t.append(t)
            neg_g.append(int(far[0]))
    out: dict[str, float] = {}
    v = bundle.value(z[t_idx], z[g_idx]).numpy()
    out["value_spearman"] = spearman(-v, np.asarray(ks))
    out["value_pairs"] = float(len(ks))
    per_k = [float(-v[np.asarray(ks) == k].mean()) for k in range(d_max + 1) if (np.asarray(ks) == k).any()]
    out["minus_v_at_k0"], out["minus_v_at_dmax"] = per_k[0], per_k[-1]
    if neg_t:
        v_neg = bundle.value(z[neg_t], z[neg_g]).numpy()
        out["negatives_below_v_loc"] = float((v_neg < v_loc).mean())
        out["negatives_mean_v"] = float(v_neg.mean())
        out["negative_pairs"] = float(len(neg_t))
    return out


@torch.no_grad()
def affordance_diagnostics(bundle: Any, dataset: Any, z: torch.Tensor, d_max: int, anchors: int,
                           rng: np.random.Generator, prior_samples: int = 16) -> dict[str, float]:
    """Imagined subgoals (posterior code) vs prior samples, as distances to the true future latent."""
    model = bundle.affordance
    h_len = bundle.history_len
    rows, hist, futures = [], [], []
    for t in _anchors(dataset, anchors, rng):
        tr = dataset.traj_id[t]
        start, last = dataset.traj_start[tr], dataset.traj_start[tr] + dataset.traj_length[tr] - 1
        if t == last:
            continue
        k = int(rng.integers(1, min(d_max, last - t) + 1))
        rows.append(t)
        hist.append(np.maximum(np.arange(t - h_len + 1, t + 1), start))
        futures.append(t + k)
    if not rows:
        return {}
    history = z[torch.as_tensor(np.stack(hist))]  # [B, H, D]
    target = z[futures]
    h = model.temporal_features(history)
    mu, _ = model.posterior(h, target)
    imagined = model.decode(h, mu, history[:, -1])
    d_post = (imagined - target).norm(dim=-1)
    gen = torch.Generator().manual_seed(int(rng.integers(0, 2 ** 31)))
    u = torch.randn(prior_samples, len(rows), bundle.code_dim, generator=gen)
    prior = torch.stack([model.imagine(history, u[i]) for i in range(prior_samples)])  # [S, B, D]
    d_prior = (prior - target[None]).norm(dim=-1)
    return {
        "affordance_ratio": float(d_post.mean() / d_prior.mean()),
        "affordance_best_of_16_ratio": float(d_prior.min(0).values.mean() / d_prior.mean()),
        "affordance_posterior_distance": float(d_post.mean()),
        "affordance_prior_distance": float(d_prior.mean()),
        "latent_step_distance": float((z[1:] - z[:-1]).norm(dim=-1).mean()),
    }


def diagnose(bundle: Any, dataset: Any, seed: int = 0, anchors: int = 300, v_loc: float = -10.0
             ) -> dict[str, float]:
    """All diagnostics that need only a dataset (novelty AUROC needs two sets: see :func:`novelty_auroc`)."""
    d_max = bundle.d_max
    z = bundle.encode(dataset.rgb)
    out = value_diagnostics(bundle, dataset, z, d_max, v_loc, anchors, np.random.default_rng([seed, 1]))
    out.update(affordance_diagnostics(bundle, dataset, z, d_max, anchors, np.random.default_rng([seed, 2])))
    return out


@torch.no_grad()
def same_place(poses: np.ndarray, pose: np.ndarray, near_m: float = 3.0, max_turn: float = 0.6) -> np.ndarray:
    """Which of ``poses`` [..., 3] (x, y, yaw; ground truth) show the place of ``pose``: within
    ``near_m`` and facing within ``max_turn`` rad of it."""
    poses, pose = np.asarray(poses, dtype=np.float64), np.asarray(pose, dtype=np.float64)
    dist = np.linalg.norm(poses[..., :2] - pose[:2], axis=-1)
    turn = np.abs(np.angle(np.exp(1j * (poses[..., 2] - pose[2]))))
    return (dist <= near_m) & (turn <= max_turn)


def place_recognition(bundle: Any, tmap: Any, dataset: Any, gt: np.ndarray, count: int = 300, seed: int = 0,
                      near_m: float = 3.0, max_turn: float = 0.6) -> dict[str, float]:
    """Place recognition against the map's nodes of *other* trajectories (see the module doc).

    ``gt``: the dataset's ground-truth poses [N, 3]; ``tmap`` must hold them too and its nodes'
    trajectory ids must be ``dataset``'s (the map was built from this dataset)."""
    if tmap.gt_pose is None:
        raise ValueError("the map holds no ground-truth poses; build it from a simulated dataset")
    rng = np.random.default_rng([seed, 5])
    frames = np.sort(rng.choice(dataset.num_frames, size=min(count, dataset.num_frames), replace=False))
    z = bundle.encode(dataset.rgb[frames])
    nodes_z = tmap.latents.float()
    pixels = None
    if tmap.rgb is not None and tmap.rgb.shape[1:] == dataset.rgb.shape[1:]:
        pixels = torch.from_numpy(tmap.rgb.reshape(tmap.num_nodes, -1)).float() / 255.0
    hits = {"v": 0, "latent": 0, "pixels": 0, "ceiling": 0}
    for row, f in enumerate(frames):
        other = tmap.trajectory != dataset.traj_id[f]
        if not other.any():
            continue
        good = same_place(tmap.gt_pose, gt[f], near_m, max_turn) & other
        hits["ceiling"] += bool(good.any())
        idx = np.flatnonzero(other)
        v = bundle.value(z[row:row + 1].expand(len(idx), -1), nodes_z[idx])
        hits["v"] += bool(good[idx[int(torch.argmax(v))]])
        hits["latent"] += bool(good[idx[int(torch.argmin(((nodes_z[idx] - z[row]) ** 2).sum(1)))]])
        if pixels is not None:
            q = torch.from_numpy(np.ascontiguousarray(dataset.rgb[f])).reshape(-1).float() / 255.0
            hits["pixels"] += bool(good[idx[int(torch.argmin(((pixels[idx] - q) ** 2).sum(1)))]])
    n = len(frames)
    out = {"place_recognition_v": hits["v"] / n, "place_recognition_latent": hits["latent"] / n,
           "place_recognition_ceiling": hits["ceiling"] / n}
    if pixels is not None:
        out["place_recognition_pixels"] = hits["pixels"] / n
    return out


@torch.no_grad()
def place_descriptor_recall(bundle: Any, tmap: Any, dataset: Any, gt: np.ndarray, heldout: list[int] | None = None,
                            count: int = 600, seed: int = 0, near_m: float = 3.0, max_turn: float = 0.6
                            ) -> dict[str, float]:
    """Recall@1 of ``bundle.describe`` against the map's nodes of other trajectories (see the module doc).

    ``tmap`` must hold its node images and ground truth and be built from ``dataset`` (``gt``: its
    poses [N, 3]); ``heldout``: the dataset's held-out trajectory ids (queries come from their
    frames; None or empty: from every trajectory's). ``count`` queries of each kind."""
    if tmap.gt_pose is None or tmap.rgb is None:
        raise ValueError("the map holds no ground-truth poses or no node images; build it from a simulated "
                         "dataset with its images")
    nodes = bundle.describe(tmap.rgb)
    lighting = np.array([str(t.lighting) for t in dataset.trajectories])
    node_light = lighting[tmap.trajectory]
    rng = np.random.default_rng([seed, 6])

    def recall(query: torch.Tensor, pose: np.ndarray, traj: np.ndarray, other_light: bool) -> tuple[float, float]:
        hits = ceiling = 0
        sims = query @ nodes.T
        for row in range(len(query)):
            ok = tmap.trajectory != traj[row]
            if other_light:
                ok &= node_light != lighting[traj[row]]
            if not ok.any():
                continue
            good = same_place(tmap.gt_pose, pose[row], near_m, max_turn) & ok
            ceiling += bool(good.any())
            best = int(torch.argmax(sims[row].masked_fill(torch.from_numpy(~ok), -9.0)))
            hits += bool(good[best])
        return hits / max(1, len(query)), ceiling / max(1, len(query))

    out: dict[str, float] = {}
    pick = np.sort(rng.choice(tmap.num_nodes, size=min(count, tmap.num_nodes), replace=False))
    out["place_nodes_recall"], out["place_nodes_ceiling"] = recall(nodes[pick], tmap.gt_pose[pick],
                                                                  tmap.trajectory[pick], False)
    pool = np.flatnonzero(np.isin(dataset.traj_id, heldout)) if heldout else np.arange(dataset.num_frames)
    frames = np.sort(rng.choice(pool, size=min(count, len(pool)), replace=False))
    query = bundle.describe(dataset.rgb[frames])
    traj = dataset.traj_id[frames]
    out["place_heldout_recall"], out["place_heldout_ceiling"] = recall(query, gt[frames], traj, False)
    if len(set(lighting)) > 1:
        out["place_across_lighting_recall"], out["place_across_lighting_ceiling"] = recall(query, gt[frames],
                                                                                          traj, True)
    return out


def verdicts(metrics: dict[str, float]) -> dict[str, bool]:
    """Whether each figure present meets its target."""
    out = {}
    for key, (op, target) in TARGETS.items():
        if key in metrics:
            out[key] = metrics[key] >= target if op == ">=" else metrics[key] <= target
    return out


def lost_detection_poses(tmap: Any, grid: Any, count: int, seed: int = 0, far_m: float = 6.0,
                         near_m: float = 1.0, near_turn: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(near, far) poses ``[N, 3]`` on ``grid``'s free cells: within ``near_m`` and ``near_turn``
    of a random node of ``tmap`` (ground truth), and ``far_m`` or more from every node, facing
    anywhere."""
    rng = np.random.default_rng([seed, 8])
    nodes = np.asarray(tmap.gt_pose, np.float64)
    near: list[tuple[float, float, float]] = []
    for _ in range(50 * count):
        if len(near) == count:
            break
        x, y, yaw = nodes[int(rng.integers(len(nodes)))]
        r, a = near_m * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
        pose = (x + r * np.cos(a), y + r * np.sin(a), yaw + rng.uniform(-near_turn, near_turn))
        if grid.is_free(pose[:2]):
            near.append(pose)
    rows, cols = np.nonzero(np.asarray(grid.free, bool))
    xy = grid.to_world(rows, cols)
    dist = np.full(len(xy), np.inf)
    for chunk in np.array_split(np.arange(len(nodes)), max(1, len(nodes) // 256)):
        d = np.linalg.norm(xy[:, None, :] - nodes[chunk][None, :, :2], axis=-1).min(1)
        dist = np.minimum(dist, d)
    far_cells = np.flatnonzero(dist >= far_m)
    pick = rng.choice(far_cells, size=min(count, len(far_cells)), replace=False) if len(far_cells) else []
    far = [(float(xy[i, 0]), float(xy[i, 1]), float(rng.uniform(-np.pi, np.pi))) for i in pick]
    return np.asarray(near, np.float64).reshape(-1, 3), np.asarray(far, np.float64).reshape(-1, 3)


def ground_novelty(controller: Any, frames: np.ndarray) -> np.ndarray | None:
    """``uint8 [N, S, S, 3]`` -> ``[N]`` by the controller's ``ground_novelty`` (the ``pose``
    controller's: how unlike the ground the data drove on the ground just ahead is), or None for a
    controller without it."""
    if not isinstance(controller, ModelsGround):
        return None
    return np.asarray([controller.ground_novelty(frame) for frame in frames], np.float64)


@torch.no_grad()
def lost_detection(bundle: Bundle, tmap: Any, world: Any, seen_lighting: list[str], count: int = 200, seed: int = 0,
                   unseen_lighting: str = "dusk", quantile: float = 0.02,
                   ground_quantile: float | None = None) -> dict[str, float]:
    """Lost detection by the best place similarity (see the module doc); ``world``: the map's
    simulated world (:class:`scaleframe.interfaces.EvaluationWorld`, reset on the way),
    ``seen_lighting``: the data's presets (each frame rendered in one at random), ``quantile``:
    the place likelihood's ``navigation.lost_place_quantile``, ``ground_quantile``: the ground
    gate's ``navigation.lost_ground_quantile`` (how many frames it, and either gate, calls lost)."""
    from scaleframe.navigation.navigator import ground_threshold
    from scaleframe.navigation.place_index import PlaceIndex

    if tmap.gt_pose is None or tmap.rgb is None:
        raise ValueError("the map holds no ground-truth poses or no node images; build it from a simulated "
                         "dataset with its images")
    index = PlaceIndex(bundle.describe(tmap.rgb), tmap.trajectory)
    threshold = index.lost_threshold(quantile)
    near, far = lost_detection_poses(tmap, world.grid, count, seed)
    if len(near) == 0 or len(far) == 0:
        raise ValueError(f"the world has {len(far)} free places 6 m or more from every node and {len(near)} "
                         "within 1 m of one: lost detection cannot be measured on this map")
    rng = np.random.default_rng([seed, 9])

    def best(poses: np.ndarray, lighting: str | None) -> tuple[np.ndarray, np.ndarray | None]:
        frames = []
        for pose in poses:
            light = lighting or seen_lighting[int(rng.integers(len(seen_lighting)))]
            world.reset(seed=seed, options={"lighting": light})
            frames.append(world.render_at(tuple(float(v) for v in pose)))
        rgb = np.stack(frames)
        sims = bundle.describe(rgb) @ index.descriptors.T
        return sims.max(1).values.numpy(), ground_novelty(bundle.controller, rgb)

    out: dict[str, float] = {"lost_threshold": threshold, "lost_near_frames": float(len(near)),
                             "lost_far_frames": float(len(far))}
    controller = bundle.controller
    ground_at = None
    if ground_quantile is not None and isinstance(controller, ModelsGround):
        ground_at = ground_threshold(controller, tmap, ground_quantile)
        out["lost_ground_threshold"] = ground_at
    for suffix, lighting in (("", None), ("_" + unseen_lighting, unseen_lighting)):
        (near_s, near_g), (far_s, far_g) = best(near, lighting), best(far, lighting)
        if near_g is not None and far_g is not None:
            out[f"lost_ground_auroc{suffix}"] = auroc(near_g, far_g)  # lost: ground unlike the data's
            if ground_at is not None:
                for name, s, g in (("far", far_s, far_g), ("near", near_s, near_g)):
                    out[f"lost_{name}_called_lost_ground{suffix}"] = float((g > ground_at).mean())
                    out[f"lost_{name}_called_lost_either{suffix}"] = float(((g > ground_at) | (s < threshold)).mean())
        out[f"lost_auroc{suffix}"] = auroc(-near_s, -far_s)  # lost: a lower best similarity
        out[f"lost_far_called_lost{suffix}"] = float((far_s < threshold).mean())
        out[f"lost_near_called_lost{suffix}"] = float((near_s < threshold).mean())
    return out


def without_trajectory(tmap: Any, traj: int) -> Any:
    """The map less one trajectory's nodes (and the edges that touch them), renumbered."""
    from dataclasses import replace

    keep = tmap.trajectory != traj
    new_id = np.cumsum(keep) - 1
    ok = keep[tmap.edges[:, 0]] & keep[tmap.edges[:, 1]]
    return replace(tmap, latents=tmap.latents[torch.from_numpy(keep)], frames=tmap.frames[keep],
                   trajectory=tmap.trajectory[keep], odom=tmap.odom[keep],
                   gt_pose=None if tmap.gt_pose is None else tmap.gt_pose[keep],
                   edges=new_id[tmap.edges[ok]], weights=tmap.weights[ok],
                   rgb=None if tmap.rgb is None else tmap.rgb[keep],
                   metric_pose=None if tmap.metric_pose is None else tmap.metric_pose[keep])


@torch.no_grad()
def localization_along(bundle: Any, tmap: Any, dataset: Any, gt: np.ndarray, trajectories: list[int],
                       config: Any, near_m: float = 3.0, node_places: torch.Tensor | None = None
                       ) -> dict[str, float]:
    """Localization along recorded trajectories (see the module doc): ``trajectories``, ids of
    ``dataset`` (built into ``tmap``, ``gt`` its poses), each driven through the localizer that
    ``config`` (a :class:`scaleframe.navigation.config.NavigationConfig`) describes on the map
    less that trajectory's nodes, with the frames' odometry (the other nodes keep the pose-graph
    poses the whole map solved for, that trajectory's steps and matches included);
    ``node_places``: the map's place descriptors, if already made."""
    from scaleframe.navigation.localization import BeliefTracker, Localizer
    from scaleframe.navigation.place_index import PlaceIndex

    uses_place = config.belief_likelihood == "place"
    if uses_place and node_places is None:
        node_places = bundle.describe(tmap.rgb)
    frames = right = covered = localized = switches = 0
    errors: list[float] = []
    for t in trajectories:
        sub = without_trajectory(tmap, t)
        place = None
        if uses_place:
            assert node_places is not None
            place = PlaceIndex(node_places[torch.from_numpy(tmap.trajectory != t)], sub.trajectory,
                               config.exact_prefilter_below, config.prefilter_dims)
        localizer = Localizer(sub, bundle, config, place)
        tracker = BeliefTracker(localizer)
        info = dataset.trajectories[t]
        rgb = dataset.rgb[info.start:info.start + info.length]
        z_all = bundle.encode(rgb)
        d_all = bundle.describe(rgb) if uses_place else None
        last = None
        for k in range(info.length):
            loc = tracker.localize(z_all[k], None if d_all is None else d_all[k], dataset.odom[info.start + k])
            switches += last is not None and sub.trajectory[loc.node] != sub.trajectory[last]
            last = loc.node
            pose = gt[info.start + k]
            errors.append(float(np.hypot(*(sub.gt_pose[loc.node, :2] - pose[:2]))))
            right += bool(same_place(sub.gt_pose[loc.node], pose, near_m))
            covered += bool(same_place(sub.gt_pose, pose, near_m).any())
            localized += not loc.lost
            frames += 1
    n = max(1, frames)
    return {"localization_share": right / n, "localization_ceiling": covered / n,
            "localization_localized_share": localized / n, "localization_frames": float(frames),
            # how often the localized node is another trajectory's than the frame before's, and how
            # far (median, ground truth) it lies from the robot
            "localization_switch_share": float(switches) / n,
            "localization_error_m": float(np.median(errors)) if errors else float("nan")}
