"""The protocols each kind of component implements.

Conventions, everywhere in scaleframe:

- images are ``uint8`` RGB, ``[H, W, 3]`` for one frame and ``[B, H, W, 3]`` for a batch (torch
  tensors or numpy arrays where noted); encoders map pixels to [-1, 1] themselves;
- latents are ``torch.float32 [B, D]`` (``D`` = ``Encoder.latent_dim``, 128 by default);
- actions are ``float32 [B, 2]``: linear velocity v in m/s and angular velocity w in rad/s;
- affordance codes u are ``float32 [B, U]`` with a standard normal prior (U = 64 by default);
- poses are ``(x, y, yaw)`` in metres and radians, world frame, yaw counter-clockwise from +x.

These are structural (``typing.Protocol``): a class implements one by having the methods, no
inheritance needed. ``runtime_checkable`` lets tests check a built component with ``isinstance``.

The second half of this page is the **training contract** (Algorithm 1): :class:`TrainsItself`
for a component that brings its own training for a stage, and what the default stages ask of a
component that does not (:class:`CodeCachingEncoder`, :class:`IQLValue`,
:class:`TrainableAffordance`; :class:`GoalHorizon`, :class:`LatentSized`, :class:`FitsInSteps`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

import numpy as np
import torch

# what a controller may offer beyond :class:`Controller`, declared in a module of its own so
# that the configuration, which the interfaces refer to, can check for it too
from scaleframe.controller_extras import ClearsCommands as ClearsCommands
from scaleframe.controller_extras import ModelsGround as ModelsGround
from scaleframe.controller_extras import TakesPoseSource as TakesPoseSource
from scaleframe.kinds import missing_members as missing_members

if TYPE_CHECKING:
    from pathlib import Path

    from scaleframe.config import Config
    from scaleframe.training.config import TrainConfig
    from scaleframe.training.control import Interrupt, StepCallback

_T = TypeVar("_T")


@runtime_checkable
class Encoder(Protocol):
    """Maps camera frames to latents z (SCALE: VQ-VAE trunk + head, Sec. III-A)."""

    latent_dim: int  # D
    image_size: int  # the square frames it reads, H = W (a bundle refuses frames of another size)

    def encode(self, rgb: torch.Tensor) -> torch.Tensor:
        """``uint8 [B, H, W, 3]`` RGB -> ``float32 [B, D]`` latents z_t."""
        ...


@runtime_checkable
class ValueFunction(Protocol):
    """Goal-conditioned value V(z_t, z_g) (SCALE: IQL, Eq. 1-2).

    Values are negative step counts to the goal under the paper's reward (-1 per step), so
    -V is a temporal distance; localization, map edges and arrival all threshold V.
    """

    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        """``z, z_goal: float32 [B, D]`` -> ``float32 [B]``."""
        ...


@runtime_checkable
class Policy(Protocol):
    """Goal-conditioned policy pi(a | z_t, z_g) (SCALE: AWR, Eq. 3)."""

    def act(self, z: torch.Tensor, z_goal: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """``z, z_goal: float32 [B, D]`` -> actions ``float32 [B, 2]`` (v m/s, w rad/s)."""
        ...


@runtime_checkable
class AffordanceModel(Protocol):
    """Imagines reachable future latents: psi(z' | h_t, u) with u ~ N(0, I) (Eq. 4-5).

    ``history`` is the last H latents ``float32 [B, H, D]``, oldest first (H = ``history_len``;
    a model without a GRU uses only the last one).
    """

    code_dim: int  # U
    history_len: int  # H

    def imagine(self, history: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """One step: ``history [B, H, D]``, ``u [B, U]`` -> subgoal latent z' ``[B, D]``."""
        ...

    def rollout(self, history: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """Recursive rollout (Alg. 2): ``history [B, H, D]``, ``codes [B, K, U]`` ->
        subgoals ``[B, K, D]``, each step's subgoal appended to the history of the next."""
        ...

    def prior_log_prob(self, u: torch.Tensor) -> torch.Tensor:
        """log N(u; 0, I) summed over the code: ``[..., U]`` -> ``[...]``."""
        ...


@runtime_checkable
class NoveltyEstimator(Protocol):
    """Scores how unfamiliar a latent is; high = novel (SCALE: RND, Sec. III-C).

    Fitted once on frozen latents of the training data (stage 3); it must be deterministic
    afterwards. Its state goes into the bundle via ``state_dict`` / ``load_state_dict`` (tensors
    only, no pickle).
    """

    def fit(self, latents: torch.Tensor, generator: torch.Generator | None = None) -> dict[str, float]:
        """Fit on ``float32 [N, D]`` training latents; returns metrics (e.g. final loss)."""
        ...

    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        """``float32 [B, D]`` -> ``float32 [B]``, larger for less familiar latents.

        The scale matters: recovery adds ``recovery.weight_novelty`` (1) times this value, as it
        is, to the cost of a plan, beside ``-0.2 log p(u)`` summed over the K = 4 steps (about
        50-75 for likely codes) and the reach hinges (steps of V). The default RND scores the
        latents it was fitted on about 10-50 (the shipped garden map's nodes: 14-33 from the 10th
        to the 90th percentile, median 22) and latents one standard deviation away from them
        about 150. Return values of that order, tens on familiar latents and more on unfamiliar
        ones, or say in the estimator's docs which ``recovery.weight_novelty`` to set; an
        estimator whose median on the latents it was fitted on is below 0.1 or above 1000 is
        named with the weight that would bring it to this scale when it is fitted at start-up
        (:func:`scaleframe.navigation.recovery.novelty_scale_warning`).
        """
        ...

    def state_dict(self) -> dict[str, torch.Tensor]: ...

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> Any: ...


#: A batched cost over affordance-code sequences: ``float32 [N, K, U]`` -> ``float32 [N]``.
CostFunction = Callable[[torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class Plan:
    """What a planner returns.

    codes:           ``float32 [K, U]``, the chosen sequence u_{1:K}.
    cost:            its cost under the cost function.
    candidate_codes: ``float32 [N, K, U]``, the samples of the last iteration.
    candidate_costs: ``float32 [N]``, their costs.
    """

    codes: torch.Tensor
    cost: float
    candidate_codes: torch.Tensor
    candidate_costs: torch.Tensor


@runtime_checkable
class Planner(Protocol):
    """Optimises a sequence of affordance codes under a cost (SCALE: MPPI, Alg. 2 lines 2-7).

    The planner knows nothing of images or maps: the recovery loop builds ``cost`` from the
    affordance model, the novelty estimator and the value function, and calls it with whole
    batches of candidates. ``warm_start`` (``[K, U]`` or None) is the previous step's plan,
    shifted by one step.
    """

    def plan(
        self,
        cost: CostFunction,
        horizon: int,
        code_dim: int,
        generator: torch.Generator,
        warm_start: torch.Tensor | None = None,
    ) -> Plan:
        """Return the best :class:`Plan` found for ``cost``."""
        ...


@dataclass(frozen=True)
class ControlInput:
    """What the navigator hands the local controller for one frame.

    rgb:      ``uint8 [S, S, 3]``, the current frame.
    z:        ``float32 [D]``, its latent (the bundle's encoder).
    odom:     ``(x, y, yaw)``, the robot's wheel odometry (its own frame, drifting), or None when the
              world gives none.
    ahead:    ``float32 [K, D]``, latents of the route's next nodes, the node the robot is at first;
              on the final approach ``[z_goal]`` alone.
    ahead_ids: ``int64 [K]``, their map node ids (-1 for the goal image on the final approach): a
              controller that keeps state per node (estimates fused over frames) keys it by these.
    ahead_odom, ahead_trajectory: ``float [K, 3]`` and ``int64 [K]``, the nodes' odometry poses
              and trajectories in the map (consecutive nodes of one trajectory: their relative
              pose is what the robot's odometry measured when it drove there); None on the final
              approach.
    goal_latent: ``float32 [D]``, the goal image's latent, and ``goal_node`` the map node it was
              localized at (the route's last node).
    final:    True on the final approach to the goal image.
    model:    the bundle (:class:`DeployedModel`): V, the policy, the encoder.
    v_reached, lookahead: the navigation settings of a waypoint counted as reached by V and of the
              nodes ahead a waypoint may be (``[navigation]``), for a controller that uses them.
    ahead_pose: ``float [K, 3]``, the nodes' poses in the map's metric frame (its pose graph,
              across cross edges too), or None for a map without one and on the final approach.
    """

    rgb: np.ndarray
    z: torch.Tensor
    odom: tuple[float, float, float] | None
    ahead: torch.Tensor
    ahead_ids: np.ndarray
    ahead_odom: np.ndarray | None
    ahead_trajectory: np.ndarray | None
    goal_latent: torch.Tensor | None
    goal_node: int | None
    final: bool
    model: DeployedModel
    v_reached: float
    lookahead: int
    ahead_pose: np.ndarray | None = None

    def at_goal_node(self, k: int) -> bool:
        """Whether ``ahead[k]`` is the goal node (the goal image is then the better target)."""
        return self.goal_node is not None and int(self.ahead_ids[k]) == self.goal_node


@dataclass(frozen=True)
class ControlOutput:
    """The controller's decision: ``action`` ``float32 [2]`` (v m/s, w rad/s) and ``target``, the
    index in ``ControlInput.ahead`` of the node it drives toward (the navigator's waypoint, whose
    time budget it keeps); ``info``: numbers for the run's record (e.g. the estimated target pose);
    ``at_goal``: the controller's own estimate puts the goal image here (the navigator then counts
    the robot arrived, as when V says so)."""

    action: np.ndarray
    target: int
    info: dict[str, float] | None = None
    at_goal: bool = False


@runtime_checkable
class Controller(Protocol):
    """The local controller: turns the route into motion, one action per frame.

    It sees the current frame (pixels, latent, odometry) and the route's next nodes
    (:class:`ControlInput`) and returns an action and the node it drives toward
    (:class:`ControlOutput`); it must reach waypoints one to a few nodes ahead, including ones
    that need a turn on the spot, and not drive into what it can see. ``horizon`` is how many
    route nodes it wants ahead (the navigator passes at most that many). ``reset`` forgets a trial.

    A controller with weights is trained in stage 4 of Algorithm 1 (:class:`TrainsItself`) and its
    ``state_dict`` is saved in the bundle (``controller.safetensors``); one without (the value
    function's own policy) has an empty ``state_dict``.

    A controller may also offer more, each declared as a protocol of its own: driving on poses
    given to it (:class:`TakesPoseSource`), a model of the ground the data drove on
    (:class:`ModelsGround`), and an obstacle check for recovery's commands (:class:`ClearsCommands`).
    """

    horizon: int

    def reset(self) -> None: ...

    def act(self, step: ControlInput) -> ControlOutput: ...

    def state_dict(self) -> dict[str, torch.Tensor]: ...

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> Any: ...


@runtime_checkable
class PlaceRecognizer(Protocol):
    """Place recognition: a descriptor of the place a frame shows, for matching frames to map nodes.

    ``describe`` maps ``uint8 [B, H, W, 3]`` RGB to ``float32 [B, descriptor_dim]``, each row of
    unit L2 norm, so that the dot product of two descriptors is their similarity (1: the same
    view). Frames of one place, seen from about the same heading, in any lighting, should be more
    similar than frames of different places. A recognizer with weights is trained in stage 5 of
    Algorithm 1 (:class:`TrainsItself`) from what a robot's log has (frames, odometry, time;
    never ground truth) and its ``state_dict`` is saved in the bundle (``place.safetensors``); one
    without weights has an empty ``state_dict``.
    """

    descriptor_dim: int

    def describe(self, rgb: torch.Tensor) -> torch.Tensor:
        """``uint8 [B, H, W, 3]`` RGB -> ``float32 [B, descriptor_dim]``, rows L2-normalised."""
        ...

    def state_dict(self) -> dict[str, torch.Tensor]: ...

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> Any: ...


# --------------------------------------------------------------------------------------------
# Deployment: the trained model as the navigator, localizer, map builder and recovery see it
# --------------------------------------------------------------------------------------------


@runtime_checkable
class DeployedModel(Protocol):
    """A trained model behind one small API: what deployment uses, and all it uses.

    :class:`scaleframe.bundle.Bundle` implements it from the four trained components (encoder,
    value function and policy, affordance model, novelty estimator); a test or a demo may stand
    in for it with anything that has these members. Calls run without gradients.

    latent_dim:  D, the size of a latent z (the encoder's).
    code_dim:    U, the size of an affordance code u (the affordance model's).
    history_len: H, the latents the affordance model reads, oldest first (1 for no history).
    image_size:  frames are ``uint8 [image_size, image_size, 3]`` RGB (the encoder's input).
    d_max:       the largest goal offset, in steps, the value function was trained on.
    v_min:       V of a goal nowhere near, ``-(d_max + 1)``: the floor of every value.
    place:       the place recognizer (:class:`PlaceRecognizer`), or None for a model without one;
                 ``describe`` then raises.
    """

    latent_dim: int
    code_dim: int
    history_len: int
    image_size: int
    d_max: int
    v_min: float
    place: PlaceRecognizer | None

    def encode(self, rgb: np.ndarray | torch.Tensor) -> torch.Tensor:
        """``uint8 [B, S, S, 3]`` RGB -> ``float32 [B, D]`` latents z_t."""
        ...

    def describe(self, rgb: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Place descriptors: ``uint8 [B, S, S, 3]`` RGB -> ``float32 [B, descriptor_dim]``, rows of
        unit norm (the place recognizer's); raises where ``place`` is None."""
        ...

    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        """V(z_t, z_g): ``[B, D], [B, D]`` -> ``float32 [B]``, about minus the steps between them."""
        ...

    def policy(self, z: torch.Tensor, z_goal: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """pi(a | z_t, z_g): ``[B, D], [B, D]`` -> ``float32 [B, 2]`` (v m/s, w rad/s)."""
        ...

    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        """``[B, D]`` -> ``float32 [B]``, larger for less familiar latents."""
        ...

    def rollout(self, history: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """psi rolled out: ``history [B, H, D]``, ``codes [B, K, U]`` -> subgoals ``[B, K, D]``."""
        ...

    def prior_log_prob(self, u: torch.Tensor) -> torch.Tensor:
        """log N(u; 0, I) summed over the code: ``[..., U]`` -> ``[...]``."""
        ...


@runtime_checkable
class ValueSettings(Protocol):
    """What the deployed model reads of a value function's settings (``[value]``)."""

    d_max: int  # the largest positive goal offset in steps; V_min = -(d_max + 1)


@runtime_checkable
class FitSettings(Protocol):
    """Settings of a component fitted by a number of update steps (a novelty estimator trained by
    gradient descent), for time estimates."""

    steps: int


@runtime_checkable
class FrameSettings(Protocol):
    """Settings of a component that sees square frames of one size (an encoder, a world)."""

    image_size: int  # frames are image_size x image_size RGB


@runtime_checkable
class WorldSettings(FrameSettings, Protocol):
    """What the core reads of any world's settings (``[world]``) before it builds the world."""

    control_rate_hz: float  # control steps per second


@runtime_checkable
class SimulatedWorldSettings(WorldSettings, Protocol):
    """Settings that fix a simulated world's layout: a dataset, bundle or map made in it records
    them, and an evaluation's cached assets are named after them."""

    world_seed: int  # a different layout of the same kind of place
    scale: float  # 1.0 = the scenario's full size


@runtime_checkable
class World(Protocol):
    """A place to drive: a gymnasium.Env plus what navigation needs (sim or real robot).

    Observation: ``{"rgb": uint8 [H, W, 3], "odom": float32 [3]}`` (odometry pose x, y, yaw).
    Action: ``float32 [2]`` (v m/s, w rad/s), clipped to ``action_space``.
    ``info`` of ``reset``/``step``: ``pose`` (ground truth, simulation only), ``collision`` (bool),
    ``geodesic_to_goal`` (m, simulation only, when a goal is set). Nothing learned may read the
    ground-truth fields.
    """

    control_rate_hz: float
    observation_space: Any
    action_space: Any

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]: ...

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]: ...

    def close(self) -> None: ...


@runtime_checkable
class SimulatedWorld(World, Protocol):
    """A World that can also render from any pose, for goal images and diagnostics."""

    def render_at(self, pose: tuple[float, float, float]) -> np.ndarray:
        """``uint8 [H, W, 3]`` from the robot's camera placed at ``pose``; the episode is untouched."""
        ...


# --------------------------------------------------------------------------------------------
# Evaluation: what an evaluation (and its diagnostics) may read from a simulated world
# --------------------------------------------------------------------------------------------

Pose = tuple[float, float, float]  # (x, y, yaw): metres and radians, world frame

#: the names a world may list in ``EvaluationWorld.ground_truth``
GROUND_TRUTH = frozenset({"pose", "paths", "occupancy", "movers"})


@runtime_checkable
class Route(Protocol):
    """A route on the world's path network, from a start pose to a goal pose."""

    start: Pose
    goal: Pose
    length: float  # m along the route (geodesic on the paths)
    waypoints: np.ndarray  # float64 [N, 2], x, y in m, start to goal


@runtime_checkable
class PathNetwork(Protocol):
    """The world's occupancy grid: boolean cells, row = y and column = x, for sampling poses."""

    free: np.ndarray  # bool [R, C]: the robot's centre fits here
    paths: np.ndarray  # bool [R, C]: on the drivable path network (the data's roads)

    def to_world(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Cell indices -> ``float64 [N, 2]`` x, y (m) of the cells' centres."""
        ...

    def is_free(self, xy: Any) -> bool: ...

    def on_path(self, xy: Any) -> bool: ...


@runtime_checkable
class EvaluationWorld(SimulatedWorld, Protocol):
    """A simulated world an evaluation can judge trials in: ground truth and the means to set
    trials up. Nothing learned may read any of it; the evaluation, its judge and its diagnostic
    rows may.

    Reset options an evaluation passes (all optional): ``start`` and ``goal`` (poses),
    ``difficulty`` ("easy", "medium", "hard": sample a start and goal on the paths whose route
    length lies in the band, the paper's < 50, 50-150, 150-200 m scaled with the world, and leave
    it in ``route``), ``start_off_path`` (sample a start off the paths), ``lighting`` (a preset
    name), ``slip`` (0-1), ``obstacles`` (a count of novel obstacles placed on the route),
    ``max_steps`` (this episode's time limit in control steps, after which a step truncates: a
    trial sets its own).
    ``info`` of ``step`` has ``pose`` (ground truth, ``float [3]``), ``collision`` (bool) and,
    with a goal, ``geodesic_to_goal`` (m around the obstacles); ``left_world`` (bool) when the
    robot left the ground; on a collision, optionally ``collided_with`` (a short name of what it
    hit, e.g. "bus", "pedestrian", "obstacle", "scenery"), which a trial's row keeps.
    """

    scenario: str  # the layout's name, e.g. "garden"
    goal: Pose | None  # the episode's goal, set by reset (``goal`` or the sampled route's)
    goal_radius: float  # m: a trial succeeds within it of the goal (the reward's radius too)
    route: Route | None  # the route reset sampled (``difficulty``), else None
    grid: PathNetwork  # the static layout's
    #: what of the ground truth the world lets an evaluation's diagnostic rows read, by name
    #: (:data:`GROUND_TRUTH`): ``"pose"`` (``pose()``, ``goal``), ``"paths"`` (``grid``),
    #: ``"occupancy"`` (``occupancy``) and ``"movers"`` (a world with moving things that is also a
    #: :class:`MovingThings`); an oracle refuses a world that does not declare what it reads
    ground_truth: frozenset[str]

    @property
    def occupancy(self) -> PathNetwork:
        """The current episode's occupancy: ``grid`` with the episode's novel obstacles
        (reset option ``obstacles``) blocked too, the robot's radius inflated as in ``grid``."""
        ...

    def pose(self) -> Pose:
        """The robot's ground-truth pose now."""
        ...

    def unseen_condition_frames(self, data_poses: np.ndarray, seen_lighting: list[str], count: int,
                                seed: int, lighting: str, min_distance: float) -> dict[str, np.ndarray]:
        """Frames of conditions a dataset never showed, each set ``uint8 [N, S, S, 3]``, by name:
        ``lighting`` (the data's places, ``data_poses [M, 3]``, under that unseen preset),
        ``"obstacles"`` (a seen lighting, a novel obstacle in view) and ``"unvisited"`` (off-path
        places at least ``min_distance`` m from every pose of the data); ``seen_lighting``: the
        data's presets. The episode is reset on the way."""
        ...


@runtime_checkable
class MovingThings(Protocol):
    """An evaluation world whose moving things (vehicles, pedestrians) keep to known paths: the
    ground truth ``"movers"``, which the geometric driver of the ``oracle-drive`` row gives way by."""

    def movers(self, ahead_s: Sequence[float]) -> np.ndarray:
        """Where the moving things will be ``ahead_s`` seconds from now: ``float [T, K, 5]``
        (x, y, yaw, half length, half width) of their footprints."""
        ...


@runtime_checkable
class BehaviourPolicy(Protocol):
    """A world's own driver for data collection (a simulated teleoperator); one drives one whole
    recording of ``scaleframe collect`` (:mod:`scaleframe.data.collect`)."""

    def start_pose(self) -> tuple[float, float, float]:
        """Where the recording starts (passed to ``reset(options={"start": ...})``)."""
        ...

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        """``float32 [2]`` (v, w) for this step; it may read ground truth in ``info``. After a step
        whose ``info["collision"]`` is true it backs off and goes back to its drive by itself: the
        collection steps it on, unrecorded, until a step ends with the chassis clear."""
        ...

    def crash_after(self, seconds: float | None) -> None:
        """Head for the nearest obstacle ``seconds`` from now and drive into it (a collision
        chunk); None calls off a crash that has not happened yet."""
        ...


@runtime_checkable
class CollectingWorld(SimulatedWorld, Protocol):
    """A simulated world that can drive itself to collect offline data (``scaleframe collect``).

    A collection resets it once per recording and steps it on through all of the recording's
    chunks, so its odometry must never be reset but by ``reset``. Optionally, a world that can step
    without rendering has a bool attribute ``render_frames`` (step and reset leave ``obs["rgb"]``
    as it was while it is False, changing nothing else) and ``observe()`` (the current observation,
    rendered now): a resumed collection then re-drives the chunks it has written without the camera.
    """

    #: the lighting presets a collection records in, one recording each
    data_lighting: tuple[str, ...]

    def behaviour_policy(self, rng: np.random.Generator) -> BehaviourPolicy:
        """A fresh behaviour policy for one whole recording, driven as the world's own settings
        say; all its randomness comes from ``rng``."""
        ...

    def dataset_attrs(self) -> dict[str, Any]:
        """The dataset's root attributes: ``scenario``, ``world_seed``, ``rate_hz``, ``image_size``
        ([H, W]), ``camera_fov_deg`` (horizontal), ``v_max``, ``w_max``."""
        ...


# --------------------------------------------------------------------------------------------
# Training (Algorithm 1): what the driver, ``scaleframe.training.driver.train``, asks of a component
# --------------------------------------------------------------------------------------------


class StageRun(Protocol):
    """What a stage receives of its training run (:class:`scaleframe.training.run.TrainingRun` is the
    one the driver makes); :meth:`TrainsItself.train_stage` says what each member is for."""

    config: Config
    components: dict[str, Any]
    train_data: Any
    heldout_data: Any | None
    out: Path
    resume: bool
    show_progress: bool
    callback: StepCallback | None
    interrupt: Interrupt
    timings: dict[str, dict[str, float]]

    @property
    def train(self) -> TrainConfig:
        """The ``[train]`` section of the config."""
        ...

    def generator(self, stage: int) -> torch.Generator:
        ...

    def checkpoint_path(self, stage: int, part: str = "") -> Path:
        ...

    def log_dir(self) -> Path | None:
        ...

    def label(self, kind: str) -> str:
        ...

    def require(self, kind: str, protocol: type[_T], by: str, module: bool = True) -> _T:
        ...


@runtime_checkable
class TrainsItself(Protocol):
    """A component that brings its own training for one or more stages of Algorithm 1.

    For each stage the driver asks, in this order, the components that may own it
    (``scaleframe.training.driver.STAGE_OWNERS``):

    =====  ==========================  ===================================================
    stage  asked, in order             default when none trains it
    =====  ==========================  ===================================================
    1      encoder                     nothing: the encoder has no pretraining
    2      value, then encoder         IQL (Eq. 1-3) + affordance (Eq. 4) on cached codes:
                                       :class:`CodeCachingEncoder`, :class:`IQLValue`,
                                       :class:`TrainableAffordance`
    3      novelty                     ``NoveltyEstimator.fit`` on the encoder's latents
    4      controller                  nothing, for a controller without weights (the value
                                       function's policy); one with weights trains itself
    5      place                       nothing, for a place recognizer without weights; one
                                       with weights trains itself
    =====  ==========================  ===================================================

    Built-in examples: the VQ-VAE's stage 1 (``plugins/encoders/vqvae.py``), the conv encoder's
    end-to-end stage 2 (``plugins/encoders/conv.py``), ViNG's regression stage 2
    (``plugins/values/ving.py``).
    """

    def train_stage(self, stage: int, run: StageRun) -> dict[str, float] | None:
        """Train ``stage`` (1 to 5) of ``run``, or return ``None`` to leave it to the next in line.

        ``run`` (:class:`StageRun`, a :class:`scaleframe.training.run.TrainingRun`) carries everything a
        stage reads:

        - ``run.config``: the resolved config; ``run.config[kind].config`` is a component's own
          settings, ``run.train`` the ``[train]`` section (steps, batch size, lr, checkpoints);
        - ``run.components``: the built ``encoder``, ``value``, ``affordance``, ``novelty``, ``controller``
          and ``place``,
          trained in place (earlier stages' weights are already loaded);
        - ``run.train_data`` / ``run.heldout_data``: the data split (an ``OfflineDataset``:
          ``rgb`` uint8 ``[N, H, W, 3]``, ``actions``, ``collisions``, ``odom``, ``trajectories``;
          held-out may be ``None``). Nothing learned may read ground truth (``load_gt_pose``);
        - ``run.generator(stage)``: the stage's random stream, from the config seed;
        - ``run.out``: the bundle folder (for extra files such as ``reconstructions.png``);
        - checkpointing: ``run.checkpoint_path(stage)``, ``run.resume``, ``run.interrupt``,
          ``run.callback``, ``run.show_progress`` and ``run.timings`` — all handled for you by
          :func:`scaleframe.training.loop.stage_loop` (AdamW, checkpoint every
          ``train.checkpoint_every``, resume, progress bar, Ctrl-C, timing);
        - ``run.require(kind, Protocol, by)``: another component, checked against a protocol here.

        Return the stage's metrics (a dict of floats, keys prefixed ``stage{N}_``; possibly empty)
        when this component trained the stage: they go into the bundle's ``metrics.json``. After
        the stage the driver writes the weights of the kinds the stage produces (stage 1: encoder;
        2: encoder, value, affordance; 3: novelty; 4: controller; 5: place) from their
        ``state_dict``; leave the modules in eval mode. The same config, seed and data must give the same weights.
        """
        ...


@runtime_checkable
class CodeCachingEncoder(Encoder, Protocol):
    """What the default stage 2 (and ViNG's) asks of the encoder, besides being a ``torch.nn.Module``.

    The encoder splits into a frozen part, computed once per dataset frame and cached, and a part
    that Q's gradient fine-tunes: ``encode(rgb) == latent_from_codes(codes(rgb))``. An encoder with
    no frozen part returns its checked pixels from ``codes`` (the conv encoder does).
    """

    def codes(self, rgb: torch.Tensor) -> torch.Tensor:
        """The frozen part, without gradient: ``uint8 [B, H, W, 3]`` -> any tensor ``[B, ...]``."""
        ...

    def latent_from_codes(self, codes: torch.Tensor) -> torch.Tensor:
        """The fine-tuned part, with its graph: ``codes [B, ...]`` -> ``float32 [B, D]``."""
        ...

    def finetune_parameters(self) -> list[torch.nn.Parameter]:
        """What the gradient of Q trains in stage 2 (Algorithm 1, line 6)."""
        ...


@runtime_checkable
class GoalHorizon(Protocol):
    """A value function trained on relabelled goals: goals up to ``d_max`` steps ahead on the same
    trajectory are positives, goals beyond (or on another trajectory) negatives (``scaleframe.data``)."""

    d_max: int  # steps


@runtime_checkable
class IQLValue(ValueFunction, GoalHorizon, Protocol):
    """What the default stage 2 asks of the value function, besides being a ``torch.nn.Module``."""

    n_step: int  # real rewards in Q's target before bootstrapping from V (1: Eq. 1 as printed)
    gamma: float  # the discount

    def loss(self, z_t: torch.Tensor, z_g: torch.Tensor, z_next: torch.Tensor, action: torch.Tensor,
             reward: torch.Tensor, terminal: torch.Tensor, negative: torch.Tensor,
             discount: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """The scalar loss of one batch and its metrics (Eq. 1-3). ``z_t``, ``z_g`` ``[B, D]`` carry
        the encoder's graph (only Q may use them undetached); ``z_next`` is ``n_step`` steps ahead
        (or fewer, ``discount`` = gamma^steps per sample, when ``n_step > 1``); ``action [B, 2]``,
        ``reward``, ``terminal`` (float 0/1) and ``negative`` (bool) are ``[B]``."""
        ...

    def trainable_parameters(self) -> list[torch.nn.Parameter]:
        """What the optimiser trains (not the target networks)."""
        ...

    def soft_update_targets(self) -> None:
        """Called after every optimiser step (Algorithm 1, line 7)."""
        ...


@runtime_checkable
class TrainableAffordance(AffordanceModel, Protocol):
    """What the default stage 2 asks of the affordance model, besides being a ``torch.nn.Module``
    (all its ``parameters()`` are trained). A batch carries the last ``history_len`` latents."""

    def loss(self, history: torch.Tensor, z_target: torch.Tensor, mask: torch.Tensor,
             generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """Eq. 4 on detached latents: ``history [B, H, D]``, the goal latent ``z_target [B, D]``
        (reachable within d_max), ``mask [B]`` bool (the positives); returns (loss, metrics)."""
        ...


@runtime_checkable
class LatentSized(Protocol):
    """A value function, affordance model or novelty estimator built for one latent size says so;
    the driver refuses a mismatch with ``Encoder.latent_dim`` before training (one that reads any
    size, such as ``examples/knn-novelty``, leaves it out)."""

    latent_dim: int  # D


@runtime_checkable
class FitsInSteps(Protocol):
    """A novelty estimator whose ``fit`` runs a number of updates; stage 3 reports their rate
    (``metrics.json`` timings, and ``scaleframe eval``'s time estimates). Optional."""

    fit_steps: int


