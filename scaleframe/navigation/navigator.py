"""The deployment's decisions: localize, route, drive toward the next waypoint, recover when lost.

:class:`Navigator` decides one action per frame (Algorithm 2 around the topological map) from a
:class:`scaleframe.interfaces.DeployedModel`; :func:`scaleframe.navigation.trial.run_trial`
drives a world with it.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from scaleframe.interfaces import DeployedModel
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.localization import BeliefTracker, Localization, Localizer, best_of
from scaleframe.navigation.recovery import Recovery, RecoveryStep
from scaleframe.navigation.routing import RouteField, route_field
from scaleframe.navigation.topological_map import TopologicalMap


@dataclass
class Decision:
    """What the navigator decided for one frame."""

    action: np.ndarray  # float32 [2]
    mode: str  # "navigate", "recover" or "arrived"
    localization: Localization
    waypoint: int | None
    route: tuple[int, ...]
    recovered: bool = False
    recovery: RecoveryStep | None = None
    value_to_goal: float = float("nan")


class Navigator:
    """Topological navigation with SCALE's localization recovery (or without, like ReViND/ViNG)."""

    def __init__(self, model: DeployedModel, tmap: TopologicalMap, config: NavigationConfig,
                 recovery: Recovery | None) -> None:
        self.model, self.map, self.config, self.recovery = model, tmap, config, recovery
        self.localizer = Localizer(tmap, model, config)
        self.tracker = BeliefTracker(self.localizer) if config.localization == "bayes" else None
        self.history: deque[torch.Tensor] = deque(maxlen=max(1, int(model.history_len)))
        self.last_node: int | None = None
        self.lost = False
        self.field: RouteField | None = None
        self.z_goal: torch.Tensor | None = None
        self.goal_node: int | None = None
        self.novelty_threshold = novelty_threshold(model, tmap, config)
        self.recent_novelty: deque[float] = deque(maxlen=config.lost_novelty_frames)

    def reset(self) -> None:
        self.history.clear()
        self.recent_novelty.clear()
        self.last_node, self.lost = None, False
        if self.tracker is not None:
            self.tracker.reset()
        if self.recovery is not None:
            self.recovery.reset()

    @torch.no_grad()
    def set_goal(self, goal_rgb: np.ndarray, goal_node: int | None = None) -> Localization:
        """Localize the goal image on the map (globally) and route every node toward it;
        ``goal_node`` overrides the goal's localization (a diagnostic that knows the goal's node)."""
        self.z_goal = self.model.encode(goal_rgb[None])[0]
        loc = self.localizer.localize(self.z_goal, None)
        if goal_node is not None:
            value = float(self.localizer.values(self.z_goal, np.array([goal_node]))[0])
            loc = Localization(int(goal_node), value, False, "given")
        self.goal_node = loc.node
        self.field = route_field(self.map, loc.node)
        return loc

    def localize(self, z_t: torch.Tensor) -> Localization:
        """Where frame latent ``z_t`` is on the map (the belief's mode, or the window's best);
        a diagnostic that knows the robot's node overrides this."""
        if self.tracker is not None:
            return self.tracker.localize(z_t)
        return self.localizer.localize(z_t, self.last_node)

    def route_from(self, node: int, limit: int = 50) -> tuple[int, ...]:
        """The next ``limit`` nodes of the route from ``node`` (the whole route is never needed)."""
        return tuple(self.field.route(node, limit)) if self.field is not None else (node,)

    @torch.no_grad()
    def planned_route(self, rgb: np.ndarray, limit: int = 50) -> tuple[int, ...]:
        """The route from where ``rgb`` localizes (globally) to the goal node."""
        loc = self.localizer.localize(self.model.encode(rgb[None])[0], None)
        return self.route_from(loc.node, limit)

    @torch.no_grad()
    def routable_node(self, z_t: torch.Tensor, loc: Localization) -> int:
        """The node to route from: the localized one, or, when no route leads from it to the goal,
        the best node V still counts as here (V >= V_loc) among the window and the latent
        neighbours that has a route (one trajectory's nodes may lead nowhere near the goal while
        another trajectory's nodes of the same place do)."""
        assert self.field is not None
        if self.field.reachable(loc.node):
            return loc.node
        cand = np.union1d(self.localizer.window(loc.node), self.localizer.nearest(z_t, self.config.prefilter))
        cand = cand[np.isfinite(self.field.distance[cand])]
        if len(cand) == 0:
            return loc.node
        node, value = best_of(self.localizer.values(z_t, cand), cand)
        return node if value >= self.config.v_loc else loc.node

    @torch.no_grad()
    def decide(self, rgb: np.ndarray) -> Decision:
        assert self.field is not None and self.z_goal is not None, "call set_goal first"
        cfg = self.config
        z_t = self.model.encode(rgb[None])[0]
        loc = self.localize(z_t)
        if self.novelty_threshold is not None:
            self.recent_novelty.append(float(self.model.novelty(z_t[None])[0]))
            novelty = sum(self.recent_novelty) / len(self.recent_novelty)
            loc = dataclasses.replace(loc, novelty=novelty, novelty_threshold=self.novelty_threshold)
            loc = dataclasses.replace(loc, lost=loc.lost or loc.novel)
        v_goal = float(self.model.value(z_t[None], self.z_goal[None])[0])

        if loc.lost and self.recovery is not None:
            self.lost = True
            past = list(self.history)[-(self.history.maxlen - 1):] if self.history.maxlen > 1 else []
            history = torch.stack([*past, z_t]) if past else z_t[None]
            if len(history) < self.history.maxlen:  # pad with the oldest latent, as in training
                history = torch.cat([history[:1].expand(self.history.maxlen - len(history), -1), history])
            step = self.recovery.step(z_t, history, self.z_goal)
            return Decision(step.action.numpy().astype(np.float32), "recover", loc, None, (), False, step, v_goal)

        recovered = self.lost and not loc.lost
        self.lost = loc.lost  # without recovery a lost robot takes its best node anyway
        self.last_node = loc.node
        self.history.append(z_t)
        route = self.route_from(self.routable_node(z_t, loc))
        if loc.node == self.goal_node and v_goal >= cfg.v_arrive:
            return Decision(np.zeros(2, np.float32), "arrived", loc, None, route, recovered, None, v_goal)
        # the waypoint: the first node ahead on the route that V does not yet count as reached
        ahead = list(route[1:1 + cfg.lookahead]) or [route[-1]]
        targets = self.map.latents[torch.tensor(ahead)]
        reached = self.model.value(z_t[None].expand(len(ahead), -1), targets) >= cfg.v_reached
        pick = next((i for i, r in enumerate(reached.tolist()) if not r), len(ahead) - 1)
        waypoint = ahead[pick]
        goal_latent = self.z_goal if waypoint == self.goal_node else self.map.latents[waypoint]
        action = self.model.policy(z_t[None], goal_latent[None])[0]
        return Decision(action.numpy().astype(np.float32), "navigate", loc, waypoint, route, recovered, None,
                        v_goal)


@torch.no_grad()
def novelty_threshold(model: DeployedModel, tmap: TopologicalMap, config: NavigationConfig) -> float | None:
    """The novelty above which the robot counts as lost (``lost_novelty_quantile`` of the map
    nodes' own novelty), or None when the gate is off."""
    q = config.lost_novelty_quantile
    if q is None:
        return None
    novelty = torch.cat([model.novelty(chunk) for chunk in tmap.latents.split(8192)]).double()
    return float(torch.quantile(novelty, q))
