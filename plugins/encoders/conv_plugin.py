"""Registers the plain conv encoder trained from scratch by Q (ReViND)."""

from __future__ import annotations

from scaleframe_plugins.encoders.conv import ConvEncoder, ConvEncoderConfig

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("encoder", "conv", ConvEncoderConfig, ConvEncoder,
                      "conv 32-64-128-256 + head, no pretraining, trained end to end by Q (ReViND)")]
