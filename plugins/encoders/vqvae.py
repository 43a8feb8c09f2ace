"""VQ-VAE vision encoder phi(z | s) (SCALE Sec. IV-A, "Implementation Detail"; stage 1 of Algorithm 1).

The encoder has two parts with different lives:

- the **trunk** (conv stack, then nearest-code assignment in the stage-1 codebook) is trained in
  stage 1 by :func:`vqvae_loss` and frozen afterwards; what it gives for a frame, the grid of code
  indices, is computed once per dataset frame and cached (:meth:`VQVAEEncoder.codes`);
- the **head** reads the code *embeddings* of those indices (a table initialised from the
  codebook) and maps them to the 128-d latent z with a linear layer and LayerNorm. Stage 2
  fine-tunes the embeddings and the head with the gradient of Q alone.

Because the assignment uses the frozen stage-1 codebook, a cached index is exactly what
``encode`` computes at deployment, while the embeddings the head reads can still move with Q.

Training (:class:`scaleframe.interfaces.TrainsItself`): stage 1 is this encoder's own
(:meth:`VQVAEEncoder.train_stage`: L_vqvae with illumination augmentation and dead-code restarts);
stage 2 is the default one, which reads :meth:`~VQVAEEncoder.codes`,
:meth:`~VQVAEEncoder.latent_from_codes` and :meth:`~VQVAEEncoder.finetune_parameters`
(:class:`scaleframe.interfaces.CodeCachingEncoder`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from torch import nn

from scaleframe.components import ComponentConfig
from scaleframe.training.loop import stage_loop

if TYPE_CHECKING:
    from scaleframe.training.run import TrainingRun


class VQVAEConfig(ComponentConfig):
    """Settings of the ``vqvae`` encoder (the official SCALE code's numbers scaled from 256x256 to 64x64 images)."""

    image_size: int = Field(64, ge=16, description="square input size; the latent grid is image_size / 4")
    # the two stride-2 convs (official: 64, 128 at 256x256). 16, 32 and one residual block: on one
    # CPU thread the convs are the whole cost of stage 1, and 32, 64 with two blocks took ~3x longer
    # per frame for reconstructions that are only a little sharper
    channels: tuple[int, int] = (16, 32)
    residual_blocks: int = Field(1, ge=0)
    code_dim: int = Field(8, ge=1, description="channels of the latent grid = codebook vector size")
    codebook_size: int = Field(512, ge=2)
    commitment: float = Field(0.25, ge=0.0, description="beta of the commitment term")
    latent_dim: int = Field(128, ge=2, description="D, size of z after the head")
    dead_code_restart_every: int = Field(200, ge=0, description="stage-1 steps between restarts of unused "
                                         "codes (0: never)")
    # illumination augmentation (stage 1): morning and afternoon frames of one place must land close
    brightness: float = Field(0.3, ge=0.0, lt=1.0)
    contrast: float = Field(0.3, ge=0.0, lt=1.0)
    saturation: float = Field(0.3, ge=0.0, lt=1.0)
    hue: float = Field(0.05, ge=0.0, le=0.5, description="largest hue rotation, in turns")
    tint: float = Field(0.1, ge=0.0, lt=1.0, description="largest per-channel gain change")
    max_shift: int = Field(4, ge=0, description="largest random shift in pixels (a small random crop)")
    reconstruct_clean: bool = True  # decode to the un-jittered frame, so the code must ignore lighting
    embedding_spread: float = Field(0.0, ge=0.0, description="std of a fixed random offset given to each "
                                    "code's head embedding at the start of stage 2, in units of the "
                                    "codebook's std (0: the codebook itself)")


# --------------------------------------------------------------------------------------------
# Loss (stage 1)
# --------------------------------------------------------------------------------------------


def vqvae_loss(x: torch.Tensor, x_hat: torch.Tensor, z_e: torch.Tensor, e: torch.Tensor, commitment: float
               ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """L_vqvae = ||x - x_hat||^2 + ||sg[z_e] - e||^2 + beta * ||z_e - sg[e]||^2.

    x: target pixels, x_hat: reconstruction, z_e: trunk output, e: the nearest codebook vectors
    (not straight-through), beta = ``commitment``.
    """
    recon = F.mse_loss(x_hat, x)
    codebook = F.mse_loss(e, z_e.detach())  # moves the codes towards the encoder outputs
    commit = F.mse_loss(z_e, e.detach())  # keeps the encoder close to its codes
    total = recon + codebook + commitment * commit
    return total, {"recon": recon.detach(), "codebook": codebook.detach(), "commit": commit.detach()}


# --------------------------------------------------------------------------------------------
# Illumination augmentation
# --------------------------------------------------------------------------------------------


def _uniform(n: int, half_width: float, generator: torch.Generator | None, centre: float = 0.0
             ) -> torch.Tensor:
    return centre + (torch.rand(n, generator=generator) * 2.0 - 1.0) * half_width


def colour_jitter(x: torch.Tensor, cfg: VQVAEConfig, generator: torch.Generator | None = None
                  ) -> torch.Tensor:
    """Random brightness, contrast, saturation, hue and tint per image; x in [-1, 1], [B, 3, H, W]."""
    b = x.shape[0]
    img = (x + 1.0) * 0.5  # work in [0, 1]
    img = img * _uniform(b, cfg.brightness, generator, 1.0).view(b, 1, 1, 1)
    mean = img.mean(dim=(1, 2, 3), keepdim=True)
    img = (img - mean) * _uniform(b, cfg.contrast, generator, 1.0).view(b, 1, 1, 1) + mean
    gray = (0.299 * img[:, 0] + 0.587 * img[:, 1] + 0.114 * img[:, 2]).unsqueeze(1)
    img = (img - gray) * _uniform(b, cfg.saturation, generator, 1.0).view(b, 1, 1, 1) + gray
    # hue: rotate the chroma plane of YIQ
    yiq = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
    angle = _uniform(b, cfg.hue * 2.0 * math.pi, generator)
    cos, sin = torch.cos(angle), torch.sin(angle)
    rot = torch.zeros(b, 3, 3)
    rot[:, 0, 0] = 1.0
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = cos, -sin, sin, cos
    m = torch.linalg.inv(yiq) @ rot @ yiq  # [B, 3, 3]
    img = torch.einsum("bij,bjhw->bihw", m, img)
    img = img * _uniform(3 * b, cfg.tint, generator, 1.0).view(b, 3, 1, 1)
    return img.clamp(0.0, 1.0) * 2.0 - 1.0


def random_shift(x: torch.Tensor, max_shift: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Shift each image by up to ``max_shift`` pixels (replicate padding, then a crop)."""
    if max_shift == 0:
        return x
    b, _, h, w = x.shape
    padded = F.pad(x, (max_shift,) * 4, mode="replicate")
    offsets = torch.randint(0, 2 * max_shift + 1, (b, 2), generator=generator)
    return torch.stack([padded[i, :, dy:dy + h, dx:dx + w] for i, (dy, dx) in enumerate(offsets.tolist())])


# --------------------------------------------------------------------------------------------
# Networks
# --------------------------------------------------------------------------------------------


class ResidualBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(nn.ReLU(), nn.Conv2d(channels, channels // 2, 3, padding=1), nn.ReLU(),
                                  nn.Conv2d(channels // 2, channels, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class VQVAEEncoder(nn.Module):
    """Conv trunk -> codebook (straight-through in stage 1) -> decoder; code embeddings -> head -> z."""

    def __init__(self, config: VQVAEConfig) -> None:
        super().__init__()
        self.config = config
        c1, c2 = config.channels
        if config.image_size % 4:
            raise ValueError(f"encoder.image_size must be a multiple of 4, got {config.image_size}")
        self.image_size = config.image_size
        self.latent_dim = config.latent_dim
        self.grid = config.image_size // 4
        self.trunk = nn.Sequential(
            nn.Conv2d(3, c1, 4, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c2, c2, 3, padding=1),
            *[ResidualBlock(c2) for _ in range(config.residual_blocks)], nn.ReLU(),
            nn.Conv2d(c2, config.code_dim, 1),
        )
        self.codebook = nn.Embedding(config.codebook_size, config.code_dim)
        self.codebook.weight.data.uniform_(-1.0 / config.codebook_size, 1.0 / config.codebook_size)
        self.decoder = nn.Sequential(
            nn.Conv2d(config.code_dim, c2, 3, padding=1),
            *[ResidualBlock(c2) for _ in range(config.residual_blocks)], nn.ReLU(),
            nn.ConvTranspose2d(c2, c1, 4, stride=2, padding=1), nn.ReLU(),
            nn.ConvTranspose2d(c1, 3, 4, stride=2, padding=1),
        )
        # what the head reads: a copy of the codebook that stage 2 may fine-tune
        self.code_embedding = nn.Embedding(config.codebook_size, config.code_dim)
        self.code_embedding.weight.data.copy_(self.codebook.weight.data)
        self.head = nn.Sequential(nn.Linear(config.code_dim * self.grid * self.grid, config.latent_dim),
                                  nn.LayerNorm(config.latent_dim))

    # -- pixels ------------------------------------------------------------------------------

    def preprocess(self, rgb: torch.Tensor | np.ndarray) -> torch.Tensor:
        """``uint8 [B, H, W, 3]`` -> ``float32 [B, 3, H, W]`` in [-1, 1]."""
        rgb = torch.as_tensor(rgb)
        if rgb.ndim != 4 or rgb.shape[-1] != 3 or rgb.shape[1] != self.image_size or \
                rgb.shape[2] != self.image_size:
            raise ValueError(f"expected uint8 [B, {self.image_size}, {self.image_size}, 3] RGB, "
                             f"got {tuple(rgb.shape)}")
        return rgb.permute(0, 3, 1, 2).float().div(127.5).sub(1.0)

    # -- the frozen part: trunk and code assignment ---------------------------------------------

    def assign(self, z_e: torch.Tensor) -> torch.Tensor:
        """Nearest codebook index per grid cell: ``[B, C, h, w]`` -> int64 ``[B, h * w]``."""
        flat = z_e.permute(0, 2, 3, 1).reshape(-1, z_e.shape[1])
        e = self.codebook.weight
        dist = flat.pow(2).sum(1, keepdim=True) - 2.0 * flat @ e.t() + e.pow(2).sum(1)[None, :]
        return dist.argmin(1).view(z_e.shape[0], -1)

    def quantize(self, z_e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Straight-through quantisation: returns (z_q with the gradient of z_e, e, indices)."""
        idx = self.assign(z_e)
        e = self.codebook(idx).view(z_e.shape[0], self.grid, self.grid, -1).permute(0, 3, 1, 2)
        z_q = z_e + (e - z_e).detach()
        return z_q, e, idx

    def reconstruct(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Stage 1 forward: pixels [-1, 1] -> (x_hat, z_e, e, indices)."""
        z_e = self.trunk(x)
        z_q, e, idx = self.quantize(z_e)
        return self.decoder(z_q), z_e, e, idx

    @torch.no_grad()
    def codes(self, rgb: torch.Tensor | np.ndarray) -> torch.Tensor:
        """The cached, frozen part of phi: ``uint8 [B, H, W, 3]`` -> int64 code grid ``[B, h * w]``."""
        return self.assign(self.trunk(self.preprocess(rgb)))

    @torch.no_grad()
    def restart_dead_codes(self, z_e: torch.Tensor, usage: torch.Tensor, generator: torch.Generator | None
                           ) -> int:
        """Move codes that no cell used since the last restart onto random encoder outputs."""
        dead = torch.nonzero(usage == 0).flatten()
        if len(dead) == 0:
            return 0
        flat = z_e.detach().permute(0, 2, 3, 1).reshape(-1, z_e.shape[1])
        pick = torch.randint(0, flat.shape[0], (len(dead),), generator=generator)
        self.codebook.weight.data[dead] = flat[pick]
        return len(dead)

    # -- the fine-tuned part: code embeddings and head ------------------------------------------

    def latent_from_codes(self, idx: torch.Tensor) -> torch.Tensor:
        """z = LayerNorm(W flatten(embedding[idx])): int64 ``[B, h * w]`` -> ``[B, D]``."""
        e = self.code_embedding(idx)  # [B, h*w, C]
        return self.head(e.permute(0, 2, 1).reshape(idx.shape[0], -1))

    def encode(self, rgb: torch.Tensor | np.ndarray) -> torch.Tensor:
        """phi(z | s): ``uint8 [B, H, W, 3]`` -> ``float32 [B, D]``."""
        return self.latent_from_codes(self.codes(rgb))

    def sync_code_embedding(self) -> None:
        """Start the head's embeddings from the trained codebook (beginning of stage 2).

        With ``embedding_spread``, each code also gets its own fixed random offset. Why: the
        illumination augmentation makes a frame under an unseen lighting use other codes whose
        vectors lie close to familiar ones, so its latent looks familiar to the novelty estimator;
        distinct offsets keep rarely used codes apart in z while similar codes stay near. The
        cost: V generalises worse to new trajectories (on the garden data, 2-6 raised RND's
        unseen-lighting AUROC on the stage-1 latent from 0.08 to 0.80-0.86; 4 lowered the held-out
        Spearman of V after stage 2 from 0.65 to 0.51), hence the default 0.
        """
        weight = self.codebook.weight.data
        self.code_embedding.weight.data.copy_(weight)
        if self.config.embedding_spread > 0.0:
            gen = torch.Generator().manual_seed(0)  # a fixed draw: the offsets are part of the weights
            noise = torch.randn(weight.shape, generator=gen)
            self.code_embedding.weight.data.add_(noise * weight.std(0) * self.config.embedding_spread)

    def stage1_parameters(self) -> list[nn.Parameter]:
        return [*self.trunk.parameters(), *self.codebook.parameters(), *self.decoder.parameters()]

    def finetune_parameters(self) -> list[nn.Parameter]:
        """What the gradient of Q trains in stage 2."""
        return [*self.code_embedding.parameters(), *self.head.parameters()]

    def augment(self, x: torch.Tensor, generator: torch.Generator | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(input, target) for stage 1: both shifted alike; only the input colour-jittered."""
        shifted = random_shift(x, self.config.max_shift, generator)
        jittered = colour_jitter(shifted, self.config, generator)
        return jittered, (shifted if self.config.reconstruct_clean else jittered)

    # -- training (stage 1 of Algorithm 1) -------------------------------------------------------

    def train_stage(self, stage: int, run: TrainingRun) -> dict[str, float] | None:
        """Stage 1: pretrain trunk, codebook and decoder by L_vqvae; stages 2 and 3 are the defaults."""
        if stage != 1:
            return None
        cfg, train = self.config, run.train
        gen = run.generator(1)
        rgb = torch.from_numpy(run.train_data.rgb)
        usage = torch.zeros(cfg.codebook_size)  # code use since the last dead-code restart
        last: dict[str, torch.Tensor] = {}  # this update's trunk outputs and codes, for the restart

        def loss(step: int) -> tuple[torch.Tensor, dict[str, float]]:
            idx = torch.randint(0, rgb.shape[0], (train.batch_size,), generator=gen)
            x_in, x_target = self.augment(self.preprocess(rgb[idx]), gen)
            x_hat, z_e, e, codes = self.reconstruct(x_in)
            total, parts = vqvae_loss(x_target, x_hat, z_e, e, cfg.commitment)
            last["z_e"], last["codes"] = z_e, codes
            probs = torch.bincount(codes.flatten(), minlength=cfg.codebook_size).float() / codes.numel()
            parts["perplexity"] = torch.exp(-(probs * (probs + 1e-10).log()).sum())
            return total, {"loss": total.item(), **{k: v.item() for k, v in parts.items()}}

        def restart(step: int) -> None:
            usage.add_(torch.bincount(last["codes"].flatten(), minlength=cfg.codebook_size).float())
            if cfg.dead_code_restart_every and (step + 1) % cfg.dead_code_restart_every == 0:
                self.restart_dead_codes(last["z_e"], usage, gen)
                usage.zero_()

        # foreach left to torch (a per-tensor loop on CPU), as this stage has always run
        metrics = stage_loop(run, 1, train.stage1_steps, {"encoder": self}, self.stage1_parameters(), loss, gen,
                             after_step=restart, extra={"usage": usage}, foreach=None)
        self.sync_code_embedding()  # the head starts stage 2 from the trained codebook
        frames = run.heldout_data.rgb if run.heldout_data is not None else run.train_data.rgb
        if train.reconstructions:
            save_reconstructions(self, frames, run.out / "reconstructions.png", train.reconstructions)
        return metrics


@torch.no_grad()
def save_reconstructions(encoder: VQVAEEncoder, frames: np.ndarray, path: Path, count: int) -> None:
    """A PNG for a person: originals on top, reconstructions below, evenly spaced frames, 2x enlarged."""
    import cv2

    pick = np.linspace(0, len(frames) - 1, min(count, len(frames))).astype(int)
    x = encoder.preprocess(torch.from_numpy(frames[pick]))
    x_hat = encoder.reconstruct(x)[0].clamp(-1.0, 1.0)
    to_img = lambda t: ((t.permute(0, 2, 3, 1).numpy() + 1.0) * 127.5).round().astype(np.uint8)  # noqa: E731
    rows = [np.concatenate(list(to_img(x)), axis=1), np.concatenate(list(to_img(x_hat)), axis=1)]
    grid = np.concatenate(rows)
    grid = cv2.resize(grid, (grid.shape[1] * 2, grid.shape[0] * 2), interpolation=cv2.INTER_NEAREST)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the strongest (lossless) PNG compression: the picture ships inside the default bundle
    cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
