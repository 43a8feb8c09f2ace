"""Localization: which map node is the robot at, or is it lost?

V(z_t, z_node) is evaluated in one batch over a window of candidate nodes around the last node
(its neighbours by index and in the graph). When the best value in the window is below V_loc, a
global search follows: the ``prefilter`` nodes nearest in latent space (exact, by one matrix
product; on very large maps in a PCA projection of the latents) are re-ranked by V. The robot is
lost when even the global best is below V_loc.

Candidates are always kept as **global node ids**: the index of the best candidate within the
window is mapped back through the candidate array, never used as a node id itself (a classic bug
in topological navigation code).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.topological_map import TopologicalMap


class ValueModel(Protocol):
    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor: ...


@dataclass(frozen=True)
class Localization:
    node: int  # best node (global id), also when lost
    value: float  # V(z_t, z_node)
    lost: bool
    searched: str  # "window" or "global"


def best_of(values: torch.Tensor, candidates: np.ndarray) -> tuple[int, float]:
    """The global node id and value of the best candidate: ``candidates[argmax(values)]``."""
    local = int(torch.argmax(values))
    return int(candidates[local]), float(values[local])


class Localizer:
    def __init__(self, tmap: TopologicalMap, model: ValueModel, config: NavigationConfig) -> None:
        self.map, self.model, self.config = tmap, model, config
        self.latents = tmap.latents.float().contiguous()
        self.neighbours = tmap.neighbours()
        # the prefilter's space: the latents themselves, or their leading principal components
        self.mean = torch.zeros(self.latents.shape[1])
        self.basis: torch.Tensor | None = None
        keys = self.latents
        if tmap.num_nodes >= config.exact_prefilter_below and config.prefilter_dims < self.latents.shape[1]:
            sample = self.latents[torch.randperm(tmap.num_nodes, generator=torch.Generator().manual_seed(0))[:20_000]]
            self.mean = sample.mean(0)
            _, _, vh = torch.linalg.svd(sample - self.mean, full_matrices=False)
            self.basis = vh[: config.prefilter_dims].T.contiguous()
            keys = (self.latents - self.mean) @ self.basis
        self.keys = keys.contiguous()
        self.sq_norms = (self.keys**2).sum(1)

    def window(self, last: int) -> np.ndarray:
        """Global ids of the nodes near ``last``: +-window by index on its trajectory, and graph neighbours."""
        w = self.config.window
        same = np.arange(max(0, last - w), min(self.map.num_nodes, last + w + 1))
        same = same[self.map.trajectory[same] == self.map.trajectory[last]]
        return np.union1d(same, self.neighbours[last])

    @torch.no_grad()
    def nearest(self, z: torch.Tensor, k: int) -> np.ndarray:
        """Global ids of the k nodes nearest to z in the prefilter space (squared L2, one matrix product)."""
        q = z.reshape(-1) if self.basis is None else (z.reshape(-1) - self.mean) @ self.basis
        d = self.sq_norms - 2.0 * (self.keys @ q)
        k = min(k, self.map.num_nodes)
        return torch.topk(d, k, largest=False).indices.numpy()

    @torch.no_grad()
    def values(self, z: torch.Tensor, nodes: np.ndarray) -> torch.Tensor:
        idx = torch.from_numpy(np.asarray(nodes, dtype=np.int64))
        return self.model.value(z.reshape(1, -1).expand(len(idx), -1), self.latents[idx])

    def localize(self, z: torch.Tensor, last: int | None) -> Localization:
        v_loc = self.config.v_loc
        if last is not None:
            cand = self.window(last)
            node, value = best_of(self.values(z, cand), cand)
            if value >= v_loc:
                return Localization(node, value, False, "window")
        cand = self.nearest(z, self.config.prefilter)
        node, value = best_of(self.values(z, cand), cand)
        return Localization(node, value, value < v_loc, "global")
