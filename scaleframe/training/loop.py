"""What every stage's loop shares: checkpoints, a safe Ctrl-C, progress bars and TensorBoard.

A checkpoint is written with ``torch.save`` and read back with ``torch.load(weights_only=True)``
(tensors, numbers and strings only: no pickled objects). Ctrl-C during a stage is deferred to the
end of the current update, a checkpoint is written there, and then the interrupt propagates: the
run resumes from exactly that step.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch

#: called after every update with (stage, step, metrics); may raise KeyboardInterrupt to stop
StepCallback = Callable[[int, int, dict[str, float]], None]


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


class Interrupt:
    """Turns SIGINT into a flag the loop checks between updates (main thread only)."""

    def __init__(self) -> None:
        self.requested = False

    @contextlib.contextmanager
    def installed(self) -> Iterator[Interrupt]:
        if threading.current_thread() is not threading.main_thread():
            yield self
            return

        def handler(signum: int, frame: object) -> None:
            self.requested = True

        previous = signal.signal(signal.SIGINT, handler)
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, previous)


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
