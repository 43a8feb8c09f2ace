"""Stage 1 of Algorithm 1 by default: nothing to pretrain.

An encoder that pretrains brings its own stage 1 (``train_stage(1, run)``, see
:class:`scaleframe.interfaces.TrainsItself`): SCALE's VQ-VAE does (``plugins/encoders/vqvae.py``).
One that does not, e.g. ReViND's conv stack trained from scratch by Q, starts stage 2 as built.
"""

from __future__ import annotations

from scaleframe.training.run import TrainingRun


def train_stage1(run: TrainingRun) -> dict[str, float]:
    if run.show_progress:
        print(f"stage 1: {run.label('encoder')} has no pretraining; stage 2 trains it")
    run.timings["stage1"] = {"steps": 0.0, "seconds": 0.0, "steps_per_s": 0.0}
    return {}
