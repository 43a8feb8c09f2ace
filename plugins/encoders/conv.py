"""A plain conv encoder trained from scratch by Q's gradient: the ReViND baseline's vision.

ReViND learns IQL directly on pixels: a conv stack (32-64-128-256 channels, as ReViND describes it) with no
pretraining, whose only training signal is the Q loss of Eq. 1. Here each conv has stride 2 (a
64x64 frame ends as a 4x4 grid of 256 channels), then a linear layer and LayerNorm give the latent
of the size the value function expects (128 by default; ReViND's own was 50).

- stage 1: the default, nothing: there is no pretraining;
- stage 2 (:meth:`ConvEncoder.train_stage`, :class:`scaleframe.interfaces.TrainsItself`): IQL
  updates end to end from pixels, through the value component's own ``loss`` (Eq. 1-3 plus the
  negatives' V_min regression), ``trainable_parameters`` and ``soft_update_targets``
  (:class:`scaleframe.interfaces.IQLValue`); Q's gradient reaches every conv weight, V and the
  policy see detached latents (the value component detaches them). The affordance model is not
  trained.

For the code paths written for a cached frozen trunk (stage 3, SCALE's stage 2), the "codes" of a
frame are its pixels: :meth:`codes` returns the uint8 frames and :meth:`latent_from_codes` runs
the whole network, so those paths train or read the conv stack as they would a VQ-VAE head.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
from pydantic import Field
from torch import nn

from scaleframe.components import ComponentConfig
from scaleframe.interfaces import IQLValue
from scaleframe.training.loop import stage_loop

if TYPE_CHECKING:
    from scaleframe.training.run import TrainingRun


class ConvEncoderConfig(ComponentConfig):
    """Settings of the ``conv`` encoder (ReViND's conv stack, scaled for 64x64 frames)."""

    image_size: int = Field(64, ge=8, description="square input size")
    channels: tuple[int, ...] = Field((32, 64, 128, 256), min_length=1,
                                      description="one 3x3 stride-2 conv per entry")
    latent_dim: int = Field(128, ge=2, description="D, size of z after the head")
    # ~12 updates/s at batch 128 on one free CPU core: 7000 end-to-end updates train in about 10 minutes
    steps: int | None = Field(7000, ge=0, description="stage-2 end-to-end IQL updates (None: "
                              "train.stage2_steps)")


class ConvEncoder(nn.Module):
    """Strided convs -> linear -> LayerNorm; implements Encoder and brings its own stages 1 and 2."""

    def __init__(self, config: ConvEncoderConfig) -> None:
        super().__init__()
        self.config = config
        stride = 2 ** len(config.channels)
        if config.image_size % stride:
            raise ValueError(f"encoder.image_size must be a multiple of {stride} for {len(config.channels)} "
                             f"stride-2 convs, got {config.image_size}")
        self.image_size = config.image_size
        self.latent_dim = config.latent_dim
        layers: list[nn.Module] = []
        width = 3
        for c in config.channels:
            layers += [nn.Conv2d(width, c, 3, stride=2, padding=1), nn.ReLU()]
            width = c
        self.convs = nn.Sequential(*layers)
        grid = config.image_size // stride
        self.head = nn.Sequential(nn.Linear(width * grid * grid, config.latent_dim),
                                  nn.LayerNorm(config.latent_dim))

    # -- pixels ------------------------------------------------------------------------------

    def preprocess(self, rgb: torch.Tensor | np.ndarray) -> torch.Tensor:
        """``uint8 [B, H, W, 3]`` -> ``float32 [B, 3, H, W]`` in [-1, 1]."""
        rgb = self.codes(rgb)
        return rgb.permute(0, 3, 1, 2).float().div(127.5).sub(1.0)

    def codes(self, rgb: torch.Tensor | np.ndarray) -> torch.Tensor:
        """No frozen part: a frame's "codes" are its checked uint8 pixels ``[B, H, W, 3]``."""
        rgb = torch.as_tensor(rgb)
        s = self.image_size
        if rgb.ndim != 4 or tuple(rgb.shape[1:]) != (s, s, 3) or rgb.dtype != torch.uint8:
            raise ValueError(f"expected uint8 [B, {s}, {s}, 3] RGB, got {rgb.dtype} {tuple(rgb.shape)}")
        return rgb

    def latent_from_codes(self, rgb: torch.Tensor) -> torch.Tensor:
        """The whole network, with its graph: ``uint8 [B, H, W, 3]`` -> ``[B, D]``."""
        return self.head(self.convs(self.preprocess(rgb)).flatten(1))

    def encode(self, rgb: torch.Tensor | np.ndarray) -> torch.Tensor:
        """phi(z | s): ``uint8 [B, H, W, 3]`` -> ``float32 [B, D]``."""
        return self.latent_from_codes(self.codes(rgb))

    def finetune_parameters(self) -> list[nn.Parameter]:
        """What Q's gradient trains: everything (there is no frozen trunk)."""
        return list(self.parameters())

    # -- training ----------------------------------------------------------------------------

    def train_stage(self, stage: int, run: TrainingRun) -> dict[str, float] | None:
        """Stage 2: IQL end to end from pixels through this encoder (Algorithm 1, lines 5-7, without
        psi). Stage 1 is left to the default (no pretraining), stage 3 too."""
        if stage != 2:
            return None
        from scaleframe.training.stage2 import IQLBatches

        by = "the conv encoder's stage 2"
        value = run.require("value", IQLValue, by)
        gen = run.generator(2)
        rgb = torch.from_numpy(run.train_data.rgb)  # shares the array: frames are decoded per batch
        batches = IQLBatches(run, by)

        def loss(step: int) -> tuple[torch.Tensor, dict[str, float]]:
            b, target, extra = batches.sample()
            n = len(b["t"])
            # z_t and z_g keep their graph: Q's loss trains the convs; V and pi detach them
            z_t, z_g = self.latent_from_codes(rgb[torch.cat([b["t"], b["goal"]])]).split(n)
            with torch.no_grad():
                z_next = self.latent_from_codes(rgb[target["t_next"]])
            return value.loss(z_t, z_g, z_next, b["action"], target["reward"], target["terminal"],
                              b["negative"], **extra)

        steps = run.train.stage2_steps if self.config.steps is None else self.config.steps
        return stage_loop(run, 2, steps, {"encoder": self, "value": value},
                          [*self.parameters(), *value.trainable_parameters()], loss, gen,
                          after_step=lambda step: value.soft_update_targets(),  # Algorithm 1, line 7
                          sampler=batches.sampler)
