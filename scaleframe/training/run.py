"""One training run's shared state, and the update loop every stage runs through."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from scaleframe.config import Config
from scaleframe.training.config import TrainConfig
from scaleframe.training.loop import (
    Interrupt,
    RunningMean,
    StageLogger,
    StepCallback,
    load_checkpoint,
    save_checkpoint,
)


@dataclass
class TrainingRun:
    """Everything a stage needs: the config, the built components, the data split, the output folder."""

    config: Config
    components: dict[str, Any]  # kind -> built component (encoder, value, affordance, novelty)
    train_data: Any  # OfflineDataset of the training trajectories
    heldout_data: Any | None  # OfflineDataset of the held-out trajectories, or None
    out: Path
    resume: bool = False
    show_progress: bool = True
    callback: StepCallback | None = None
    interrupt: Interrupt = field(default_factory=Interrupt)
    timings: dict[str, dict[str, float]] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def train(self) -> TrainConfig:
        return self.config.core.train

    def generator(self, stage: int) -> torch.Generator:
        """The stage's own random stream, derived from the config seed."""
        return torch.Generator().manual_seed(self.config.core.seed * 1009 + stage)

    def checkpoint_path(self, stage: int) -> Path:
        return self.out / "checkpoints" / f"stage{stage}.pt"

    def log_dir(self) -> Path | None:
        return self.out / "logs" if self.train.tensorboard else None


@dataclass
class LoopState:
    """What a checkpoint holds besides the step: modules, optimiser, random streams, extra tensors."""

    modules: dict[str, nn.Module]
    optimiser: torch.optim.Optimizer
    generator: torch.Generator
    extra: dict[str, torch.Tensor] = field(default_factory=dict)  # updated in place by the stage
    sampler: Any | None = None  # a RelabelledSampler whose numpy rng state is saved

    def payload(self, step: int) -> dict[str, Any]:
        out: dict[str, Any] = {
            "step": step,
            "modules": {k: m.state_dict() for k, m in self.modules.items()},
            "optimiser": self.optimiser.state_dict(),
            "generator": self.generator.get_state(),
            "extra": dict(self.extra),
        }
        if self.sampler is not None:
            out["sampler_rng"] = json.dumps(self.sampler.rng.bit_generator.state)
        return out

    def restore(self, payload: dict[str, Any]) -> int:
        for k, m in self.modules.items():
            m.load_state_dict(payload["modules"][k])
        self.optimiser.load_state_dict(payload["optimiser"])
        self.generator.set_state(payload["generator"])
        for k, v in payload["extra"].items():
            self.extra[k].copy_(v)
        if self.sampler is not None:
            self.sampler.rng.bit_generator.state = json.loads(payload["sampler_rng"])
        return int(payload["step"])


def run_updates(run: TrainingRun, stage: int, steps: int, state: LoopState,
                update: Callable[[int], dict[str, float]]) -> dict[str, float]:
    """Call ``update(step)`` for the remaining steps with checkpoints, progress and safe interrupts.

    Returns the metrics averaged over the last ``log_every`` updates.
    """
    path = run.checkpoint_path(stage)
    start = 0
    if run.resume:
        payload = load_checkpoint(path)
        if payload is not None:
            start = min(state.restore(payload), steps)
    logger = StageLogger(stage, steps, start, run.log_dir(), run.train.log_every, run.show_progress)
    mean, last = RunningMean(), {}
    done = start
    began = time.perf_counter()
    try:
        with run.interrupt.installed() as interrupt:
            for step in range(start, steps):
                metrics = update(step)
                done = step + 1
                mean.add(metrics)
                logger.step(step, mean.mean())
                if done % run.train.log_every == 0 or done == steps:
                    last = mean.mean()
                    mean.reset()
                if run.callback is not None:
                    run.callback(stage, done, metrics)
                if interrupt.requested:
                    raise KeyboardInterrupt
                if done % run.train.checkpoint_every == 0 and done < steps:
                    save_checkpoint(path, state.payload(done))
    except KeyboardInterrupt:
        save_checkpoint(path, state.payload(done))
        raise
    finally:
        logger.close()
    seconds = time.perf_counter() - began
    save_checkpoint(path, state.payload(done))
    run.timings[f"stage{stage}"] = {"steps": float(done - start), "seconds": seconds,
                                    "steps_per_s": (done - start) / seconds if seconds > 0 else 0.0}
    return last
