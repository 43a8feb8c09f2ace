"""What every stage's loop shares: checkpoints, a safe Ctrl-C, progress bars, TensorBoard, timing.

:func:`stage_loop` is the loop a stage (the default ones and a component's own ``train_stage``)
runs its updates through: AdamW over the given parameters, ``loss(step)`` then backward and step,
a checkpoint every ``train.checkpoint_every`` updates, resumption from it, a progress bar and
TensorBoard every ``train.log_every``, and the stage's timing. :func:`run_updates` is the same
without the optimiser, for a stage that updates its networks some other way.

A checkpoint is written with ``torch.save`` and read back with ``torch.load(weights_only=True)``
(tensors, numbers and strings only: no pickled objects). Ctrl-C during a stage is deferred to the
end of the current update, a checkpoint is written there, and then the interrupt propagates: the
run resumes from exactly that step.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

# the run's controls, also importable from here as before
from scaleframe.training.control import Interrupt as Interrupt
from scaleframe.training.control import StepCallback as StepCallback

if TYPE_CHECKING:
    from scaleframe.training.run import TrainingRun


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write atomically: a crash mid-write leaves the previous checkpoint intact."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    return torch.load(path, weights_only=True)


class StageLogger:
    """A tqdm bar with the latest losses, and TensorBoard scalars when available."""

    def __init__(self, stage: int, total: int, start: int, log_dir: Path | None, every: int,
                 show: bool) -> None:
        from tqdm.auto import tqdm

        self.stage, self.every = stage, every
        self.bar = tqdm(total=total, initial=start, desc=f"stage {stage}", disable=not show,
                        dynamic_ncols=True, leave=True)
        self.writer = None
        if log_dir is not None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard is optional
                self.writer = None
            else:
                self.writer = SummaryWriter(str(log_dir / f"stage{stage}"), purge_step=start)

    def step(self, step: int, metrics: dict[str, float]) -> None:
        self.bar.update(1)
        if (step + 1) % self.every == 0:
            self.bar.set_postfix({k: f"{v:.3g}" for k, v in metrics.items()}, refresh=False)
            if self.writer is not None:
                for key, value in metrics.items():
                    self.writer.add_scalar(f"stage{self.stage}/{key}", value, step + 1)

    def close(self) -> None:
        self.bar.close()
        if self.writer is not None:
            self.writer.close()


class RunningMean:
    """Mean of each metric since the last reset (what the bar shows)."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.count = 0

    def add(self, metrics: dict[str, float]) -> None:
        for k, v in metrics.items():
            self.sums[k] = self.sums.get(k, 0.0) + float(v)
        self.count += 1

    def mean(self) -> dict[str, float]:
        return {k: v / max(1, self.count) for k, v in self.sums.items()}

    def reset(self) -> None:
        self.sums, self.count = {}, 0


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
                update: Callable[[int], dict[str, float]], part: str = "") -> dict[str, float]:
    """Call ``update(step)`` for the remaining steps with checkpoints, progress and safe interrupts;
    ``part`` names one of several loops of the stage (its own checkpoint and timing).

    Returns the metrics averaged over the last ``log_every`` updates.
    """
    path = run.checkpoint_path(stage, part)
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
    key = f"stage{stage}_{part}" if part else f"stage{stage}"
    run.timings[key] = {"steps": float(done - start), "seconds": seconds,
                        "steps_per_s": (done - start) / seconds if seconds > 0 else 0.0}
    return last


#: one update's loss: ``loss(step) -> (scalar loss to minimise, metrics as floats)``
StepLoss = Callable[[int], tuple[torch.Tensor, dict[str, float]]]


def stage_loop(run: TrainingRun, stage: int, steps: int, modules: dict[str, nn.Module],
               parameters: Iterable[nn.Parameter], loss: StepLoss, generator: torch.Generator, *,
               after_step: Callable[[int], None] | None = None, sampler: Any | None = None,
               extra: dict[str, torch.Tensor] | None = None, frozen: Iterable[str] = (),
               foreach: bool | None = True, lr: float | None = None, part: str = "") -> dict[str, float]:
    """``steps`` AdamW updates (``lr``, by default ``train.lr``; ``train.weight_decay``) of
    ``parameters``, resumably.

    Each update is ``loss(step)``, backward, the optimiser step, then ``after_step(step)`` (e.g.
    the target networks' soft update); ``part`` names one of several loops a stage runs (see
    :func:`run_updates`). A checkpoint holds ``modules`` (by name), the optimiser,
    ``generator`` (the stage's stream, which ``loss`` draws from), ``sampler``'s numpy stream and
    the ``extra`` tensors (which ``loss``/``after_step`` update in place); with ``run.resume`` the
    loop continues from it. ``modules`` are in train mode during the loop (those named in
    ``frozen`` in eval mode) and in eval mode after it. ``foreach``: AdamW's (True, the default: one
fused update over all tensors, since the per-tensor loop costs more than the maths of these small
networks; None: torch's choice).

    Returns the metrics averaged over the last ``train.log_every`` updates, keyed ``stage{N}_<name>``.
    """
    params = list(parameters)
    train = run.train
    optimiser = torch.optim.AdamW(params, lr=train.lr if lr is None else lr, weight_decay=train.weight_decay,
                                  foreach=foreach)
    state = LoopState(modules, optimiser, generator, {} if extra is None else extra, sampler)
    frozen = set(frozen)
    for name, module in modules.items():
        module.train(name not in frozen)

    def update(step: int) -> dict[str, float]:
        value, metrics = loss(step)
        optimiser.zero_grad(set_to_none=True)
        value.backward()
        optimiser.step()
        if after_step is not None:
            after_step(step)
        return metrics

    metrics = run_updates(run, stage, steps, state, update, part)
    for module in modules.values():
        module.eval()
    return {f"stage{stage}_{k}": v for k, v in metrics.items()}
