"""The ``colour`` place descriptor: the top of the frame as a small, normalised colour image.

No weights and no training. The top ``rows`` of the frame (where the landmarks are; the near
ground changes with the path the robot takes) are averaged into a ``grid`` of cells, each colour
channel is brought to zero mean and unit spread over the frame (so a change of overall light or
tint moves it little), and the result is flattened and L2-normalised. A baseline for the learned
descriptors and a recognizer for a method that trains none.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from pydantic import Field

from scaleframe.components import ComponentConfig


class ColourPlaceConfig(ComponentConfig):
    """Settings of the ``colour`` descriptor."""

    rows: int = Field(40, ge=1)  # the top rows read, of a 64-row frame (scaled with the frame's height)
    grid: tuple[int, int] = (8, 16)  # cells (rows, columns) the crop is averaged into


class ColourPlace(torch.nn.Module):
    """:class:`scaleframe.interfaces.PlaceRecognizer` without weights."""

    def __init__(self, config: ColourPlaceConfig | None = None) -> None:
        super().__init__()
        self.config = config or ColourPlaceConfig()
        self.descriptor_dim = self.config.grid[0] * self.config.grid[1] * 3

    @torch.no_grad()
    def describe(self, rgb: torch.Tensor) -> torch.Tensor:
        rgb = torch.as_tensor(rgb)
        rows = max(1, round(self.config.rows * rgb.shape[1] / 64))
        x = rgb[:, :rows].permute(0, 3, 1, 2).float() / 255.0
        x = F.adaptive_avg_pool2d(x, self.config.grid)
        x = (x - x.mean((2, 3), keepdim=True)) / x.std((2, 3), keepdim=True).clamp(min=1e-3)
        return F.normalize(x.reshape(len(x), -1), dim=-1)
