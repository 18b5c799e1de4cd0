"""T4 (paper VI-A): T1 in closed loop under sensor noise."""

from __future__ import annotations

import dataclasses


__all__ = ["NoiseSweep"]


@dataclasses.dataclass(frozen=True)
class NoiseSweep:
    """T4 (paper VI-A): T1 in closed loop with observation noise."""

    sigmas: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4)
    trials: int = 20
    episode: float = 5.0  # s
    # Goal components of the metric, as indices into [q, qd]: x, theta, xd, ld, thetad.
    metric_components: tuple[int, ...] = (0, 4, 5, 8, 9)
