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
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch


@runtime_checkable
class Encoder(Protocol):
    """Maps camera frames to latents z (SCALE: VQ-VAE trunk + head, Sec. III-A)."""

    latent_dim: int  # D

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
        """``float32 [B, D]`` -> ``float32 [B]``, larger for less familiar latents."""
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


@runtime_checkable
class BehaviourPolicy(Protocol):
    """A world's own driver for data collection (a simulated teleoperator)."""

    def start_pose(self) -> tuple[float, float, float]:
        """Where the trajectory starts (passed to ``reset(options={"start": ...})``)."""
        ...

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        """``float32 [2]`` (v, w) for this step; it may read ground truth in ``info``."""
        ...


@runtime_checkable
class CollectingWorld(SimulatedWorld, Protocol):
    """A simulated world that can drive itself to collect offline data (``scaleframe collect``)."""

    def behaviour_policy(self, rng: np.random.Generator, config: Any, collide: bool,
                         duration_s: float) -> BehaviourPolicy:
        """A fresh behaviour policy for one trajectory; ``config`` is a
        :class:`scaleframe.data.collect.BehaviourConfig`; ``collide``: end in a collision."""
        ...

    def dataset_attrs(self) -> dict[str, Any]:
        """The dataset's root attributes: ``scenario``, ``world_seed``, ``rate_hz``, ``image_size``
        ([H, W]), ``camera_fov_deg`` (horizontal), ``v_max``, ``w_max``."""
        ...
