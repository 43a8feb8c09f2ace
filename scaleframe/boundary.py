"""Where the core calls a component: what comes back is checked, and a failure names the plugin.

A component is a third party's code. When its factory or one of its methods raises, or returns a
tensor of the wrong shape or with NaN in it, the user must learn *which* component of *which*
plugin did it, in one line, instead of a traceback that ends deep in the core (``IndexError:
index 512 is out of bounds``) or in torch (``Normal: expected finite loc``)::

    planner 'greedy' (plugin my-planners): plan() returned codes of shape (3,), expected [K=8, U=4]

:class:`ComponentError` is a :class:`~scaleframe.errors.PluginError` (exit code 2); the original
exception is kept as ``__cause__``, and ``scaleframe --debug`` prints its traceback.

The checks cost about 10 microseconds per call on one thread here (a shape comparison and one
sum; measured on a [512, 64] tensor) against the 0.8 ms of a small MLP on the same batch.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import torch

from scaleframe.errors import PluginError, ScaleframeError


class ComponentError(PluginError):
    """A component raised, or returned something its protocol does not allow (exit code 2)."""


def component_label(info: Any) -> str:
    """``planner 'mppi' (plugin scale-planners)`` for a :class:`~scaleframe.components.ComponentInfo`;
    a plain description for an object built outside the registry."""
    if info is None:
        return "component"
    return f"{info.kind} {info.name!r} (plugin {info.plugin})"


@contextlib.contextmanager
def calling(info: Any, call: str) -> Iterator[None]:
    """Run a component's ``call`` (e.g. ``"plan()"``): an exception that is not already one clear
    scaleframe line becomes a :class:`ComponentError` naming the component and its plugin."""
    try:
        yield
    except ScaleframeError:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of third-party code is reported the same way
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ComponentError(f"{component_label(info)}: {call} raised {type(exc).__name__}"
                             + (f": {message}" if message else "")) from exc


def check_tensor(info: Any, call: str, what: str, value: Any, shape: dict[str, int | None],
                 dtype: torch.dtype | None = torch.float32, finite: bool = True) -> torch.Tensor:
    """``value`` must be a tensor of ``shape`` (named dims, in order; ``None`` = any size) and
    ``dtype``, finite unless ``finite=False``; otherwise a :class:`ComponentError` such as
    ``novelty 'rnd' (plugin scale-novelty): novelty() returned NaN in 3 of 64 values``."""
    expected = "[" + ", ".join(k if v is None or k == str(v) else f"{k}={v}" for k, v in shape.items()) + "]"
    if not isinstance(value, torch.Tensor):
        raise ComponentError(f"{component_label(info)}: {call} returned {type(value).__name__} as {what}, "
                             f"expected a torch.Tensor {expected}")
    want = list(shape.values())
    if value.ndim != len(want) or any(w is not None and s != w for s, w in zip(value.shape, want, strict=True)):
        raise ComponentError(f"{component_label(info)}: {call} returned {what} of shape {tuple(value.shape)}, "
                             f"expected {expected}")
    if dtype is not None and value.dtype != dtype:
        raise ComponentError(f"{component_label(info)}: {call} returned {what} of dtype {value.dtype}, "
                             f"expected {dtype}")
    # a NaN or inf anywhere makes the sum non-finite: one reduction to a scalar is the test (an
    # elementwise isfinite costs ten times as much), the elementwise look only when it fails
    if finite and value.is_floating_point() and not bool(torch.isfinite(value.sum())):
        bad = ~torch.isfinite(value)
        if bool(bad.any()):  # otherwise the sum overflowed on finite values
            kind = "NaN" if bool(torch.isnan(value).any()) else "inf"
            raise ComponentError(f"{component_label(info)}: {call} returned {kind} in {int(bad.sum())} of "
                                 f"{value.numel()} values of {what}")
    return value
