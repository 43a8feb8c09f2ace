"""One training run's shared state: what every stage, the default ones and a component's own, receives."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import torch
from torch import nn

from scaleframe.boundary import ComponentError, component_label
from scaleframe.config import Config
from scaleframe.interfaces import missing_members
from scaleframe.training.config import TrainConfig
from scaleframe.training.control import Interrupt, StepCallback

T = TypeVar("T")


@dataclass
class TrainingRun:
    """Everything a stage needs: the config, the built components, the data split, the output folder.

    See :meth:`scaleframe.interfaces.TrainsItself.train_stage` for what a stage may read and must do.
    """

    config: Config
    components: dict[str, Any]  # kind -> built component (encoder, value, affordance, novelty)
    train_data: Any  # OfflineDataset of the training trajectories
    heldout_data: Any | None  # OfflineDataset of the held-out trajectories, or None
    out: Path
    resume: bool = False
    show_progress: bool = True
    callback: StepCallback | None = None
    interrupt: Interrupt = field(default_factory=Interrupt)
    timings: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def train(self) -> TrainConfig:
        return self.config.core.train

    def generator(self, stage: int) -> torch.Generator:
        """The stage's own random stream, derived from the config seed."""
        return torch.Generator().manual_seed(self.config.core.seed * 1009 + stage)

    def checkpoint_path(self, stage: int, part: str = "") -> Path:
        """Where ``stage``'s checkpoint goes; ``part``: one of several loops a stage runs one after
        another (each resumes from its own)."""
        return self.out / "checkpoints" / (f"stage{stage}-{part}.pt" if part else f"stage{stage}.pt")

    def log_dir(self) -> Path | None:
        return self.out / "logs" if self.train.tensorboard else None

    def label(self, kind: str) -> str:
        """``encoder 'vqvae' (plugin scale-encoders)``: how a message names the component of ``kind``."""
        return component_label(self.config[kind].info if kind in self.config else None)

    def require(self, kind: str, protocol: type[T], by: str, module: bool = True) -> T:
        """The component of ``kind``, checked to implement ``protocol`` (of :mod:`scaleframe.interfaces`)
        and, with ``module``, to be a ``torch.nn.Module`` (a training loop checkpoints its state);
        otherwise a :class:`~scaleframe.boundary.ComponentError` naming the component, what it lacks
        and who needs it (``by``, e.g. ``"the default stage 2"``)."""
        component = self.components[kind]
        missing = missing_members(component, protocol)
        if module and not isinstance(component, nn.Module):
            missing.insert(0, "torch.nn.Module (base class)")
        if missing:
            raise ComponentError(f"{self.label(kind)} cannot be trained by {by}: it lacks {', '.join(missing)} "
                                 f"(scaleframe.interfaces.{protocol.__name__}); implement them, or give the "
                                 "component its own train_stage (scaleframe.interfaces.TrainsItself)")
        return component  # type: ignore[return-value]
