"""Stage 4 of Algorithm 1 by default: the local controller.

A controller without weights (the value function's own policy, ``awr``) has nothing to learn, and
the default stage does nothing for it; a controller with weights trains itself
(:class:`scaleframe.interfaces.TrainsItself`), as the ``pose`` controller does.
"""

from __future__ import annotations

from scaleframe.boundary import ComponentError
from scaleframe.training.run import TrainingRun


def train_stage4(run: TrainingRun) -> dict[str, float]:
    controller = run.components["controller"]
    if controller.state_dict():
        raise ComponentError(f"{run.label('controller')} has weights but does not train itself: give it a "
                             "train_stage(4, run) (scaleframe.interfaces.TrainsItself)")
    return {}
