"""The five tasks of ``shared/tasks.md`` (T1-T5), the PD gains, the planning
cost and the paper's reported numbers: the one place these numbers live.

Every field can be overridden with ``dataclasses.replace`` (the CLI exposes
them as flags). Start states depend on the robot (``R_w``), so they are
methods taking a :class:`~vlwip_jax.params.VLWIPParams`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from vlwip_jax.params import VLWIPParams

__all__ = [
    "CostWeights", "DriveTask", "SwingUpTask", "JumpTask", "NoiseSweep",
    "TerrainSweep", "PDGains", "PAPER_MPC_RATE_HZ", "PAPER_JUMP_OPTIMAL_T",
]


@dataclasses.dataclass(frozen=True)
class CostWeights:
    """Minimum-energy cost ``J = sum_i dt u_i^T W u_i``, ``W = diag(1/tau_scale^2,
    1/f_scale^2)`` (paper Fig. 3)."""

    tau_scale: float = 10.0  # N m
    f_scale: float = 200.0  # N

    def matrix(self) -> np.ndarray:
        return np.diag([1.0 / self.tau_scale**2, 1.0 / self.f_scale**2])


def _upright_at_rest(params: VLWIPParams) -> np.ndarray:
    return np.array([0.0, float(params.R_w), 0.0, float(params.l_nominal), 0.0, 0, 0, 0, 0, 0])


@dataclasses.dataclass(frozen=True)
class DriveTask:
    """T1 (paper V-B): drive 1 m upright and stop. Ground phase throughout.

    Goal at ``t = T``: ``x = x_goal``, ``theta = 0``, ``xd = zd = ld = thetad = 0``."""

    x_goal: float = 1.0  # m
    horizon: float = 3.0  # s
    intervals: int = 50

    def start_state(self, params: VLWIPParams) -> np.ndarray:
        return _upright_at_rest(params)


@dataclasses.dataclass(frozen=True)
class SwingUpTask:
    """T2 (paper V-A): swing up from lying behind the wheel while driving.

    Goal at ``t = T``: ``theta = 0``, ``thetad = xd = ld = 0``. The paper used 20
    intervals; 100 is the default (see ``tasks.md``)."""

    speed: float = 3.0  # m/s, initial xd (and phid = speed / R_w)
    theta0: float = -math.pi / 2
    horizon: float = 5.0  # s
    intervals: int = 100

    def start_state(self, params: VLWIPParams) -> np.ndarray:
        s = _upright_at_rest(params)
        s[4] = self.theta0
        s[5] = self.speed
        s[7] = self.speed / float(params.R_w)
        return s


@dataclasses.dataclass(frozen=True)
class JumpTask:
    """T3 (paper V-C): jump over the gap ``[gap_start, gap_end]`` (wheel-centre x).

    Phases with uniform steps: pre-takeoff (``x <= gap_start``, ground), flight
    (``lambda = 0``, ``R_w <= z <= z_max``), post-touchdown (``x >= gap_end``,
    ground). ``horizon`` is the paper's optimum for its robot; the timing
    optimisation searches ``horizon_bounds``."""

    gap_start: float = 1.0  # m
    gap_end: float = 1.5  # m
    x_goal: float = 2.5  # m
    z_max: float = 1.0  # m
    intervals_pre: int = 40
    intervals_flight: int = 20
    intervals_post: int = 40
    horizon: float = 2.3  # s
    horizon_bounds: tuple[float, float] = (0.3, 5.0)  # s
    touchdown_speed_bound: float | None = None  # m/s, off by default
    pit_depth: float = 1.0  # m, for the simulated pit

    def start_state(self, params: VLWIPParams) -> np.ndarray:
        return _upright_at_rest(params)


@dataclasses.dataclass(frozen=True)
class NoiseSweep:
    """T4 (paper VI-A): T1 in closed loop with observation noise."""

    sigmas: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4)
    trials: int = 20
    episode: float = 5.0  # s
    # Goal components of the metric, as indices into [q, qd]: x, theta, xd, ld, thetad.
    metric_components: tuple[int, ...] = (0, 4, 5, 8, 9)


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


@dataclasses.dataclass(frozen=True)
class PDGains:
    """The paper's PD baseline gains (Sec. VI)."""

    kp_theta: float = 15.0
    kd_theta: float = 2.0
    kp_f: float = 1000.0
    kd_f: float = 100.0
    kp_x: float = 1.25
    kd_x: float = 2.0


# Paper Sec. VII, Intel Core i9-9980HK, CasADi + KNITRO: (mean, std) in Hz.
PAPER_MPC_RATE_HZ = {"drive": (109.0, 64.0), "swingup": (36.0, 13.0), "jump": (18.0, 37.0)}
PAPER_JUMP_OPTIMAL_T = 2.3  # s
