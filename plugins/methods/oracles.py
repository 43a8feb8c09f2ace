"""The diagnostic rows of an evaluation as methods: ``oracle-drive``, ``oracle-pose``, ``oracle-localize``,
``oracle-goal``.

Each takes a method's bundle and map (SCALE's by default: the same components, so an evaluation
that makes its assets shares SCALE's bundle and map) and replaces one part with the simulator's
ground truth, to measure where success is lost (read a table from the bottom up):

- ``oracle-drive``: true localization and goal node, a geometric driver that follows the map's
  route node by node. It measures the map.
- ``oracle-localize``: true localization and goal node, the method's own controller. It
  measures the controller (``oracle-localize-awr``: the paper's, SCALE's AWR policy).
- ``oracle-pose``: that, and the controller drives on the true relative poses of its targets. It
  splits the controller's misses into its estimates (oracle-localize against oracle-pose) and its
  driving (oracle-pose against oracle-drive). ``oracle-pose-map`` puts the route's nodes where
  the map's pose graph has them, seen from the robot's true pose at the node it is at: against
  oracle-pose, what the pose graph costs.
- ``oracle-goal``: the true goal node, the method's own localization and controller. It measures
  goal localization.

They read ground truth, so they run only in an evaluation world (``scaleframe eval``, or ``run``
in a simulated world) and their rows are diagnostics, never averaged or paired with the methods.
The navigators are in :mod:`scaleframe.evaluation.oracles`.
"""

from __future__ import annotations

from typing import Any, Literal

from scaleframe_plugins.methods.plugin import ScaleMethodConfig

from scaleframe.components import Component, method_composition
from scaleframe.evaluation.config import DiagnosticMethodConfig
from scaleframe.hookspecs import hookimpl


class _OnScale(DiagnosticMethodConfig):
    """A diagnostic on SCALE's components (its bundle and map, unless others are given)."""

    components: dict[str, str] = dict(ScaleMethodConfig.model_fields["components"].default)
    overrides: dict[str, dict[str, Any]] = dict(ScaleMethodConfig.model_fields["overrides"].default)


class OracleDriveConfig(_OnScale):
    """oracle-drive: ground-truth localization and goal node, a geometric driver on the route."""

    diagnostic: Literal["drive"] = "drive"
    takes_away: dict[str, dict[str, Any]] = {"recovery": {"enabled": False}}  # never lost: it knows where it is


class OracleLocalizeConfig(_OnScale):
    """oracle-localize: ground-truth localization and goal node, the method's own controller."""

    diagnostic: Literal["localize"] = "localize"


class OracleLocalizeAwrConfig(OracleLocalizeConfig):
    """oracle-localize-awr: the same, driven by the paper's controller (SCALE's AWR policy)."""

    components: dict[str, str] = {**_OnScale.model_fields["components"].default, "controller": "policy"}


class OraclePoseConfig(_OnScale):
    """oracle-pose: oracle-localize, the controller driving on its targets' true relative poses."""

    diagnostic: Literal["pose"] = "pose"
    # "truth": the targets where ground truth puts them; "map": the route's nodes where the map's
    # pose graph puts them, seen from the robot's true pose registered at the node it is at
    poses: Literal["truth", "map"] = "truth"


class OraclePoseMapConfig(OraclePoseConfig):
    """oracle-pose-map: the route's nodes where the map's pose graph puts them, seen from the
    robot's true pose at the node it is at: against oracle-pose, what the pose graph costs."""

    poses: Literal["truth", "map"] = "map"


class OracleGoalConfig(_OnScale):
    """oracle-goal: the ground-truth goal node, everything else the method's own."""

    diagnostic: Literal["goal"] = "goal"


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("method", "oracle-drive", OracleDriveConfig, method_composition,
                  "diagnostic (simulator's ground truth): true localization, geometric driver on the map's route to "
                  "the goal node"),
        Component("method", "oracle-localize", OracleLocalizeConfig, method_composition,
                  "diagnostic (simulator's ground truth): true localization and goal node, the method's controller"),
        Component("method", "oracle-localize-awr", OracleLocalizeAwrConfig, method_composition,
                  "diagnostic (simulator's ground truth): true localization and goal node, the AWR policy"),
        Component("method", "oracle-pose", OraclePoseConfig, method_composition,
                  "diagnostic (simulator's ground truth): oracle-localize, the controller on true target poses"),
        Component("method", "oracle-pose-map", OraclePoseMapConfig, method_composition,
                  "diagnostic (simulator's ground truth): oracle-pose, the route's nodes where the map's pose graph "
                  "puts them"),
        Component("method", "oracle-goal", OracleGoalConfig, method_composition,
                  "diagnostic (simulator's ground truth): true goal node, the method's localization"),
    ]
