"""Training settings (the ``[train]`` section of a config) and the named presets in ``presets/``."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, ClassVar

from pydantic import ConfigDict, Field

from scaleframe.errors import ConfigError
from scaleframe.retired import RetiringSettings

#: ``presets/NAME.toml``: the preset NAME (``--preset NAME``, or ``preset = "NAME"`` in a config)
PRESET_DIR = Path(__file__).with_name("presets")


class TrainConfig(RetiringSettings):
    """How the three stages of Algorithm 1 run; the networks' own sizes live in their components."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # sized so that the three stages fit in 30 minutes on one CPU thread (about 6 VQ-VAE and 30
    # stage-2 updates/s at batch 64): stage 2 gets the time, since V needs many backups to
    # carry the goal's value d_max steps back; stage 1 only has to make the codes recognisable
    stage1_steps: int = Field(2000, ge=0, description="VQ-VAE updates (stage 1)")
    stage2_steps: int = Field(20000, ge=0, description="IQL + affordance updates (stage 2; official 30k)")
    batch_size: int = Field(64, ge=1, description="every stage (official stage 2: 32 positives + 32 negatives)")
    lr: float = Field(3e-4, gt=0.0, description="AdamW learning rate, every stage")
    weight_decay: float = Field(1e-4, ge=0.0)
    # negatives from other trajectories come from ones recorded under the same condition (lighting),
    # so the condition alone never tells a negative (scaleframe.data.relabel)
    negative_fraction: float = Field(0.5, ge=0.0, lt=1.0, description="share of negatives in a batch")
    holdout_fraction: float = Field(0.2, ge=0.0, lt=1.0,
                                    description="share of trajectories held out for diagnostics")
    checkpoint_every: int = Field(1000, ge=1, description="steps between checkpoints")
    log_every: int = Field(50, ge=1, description="steps between progress/TensorBoard updates")
    threads: int = Field(1, ge=1, le=2, description="torch CPU threads")
    tensorboard: bool = True  # write logs/ when tensorboard is installed
    reconstructions: int = Field(8, ge=0, description="frames shown in reconstructions.png")
    diagnostic_anchors: int = Field(300, ge=1, description="held-out anchor frames for the diagnostics")
    novelty_frames: int = Field(100, ge=0, description="frames per unseen set the simulated world renders "
                                "for the novelty AUROC (0: skip; needs a dataset of a simulated world)")

    #: settings an experiment retired: (their old default, what replaced them)
    retired_section: ClassVar[str] = "train"
    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {
        "negatives_same_condition": (True, "negatives on other trajectories always come from ones recorded "
                                           "under the same condition where there are any"),
    }



def preset_names() -> list[str]:
    """The presets scaleframe ships, by name."""
    return sorted(path.stem for path in PRESET_DIR.glob("*.toml"))


def preset_path(name: str) -> Path:
    return PRESET_DIR / f"{name}.toml"


def read_preset(name: str) -> dict[str, Any]:
    """The preset's tables as written: core sections (``[train]``) and ``[KIND.NAME]`` sections.

    How they apply is :func:`scaleframe.config.resolve`'s: a ``[KIND.NAME]`` section only to the
    component NAME when it is the one selected for KIND, under the user's own settings.
    """
    if name not in preset_names():
        raise ConfigError(f"config field preset = {name!r}: no such preset; presets: {', '.join(preset_names())}")
    path = preset_path(name)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"preset file {path} is not valid TOML: {exc}") from None
