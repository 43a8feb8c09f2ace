"""Quality checks of a trained bundle on held-out trajectories (numbers a person can judge).

- value ranking: Spearman correlation between -V(z_t, z_{t+k}) and k, k in [0, d_max] (target >= 0.9);
- negatives: share of goals beyond d_max (or on another trajectory) with V < V_loc (target >= 0.95);
- affordance: distance of imagined subgoals (posterior code) to the true future latents, over the
  distance of prior samples' subgoals (target ratio <= 0.5), and the same for the best of 16 prior
  samples;
- novelty: AUROC of novelty scores between frames of seen and unseen conditions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

#: the targets each figure is judged against
TARGETS = {"value_spearman": (">=", 0.9), "negatives_below_v_loc": (">=", 0.95),
           "affordance_ratio": ("<=", 0.5), "novelty_auroc": (">=", 0.8)}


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
    d_max = int(getattr(bundle.value_function.config, "d_max", 29))
    z = bundle.encode(dataset.rgb)
    out = value_diagnostics(bundle, dataset, z, d_max, v_loc, anchors, np.random.default_rng([seed, 1]))
    out.update(affordance_diagnostics(bundle, dataset, z, d_max, anchors, np.random.default_rng([seed, 2])))
    return out


def verdicts(metrics: dict[str, float]) -> dict[str, bool]:
    """Whether each figure present meets its target."""
    out = {}
    for key, (op, target) in TARGETS.items():
        if key in metrics:
            out[key] = metrics[key] >= target if op == ">=" else metrics[key] <= target
    return out
