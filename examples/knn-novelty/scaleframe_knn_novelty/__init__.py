"""k-nearest-neighbour novelty: mean distance of a latent to its k nearest training latents."""

from __future__ import annotations

import torch
from pydantic import Field

from scaleframe import Component, hookimpl
from scaleframe.components import ComponentConfig


class KnnNoveltyConfig(ComponentConfig):
    k: int = Field(5, ge=1, description="neighbours averaged over")
    max_memory: int = Field(50_000, ge=1, description="training latents kept (evenly subsampled)")
    chunk: int = Field(4096, ge=1, description="memory rows compared per matrix product")


class KnnNovelty:
    """Implements scaleframe.interfaces.NoveltyEstimator by brute-force nearest neighbours."""

    def __init__(self, config: KnnNoveltyConfig) -> None:
        self.config = config
        self.memory = torch.empty(0, 0)

    def fit(self, latents: torch.Tensor, generator: torch.Generator | None = None) -> dict[str, float]:
        if latents.ndim != 2 or len(latents) == 0:
            raise ValueError(f"knn novelty: expected latents [N, D] with N > 0, got {tuple(latents.shape)}")
        step = max(1, len(latents) // self.config.max_memory)
        self.memory = latents[::step][: self.config.max_memory].detach().float().clone()
        return {"memory": float(len(self.memory))}

    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        if self.memory.numel() == 0:
            raise RuntimeError("knn novelty: call fit() (or load_state_dict) before novelty()")
        k = min(self.config.k, len(self.memory))
        best = None
        for start in range(0, len(self.memory), self.config.chunk):
            d = torch.cdist(z.float(), self.memory[start : start + self.config.chunk])
            best = d if best is None else torch.cat([best, d], dim=1)
            best = best.topk(min(k, best.shape[1]), dim=1, largest=False).values
        assert best is not None
        return best.mean(dim=1)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"memory": self.memory}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.memory = state["memory"].float().clone()


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("novelty", "knn", KnnNoveltyConfig, KnnNovelty,
                  "mean distance to the k nearest training latents"),
    ]
