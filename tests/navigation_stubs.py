"""A hand-checkable stand-in for a trained bundle: latents are 2-D positions read off the pixels.

encode: z = (red, green) / 10 of the frame's mean colour; V(z, g) = -2 ||z - g|| (steps);
pi(z, g) = g - z clipped; novelty = squared distance to the origin; psi: z_k = z_{k-1} + 0.5 u_k.
"""

from __future__ import annotations

import math

import numpy as np
import torch


class StubModel:
    latent_dim = 2
    history_len = 2
    code_dim = 2
    image_size = 8

    def encode(self, rgb) -> torch.Tensor:
        rgb = torch.as_tensor(np.asarray(rgb)).float()
        return rgb[..., :2].mean(dim=(1, 2)) / 10.0

    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        return -2.0 * (z - z_goal).norm(dim=-1)

    def policy(self, z: torch.Tensor, z_goal: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        return (z_goal - z).clamp(-1.0, 1.0)

    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        return (z**2).sum(-1)

    def rollout(self, history: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        return history[:, -1:, :] + 0.5 * codes.cumsum(1)

    def prior_log_prob(self, u: torch.Tensor) -> torch.Tensor:
        return -0.5 * (u**2).sum(-1) - 0.5 * u.shape[-1] * math.log(2 * math.pi)


def frame_at(x: float, y: float, size: int = 8) -> np.ndarray:
    """A frame that the stub encodes to latent (x, y) (x, y in [0, 25])."""
    frame = np.zeros((size, size, 3), np.uint8)
    frame[..., 0], frame[..., 1] = round(x * 10), round(y * 10)
    return frame
