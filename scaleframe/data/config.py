"""Collection settings (the ``[collect]`` section of a config), apart from the collection itself so
that the core config reads them without importing :mod:`scaleframe.data.collect`."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class CollectConfig(BaseModel):
    """Settings of ``scaleframe collect``; the ``[collect]`` section of the config."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    minutes: float = Field(35.0, gt=0, description="simulated minutes to collect (the paper's 35), "
                                                   "shared out equally among the recordings")
    # seconds of each chunk of a recording (one dataset trajectory), drawn per chunk
    trajectory_seconds: tuple[float, float] = (40.0, 110.0)
    collision_share: float = Field(0.1, ge=0, le=1,
                                   description="share of chunks that end in a collision")
    workers: int = Field(1, ge=1, description="worker processes, one recording each")
    # the label of teleoperated trajectories (a simulated collection records one per world preset)
    lighting: Literal["morning", "afternoon"] | None = None

