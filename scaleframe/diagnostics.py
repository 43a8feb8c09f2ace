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
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

#: the targets each figure is judged against
TARGETS = {"value_spearman": (">=", 0.9), "negatives_below_v_loc": (">=", 0.95),
           "affordance_ratio": ("<=", 0.5), "novelty_auroc": (">=", 0.95),
           "place_nodes_recall": (">=", 0.9), "place_heldout_recall": (">=", 0.9),
           "place_across_lighting_recall": (">=", 0.85)}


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
