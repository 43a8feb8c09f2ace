"""Temporal affordance model: a conditional VAE over latents with a VIB (SCALE Sec. III-B/C, Eq. 4-5).

- history encoder: h_t = GRU(z_{t-H+1:t}) (``cvae-gru``) or an MLP of z_t alone (``cvae``, the
  "w/o RNN" ablation);
- encoder varphi: q(u | h_t, z') = N(mu, sigma^2), u in R^U with prior p(u) = N(0, I);
- decoder psi: z' = psi(h_t, u) through FiLM, f(h, u) = gamma(h) * u + delta(h) (Eq. 5);
- loss (Eq. 4): prediction (weighted SmoothL1 for -log p(z' | h, u)) + beta * KL(q || p).

z' in training is the goal latent at the relabelled offset k in [0, d_max], so psi(h_t, u) with
u ~ p(u) imagines a reachable subgoal; ``rollout`` chains K of them, each appended to the history.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from pydantic import Field
from scaleframe_plugins.nets import masked_mean, mlp
from torch import nn

from scaleframe.components import ComponentConfig


class CVAEConfig(ComponentConfig):
    """Affordance model settings (the official SCALE code: U 64, hidden 128 x 3, GRU 128, H 4, 1e4 SmoothL1 + KL)."""

    latent_dim: int = Field(128, ge=1, description="D, must equal encoder.latent_dim")
    code_dim: int = Field(64, ge=1, description="U, size of the affordance code u")
    hidden: int = Field(128, ge=1)
    layers: int = Field(3, ge=1)
    history: int = Field(4, ge=1, description="H, latents the GRU reads (the cvae ablation reads 1)")
    gru_hidden: int = Field(128, ge=1)
    prediction_weight: float = Field(1.0e4, gt=0.0, description="weight of the SmoothL1 prediction term")
    beta: float = Field(1.0, ge=0.0, description="weight of KL(q(u | h, z') || N(0, I))")
    predict_residual: bool = True  # psi predicts z' - z_t: a subgoal within d_max is near z_t


# --------------------------------------------------------------------------------------------
# Loss
# --------------------------------------------------------------------------------------------


def gaussian_kl_eq4(mu: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, sigma^2) || N(0, I)) summed over the code: ``[B, U]`` -> ``[B]``."""
    return 0.5 * (mu.pow(2) + log_var.exp() - 1.0 - log_var).sum(-1)


def affordance_loss_eq4(z_pred: torch.Tensor, z_target: torch.Tensor, mu: torch.Tensor, log_var: torch.Tensor,
                        prediction_weight: float, beta: float, mask: torch.Tensor
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Eq. 4: w * SmoothL1(psi(h, u), z') + beta * KL(q(u | h, z') || p(u)), over ``mask``.

    Returns (loss, prediction term, KL term), the last two unweighted.
    """
    prediction = F.smooth_l1_loss(z_pred, z_target, reduction="none").mean(-1)
    kl = gaussian_kl_eq4(mu, log_var)
    pred_term, kl_term = masked_mean(prediction, mask), masked_mean(kl, mask)
    return prediction_weight * pred_term + beta * kl_term, pred_term, kl_term


# --------------------------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------------------------


class FiLM(nn.Module):
    """f(h, u) = gamma(h) * u + delta(h), gamma and delta linear layers (Eq. 5)."""

    def __init__(self, cond_dim: int, code_dim: int) -> None:
        super().__init__()
        self.gamma = nn.Linear(cond_dim, code_dim)
        self.delta = nn.Linear(cond_dim, code_dim)

    def forward(self, h: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.gamma(h) * u + self.delta(h)


class CVAEAffordance(nn.Module):
    """varphi(u | h_t, z') and psi(z' | h_t, u); implements AffordanceModel."""

    def __init__(self, config: CVAEConfig, recurrent: bool = True) -> None:
        super().__init__()
        self.config = config
        self.recurrent = recurrent
        self.code_dim = config.code_dim
        self.latent_dim = config.latent_dim
        self.history_len = config.history if recurrent else 1
        d, c = config.latent_dim, config.gru_hidden
        if recurrent:
            self.history_encoder: nn.Module = nn.GRU(d, c, batch_first=True)
        else:
            self.history_encoder = mlp(d, config.hidden, c, 1)
        self.varphi = mlp(c + d, config.hidden, 2 * config.code_dim, config.layers)  # -> (mu, log_var)
        self.film = FiLM(c, config.code_dim)
        self.psi = mlp(config.code_dim, config.hidden, d, config.layers)

    def temporal_features(self, history: torch.Tensor) -> torch.Tensor:
        """h_t from ``[B, H, D]`` latents, oldest first (the ablation uses the last one only)."""
        if self.recurrent:
            _, h_n = self.history_encoder(history[:, -self.history_len:])
            return h_n[-1]
        return self.history_encoder(history[:, -1])

    def posterior(self, h: torch.Tensor, z_target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(u | h_t, z'): (mu, log_var), each ``[B, U]``."""
        mu, log_var = self.varphi(torch.cat([h, z_target], dim=-1)).chunk(2, dim=-1)
        return mu, log_var.clamp(-10.0, 4.0)

    def decode(self, h: torch.Tensor, u: torch.Tensor, z_t: torch.Tensor) -> torch.Tensor:
        """psi(h_t, u) -> z'."""
        out = self.psi(self.film(h, u))
        return z_t + out if self.config.predict_residual else out

    # -- the protocol ------------------------------------------------------------------------

    def imagine(self, history: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """One imagined subgoal: ``history [B, H, D]``, ``u [B, U]`` -> ``[B, D]``."""
        return self.decode(self.temporal_features(history), u, history[:, -1])

    def rollout(self, history: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """K recursive steps (Alg. 2): ``[B, H, D]``, ``[B, K, U]`` -> ``[B, K, D]``."""
        out = []
        for k in range(codes.shape[1]):
            z_next = self.imagine(history, codes[:, k])
            out.append(z_next)
            history = torch.cat([history[:, 1:], z_next[:, None]], dim=1)  # slide the window
        return torch.stack(out, dim=1)

    def prior_log_prob(self, u: torch.Tensor) -> torch.Tensor:
        """log N(u; 0, I) summed over the code: ``[..., U]`` -> ``[...]``."""
        return -0.5 * (u.pow(2) + math.log(2.0 * math.pi)).sum(-1)

    # -- training (stage 2) ----------------------------------------------------------------------

    def loss(self, history: torch.Tensor, z_target: torch.Tensor, mask: torch.Tensor,
             generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """Eq. 4 on detached latents: history ``[B, H, D]``, target z' ``[B, D]``, mask of positives."""
        history, z_target = history.detach(), z_target.detach()
        h = self.temporal_features(history)
        mu, log_var = self.posterior(h, z_target)
        eps = torch.randn(mu.shape, generator=generator)
        u = mu + eps * (0.5 * log_var).exp()  # reparameterisation
        z_pred = self.decode(h, u, history[:, -1])
        loss, pred, kl = affordance_loss_eq4(z_pred, z_target, mu, log_var, self.config.prediction_weight,
                                             self.config.beta, mask)
        return loss, {"aff_pred": pred.item(), "aff_kl": kl.item()}


def cvae_gru(config: CVAEConfig) -> CVAEAffordance:
    return CVAEAffordance(config, recurrent=True)


def cvae_single(config: CVAEConfig) -> CVAEAffordance:
    return CVAEAffordance(config, recurrent=False)
