"""How a training run is steered from outside its loop: a callback after every update and a safe
Ctrl-C. :class:`scaleframe.training.run.TrainingRun` holds both; :mod:`scaleframe.training.loop`
acts on them."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator

#: called after every update with (stage, step, metrics); may raise KeyboardInterrupt to stop
StepCallback = Callable[[int, int, dict[str, float]], None]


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
