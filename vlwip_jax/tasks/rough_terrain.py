"""T5 (paper VI-B): drive upright over Perlin terrain that the controller does not know."""

from __future__ import annotations

import dataclasses
import math

__all__ = ["TerrainSweep"]


@dataclasses.dataclass(frozen=True)
class TerrainSweep:
    """T5 (paper VI-B): drive upright over Perlin terrain, unknown to the controller."""

    heights: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4)  # m
    trials: int = 20
    episode: float = 5.0  # s
    target_speed: float = 1.0  # m/s
    mpc_horizon: float = 1.0  # s
    fall_angle: float = math.radians(85.0)  # rad, ends the episode
    wavelength: float = 1.0  # m
    octaves: int = 3
    persistence: float = 0.5
    flat_until: float = 0.5  # m
