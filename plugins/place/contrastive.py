"""The ``contrastive`` place recognizer: a small CNN trained from the robot's own log (stage 5).

What it reads: the top ``rows`` of the frame (the landmarks: the near ground changes with the path
taken), normalized in one or more ways (``normalize_colour``), each through its own branch: four
convolutions, generalized-mean (GeM) pooling with a learned exponent and a linear head to a
unit-norm descriptor. The descriptor joins the branches' (scaled by 1/sqrt of their number), so the
dot product of two descriptors, their similarity, is the mean of the branches' similarities. The
default has two: one reads colour divided by each channel's mean (``"gain"``: the colour of a
surface is kept, and it tells look-alike places apart across the recorded lightings), the other
each pixel against its neighbourhood (``"local"``: light that changes across the frame, as dusk's,
is removed). Each branch learns apart, exactly as a recognizer of that normalization alone would,
so a two-branch recognizer is the join of two one-branch ones (:func:`join_recognizers`).

How it learns, from what a real robot's log has (frames, wheel odometry, trajectory order; never
the simulator's ground truth):

1. **Odometry positives** (``steps`` updates). A frame and another of the same trajectory within
   ``positive_m`` metres and ``positive_rad`` radians of it by odometry are the same place; the
   other pairs of the batch are negatives (InfoNCE, :func:`place_info_nce`, for each branch by
   itself: the loss is the mean of the branches'), except frames of the
   same trajectory within ``negative_m`` of arc length, which may show the same place. Both sides
   are photometrically distorted (gain, tint, gamma) and shifted by up to ``shift_px`` pixels, so
   the descriptor holds under lighting and small changes of pose.
2. **Verified loop closures** (``closure_steps`` more updates). The descriptor of step 1 proposes,
   for every ``closure_stride``-th training frame, its ``closure_top_k`` most similar frames of
   *other* trajectories. A proposal is kept only when its sequences agree (:func:`mine_closures`):
   at each of ``closure_offsets_m`` metres before and after along both trajectories, the relative
   motion measured by odometry is the same on both sides and the two frames there are similar too
   (a look-alike place seldom has look-alike neighbours in the same arrangement). Half of each
   later batch are such cross-trajectory pairs, the place seen by another run, in another
   lighting, which odometry alone can never pair.
"""

from __future__ import annotations

import copy
import itertools
import math
import time
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field, field_validator, model_validator
from torch import nn

from scaleframe.components import ComponentConfig
from scaleframe.retired import RetiringSettings
from scaleframe.training.loop import stage_loop

if TYPE_CHECKING:
    from scaleframe.training.run import TrainingRun

STAGE = 5
#: the ``local`` normalization's window: each pixel against the 7 x 7 square about it
LOCAL_PX = 7


NormalizeMode = Literal["gain", "standardize", "local"]


class ContrastivePlaceConfig(ComponentConfig, RetiringSettings):
    """Settings of the ``contrastive`` place recognizer: its network and its training (stage 5)."""

    rows: int = Field(43, ge=8)  # the top rows of a 64-row frame it reads (scaled with the frame's height)
    # channels of each branch's first convolution, doubled at each of the next: one for every branch,
    # or one per branch (in the order of normalize_colour)
    width: int | tuple[int, ...] = 16
    descriptor_dim: int = Field(256, ge=8)  # of each branch
    # training: odometry positives, then verified loop closures
    steps: int = Field(800, ge=0)
    closure_steps: int = Field(400, ge=0)
    batch_size: int = Field(128, ge=2)
    lr: float = Field(1e-3, gt=0)
    temperature: float = Field(0.07, gt=0)  # of the InfoNCE logits
    positive_m: float = Field(2.0, gt=0)
    positive_rad: float = Field(0.5, gt=0)
    positive_frames: int = Field(40, ge=1)  # how far along its trajectory a positive is looked for
    negative_m: float = Field(6.0, ge=0)  # same-trajectory frames within this arc length are never negatives
    augment_gain: tuple[float, float] = (0.5, 1.6)
    augment_tint: float = Field(0.15, ge=0)  # log of the largest per-channel gain
    augment_gamma: float = Field(0.3, ge=0)  # log of the largest gamma
    augment_contrast: tuple[float, float] = (1.0, 1.0)  # each channel's spread about its mean scaled by
    shift_px: int = Field(3, ge=0)
    # how the crop is normalized before a network reads it: each colour channel divided by its mean
    # ("gain": a lighting that scales the channels changes the input little), also brought to zero
    # mean and unit spread ("standardize"), each pixel brought to zero mean and unit spread over the
    # LOCAL_PX square about it ("local", the patch normalization of SeqSLAM: light that changes
    # slowly across the frame, as dusk's does, is removed too, and so is the flat colour of a
    # surface). Several: one network (a branch) for each, and the descriptor joins
    # theirs. The default has two: "gain" tells look-alike places apart by their colours, "local"
    # holds under light that changes across the frame. Several branches learn apart: each exactly
    # as a recognizer of its normalization alone would (the same initial weights, its own updates,
    # loop closures mined by its own descriptor), one after the other
    normalize_colour: tuple[NormalizeMode, ...] = ("gain", "local")

    #: settings an experiment retired: (their old default, what replaced them)
    retired_section: ClassVar[str] = "place"
    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {
        "local_px": (7, "the local normalization reads a 7 x 7 window"),
        "branch_training": ("apart", "several branches always learn apart, each as a recognizer of its "
                                     "normalization alone"),
    }


    @field_validator("normalize_colour", mode="before")
    @classmethod
    def _one_or_several(cls, value: Any) -> Any:
        return (value,) if isinstance(value, str) else value

    @field_validator("normalize_colour")
    @classmethod
    def _at_least_one(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if not value:
            raise ValueError("name at least one normalization, e.g. [\"gain\", \"local\"]")
        return value

    @field_validator("width")
    @classmethod
    def _positive(cls, value: int | tuple[int, ...]) -> int | tuple[int, ...]:
        if min((value,) if isinstance(value, int) else value or (0,)) < 1:
            raise ValueError("a branch needs at least one channel: give one width >= 1, or one per branch")
        return value

    @model_validator(mode="after")
    def _one_width_per_branch(self) -> ContrastivePlaceConfig:
        if not isinstance(self.width, int) and len(self.width) != len(self.normalize_colour):
            raise ValueError(f"width names {len(self.width)} branches and normalize_colour "
                             f"{len(self.normalize_colour)}; give one width per normalization, or one for all")
        return self

    @property
    def widths(self) -> tuple[int, ...]:
        """Each branch's width."""
        return (self.width,) * len(self.normalize_colour) if isinstance(self.width, int) else tuple(self.width)

    closure_stride: int = Field(2, ge=1)
    closure_top_k: int = Field(5, ge=1)
    closure_offsets_m: tuple[float, ...] = (1.0, 2.0, 3.0)
    closure_arc_tolerance_m: float = Field(0.3, gt=0)  # a frame counts as at an offset within this
    closure_odometry_m: float = Field(0.6, gt=0)  # the two sides' relative motion agrees within this ...
    closure_odometry_rad: float = Field(0.35, gt=0)  # ... and this
    closure_min_similarity: float = Field(0.0, ge=-1, le=1)  # of the proposal and of each offset pair
    closure_share: float = Field(0.5, ge=0, le=1)  # of a batch, once closures are mined


def place_info_nce(anchor: torch.Tensor, positive: torch.Tensor, temperature: float,
                   masks: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """Symmetric InfoNCE: row ``r``'s positive is ``positive[r]``, the other rows are its
    negatives, except where ``masks`` (``bool [B, B]``: anchor-to-positive, positive-to-anchor)
    say a pair may show the same place."""
    logits = anchor @ positive.T / temperature
    labels = torch.arange(len(anchor))
    eye = torch.eye(len(anchor), dtype=torch.bool)
    forward = logits.masked_fill(masks[0] & ~eye, -1e4)
    backward = logits.T.masked_fill(masks[1] & ~eye, -1e4)
    return 0.5 * (F.cross_entropy(forward, labels) + F.cross_entropy(backward, labels))


def box_mean(x: torch.Tensor, k: int) -> torch.Tensor:
    """The mean of each ``k`` x ``k`` square (``k`` odd) about every pixel of ``x [B, C, H, W]``,
    over the pixels of the square inside the image, from one integral image."""
    r = k // 2
    h, w = x.shape[2:]
    c = F.pad(x, (r + 1, r, r + 1, r)).cumsum(2).cumsum(3)
    total = c[:, :, k:, k:] - c[:, :, :-k, k:] - c[:, :, k:, :-k] + c[:, :, :-k, :-k]
    rows = torch.arange(h)
    cols = torch.arange(w)
    count_h = (rows + r).clamp(max=h - 1) - (rows - r).clamp(min=0) + 1
    count_w = (cols + r).clamp(max=w - 1) - (cols - r).clamp(min=0) + 1
    return total / (count_h[:, None] * count_w[None, :]).to(x.dtype)


class PlaceNet(nn.Module):
    """Four 3x3 convolutions (stride 2, 2, 2, 1) with batch norm, GeM pooling, a linear head."""

    def __init__(self, width: int, dim: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        chans = [3, width, 2 * width, 4 * width, 8 * width]
        for k, (a, b) in enumerate(zip(chans[:-1], chans[1:], strict=True)):
            layers += [nn.Conv2d(a, b, 3, 2 if k < 3 else 1, 1), nn.BatchNorm2d(b), nn.ReLU()]
        self.body = nn.Sequential(*layers)
        self.gem_p = nn.Parameter(torch.tensor(3.0))
        self.head = nn.Linear(chans[-1], dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.body(x).clamp(min=1e-6)
        pooled = f.pow(self.gem_p).mean((2, 3)).pow(1.0 / self.gem_p)
        return F.normalize(self.head(pooled), dim=-1)


def fold_batch_norms(net: PlaceNet) -> PlaceNet:
    """A copy of ``net`` in eval mode whose batch norms are folded into the convolutions before them."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    folded = copy.deepcopy(net).eval()
    layers, out = list(folded.body), []
    while layers:
        layer = layers.pop(0)
        if isinstance(layer, nn.Conv2d) and layers and isinstance(layers[0], nn.BatchNorm2d):
            layer = fuse_conv_bn_eval(layer, layers.pop(0))
        out.append(layer)
    folded.body = nn.Sequential(*out)
    return folded.requires_grad_(False)


class Trajectories:
    """Per-frame trajectory bookkeeping of a dataset: arc length by odometry, first and last frame."""

    def __init__(self, data: Any) -> None:
        self.odom = np.asarray(data.odom, dtype=np.float64)
        self.traj = np.asarray(data.traj_id)
        starts, lengths = np.asarray(data.traj_start), np.asarray(data.traj_length)
        self.first = np.repeat(starts, lengths)
        self.last = self.first + np.repeat(lengths, lengths) - 1
        step = np.r_[0.0, np.linalg.norm(np.diff(self.odom[:, :2], axis=0), axis=1)]
        step[starts] = 0.0
        self.arc = np.zeros(len(self.odom))
        for s, n in zip(starts, lengths, strict=True):
            self.arc[s:s + n] = np.cumsum(step[s:s + n])
        # one increasing key over the whole dataset: trajectory, then arc length
        self.key = self.arc + self.traj * (self.arc.max(initial=0.0) + 1e3)

    def relative(self, frm: np.ndarray, to: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Odometry pose of ``to`` seen from ``frm`` (both of one trajectory): (x, y) ``[N, 2]``, yaw ``[N]``."""
        d = self.odom[to, :2] - self.odom[frm, :2]
        c, s = np.cos(self.odom[frm, 2]), np.sin(self.odom[frm, 2])
        xy = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)
        return xy, np.angle(np.exp(1j * (self.odom[to, 2] - self.odom[frm, 2])))

    def at_arc(self, frames: np.ndarray, offset_m: float, tolerance_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The frame nearest ``offset_m`` of arc length after each of ``frames`` on its trajectory, and
        whether one lies there (within ``tolerance_m``)."""
        target = self.key[frames] + offset_m
        after = np.clip(np.searchsorted(self.key, target), self.first[frames], self.last[frames])
        before = np.clip(after - 1, self.first[frames], self.last[frames])
        at = np.where(np.abs(self.key[before] - target) < np.abs(self.key[after] - target), before, after)
        return at, np.abs(self.arc[at] - self.arc[frames] - offset_m) <= tolerance_m

    def near(self, a: np.ndarray, b: np.ndarray, within_m: float) -> np.ndarray:
        """``bool [len(a), len(b)]``: same trajectory and within ``within_m`` of arc length."""
        return (self.traj[a][:, None] == self.traj[b][None, :]) & \
            (np.abs(self.arc[a][:, None] - self.arc[b][None, :]) < within_m)

    def same_place(self, a: np.ndarray, b: np.ndarray, within_m: float, ends: np.ndarray) -> np.ndarray:
        """``bool [len(a), len(b)]``: may show the same place, as far as the log knows: near on one
        trajectory, or near the two ends of one loop closure. ``ends`` ``[M, 2]``: the closures both
        ways round, sorted by the first end (:meth:`closure_ends`)."""
        out = self.near(a, b, within_m)
        if len(ends) == 0:
            return out
        keys = self.key[ends[:, 0]]
        lo = np.searchsorted(keys, self.key[a] - within_m)
        hi = np.searchsorted(keys, self.key[a] + within_m, side="right")
        counts = hi - lo
        if counts.sum() == 0:
            return out
        rows = np.repeat(np.arange(len(a)), counts)
        offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        hit = self.near(ends[np.repeat(lo, counts) + offsets, 1], b, within_m)
        firsts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
        out[rows[firsts]] |= np.logical_or.reduceat(hit, firsts, axis=0)
        return out

    def closure_ends(self, closures: np.ndarray) -> np.ndarray:
        """Closures ``[M, 2]`` both ways round, sorted by the first end, for :meth:`same_place`."""
        ends = np.concatenate([closures, closures[:, ::-1]]).reshape(-1, 2)
        return ends[np.argsort(self.key[ends[:, 0]], kind="stable")]


class PairSampler:
    """Training pairs: odometry positives, and mined closures once there are any; ``rng`` is checkpointed."""

    def __init__(self, frames: Trajectories, config: ContrastivePlaceConfig, seed: int) -> None:
        self.t, self.config = frames, config
        self.rng = np.random.default_rng([seed, STAGE])

    def odometry_pairs(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        cfg, t = self.config, self.t
        got_i: list[np.ndarray] = []
        got_j: list[np.ndarray] = []
        for _ in range(100):
            i = self.rng.integers(0, len(t.odom), 4 * n)
            j = np.clip(i + self.rng.integers(-cfg.positive_frames, cfg.positive_frames + 1, 4 * n),
                        t.first[i], t.last[i])
            xy, yaw = t.relative(i, j)
            ok = (np.linalg.norm(xy, axis=1) <= cfg.positive_m) & (np.abs(yaw) <= cfg.positive_rad) & (i != j)
            got_i.append(i[ok])
            got_j.append(j[ok])
            if sum(map(len, got_i)) >= n:
                break
        i, j = np.concatenate(got_i)[:n], np.concatenate(got_j)[:n]
        if len(i) < n:
            raise ValueError("too few frame pairs within positive_m of each other by odometry; the robot "
                             "must move between frames (or raise place.positive_m)")
        return i, j

    def pairs(self, n: int, closures: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = int(round(n * self.config.closure_share)) if len(closures) else 0
        i, j = self.odometry_pairs(n - k)
        if k:
            pick = closures[self.rng.integers(0, len(closures), k)]
            swap = self.rng.random(k) < 0.5  # either trajectory is the anchor
            i = np.r_[i, np.where(swap, pick[:, 1], pick[:, 0])]
            j = np.r_[j, np.where(swap, pick[:, 0], pick[:, 1])]
        return i, j


class ContrastivePlace(nn.Module):
    """:class:`scaleframe.interfaces.PlaceRecognizer`, trained by itself in stage 5."""

    def __init__(self, config: ContrastivePlaceConfig | None = None) -> None:
        super().__init__()
        self.config = config or ContrastivePlaceConfig()
        modes = self.config.normalize_colour
        self.descriptor_dim = self.config.descriptor_dim * len(modes)
        # the first branch keeps the name a one-branch recognizer's weights have always had
        widths = self.config.widths
        # trained apart, every branch starts from the initial weights it would have as the only one
        replay = torch.random.get_rng_state()

        def branch(width: int) -> PlaceNet:
            torch.random.set_rng_state(replay)
            return PlaceNet(width, self.config.descriptor_dim)

        self.net = branch(widths[0])
        self.other_nets = nn.ModuleList(branch(w) for w in widths[1:])
        self._folded_nets: list[tuple[str, nn.Module]] | None = None  # what describe runs (_folded)
        self._folded_key: tuple[int, ...] = ()

    @property
    def branches(self) -> list[tuple[str, PlaceNet]]:
        """(normalization, network) of each branch."""
        return list(zip(self.config.normalize_colour, [self.net, *self.other_nets], strict=True))

    def _crop(self, rgb: torch.Tensor) -> torch.Tensor:
        """``uint8 [B, H, W, 3]`` -> the top rows as ``float [B, 3, rows, W]`` in [0, 1]."""
        rows = max(8, round(self.config.rows * rgb.shape[1] / 64))
        return rgb[:, :rows].permute(0, 3, 1, 2).float() / 255.0

    def _normalized(self, x: torch.Tensor, mode: str) -> torch.Tensor:
        """A branch's input from a crop in [0, 1]."""
        if mode == "standardize":
            return (x - x.mean((2, 3), keepdim=True)) / x.std((2, 3), keepdim=True).clamp(min=0.02)
        if mode == "local":
            return self._local(x)
        return self._gain(x)

    def _descriptors(self, crop: torch.Tensor) -> list[torch.Tensor]:
        """Each branch's unit-norm descriptor of a crop in [0, 1]."""
        return [net(self._normalized(crop, mode)) for mode, net in self.branches]

    def _joined(self, parts: list[torch.Tensor]) -> torch.Tensor:
        return parts[0] if len(parts) == 1 else torch.cat(parts, 1) / math.sqrt(len(parts))

    @staticmethod
    def _gain(x: torch.Tensor) -> torch.Tensor:
        return (x / x.mean((2, 3), keepdim=True).clamp(min=0.02) - 1.0) / 0.5

    def _local(self, x: torch.Tensor) -> torch.Tensor:
        """Each pixel less the mean of the ``LOCAL_PX`` square about it (clipped at the border),
        over that square's spread."""
        mean, mean_sq = box_mean(torch.cat([x, x * x], 1), LOCAL_PX).chunk(2, 1)
        return (x - mean) / (mean_sq - mean * mean).clamp(min=0).add(1e-4).sqrt().clamp(min=0.02)

    @torch.no_grad()
    def describe(self, rgb: torch.Tensor) -> torch.Tensor:
        crop = self._crop(torch.as_tensor(rgb))
        return self._joined([net(self._normalized(crop, mode)) for mode, net in self._folded()])

    def _folded(self) -> list[tuple[str, nn.Module]]:
        """Each branch as it describes (eval mode) with its batch norms folded into the
        convolutions before them: the same descriptors in fewer operations. Folded again whenever
        a weight or a batch-norm statistic changed (an update, a load)."""
        key = tuple(t._version for t in itertools.chain(self.parameters(), self.buffers()))
        if self._folded_key != key or self._folded_nets is None:
            self._folded_nets = [(mode, fold_batch_norms(net)) for mode, net in self.branches]
            self._folded_key = key
        return self._folded_nets

    def describe_all(self, rgb: np.ndarray, chunk: int = 1024) -> torch.Tensor:
        """Descriptors of many frames (``uint8 [N, H, W, 3]`` numpy), in chunks."""
        if len(rgb) == 0:
            return torch.zeros(0, self.descriptor_dim)
        return torch.cat([self.describe(torch.from_numpy(np.ascontiguousarray(rgb[i:i + chunk])))
                          for i in range(0, len(rgb), chunk)])

    def augment(self, rgb: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
        """The crop for training, in [0, 1] before any branch's normalization: photometric
        distortion and a small shift of each frame."""
        cfg = self.config
        x = self._crop(torch.from_numpy(rgb))
        n = len(x)
        lo, hi = cfg.augment_gain
        gain = np.exp(rng.uniform(math.log(lo), math.log(hi), (n, 1, 1, 1)))
        tint = np.exp(rng.uniform(-cfg.augment_tint, cfg.augment_tint, (n, 3, 1, 1)))
        gamma = np.exp(rng.uniform(-cfg.augment_gamma, cfg.augment_gamma, (n, 1, 1, 1)))
        x = (x.clamp(min=1e-4) ** torch.from_numpy(gamma).float() * torch.from_numpy(gain * tint).float()).clamp(0, 1)
        lo_c, hi_c = cfg.augment_contrast
        if (lo_c, hi_c) != (1.0, 1.0):
            c = torch.from_numpy(rng.uniform(lo_c, hi_c, (n, 1, 1, 1))).float()
            mean = x.mean((2, 3), keepdim=True)
            x = (mean + (x - mean) * c).clamp(0, 1)
        s = cfg.shift_px
        if s:
            h, w = x.shape[2:]
            padded = F.pad(x, (s, s, s, s), mode="replicate")
            dy, dx = rng.integers(0, 2 * s + 1, (2, n))
            x = torch.stack([padded[k, :, dy[k]:dy[k] + h, dx[k]:dx[k] + w] for k in range(n)])
        return x

    # -- training (stage 5) ----------------------------------------------------------------------

    def train_stage(self, stage: int, run: TrainingRun) -> dict[str, float] | None:
        """Stage 5: InfoNCE on odometry positives, then on verified loop closures as well (several
        branches: apart, one after the other)."""
        if stage != STAGE:
            return None
        cfg = self.config
        if len(self.branches) > 1:
            metrics: dict[str, float] = {}
            for k, (mode, net) in enumerate(self.branches):
                alone = ContrastivePlace(cfg.model_copy(update={"normalize_colour": (mode,), "width": cfg.widths[k]}))
                alone.net.load_state_dict(net.state_dict())
                part = alone._train(run, part=f"branch{k}" if k else "")
                net.load_state_dict(alone.net.state_dict())
                metrics.update({f"{key}_{mode}" if k else key: value for key, value in part.items()})
            self.eval()
        else:
            metrics = self._train(run)
        if run.heldout_data is not None:  # of the whole recognizer, once
            metrics.update(self.heldout_metrics(run.heldout_data, run.config.core.seed))
        return metrics

    def _train(self, run: TrainingRun, part: str = "") -> dict[str, float]:
        """The updates of a one-branch recognizer (:meth:`train_stage` trains several apart, one by
        one; ``part``: the checkpoint's name, see :func:`stage_loop`); their metrics, the held-out
        figure left to :meth:`train_stage`."""
        cfg = self.config
        data = run.train_data
        frames = Trajectories(data)
        sampler = PairSampler(frames, cfg, run.config.core.seed)
        capacity = max(1, math.ceil(len(frames.odom) / cfg.closure_stride) * cfg.closure_top_k)
        extra = {"closures": torch.full((capacity, 2), -1, dtype=torch.int64),
                 "closure_count": torch.zeros((), dtype=torch.int64)}
        mined: dict[str, Any] = {}

        def closures(step: int) -> np.ndarray:
            if step < cfg.steps:
                return np.zeros((0, 2), np.int64)
            if "pairs" not in mined:
                if int(extra["closure_count"]) == 0:  # mined once, at the end of the first phase
                    began = time.perf_counter()
                    found = mine_closures(self, data.rgb, frames, cfg)
                    extra["closures"][:len(found)] = torch.from_numpy(found)
                    extra["closure_count"].fill_(len(found))
                    mined["seconds"] = time.perf_counter() - began
                mined["pairs"] = extra["closures"][:int(extra["closure_count"])].numpy()
                mined["ends"] = frames.closure_ends(mined["pairs"])
            return mined["pairs"]

        def loss(step: int) -> tuple[torch.Tensor, dict[str, float]]:
            known = closures(step)
            i, j = sampler.pairs(cfg.batch_size, known)
            crops = self.augment(np.concatenate([data.rgb[i], data.rgb[j]]), sampler.rng)
            # never a negative: what may show the anchor's place, or its positive's
            ij = np.concatenate([i, j])
            same = torch.from_numpy(frames.same_place(ij, ij, cfg.negative_m, mined.get("ends", known)))
            n = len(i)
            masks = (same[:n, n:] | same[n:, n:], same[n:, :n] | same[:n, :n])
            # each branch learns by itself, on the same pairs: the mean of their losses
            losses = [place_info_nce(z[:n], z[n:], cfg.temperature, masks) for z in self._descriptors(crops)]
            value = torch.stack(losses).mean()
            return value, {"info_nce": value.item()}

        metrics = stage_loop(run, STAGE, cfg.steps + cfg.closure_steps, {"place": self}, self.parameters(), loss,
                             run.generator(STAGE), sampler=sampler, extra=extra, lr=cfg.lr, part=part)
        metrics[f"stage{STAGE}_closures"] = float(extra["closure_count"])
        if "seconds" in mined:
            metrics[f"stage{STAGE}_closure_mining_s"] = mined["seconds"]
        return metrics

    @torch.no_grad()
    def heldout_metrics(self, data: Any, seed: int, pairs: int = 512) -> dict[str, float]:
        """On held-out trajectories, by odometry only: how often a frame's odometry positive is its
        most similar among ``pairs`` others' (the frames of its own trajectory near it left out)."""
        frames = Trajectories(data)
        sampler = PairSampler(frames, self.config, seed + 1)
        try:
            i, j = sampler.odometry_pairs(pairs)
        except ValueError:
            return {}
        sim = self.describe_all(data.rgb[i]) @ self.describe_all(data.rgb[j]).T
        mask = torch.from_numpy(frames.near(i, j, self.config.negative_m)) & ~torch.eye(len(i), dtype=torch.bool)
        best = sim.masked_fill(mask, -9.0).argmax(1)
        return {f"stage{STAGE}_heldout_pair_top1": float((best == torch.arange(len(i))).float().mean())}


def mine_closures(model: ContrastivePlace, rgb: np.ndarray, frames: Trajectories,
                  config: ContrastivePlaceConfig) -> np.ndarray:
    """Loop closures between trajectories, verified by their sequences (no ground truth): ``int64 [M, 2]``
    frame pairs (see the module docstring)."""
    model.eval()
    desc = model.describe_all(rgb)
    cand = np.arange(0, len(rgb), config.closure_stride)
    traj = frames.traj
    proposals = []
    for s in range(0, len(cand), 2048):
        rows = cand[s:s + 2048]
        sim = desc[rows] @ desc[cand].T
        sim[torch.from_numpy(traj[rows][:, None] == traj[cand][None, :])] = -9.0
        k = min(config.closure_top_k, len(cand))
        value, best = sim.topk(k, dim=1)
        for c in range(k):
            keep = (value[:, c] >= config.closure_min_similarity).numpy()
            proposals.append(np.stack([rows[keep], cand[best[keep, c].numpy()]], 1))
    model.train()
    if not proposals:
        return np.zeros((0, 2), np.int64)
    pairs = np.concatenate(proposals)
    i, j = pairs[:, 0], pairs[:, 1]
    ok = traj[i] != traj[j]
    for offset in config.closure_offsets_m:
        for signed in (-offset, offset):
            a, on_a = frames.at_arc(i, signed, config.closure_arc_tolerance_m)
            b, on_b = frames.at_arc(j, signed, config.closure_arc_tolerance_m)
            xy_a, yaw_a = frames.relative(i, a)
            xy_b, yaw_b = frames.relative(j, b)
            ok &= on_a & on_b
            ok &= np.linalg.norm(xy_a - xy_b, axis=1) <= config.closure_odometry_m
            ok &= np.abs(np.angle(np.exp(1j * (yaw_a - yaw_b)))) <= config.closure_odometry_rad
            ok &= (desc[a] * desc[b]).sum(1).numpy() >= config.closure_min_similarity
    return pairs[ok].astype(np.int64)


def join_recognizers(first: ContrastivePlace, second: ContrastivePlace) -> ContrastivePlace:
    """One recognizer whose branches are ``first``'s, then ``second``'s, with their weights: what
    training them side by side would give, from two recognizers trained apart (each stage 5 with
    its own ``normalize_colour``). Their crop and descriptor size must agree."""
    a, b = first.config, second.config
    for name in ("rows", "descriptor_dim"):
        if getattr(a, name) != getattr(b, name):
            raise ValueError(f"the recognizers differ in place.{name} ({getattr(a, name)} and {getattr(b, name)}); "
                             "only recognizers of the same crop and descriptor size join")
    joined = ContrastivePlace(a.model_copy(update={"normalize_colour": (*a.normalize_colour, *b.normalize_colour),
                                                   "width": (*a.widths, *b.widths)}))
    nets = [net for _, net in first.branches] + [net for _, net in second.branches]
    for target, (_, source) in zip(nets, joined.branches, strict=True):
        source.load_state_dict(target.state_dict())
    return joined
