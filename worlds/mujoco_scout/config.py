"""Settings of a MuJoCo Scout-mini world, shared by the three scenarios."""

from __future__ import annotations

from typing import Any, ClassVar, Literal, get_args

from pydantic import ConfigDict, Field, ValidationError

from scaleframe.components import ComponentConfig
from scaleframe.errors import ConfigError
from scaleframe.retired import RetiringSettings

Lighting = Literal["morning", "afternoon", "noon", "dusk", "overcast"]
LIGHTINGS: tuple[str, ...] = get_args(Lighting)
#: the presets of the offline data: a collection records one continuous drive in each; the others
#: are unseen, for evaluation
DATA_LIGHTING: tuple[str, ...] = ("morning", "afternoon")
Scenario = Literal["garden", "office_park", "plaza"]
SCENARIOS: tuple[str, ...] = get_args(Scenario)


class BehaviourConfig(RetiringSettings):
    """How the simulated teleoperator drives when collecting data (``behaviour.py``)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    speed_range: tuple[float, float] = (0.6, 1.3)  # m/s, cruise speed, drawn anew every 40-110 s of a drive
    lookahead_m: float = Field(1.5, gt=0)
    heading_gain: float = Field(1.8, gt=0)  # rad/s per rad of heading error
    steer_noise: float = Field(0.25, ge=0)  # rad/s, std of the OU noise on the steering
    noise_tau_s: float = Field(1.5, gt=0)
    excursion_per_min: float = Field(1.5, ge=0)  # leaves the path and comes back
    excursion_m: tuple[float, float] = (2.0, 5.0)
    sharp_turn_per_min: float = Field(1.0, ge=0)
    reverse_per_min: float = Field(0.5, ge=0)
    # "tour": a recording drives the world's tour of its paths, which drives every segment once
    # each way, from its start and lap after lap (so a recording long enough covers the network
    # both ways in its lighting); "random": shortest routes between random points of the paths, at
    # least min_leg_m apart
    route: Literal["tour", "random"] = "tour"
    min_leg_m: float = Field(20.0, gt=0)  # shortest random route leg at scale 1
    # m/s: the least pace the drive keeps along the tour: it holds back its excursions, turns and
    # reversals while it is behind it, so a recording of T seconds drives about tour_speed * T m of
    # the tour or more; below the slowest cruise speed, to leave room for the events
    tour_speed: float = Field(0.45, gt=0)
    junction_uturn: float = Field(0.3, ge=0, le=1)  # share of junctions where the tour turns around

    #: settings no longer read: (their old default, what replaced them); a config or bundle written
    #: before still loads with the old default, another value is refused
    retired_section: ClassVar[str] = "world.behaviour"
    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {
        "tour_overlap_m": (12.0, "a collection's trajectories are chunks of one continuous drive per lighting, "
                                 "which need no overlap"),
    }



class ScoutWorldConfig(ComponentConfig):
    """One scenario of the simulated Scout mini; every field can be set with ``--set world.X=``.

    ``lighting``, ``slip`` and ``actuator_noise`` are the defaults of each episode; a reset may
    override them through ``options`` without recompiling the model.
    """

    scale: float = Field(1.0, gt=0.0, le=2.0)  # 1.0 = the paper's sizes; 0.2 for fast tests
    world_seed: int = Field(0, ge=0)  # a different layout of the same kind of place
    lighting: Lighting = "afternoon"  # morning / afternoon are the data; the others evaluate
    image_size: int = Field(64, ge=16, le=1024)  # square frames, pixels a side
    slip: float = Field(0.0, ge=0.0, le=1.0)  # share of commanded motion lost to wheel slip
    actuator_noise: float = Field(0.0, ge=0.0, le=1.0)  # std of wheel speed error / command
    odom_noise: float = Field(0.01, ge=0.0, le=1.0)  # std of encoder error / wheel speed
    control_rate_hz: float = Field(5.0, gt=0.0, le=50.0)
    physics_dt: float = Field(0.02, gt=0.0, le=0.05)  # s per mj_step; substeps = 1/(rate*dt)
    max_steps: int = Field(1000, ge=1)  # truncation of an episode, in control steps
    goal_radius: float = Field(1.0, gt=0.0)  # m; Habitat ImageNav counts success within 1 m
    pedestrians: int = Field(4, ge=0, le=16)  # walkers in office_park and plaza
    shuttle: bool = True  # the shuttle bus on its loop (office_park and plaza)
    obstacle_pool: int = Field(9, ge=0, le=30)  # hidden novel obstacles a reset can place
    # the simulated teleoperator of `scaleframe collect` (an old config's [collect.behaviour])
    behaviour: BehaviourConfig = BehaviourConfig()


def config_from_kwargs(config: ScoutWorldConfig | None, kwargs: dict[str, Any]
                       ) -> ScoutWorldConfig:
    """A config from gymnasium keyword settings; a bad value is one-line ConfigError."""
    base = config.model_dump() if config is not None else {}
    base.update(kwargs)
    try:
        return ScoutWorldConfig(**base)
    except ValidationError as exc:
        raise config_error(exc) from None


def config_error(exc: ValidationError, prefix: str = "world") -> ConfigError:
    """The first pydantic error as one line: the field, what came, what is expected."""
    err = exc.errors()[0]
    field = ".".join([prefix, *map(str, err["loc"])])
    if err["type"] == "extra_forbidden":
        known = ", ".join(ScoutWorldConfig.model_fields)
        return ConfigError(f"unknown setting {field}; valid settings: {known}")
    return ConfigError(f"{field}: got {err.get('input')!r}: {err['msg'].lower()}; "
                       f"{_fix(str(err['loc'][0]))}")


def _fix(name: str) -> str:
    if name == "lighting":
        return f"use one of {', '.join(LIGHTINGS)}"
    field = ScoutWorldConfig.model_fields.get(name)
    default = field.default if field is not None else None
    return f"set a valid value (default {default!r})"
