"""The map nodes' place descriptors, searched by similarity, and when a frame matches none of them.

:class:`PlaceIndex` holds the descriptors of a map's node images (the bundle's place recognizer,
rows of unit norm: the dot product is the similarity). A query's best matches come from one
matrix product; on large maps (``exact_below`` nodes or more) from a product in the leading
principal components of the descriptors, whose best ``rerank`` are then scored exactly. One
100k x 256 float32 product reads 100 MB, which takes longer than a control step allows; 32
components read an eighth of it.

"Lost" by place (:meth:`PlaceIndex.lost_threshold`): a frame at a place the map has is, almost
always, more similar to some node than a frame far from every node. How similar, the map says
itself: each of a sample of nodes is matched to the nodes of the *other* trajectories, as a new
drive through a mapped place would be, and the ``quantile`` of those best similarities is the
threshold below which the robot counts as lost.
"""

from __future__ import annotations

import numpy as np
import torch


class PlaceIndex:
    """Similarity search over ``descriptors [M, D]`` (unit rows); ``trajectory [M]``: each node's."""

    def __init__(self, descriptors: torch.Tensor, trajectory: np.ndarray, exact_below: int = 20_000,
                 dims: int = 32, rerank: int = 256, seed: int = 0) -> None:
        self.descriptors = descriptors.float().contiguous()
        self.trajectory = np.asarray(trajectory)
        if len(self.trajectory) != len(self.descriptors):
            raise ValueError(f"{len(self.descriptors)} descriptors but {len(self.trajectory)} trajectory ids")
        self.num_nodes = len(self.descriptors)
        self.rerank = rerank
        self.mean: torch.Tensor | None = None
        self.basis: torch.Tensor | None = None
        self.keys: torch.Tensor | None = None
        if self.num_nodes >= exact_below and dims < self.descriptors.shape[1]:
            gen = torch.Generator().manual_seed(seed)
            sample = self.descriptors[torch.randperm(self.num_nodes, generator=gen)[:20_000]]
            self.mean = sample.mean(0)
            _, _, vh = torch.linalg.svd(sample - self.mean, full_matrices=False)
            self.basis = vh[:dims].T.contiguous()
            self.keys = ((self.descriptors - self.mean) @ self.basis).contiguous()

    @property
    def approximate(self) -> bool:
        """Whether searches prefilter in the principal components (a large map)."""
        return self.keys is not None

    @torch.no_grad()
    def search(self, query: torch.Tensor, k: int) -> tuple[np.ndarray, torch.Tensor]:
        """The ``k`` most similar nodes to one descriptor ``query [D]``: global ids (best first)
        and their similarities ``[k]``."""
        q = query.reshape(-1).float()
        k = min(k, self.num_nodes)
        if self.keys is None:
            top = torch.topk(self.descriptors @ q, k)
            return top.indices.numpy(), top.values
        assert self.basis is not None
        pre = torch.topk(self.keys @ (self.basis.T @ q), min(max(k, self.rerank), self.num_nodes)).indices
        sims = self.descriptors[pre] @ q
        top = torch.topk(sims, k)
        return pre[top.indices].numpy(), top.values

    @torch.no_grad()
    def similarities(self, query: torch.Tensor, nodes: np.ndarray) -> torch.Tensor:
        """The similarity of one descriptor to each of ``nodes`` (global ids)."""
        return self.descriptors[torch.from_numpy(np.asarray(nodes, np.int64))] @ query.reshape(-1).float()

    @torch.no_grad()
    def lost_threshold(self, quantile: float, sample: int = 2000, seed: int = 0) -> float:
        """The ``quantile`` of a sample of nodes' best similarity to the nodes of other trajectories
        (see the module doc); -1 (never lost) when the map has one trajectory only."""
        if len(np.unique(self.trajectory)) < 2:  # with two or more, every node has other trajectories'
            return -1.0
        rng = np.random.default_rng([seed, 7])
        pick = np.sort(rng.choice(self.num_nodes, size=min(sample, self.num_nodes), replace=False))
        best = []
        for chunk in np.array_split(pick, max(1, len(pick) // 512)):
            sims = self.descriptors[torch.from_numpy(chunk)] @ self.descriptors.T
            same = torch.from_numpy(self.trajectory[chunk][:, None] == self.trajectory[None, :])
            best.append(sims.masked_fill(same, -2.0).max(1).values)
        return float(torch.quantile(torch.cat(best).double(), quantile))
