"""Localization recovery (Algorithm 2, lines 2-8): imagine, score, plan, take one step.

When lost, candidate code sequences u_{1:K} are rolled out by the affordance model from the
history of the last localized latents (plus the current one), giving imagined subgoals
z_1 .. z_K. Each candidate is scored by the paper's cost function (signs made explicit: every
constraint is a hinge that is zero when it holds, and log p(u) enters so that likely codes are
cheaper):

    c(u) = w_nov * T(z_K)                                   anti-novelty (RND, Eq. rnd)
         + w_goal * ||z_K - z_g||^2                         if a goal is given
         + sum_k w_reach * max(0, V_loc - V(z_{k-1}, z_k))  each hop must be reachable
         - sum_k w_prior * log p(u_k)                       likely codes
         + w_aggr * max(0, dtheta_min - |dtheta_K|)         turn enough to see anew

dtheta_K integrates the policy's yaw rate while following the subgoals. The planner refines u;
the robot executes the first step toward z_1 with the policy, and plans again on the next step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from scaleframe.boundary import ComponentError, calling, check_tensor, component_label
from scaleframe.interfaces import DeployedModel, Plan
from scaleframe.navigation.config import RecoveryConfig


@dataclass
class CostTerms:
    """Per-candidate terms ``[N]`` of the recovery cost, and the imagined subgoals ``[N, K, D]``."""

    novelty: torch.Tensor
    goal: torch.Tensor
    reach: torch.Tensor
    prior: torch.Tensor
    aggressive: torch.Tensor
    subgoals: torch.Tensor

    def total(self, cfg: RecoveryConfig) -> torch.Tensor:
        return (cfg.weight_novelty * self.novelty + cfg.weight_goal * self.goal + cfg.weight_reach * self.reach
                + cfg.weight_prior * self.prior + cfg.weight_aggressive * self.aggressive)

    def weighted(self, cfg: RecoveryConfig, i: int) -> dict[str, float]:
        return {"novelty": cfg.weight_novelty * float(self.novelty[i]),
                "goal": cfg.weight_goal * float(self.goal[i]),
                "reach": cfg.weight_reach * float(self.reach[i]),
                "prior": cfg.weight_prior * float(self.prior[i]),
                "aggressive": cfg.weight_aggressive * float(self.aggressive[i])}


@torch.no_grad()
def cost_terms(model: DeployedModel, z_t: torch.Tensor, history: torch.Tensor, codes: torch.Tensor,
               z_goal: torch.Tensor | None, cfg: RecoveryConfig, v_loc: float) -> CostTerms:
    """The cost terms of every candidate: ``codes [N, K, U]``, ``history [H, D]``, ``z_t [D]``.
    A term whose weight is 0 is not computed (``weight_novelty = 0``: the w/o RND ablations)."""
    n, k, _ = codes.shape
    subgoals = model.rollout(history[None].expand(n, -1, -1), codes)  # psi rolled out: [N, K, D]
    d = subgoals.shape[-1]
    z_k = subgoals[:, -1]
    novelty = model.novelty(z_k) if cfg.weight_novelty > 0 else torch.zeros(n)
    goal = ((z_k - z_goal) ** 2).sum(-1) if z_goal is not None and cfg.weight_goal > 0 else torch.zeros(n)
    # V_k = V(z_{k-1}, z_k), with z_0 = z_t: one batch of N * K hops
    previous = torch.cat([z_t.reshape(1, 1, d).expand(n, 1, d), subgoals[:, :-1]], 1)
    flat_prev, flat_next = previous.reshape(-1, d), subgoals.reshape(-1, d)
    v_k = model.value(flat_prev, flat_next).reshape(n, k)
    reach = torch.clamp(v_loc - v_k, min=0).sum(1)
    prior = -model.prior_log_prob(codes).sum(1)
    if cfg.weight_aggressive > 0:
        w = model.policy(flat_prev, flat_next)[:, 1].reshape(n, k)
        dtheta = (w * cfg.subgoal_seconds).sum(1)
        aggressive = torch.clamp(cfg.dtheta_min - dtheta.abs(), min=0)
    else:
        aggressive = torch.zeros(n)
    return CostTerms(novelty, goal, reach, prior, aggressive, subgoals)


#: what a novelty estimator should score the latents of the data it was fitted on (its median):
#: the term enters the cost above as it is, beside -w_prior log p(u) summed over the horizon (about
#: 50-75 at the default weights and K = 4) and the reach hinges (steps of V). The default RND gives
#: 14-33 on the shipped garden map's node latents (10th to 90th percentile, median 22) and about
#: 150 on latents one standard deviation away from them.
NOVELTY_FAMILIAR_RANGE = (0.1, 1000.0)


def novelty_scale_warning(name: str, familiar: torch.Tensor, weight: float) -> str | None:
    """A line saying that the novelty estimator ``name`` scores the latents it was fitted on
    (``familiar``, ``float32 [N]`` of its novelty) orders of magnitude away from what the cost's
    other terms are (:data:`NOVELTY_FAMILIAR_RANGE`), and how to rescale it; None when it does not."""
    median = float(familiar.median()) if familiar.numel() else float("nan")
    low, high = NOVELTY_FAMILIAR_RANGE
    if low <= median <= high:
        return None
    return (f"novelty: {name!r} scores the latents it was fitted on {median:.3g} (median); recovery adds it "
            f"unscaled to a cost whose other terms are tens (the default RND gives about 22), so it will "
            f"{'hardly count' if median < low else 'decide alone'}: set recovery.weight_novelty (now {weight:g}) "
            f"to about {weight * 22 / median:.3g}, or return values between {low:g} and {high:g}")


def make_cost(model: DeployedModel, z_t: torch.Tensor, history: torch.Tensor, z_goal: torch.Tensor | None,
              cfg: RecoveryConfig, v_loc: float) -> Callable[[torch.Tensor], torch.Tensor]:
    """The batched cost the planner minimises: ``[N, K, U] -> [N]``."""

    def cost(codes: torch.Tensor) -> torch.Tensor:
        return cost_terms(model, z_t, history, codes, z_goal, cfg, v_loc).total(cfg)

    return cost


@dataclass
class RecoveryStep:
    action: torch.Tensor  # [2]
    plan: Plan
    subgoals: torch.Tensor  # [K, D] of the chosen plan
    cost_terms: dict[str, float]
    candidate_subgoals: torch.Tensor | None  # [N, K, D] of the last planner iteration, if asked for


class Recovery:
    """Plans over u with a planner component and returns the first action of the best plan."""

    def __init__(self, model: DeployedModel, planner: Any, cfg: RecoveryConfig, v_loc: float,
                 keep_candidates: bool = False, planner_info: Any = None) -> None:
        self.model, self.planner, self.cfg = model, planner, cfg
        self.planner_info = planner_info  # its ComponentInfo, named when plan() fails
        self.v_loc = v_loc
        self.keep_candidates = keep_candidates  # imagine every candidate's subgoals, for observers
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.warm: torch.Tensor | None = None

    def reset(self) -> None:
        self.warm = None
        self.generator.manual_seed(self.cfg.seed)

    @torch.no_grad()
    def step(self, z_t: torch.Tensor, history: torch.Tensor, z_goal: torch.Tensor | None) -> RecoveryStep:
        cost = make_cost(self.model, z_t, history, z_goal, self.cfg, self.v_loc)
        with calling(self.planner_info, "plan()"):
            plan = self.planner.plan(cost, self.cfg.horizon, self.model.code_dim, self.generator, self.warm)
        check_plan(self.planner_info, plan, self.cfg.horizon, self.model.code_dim)
        terms = cost_terms(self.model, z_t, history, plan.codes[None], z_goal, self.cfg, self.v_loc)
        subgoals = terms.subgoals[0]
        action = self.model.policy(z_t[None], subgoals[:1])[0]
        # warm start: the plan shifted by one step, the prior mean at the end
        self.warm = torch.cat([plan.codes[1:], torch.zeros(1, plan.codes.shape[1])])
        candidates = None
        if self.keep_candidates:
            n = len(plan.candidate_codes)
            candidates = self.model.rollout(history[None].expand(n, -1, -1), plan.candidate_codes)
        return RecoveryStep(action, plan, subgoals, terms.weighted(self.cfg, 0), candidates)


def check_plan(info: Any, plan: Any, horizon: int, code_dim: int) -> Plan:
    """What a planner returned must be a :class:`Plan` of this horizon and code size, finite."""
    if not isinstance(plan, Plan):
        raise ComponentError(f"{component_label(info)}: plan() returned {type(plan).__name__}, expected "
                             "scaleframe.interfaces.Plan(codes, cost, candidate_codes, candidate_costs)")
    check_tensor(info, "plan()", "codes", plan.codes, {"K": horizon, "U": code_dim})
    n = plan.candidate_codes.shape[0] if isinstance(plan.candidate_codes, torch.Tensor) else None
    check_tensor(info, "plan()", "candidate_codes", plan.candidate_codes, {"N": n, "K": horizon, "U": code_dim})
    check_tensor(info, "plan()", "candidate_costs", plan.candidate_costs, {"N": n}, finite=False)
    if not math.isfinite(float(plan.cost)):
        raise ComponentError(f"{component_label(info)}: plan() returned a cost of {float(plan.cost)}, "
                             "expected a finite number")
    return plan
