"""Goal-conditioned implicit Q-learning: Q, target Q, V and an AWR policy (SCALE Sec. III-A, Eq. 1-3).

Read next to the paper: the three losses below are Eq. 1, 2 and 3; negatives (goals more than
d_max steps away) regress Q and V to V_min = -(d_max + 1); every network sees the relative goal
embedding z_g - z_t (or z_g itself for ``goal_embedding = "absolute"``, the ReViND baseline).

Gradients: only Q's loss reaches the encoder (the caller passes latents with their graph);
V and the policy are trained on detached latents here.
"""

from __future__ import annotations

import copy
import math
from typing import Literal

import torch
import torch.nn.functional as F
from pydantic import Field
from scaleframe_plugins.nets import masked_mean, mlp
from torch import nn

from scaleframe.components import ComponentConfig


class IQLConfig(ComponentConfig):
    """Settings of the ``iql`` value function and policy (the paper's and the official SCALE code's defaults)."""

    latent_dim: int = Field(128, ge=1, description="D, must equal encoder.latent_dim")
    hidden: int = Field(256, ge=1)
    layers: int = Field(2, ge=1)
    layer_norm: bool = Field(False, description="LayerNorm in the hidden layers of Q and V")
    gamma: float = Field(0.99, gt=0.0, le=1.0)
    expectile: float = Field(0.7, gt=0.0, lt=1.0, description="tau of Eq. 2")
    inverse_temperature: float = Field(3.0, ge=0.0, description="beta of Eq. 3")
    max_weight: float = Field(100.0, gt=0.0, description="clip of the AWR weight exp(beta A)")
    target_update: float = Field(0.005, gt=0.0, le=1.0, description="soft update rate of the target Q")
    d_max: int = Field(29, ge=1, description="largest positive goal offset; V_min = -(d_max + 1)")
    # 10 real rewards per backup: with one, V's value of a goal d_max = 29 steps away had not formed
    # within the stage-2 budget (results/NOTEBOOK.md, "Retired settings")
    n_step: int = Field(10, ge=1, description="steps of real reward in Q's target before bootstrapping "
                        "from V (1: Eq. 1 as printed)")
    negative_weight: float = Field(1.0, ge=0.0, description="weight of the V_min regression on negatives")
    goal_embedding: Literal["relative", "absolute"] = "relative"
    # |v| m/s, |w| rad/s: training sets them from the dataset's robot limits (v_max, w_max, the world's
    # action space); these defaults are the simulated Scout mini's
    action_limits: tuple[float, float] = (3.0, 2.52)
    log_std_min: float = math.log(0.135)  # the policy's state-independent std lies in [0.135, 0.37]
    log_std_max: float = math.log(0.37)   # (in units of the action limits)

    @property
    def v_min(self) -> float:
        return -(self.d_max + 1.0)


# --------------------------------------------------------------------------------------------
# Losses, named after the paper's equations
# --------------------------------------------------------------------------------------------


def expectile_loss(u: torch.Tensor, tau: float) -> torch.Tensor:
    """L_2^tau(u) = |tau - 1(u < 0)| u^2, elementwise, with u = Q_hat - V.

    (The paper prints 1(u > 0); with u = Q_hat - V that would fit a lower expectile, so this is
    IQL's original form: residuals where Q_hat is above V weigh tau, and V tracks an upper expectile.)
    """
    weight = torch.abs(tau - (u < 0).to(u.dtype))
    return weight * u.pow(2)


def q_loss_eq1(q1: torch.Tensor, q2: torch.Tensor, reward: torch.Tensor, terminal: torch.Tensor,
               v_next: torch.Tensor, gamma: float | torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Eq. 1: (r + gamma V(s', g) - Q(s, a, g))^2 for both twin Qs, over the positives in ``mask``.

    For an n-step target, ``reward`` is the discounted sum of n rewards, ``gamma`` the per-sample
    gamma^n and ``v_next`` V(s_{t+n}, g).
    """
    target = reward + gamma * (1.0 - terminal) * v_next
    return masked_mean((q1 - target).pow(2) + (q2 - target).pow(2), mask)


def v_loss_eq2(q_hat: torch.Tensor, v: torch.Tensor, tau: float, mask: torch.Tensor) -> torch.Tensor:
    """Eq. 2: L_2^tau(Q_hat(s, a, g) - V(s, g)) over the positives in ``mask``."""
    return masked_mean(expectile_loss(q_hat - v, tau), mask)


def awr_policy_loss_eq3(log_prob: torch.Tensor, q_hat: torch.Tensor, v: torch.Tensor, beta: float,
                        max_weight: float, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 3 as a loss: -exp(beta (Q_hat - V)) log pi(a | s, g), the weight clipped at ``max_weight``."""
    weight = torch.exp(beta * (q_hat - v)).clamp(max=max_weight).detach()
    return masked_mean(-weight * log_prob, mask), weight


def negative_loss(prediction: torch.Tensor, v_min: float, mask: torch.Tensor) -> torch.Tensor:
    """Negatives (goal beyond d_max or on another trajectory): regress to V_min with SmoothL1."""
    return masked_mean(F.smooth_l1_loss(prediction, torch.full_like(prediction, v_min), reduction="none"),
                       mask)


# --------------------------------------------------------------------------------------------
# Networks
# --------------------------------------------------------------------------------------------


class GaussianPolicy(nn.Module):
    """pi(a | z_t, z_g): tanh mean scaled to the action limits, state-independent clamped log-std."""

    def __init__(self, in_dim: int, config: IQLConfig) -> None:
        super().__init__()
        self.config = config
        self.mean = mlp(in_dim, config.hidden, 2, config.layers)
        self.log_std = nn.Parameter(torch.full((2,), 0.5 * (config.log_std_min + config.log_std_max)))
        self.register_buffer("limits", torch.tensor(config.action_limits, dtype=torch.float32))

    def distribution(self, x: torch.Tensor) -> torch.distributions.Normal:
        """The Gaussian over actions in units of the limits, i.e. a / limits."""
        std = self.log_std.clamp(self.config.log_std_min, self.config.log_std_max).exp()
        return torch.distributions.Normal(torch.tanh(self.mean(x)), std.expand(x.shape[0], 2))

    def log_prob(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        a = (action / self.limits).clamp(-1.0, 1.0)
        return self.distribution(x).log_prob(a).sum(-1)


class IQL(nn.Module):
    """Twin Q with targets, V and the AWR policy on latents; implements ValueFunction and Policy."""

    def __init__(self, config: IQLConfig) -> None:
        super().__init__()
        self.config = config
        # what the default stage 2 reads (scaleframe.interfaces.IQLValue, LatentSized)
        self.latent_dim, self.d_max = config.latent_dim, config.d_max
        self.n_step, self.gamma = config.n_step, config.gamma
        d = config.latent_dim
        ln = config.layer_norm
        self.q1 = mlp(2 * d + 2, config.hidden, 1, config.layers, layer_norm=ln)
        self.q2 = mlp(2 * d + 2, config.hidden, 1, config.layers, layer_norm=ln)
        self.q1_target = copy.deepcopy(self.q1).requires_grad_(False)
        self.q2_target = copy.deepcopy(self.q2).requires_grad_(False)
        self.v = mlp(2 * d, config.hidden, 1, config.layers, layer_norm=ln)
        self.policy = GaussianPolicy(2 * d, config)

    def goal_input(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        """[z_t, z_g - z_t] (relative goal embedding) or [z_t, z_g] (absolute)."""
        goal = z_goal - z if self.config.goal_embedding == "relative" else z_goal
        return torch.cat([z, goal], dim=-1)

    # -- the protocols -------------------------------------------------------------------------

    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        """V(z_t, z_g): ``[B, D], [B, D]`` -> ``[B]``; -V is about the number of steps to the goal."""
        return self.v(self.goal_input(z, z_goal)).squeeze(-1)

    def act(self, z: torch.Tensor, z_goal: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """pi(a | z_t, z_g): ``[B, 2]`` actions (v m/s, w rad/s) within the limits."""
        dist = self.policy.distribution(self.goal_input(z, z_goal))
        a = dist.mean if deterministic else dist.sample()
        return a.clamp(-1.0, 1.0) * self.policy.limits

    def q_value(self, z: torch.Tensor, z_goal: torch.Tensor, action: torch.Tensor, target: bool = False
                ) -> torch.Tensor:
        """min(Q1, Q2)(z_t, z_g, a) of the online (or target) twins: ``[B]``."""
        x = torch.cat([self.goal_input(z, z_goal), action], dim=-1)
        q1, q2 = (self.q1_target, self.q2_target) if target else (self.q1, self.q2)
        return torch.min(q1(x), q2(x)).squeeze(-1)

    # -- training (stage 2) ----------------------------------------------------------------------

    def loss(self, z_t: torch.Tensor, z_g: torch.Tensor, z_next: torch.Tensor, action: torch.Tensor,
             reward: torch.Tensor, terminal: torch.Tensor, negative: torch.Tensor,
             discount: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """Eq. 1-3 plus the negatives' V_min regression, summed.

        ``z_t`` and ``z_g`` may carry the encoder's graph: only the Q terms use them undetached.
        ``discount`` (per sample, default gamma) is gamma^n when ``z_next`` is n steps ahead.
        """
        cfg = self.config
        pos = ~negative
        # Eq. 1: Q(z_t, z_g, a) <- r + gamma V(z_{t+1}, z_g); V's target is fixed
        with torch.no_grad():
            v_next = self.value(z_next.detach(), z_g.detach())
        x_q = torch.cat([self.goal_input(z_t, z_g), action], dim=-1)
        q1, q2 = self.q1(x_q).squeeze(-1), self.q2(x_q).squeeze(-1)
        gamma = cfg.gamma if discount is None else discount
        loss_q = q_loss_eq1(q1, q2, reward, terminal, v_next, gamma, pos)
        loss_q_neg = negative_loss(q1, cfg.v_min, negative) + negative_loss(q2, cfg.v_min, negative)

        # Eq. 2: V(z_t, z_g) <- expectile of min Q_hat, on detached latents
        z_t_, z_g_ = z_t.detach(), z_g.detach()
        with torch.no_grad():
            q_hat = self.q_value(z_t_, z_g_, action, target=True)
        v = self.value(z_t_, z_g_)
        loss_v = v_loss_eq2(q_hat, v, cfg.expectile, pos)
        loss_v_neg = negative_loss(v, cfg.v_min, negative)

        # Eq. 3: AWR on the positives (a negative's goal is not reachable, so its action says nothing)
        log_prob = self.policy.log_prob(self.goal_input(z_t_, z_g_), action)
        loss_pi, weight = awr_policy_loss_eq3(log_prob, q_hat, v.detach(), cfg.inverse_temperature,
                                              cfg.max_weight, pos)

        total = loss_q + loss_v + loss_pi + cfg.negative_weight * (loss_q_neg + loss_v_neg)
        metrics = {"q": loss_q.item(), "v": loss_v.item(), "pi": loss_pi.item(),
                   "neg": (loss_q_neg + loss_v_neg).item(), "V_pos": masked_mean(v.detach(), pos).item(),
                   "awr_w": masked_mean(weight, pos).item()}
        return total, metrics

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [*self.q1.parameters(), *self.q2.parameters(), *self.v.parameters(),
                *self.policy.parameters()]

    @torch.no_grad()
    def soft_update_targets(self) -> None:
        """Q_hat <- (1 - rate) Q_hat + rate Q (Algorithm 1, line 7)."""
        rate = self.config.target_update
        online = [*self.q1.parameters(), *self.q2.parameters()]
        target = [*self.q1_target.parameters(), *self.q2_target.parameters()]
        torch._foreach_lerp_(target, online, rate)  # one call instead of a Python loop per tensor
