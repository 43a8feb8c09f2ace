"""The ``[eval]`` section: how trials are drawn and judged."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class EvalConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    seed: int = 0  # every trial (start, goal, conditions) derives from this
    trials: int = Field(10, ge=1)  # per scenario and difficulty
    difficulties: list[str] = ["easy", "medium", "hard"]
    slip: float = Field(0.1, ge=0, le=1)  # wheel slip in every trial, moderate
    # shares of trials with one challenge each; the rest are nominal
    share_unseen_lighting: float = Field(0.2, ge=0, le=1)
    share_obstacles: float = Field(0.2, ge=0, le=1)
    share_active_init: float = Field(0.2, ge=0, le=1)
    unseen_lighting: list[str] = ["noon", "dusk", "overcast"]
    obstacles: int = Field(3, ge=1)  # novel obstacles placed on the route in an obstacle trial
    active_init_offset_m: tuple[float, float] = (2.0, 6.0)  # start this far beside the route's start
    time_per_metre_s: float = Field(3.0, gt=0)  # time limit: this per metre of route, plus slack
    time_slack_s: float = Field(60.0, ge=0)
    bootstrap: int = Field(2000, ge=100)  # resamples of the paired intervals
    # trial spec 2: a goal is a place the data saw, a frame within this distance and heading of the
    # goal pose (a route is drawn again until its goal is); None: any goal on the paths (spec 1)
    goal_seen_m: float | None = Field(1.0, gt=0)
    goal_seen_rad: float = Field(0.5, gt=0)
