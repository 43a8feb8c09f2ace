"""The ``policy`` controller: the value function's own policy drives toward a waypoint V picks.

This is how the paper drives (SCALE's AWR policy pi(a | z_t, z_g) on the IQL critic; ViNG's
value component brings its waypoint controller as its policy): the waypoint is the first of the
next ``navigation.lookahead`` route nodes that V does not yet count as reached
(``V(z_t, z_wp) < navigation.v_reached``), and the policy is asked for the action toward it
(toward the goal image itself when the waypoint is the goal node, and on the final approach).
"""

from __future__ import annotations

import numpy as np
import torch

from scaleframe.components import ComponentConfig
from scaleframe.interfaces import ControlInput, ControlOutput


class PolicyControllerConfig(ComponentConfig):
    """No settings of its own: ``navigation.v_reached`` and ``navigation.lookahead`` pick the waypoint."""


class PolicyController:
    """pi(a | z_t, z_waypoint) from the bundle's value component; no weights of its own."""

    def __init__(self, config: PolicyControllerConfig | None = None) -> None:
        self.config = config or PolicyControllerConfig()
        self.horizon = 64  # more than any navigation.lookahead a config sets

    def reset(self) -> None:
        pass

    @torch.no_grad()
    def act(self, step: ControlInput) -> ControlOutput:
        model = step.model
        if step.final:
            action = model.policy(step.z[None], step.ahead[:1])[0]
            return ControlOutput(action.numpy().astype(np.float32), 0)
        last = len(step.ahead) - 1
        pick = list(range(1, min(len(step.ahead), 1 + step.lookahead))) or [last]
        targets = step.ahead[pick]
        reached = model.value(step.z[None].expand(len(pick), -1), targets) >= step.v_reached
        k = next((i for i, r in zip(pick, reached.tolist(), strict=True) if not r), pick[-1])
        goal = step.ahead[k][None] if step.goal_latent is None or not step.at_goal_node(k) else step.goal_latent[None]
        action = model.policy(step.z[None], goal)[0]
        return ControlOutput(action.numpy().astype(np.float32), k)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        if state:
            raise RuntimeError(f"the policy controller has no weights, got {sorted(state)[:3]}")
