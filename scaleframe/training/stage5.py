"""Stage 5 by default: the place recognizer.

A place recognizer without weights (the ``colour`` descriptor) has nothing to learn, and the
default stage does nothing for it; one with weights trains itself
(:class:`scaleframe.interfaces.TrainsItself`), as the ``contrastive`` recognizer does.
"""

from __future__ import annotations

from scaleframe.boundary import ComponentError
from scaleframe.training.run import TrainingRun


def train_stage5(run: TrainingRun) -> dict[str, float]:
    place = run.components["place"]
    if place.state_dict():
        raise ComponentError(f"{run.label('place')} has weights but does not train itself: give it a "
                             "train_stage(5, run) (scaleframe.interfaces.TrainsItself)")
    return {}
