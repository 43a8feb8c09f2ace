"""The three planners of recovery (Algorithm 2, lines 2-7), each a pure optimiser of a batched cost.

A plan is a sequence of affordance codes u_{1:K} (``[K, U]``) with prior N(0, I). Each planner
evaluates whole batches ``[N, K, U]`` of candidates with one call of the cost, so the recovery
loop's networks run once per horizon step for all N candidates.
"""

from __future__ import annotations

import torch
from pydantic import Field

from scaleframe.components import ComponentConfig
from scaleframe.interfaces import CostFunction, Plan


class MPPIConfig(ComponentConfig):
    """Model predictive path integral over u (the paper's planner).

    The official code uses N 1024 and 5 iterations with noise 1.0 / 0.5 / 0.2 / 0.1 / 0.1 (about
    0.55 s a step on one core here); scaleframe's default, 3 iterations of 128 samples warm-started
    from the previous step's plan, does a thirteenth of that work (benchmarks/bench_deploy.py).
    """

    samples: int = Field(128, ge=2)
    iterations: int = Field(3, ge=1)
    noise: list[float] = Field(default_factory=lambda: [1.0, 0.5, 0.2], min_length=1)  # std per iteration
    temperature: float = Field(0.1, gt=0)
    normalize_costs: bool = True  # divide by the cost spread, so the temperature is scale-free


class CEMConfig(ComponentConfig):
    """Cross-entropy method: refit a diagonal Gaussian to the elite candidates."""

    samples: int = Field(256, ge=2)
    iterations: int = Field(3, ge=1)
    elite_fraction: float = Field(0.1, gt=0, le=1)
    init_std: float = Field(1.0, gt=0)
    min_std: float = Field(0.05, ge=0)
    momentum: float = Field(0.1, ge=0, lt=1)  # share of the old mean/std kept at each refit


class RandomShootingConfig(ComponentConfig):
    """Sample from the prior once and keep the cheapest candidate."""

    samples: int = Field(768, ge=1)


def _initial_mean(horizon: int, code_dim: int, warm_start: torch.Tensor | None) -> torch.Tensor:
    if warm_start is None:
        return torch.zeros(horizon, code_dim)
    if tuple(warm_start.shape) != (horizon, code_dim):
        raise ValueError(f"warm_start has shape {tuple(warm_start.shape)}, expected {(horizon, code_dim)}")
    return warm_start.detach().clone().float()


def _best(codes: torch.Tensor, costs: torch.Tensor, than: tuple[torch.Tensor, float] | None = None
          ) -> tuple[torch.Tensor, float]:
    """The cheapest candidate, or ``than`` (an earlier best) when that is cheaper still."""
    i = int(torch.argmin(costs))
    if than is not None and than[1] <= float(costs[i]):
        return than
    return codes[i], float(costs[i])


class MPPIPlanner:
    """Iterates: sample around the mean, weight by exp(-cost / temperature), move the mean."""

    def __init__(self, config: MPPIConfig) -> None:
        self.config = config

    @torch.no_grad()
    def plan(self, cost: CostFunction, horizon: int, code_dim: int, generator: torch.Generator,
             warm_start: torch.Tensor | None = None) -> Plan:
        cfg = self.config
        mean = _initial_mean(horizon, code_dim, warm_start)
        best: tuple[torch.Tensor, float] | None = None
        codes = costs = torch.empty(0)
        for it in range(cfg.iterations):
            std = cfg.noise[min(it, len(cfg.noise) - 1)]
            eps = torch.randn(cfg.samples - 1, horizon, code_dim, generator=generator) * std
            codes = torch.cat([mean[None], mean[None] + eps])  # the current mean competes too
            costs = cost(codes)
            best = _best(codes, costs, best)
            shifted = costs - costs.min()
            if cfg.normalize_costs:
                shifted = shifted / (costs.std() + 1e-6)
            weights = torch.softmax(-shifted / cfg.temperature, dim=0)
            mean = (weights[:, None, None] * codes).sum(0)
        # the path-integral mean, unless a sample was better
        assert best is not None
        best_u, best_c = _best(mean[None], cost(mean[None]), best)
        return Plan(best_u, best_c, codes, costs)


class CEMPlanner:
    """Iterates: sample from N(mean, std), keep the elites, refit mean and std to them."""

    def __init__(self, config: CEMConfig) -> None:
        self.config = config

    @torch.no_grad()
    def plan(self, cost: CostFunction, horizon: int, code_dim: int, generator: torch.Generator,
             warm_start: torch.Tensor | None = None) -> Plan:
        cfg = self.config
        mean = _initial_mean(horizon, code_dim, warm_start)
        std = torch.full((horizon, code_dim), cfg.init_std)
        n_elite = max(1, int(round(cfg.elite_fraction * cfg.samples)))
        best: tuple[torch.Tensor, float] | None = None
        codes = costs = torch.empty(0)
        for _ in range(cfg.iterations):
            eps = torch.randn(cfg.samples, horizon, code_dim, generator=generator)
            codes = mean[None] + std[None] * eps
            costs = cost(codes)
            best = _best(codes, costs, best)
            elites = codes[torch.topk(costs, n_elite, largest=False).indices]
            mean = cfg.momentum * mean + (1 - cfg.momentum) * elites.mean(0)
            std = (cfg.momentum * std + (1 - cfg.momentum) * elites.std(0, unbiased=False)).clamp_min(cfg.min_std)
        assert best is not None
        return Plan(best[0], best[1], codes, costs)


class RandomShootingPlanner:
    """One batch from the prior N(0, I); the cheapest candidate wins."""

    def __init__(self, config: RandomShootingConfig) -> None:
        self.config = config

    @torch.no_grad()
    def plan(self, cost: CostFunction, horizon: int, code_dim: int, generator: torch.Generator,
             warm_start: torch.Tensor | None = None) -> Plan:
        codes = torch.randn(self.config.samples, horizon, code_dim, generator=generator)
        if warm_start is not None:
            codes[0] = _initial_mean(horizon, code_dim, warm_start)
        costs = cost(codes)
        u, c = _best(codes, costs)
        return Plan(u, c, codes, costs)
