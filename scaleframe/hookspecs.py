"""The whole extension surface of scaleframe: every hook a plugin may implement.

A plugin is any module or object with functions decorated by :data:`hookimpl`, registered through
the entry-point group ``scaleframe``::

    # pyproject.toml of your package
    [project.entry-points.scaleframe]
    my-novelty = "my_package.plugin"

scaleframe's own encoders, planners and worlds are registered the same way, so anything a built-in
can do, a third-party plugin can do. Hook names start with ``scaleframe_``; all arguments are passed
by keyword and a hookimpl may accept any subset of them.

There are two groups of hooks.

**Component hooks** contribute things to build: encoders, value functions, affordance models,
novelty estimators, planners, worlds and methods (see :class:`scaleframe.components.Component`
and the protocols in :mod:`scaleframe.interfaces`). A user picks one component per kind by name
(``--novelty rnd``, or ``[novelty] name = "rnd"`` in TOML); the component's pydantic config model
gives the fields under that kind (``--set novelty.hidden=256``).

**Training** needs no hook: the component is the plugin's object that knows how it learns. The
driver (``scaleframe.training.driver``) runs the stages of Algorithm 1 (and the controller's and the
place recognizer's); for each it asks the components that may own it (stage 1: the encoder;
stage 2: the value function, then the encoder; stage 3: the novelty estimator; stage 4: the local
controller; stage 5: the place recognizer) through one declared method,
``train_stage(stage, run) -> metrics | None`` (:class:`scaleframe.interfaces.TrainsItself`), and
runs the stage's default when none of them trains it. What the defaults ask of a component that
does not train itself is declared there too (:class:`~scaleframe.interfaces.CodeCachingEncoder`,
:class:`~scaleframe.interfaces.IQLValue`, :class:`~scaleframe.interfaces.TrainableAffordance`); a
component missing one of those members is refused in one line naming it and what it lacks. A
stage receives a :class:`scaleframe.training.run.TrainingRun` (config, components, data split,
random stream, output folder, checkpointing) and runs its updates through
:func:`scaleframe.training.loop.stage_loop` (checkpoints, resume, progress, Ctrl-C, timing).

**Event hooks** are called by the deployment loop and the evaluation, in this order for one trial:
``scaleframe_trial_start``, then per control step any of ``scaleframe_localized``,
``scaleframe_lost``, ``scaleframe_plan_chosen`` and always ``scaleframe_step``, then
``scaleframe_trial_end``. They observe; they must not change the loop's state, and their return
values are ignored. An exception in an observer ends the trial (a broken logger must not be
silent). Observers such as the visualizer and loggers are plugins implementing these.

Minimal example, a complete third-party novelty estimator (see ``examples/knn-novelty``)::

    from scaleframe import Component, hookimpl
    from scaleframe.components import ComponentConfig

    class KnnConfig(ComponentConfig):
        k: int = 5

    @hookimpl
    def scaleframe_components():
        return [Component("novelty", "knn", KnnConfig, KnnNovelty, "distance to k nearest")]
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from scaleframe.components import Component
    from scaleframe.events import (
        LocalizedEvent,
        LostEvent,
        PlanChosenEvent,
        StepEvent,
        TrialEnd,
        TrialStart,
    )

PROJECT = "scaleframe"

hookspec = pluggy.HookspecMarker(PROJECT)
#: Decorate your plugin's hook functions with this.
hookimpl = pluggy.HookimplMarker(PROJECT)


# --------------------------------------------------------------------------------------------
# Component hooks
# --------------------------------------------------------------------------------------------


@hookspec
def scaleframe_components() -> Sequence[Component]:
    """Return the components this plugin provides.

    Called once, when the plugin manager is built (at start-up of every command), for every
    registered plugin. Takes no arguments.

    Return a list of :class:`scaleframe.components.Component`, each with a ``kind`` (one of
    ``encoder``, ``value``, ``affordance``, ``novelty``, ``planner``, ``controller``, ``place``,
    ``world``, ``method``), a
    ``name`` unique within its kind across all installed plugins, a pydantic ``config`` model
    (subclass :class:`scaleframe.components.ComponentConfig`; for methods,
    :class:`scaleframe.components.MethodConfig`) and a ``factory(config)`` that returns an object
    implementing the kind's protocol in :mod:`scaleframe.interfaces`:

    ============  =====================================  ========================================
    kind          protocol                                called by
    ============  =====================================  ========================================
    encoder       ``Encoder``                             training stages 1-3, bundles, deployment
    value         ``ValueFunction`` (and ``Policy``)      training stage 2, map, localization
    affordance    ``AffordanceModel``                     training stage 2, recovery
    novelty       ``NoveltyEstimator``                    training stage 3, recovery cost
    planner       ``Planner``                             recovery (Algorithm 2, lines 2-8)
    controller    ``Controller``                          the navigator: the route into motion
                                                          (training stage 4 when it has weights)
    place         ``PlaceRecognizer``                     place descriptors (``Bundle.describe``); training
                                                          stage 5 when it has weights
    world         ``World`` (a gymnasium.Env)             collect, run, eval
    method        none: its ``MethodConfig`` defaults     config resolution
                  name one component per kind
    ============  =====================================  ========================================

    A component of the first four kinds, a controller and a place recognizer are trained into a bundle: it either
    implements ``TrainsItself`` for its stage or what that stage's default needs (the training
    protocols in :mod:`scaleframe.interfaces`), and its weights are saved from ``state_dict()``
    (tensors only).

    Two plugins providing the same kind and name is an error that names both; disable one with
    ``--disable-plugin NAME``. Return an empty list to provide nothing.
    """


# --------------------------------------------------------------------------------------------
# Event hooks: the deployment loop (``scaleframe run``) and the evaluation call these
# --------------------------------------------------------------------------------------------


@hookspec
def scaleframe_trial_start(event: TrialStart) -> None:
    """A trial begins: the world is reset, the goal is set, the map is loaded.

    ``event`` (:class:`scaleframe.events.TrialStart`) carries the trial id, method, world name,
    start and goal poses (ground truth, ``None`` on a robot), the goal image, the trial's
    conditions, and the world, map and planned route objects for observers that draw them.
    Called once per trial before the first step.
    """


@hookspec
def scaleframe_step(event: StepEvent) -> None:
    """A control step has been executed (5 Hz by default).

    ``event`` (:class:`scaleframe.events.StepEvent`) carries the frame the action was computed
    from, odometry, the action sent, the ground-truth pose in simulation, the localized node
    (``None`` when lost), the mode (``navigate``, ``recover``, ``arrived``) and the remaining
    route. Called after the localization and planning events of the same step. Keep it cheap: it
    runs inside the control loop.
    """


@hookspec
def scaleframe_localized(event: LocalizedEvent) -> None:
    """The robot is localized to a map node.

    Called on every step on which localization succeeds; ``event.recovered`` is true on the first
    such step after being lost, i.e. when a recovery ended.
    """


@hookspec
def scaleframe_lost(event: LostEvent) -> None:
    """Localization failed: max over nodes of V(z_t, z_node) < V_loc.

    Called on every step on which the robot is lost, before recovery plans for that step.
    """


@hookspec
def scaleframe_plan_chosen(event: PlanChosenEvent) -> None:
    """The recovery planner has chosen a plan u_{1:K} (Algorithm 2, line 7).

    ``event`` (:class:`scaleframe.events.PlanChosenEvent`) carries the chosen codes, the subgoal
    latents they imagine, the cost and its terms, and all candidates weighed with their costs.
    Called once per recovery step, before the first action of the plan is executed.
    """


@hookspec
def scaleframe_trial_end(event: TrialEnd) -> None:
    """A trial has ended: goal reached, an intervention, or stopped by the operator.

    ``event`` (:class:`scaleframe.events.TrialEnd`) carries success, the reason, the number of
    steps, the distance driven and the trial's metrics. Called once, also when the trial ended
    by an error or Ctrl-C (reason ``"stopped"``), so loggers can close their files.
    """
