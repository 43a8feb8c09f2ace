"""Hindsight goal relabelling: positive and negative (s_t, a_t, s_{t+1}, g) samples.

Positives (``B_+`` in the paper): the goal is the frame k steps ahead on the same trajectory, k
uniform in [0, min(d_max, steps left)]. The paper's reward: 0 and terminal when the goal is
reached (k = 0), -10 and terminal when the action at t ended in a collision, else -1.

Negatives (``B_-``): the goal is more than d_max steps away on the same trajectory, or on another
trajectory; the learner regresses V (and Q) on them to V_min = -(d_max + 1). A positive's goal
always shares its frame's recording condition (lighting); if negatives from other trajectories
came from any condition, "the goal is lit differently" would mark a negative for certain, and V
would learn that shortcut instead of places: then a robot driving in the afternoon would never
recognise the map's morning nodes. So they come from trajectories recorded under the same
condition, from any when the frame's condition has no other trajectory.

Everything is returned as **frame indices** into the dataset's global frame index, so the learner
looks up cached features instead of decoding images.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch
from pydantic import ConfigDict, Field

from scaleframe.data.reader import OfflineDataset
from scaleframe.retired import RetiringSettings


class RelabelConfig(RetiringSettings):
    """Goal relabelling settings (the paper's defaults, as the official SCALE code sets them)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    d_max: int = Field(29, ge=1, description="largest positive goal offset, in steps")
    negative_fraction: float = Field(0.5, ge=0.0, lt=1.0, description="share of negatives in a batch")
    other_trajectory_share: float = Field(
        0.5, ge=0.0, le=1.0, description="share of negatives whose goal is on another trajectory")
    history: int = Field(4, ge=1, description="H, latents in the affordance GRU's history")
    goal_reward: float = 0.0
    step_reward: float = -1.0
    collision_reward: float = -10.0

    #: settings an experiment retired: (their old default, what replaced them)
    retired_section: ClassVar[str] = "relabel"
    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {
        "other_same_condition": (True, "negatives on other trajectories always come from ones of the same "
                                       "condition where there are any"),
    }


    @property
    def v_min(self) -> float:
        return -(self.d_max + 1.0)


class RelabelledSampler:
    """Draws relabelled batches from a dataset, reproducibly from ``seed``.

    ``sample(B)`` returns int64 frame indices ``t``, ``t_next``, ``goal``, ``history [B, H]``
    (oldest first, clamped at the trajectory's first frame) and ``offset`` (k, or -1 for
    negatives), float32 ``action [B, 2]``, ``reward``, ``terminal``, and bool ``negative``.
    """

    def __init__(self, dataset: OfflineDataset, config: RelabelConfig | None = None, seed: int = 0) -> None:
        self.dataset = dataset
        self.config = config or RelabelConfig()
        self.rng = np.random.default_rng(seed)
        # s_t must have a successor s_{t+1} in its own trajectory
        self.candidates = np.flatnonzero(dataset.step < dataset.traj_length[dataset.traj_id] - 1)
        if len(self.candidates) == 0:
            raise ValueError("the dataset has no transition: every trajectory has a single frame")
        self.pools = ConditionPools(dataset)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        return sample_relabelled(self.dataset, self.config, self.rng, self.candidates, batch_size, self.pools)


class RelabelledPairs(torch.utils.data.Dataset):
    """The same samples as a map-style torch Dataset: item i is reproducible from (seed, i)."""

    def __init__(self, dataset: OfflineDataset, config: RelabelConfig | None = None, seed: int = 0,
                 length: int | None = None) -> None:
        self.sampler = RelabelledSampler(dataset, config, seed)
        self.seed = seed
        self.length = length if length is not None else len(self.sampler.candidates)

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not 0 <= i < self.length:
            raise IndexError(i)
        rng = np.random.default_rng([self.seed, i])
        batch = sample_relabelled(self.sampler.dataset, self.sampler.config, rng, self.sampler.candidates, 1,
                                  self.sampler.pools)
        return {k: v[0] for k, v in batch.items()}


class ConditionPools:
    """Frames grouped by recording condition: ``frames[offset[c]:offset[c + 1]]`` are condition c's,
    in dataset order, so each trajectory's frames are one contiguous run inside its pool."""

    def __init__(self, dataset: OfflineDataset) -> None:
        names = [t.lighting for t in dataset.trajectories]
        _, traj_cond = np.unique(np.asarray(names, dtype=object).astype(str), return_inverse=True)
        self.traj_condition = traj_cond.astype(np.int64)
        frame_cond = self.traj_condition[dataset.traj_id]
        order = np.argsort(frame_cond, kind="stable")
        self.frames = order.astype(np.int64)
        counts = np.bincount(frame_cond, minlength=int(self.traj_condition.max()) + 1)
        self.offset = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        # where each trajectory's run begins inside its condition's pool
        position = np.empty(dataset.num_frames, np.int64)
        position[order] = np.arange(dataset.num_frames)
        self.traj_position = position[dataset.traj_start] - self.offset[self.traj_condition]


def sample_relabelled(dataset: OfflineDataset, cfg: RelabelConfig, rng: np.random.Generator,
                      candidates: np.ndarray, batch_size: int, pools: ConditionPools
                      ) -> dict[str, torch.Tensor]:
    """One batch of relabelled samples (see the module docstring for the rules)."""
    t = candidates[rng.integers(0, len(candidates), batch_size)]
    traj = dataset.traj_id[t]
    start = dataset.traj_start[traj]
    length = dataset.traj_length[traj]
    step = t - start
    last = start + length - 1

    negative = rng.random(batch_size) < cfg.negative_fraction
    # positives: k ~ U{0, ..., min(d_max, steps left)}
    k = np.floor(rng.random(batch_size) * (np.minimum(cfg.d_max, last - t) + 1)).astype(np.int64)
    goal = t + k

    # negatives on the same trajectory: any frame more than d_max steps away, before or after
    n_before = np.maximum(0, step - cfg.d_max)
    n_after = np.maximum(0, (length - 1) - (step + cfg.d_max))
    n_same = n_before + n_after
    other = rng.random(batch_size) < cfg.other_trajectory_share
    n_traj = len(dataset.trajectories)
    other = np.where(n_same == 0, True, other) if n_traj > 1 else np.zeros(batch_size, bool)
    r = np.floor(rng.random(batch_size) * np.maximum(n_same, 1)).astype(np.int64)
    same_goal = np.where(r < n_before, start + r, t + cfg.d_max + 1 + (r - n_before))
    # negatives on another trajectory: uniform over the frames outside this one
    r_other = np.floor(rng.random(batch_size) * np.maximum(dataset.num_frames - length, 1)).astype(np.int64)
    other_goal = np.where(r_other >= start, r_other + length, r_other)
    # the same inside the pool of the frame's own condition, where it holds another trajectory
    cond = pools.traj_condition[traj]
    pool_size = pools.offset[cond + 1] - pools.offset[cond]
    room = pool_size - length
    r_pool = np.floor(rng.random(batch_size) * np.maximum(room, 1)).astype(np.int64)
    own = pools.traj_position[traj]
    in_pool = pools.frames[pools.offset[cond] + np.where(r_pool >= own, r_pool + length, r_pool)
                           .clip(0, np.maximum(pool_size - 1, 0))]
    other_goal = np.where(room > 0, in_pool, other_goal)
    neg_goal = np.where(other, other_goal, same_goal)
    possible = other | (n_same > 0)  # a short lone trajectory may have no negative at all
    negative &= possible
    goal = np.where(negative, neg_goal, goal)
    offset = np.where(negative, -1, k)

    collided = dataset.collisions[t]
    reached = (~negative) & (k == 0)
    reward = np.full(batch_size, cfg.step_reward, dtype=np.float32)
    reward[collided & ~negative] = cfg.collision_reward
    reward[reached] = cfg.goal_reward
    terminal = ((reached | collided) & ~negative).astype(np.float32)

    h = np.arange(cfg.history - 1, -1, -1)
    history = np.maximum(t[:, None] - h[None, :], start[:, None])
    return {
        "t": torch.from_numpy(t.astype(np.int64)),
        "t_next": torch.from_numpy((t + 1).astype(np.int64)),
        "goal": torch.from_numpy(goal.astype(np.int64)),
        "history": torch.from_numpy(history.astype(np.int64)),
        "offset": torch.from_numpy(offset.astype(np.int64)),
        "action": torch.from_numpy(dataset.actions[t].astype(np.float32)),
        "reward": torch.from_numpy(reward),
        "terminal": torch.from_numpy(terminal),
        "negative": torch.from_numpy(negative),
    }
