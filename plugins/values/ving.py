"""ViNG as a value component: temporal distance and relative pose regressed from latent pairs.

ViNG (the paper's Table I baseline) learns, by plain supervised regression on pairs of frames of
the offline data, how many steps k lie between an observation and a goal and where the goal sits
relative to the robot; a graph over the data, pruned by that distance, plans the route and a
waypoint controller drives toward the next node.

Here the network reads SCALE's latents: [z_t, z_g - z_t] -> (k_hat, dx, dy, dyaw), with

- positives (goal k <= d_max steps ahead on the same trajectory): k_hat regresses k, the pose
  head regresses the goal's pose in t's frame from **wheel odometry** (never ground truth);
- negatives (goal beyond d_max or on another trajectory, negative mining): k_hat regresses the
  maximum distance d_max + 1; their relative pose means nothing and is not trained.

``value(z, z_g) = -k_hat`` puts the distance on the same scale as SCALE's V (minus steps), so the
map's edges and pruning, localization with V_loc and routing all work unchanged. ``act`` is the
waypoint controller: v = k_v dx (forward only, clipped), w = k_w atan2(dy, dx) (clipped).

Stage 2 (:meth:`ViNG.train_stage`, :class:`scaleframe.interfaces.TrainsItself`) trains on the
cached code grids of the frozen stage-1 VQ-VAE trunk (the encoder is a
:class:`scaleframe.interfaces.CodeCachingEncoder`), like SCALE's stage 2; the distance and pose
losses fine-tune the encoder's head (ViNG learns its own image features from the distance
objective) unless ``finetune_encoder`` is off.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from scaleframe_plugins.nets import masked_mean, mlp
from torch import nn

from scaleframe.components import ComponentConfig
from scaleframe.interfaces import CodeCachingEncoder
from scaleframe.training.loop import stage_loop

if TYPE_CHECKING:
    from scaleframe.training.run import TrainingRun


class ViNGConfig(ComponentConfig):
    """Settings of the ``ving`` value function and waypoint controller."""

    latent_dim: int = Field(128, ge=1, description="D, must equal encoder.latent_dim")
    hidden: int = Field(256, ge=1)
    layers: int = Field(2, ge=1)
    layer_norm: bool = Field(False, description="LayerNorm in the hidden layers")
    d_max: int = Field(29, ge=1, description="largest positive goal offset; negatives are labelled d_max + 1")
    pose_weight: float = Field(1.0, ge=0.0, description="weight of the relative-pose loss")
    finetune_encoder: bool = Field(True, description="the losses also train the encoder's head (the "
                                   "VQ-VAE trunk stays frozen)")
    steps: int | None = Field(None, ge=0, description="stage-2 updates (None: train.stage2_steps)")
    # the waypoint controller (act); map nodes are ~1 m apart and the data drove at 0.6-1.3 m/s
    gain_v: float = Field(0.8, ge=0.0, description="k_v: v = k_v * dx, in 1/s")
    gain_w: float = Field(1.5, ge=0.0, description="k_w: w = k_w * atan2(dy, dx), in 1/s")
    v_max: float = Field(1.0, gt=0.0, description="largest commanded speed, m/s (robot: 3.0)")
    # |v| m/s, |w| rad/s: training sets them from the dataset's robot limits (v_max, w_max, the world's
    # action space); these defaults are the simulated Scout mini's
    action_limits: tuple[float, float] = (3.0, 2.52)

    @property
    def max_distance(self) -> float:
        """The label of a negative: one step beyond the largest positive offset."""
        return self.d_max + 1.0


# --------------------------------------------------------------------------------------------
# Labels and losses
# --------------------------------------------------------------------------------------------


def relative_pose(odom_t: np.ndarray | torch.Tensor, odom_g: np.ndarray | torch.Tensor) -> torch.Tensor:
    """The goal's odometry pose in the frame of t: ``[B, 3]`` (x, y, yaw) pairs -> ``[B, 3]`` (dx, dy, dyaw).

    dx is ahead of the robot at t, dy to its left; dyaw wrapped to [-pi, pi).
    """
    t, g = torch.as_tensor(odom_t, dtype=torch.float32), torch.as_tensor(odom_g, dtype=torch.float32)
    d = g[:, :2] - t[:, :2]
    cos, sin = torch.cos(t[:, 2]), torch.sin(t[:, 2])
    dx = cos * d[:, 0] + sin * d[:, 1]  # rotate the world offset by -yaw_t
    dy = -sin * d[:, 0] + cos * d[:, 1]
    dyaw = torch.remainder(g[:, 2] - t[:, 2] + math.pi, 2.0 * math.pi) - math.pi
    return torch.stack([dx, dy, dyaw], dim=-1)


def distance_targets(offset: torch.Tensor, negative: torch.Tensor, max_distance: float) -> torch.Tensor:
    """k for a positive, d_max + 1 for a mined negative (the maximum distance class)."""
    return torch.where(negative, torch.full_like(offset, max_distance, dtype=torch.float32), offset.float())


def distance_loss(k_hat: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """SmoothL1(k_hat, k) over positives and negatives alike (steps)."""
    return F.smooth_l1_loss(k_hat, k)


def relative_pose_loss(pose_hat: torch.Tensor, pose: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """||pose_hat - pose||^2 summed over (dx, dy, dyaw), averaged over the positives in ``mask``."""
    return masked_mean((pose_hat - pose).pow(2).sum(-1), mask)


def waypoint_controller(pose: torch.Tensor, config: ViNGConfig) -> torch.Tensor:
    """(dx, dy, ...) of the waypoint -> (v, w): v = clip(k_v dx, 0, v_max), w = clip(k_w atan2(dy, dx)).

    Forward only: the camera sees ahead, so a waypoint behind is turned toward in place.
    """
    dx, dy = pose[:, 0], pose[:, 1]
    v_cap = min(config.v_max, config.action_limits[0])
    v = (config.gain_v * dx).clamp(0.0, v_cap)
    w = (config.gain_w * torch.atan2(dy, dx)).clamp(-config.action_limits[1], config.action_limits[1])
    return torch.stack([v, w], dim=-1)


# --------------------------------------------------------------------------------------------
# The network
# --------------------------------------------------------------------------------------------


class ViNG(nn.Module):
    """Distance and relative-pose regressor on latents; implements ValueFunction and Policy."""

    def __init__(self, config: ViNGConfig) -> None:
        super().__init__()
        self.config = config
        self.latent_dim = config.latent_dim
        self.d_max = config.d_max  # goals up to d_max steps ahead are positives (GoalHorizon)
        d = config.latent_dim
        self.net = mlp(2 * d, config.hidden, 4, config.layers, layer_norm=config.layer_norm)

    def predict(self, z: torch.Tensor, z_goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(k_hat ``[B]`` in steps, relative pose ``[B, 3]`` (dx m, dy m, dyaw rad)) of z_g from z_t."""
        out = self.net(torch.cat([z, z_goal - z], dim=-1))
        return out[:, 0], out[:, 1:]

    # -- the protocols -------------------------------------------------------------------------

    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        """-k_hat: minus the predicted number of steps, on V's scale (``[B]``)."""
        return -self.predict(z, z_goal)[0].clamp(min=0.0)

    def act(self, z: torch.Tensor, z_goal: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """The waypoint controller on the predicted relative pose (deterministic either way)."""
        return waypoint_controller(self.predict(z, z_goal)[1], self.config)

    # -- training (stage 2) ----------------------------------------------------------------------

    def loss(self, z_t: torch.Tensor, z_g: torch.Tensor, offset: torch.Tensor, negative: torch.Tensor,
             pose: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """distance + pose_weight * pose loss; ``pose`` is the odometry relative pose ``[B, 3]``."""
        cfg = self.config
        k_hat, pose_hat = self.predict(z_t, z_g)
        k = distance_targets(offset, negative, cfg.max_distance)
        pos = ~negative
        loss_k = distance_loss(k_hat, k)
        loss_pose = relative_pose_loss(pose_hat, pose, pos)
        total = loss_k + cfg.pose_weight * loss_pose
        k_hat_ = k_hat.detach()
        metrics = {"distance": loss_k.item(), "pose": loss_pose.item(),
                   "k_mae_pos": masked_mean((k_hat_ - k).abs(), pos).item(),
                   "k_hat_neg": masked_mean(k_hat_, negative).item()}
        return total, metrics

    def train_stage(self, stage: int, run: TrainingRun) -> dict[str, float] | None:
        """Stage 2: supervised regression on relabelled pairs through the frozen trunk's cached codes
        (stages 1 and 3 are the defaults, or the encoder's own)."""
        if stage != 2:
            return None
        from scaleframe.data import RelabelledSampler
        from scaleframe.training.stage2 import cache_codes, relabel_config

        by = "ViNG's stage 2"
        encoder = run.require("encoder", CodeCachingEncoder, by)
        gen = run.generator(2)
        codes = cache_codes(encoder, run.train_data.rgb)
        sampler = RelabelledSampler(run.train_data, relabel_config(run, by), seed=run.config.core.seed * 1009 + 2)
        odom = torch.from_numpy(run.train_data.odom)
        tune = self.config.finetune_encoder

        def loss(step: int) -> tuple[torch.Tensor, dict[str, float]]:
            b = sampler.sample(run.train.batch_size)
            n = len(b["t"])
            with torch.set_grad_enabled(tune):
                z_t, z_g = encoder.latent_from_codes(codes[torch.cat([b["t"], b["goal"]])]).split(n)
            pose = relative_pose(odom[b["t"]], odom[b["goal"]])
            return self.loss(z_t, z_g, b["offset"], b["negative"], pose)

        steps = run.train.stage2_steps if self.config.steps is None else self.config.steps
        params = [*self.parameters(), *(encoder.finetune_parameters() if tune else [])]
        return stage_loop(run, 2, steps, {"encoder": encoder, "value": self}, params, loss, gen, sampler=sampler,
                          frozen=() if tune else ("encoder",))
