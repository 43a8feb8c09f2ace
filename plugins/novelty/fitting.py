"""What the novelty estimators share: running input normalisation and the fitting loop."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn


class RunningNorm(nn.Module):
    """Normalises inputs by a running mean and std of what it has seen, clipped to +-``clip``."""

    def __init__(self, dim: int, clip: float = 5.0) -> None:
        super().__init__()
        self.clip = clip
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros(()))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge a batch's moments into the running ones (parallel-variance formula)."""
        n, mean, var = x.shape[0], x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta.pow(2) * self.count * n / total
        self.mean += delta * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / (self.var + 1e-8).sqrt()).clamp(-self.clip, self.clip)


def fit_minibatches(params: list[nn.Parameter], latents: torch.Tensor, loss_fn: Callable[[torch.Tensor],
                    torch.Tensor], steps: int, batch_size: int, lr: float, generator: torch.Generator | None,
                    before_step: Callable[[torch.Tensor], None] | None = None) -> dict[str, float]:
    """AdamW on random minibatches of ``latents``; returns the mean loss of the last tenth of steps."""
    optimiser = torch.optim.AdamW(params, lr=lr)
    tail: list[float] = []
    for step in range(steps):
        batch = latents[torch.randint(0, latents.shape[0], (batch_size,), generator=generator)]
        if before_step is not None:
            before_step(batch)
        loss = loss_fn(batch)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        if step >= steps - max(1, steps // 10):
            tail.append(loss.item())
    return {"loss": sum(tail) / max(1, len(tail))}
