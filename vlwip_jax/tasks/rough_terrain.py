"""T5 (paper VI-B): drive upright over Perlin terrain that the controller does
not know, and its MPC's problem.

The MPC plans on flat ground (:func:`speed_problem`): T1's closed-form model
and path rows, no position goal, a quadratic tracking of "upright at the
target speed, leg at ``l_ref``" plus T1's minimum-energy term, and the LQR
cost-to-go at that target as terminal cost (the standard stabilising
receding-horizon design, Mayne et al., Automatica 2000; the minimum-energy
problem with a terminal equality lowered the body onto its stop and fell,
``docs/control.md``).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax.numpy as jnp
import numpy as np

from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import Y
from vlwip_jax.ocp.problem import Problem
from vlwip_jax.tasks.common import (CostWeights, hold_control_value, interval_length, param_key,
                                    params_of_key)
from vlwip_jax.tasks.drive import fast_drive_problem, lqr_cost_to_go

__all__ = ["TerrainSweep", "SpeedTracking", "speed_problem"]


@dataclasses.dataclass(frozen=True)
class TerrainSweep:
    """T5 (paper VI-B): drive upright over Perlin terrain, unknown to the controller."""

    heights: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4)  # m
    trials: int = 20
    episode: float = 5.0  # s
    target_speed: float = 1.0  # m/s
    mpc_horizon: float = 1.0  # s
    mpc_iterations: int = 3  # real-time iterations per MPC step (1 lets the plans drift)
    fall_angle: float = math.radians(85.0)  # rad, ends the episode
    wavelength: float = 1.0  # m
    octaves: int = 3
    persistence: float = 0.5
    flat_until: float = 0.5  # m


@dataclasses.dataclass(frozen=True)
class SpeedTracking:
    """The cost of T5's MPC (:func:`speed_problem`), static.

    Stage cost ``dt (du^T W du + e^T Q e)``: T1's weight ``W`` on ``du = u``
    (``effort="energy"``, the paper's term) or ``u - [0, m_b g]``
    (``"deviation"``), and the tracking error ``e = [l - l_ref, theta, xd -
    speed, ld, thetad]`` with ``Q = diag(q_l, q_theta, q_xd, q_ld, q_thetad)``
    (``x`` is free: speed, not position, is tracked). Terminal cost
    ``terminal="lqr"``: ``(y_N - y*)^T P (y_N - y*)``, ``P`` the discrete LQR
    cost-to-go at the target; ``"equality"``: minimum energy alone with the
    hard terminal equality ``[theta, xd - speed, ld, thetad] = 0`` (the
    previous design, kept for comparison; it falls).

    Attributes:
      q_l, q_theta, q_xd, q_ld, q_thetad: the diagonal of ``Q`` [1/(m^2 s),
        1/(rad^2 s), s/m^2, s/m^2, s/rad^2].
      l_ref: the leg length held [m]; ``None``: ``params.l_nominal``.
      terminal: ``"lqr"`` or ``"equality"``.
      effort: ``"energy"`` or ``"deviation"``.
    """

    q_l: float = 100.0
    q_theta: float = 30.0
    q_xd: float = 3.0
    q_ld: float = 1.0
    q_thetad: float = 0.1
    l_ref: float | None = None
    terminal: str = "lqr"
    effort: str = "energy"

    def validate(self) -> "SpeedTracking":
        w = (self.q_l, self.q_theta, self.q_xd, self.q_ld, self.q_thetad)
        if not all(np.isfinite(v) and v >= 0 for v in w):
            raise ValueError(f"tracking weights must be finite and >= 0, got {w}")
        if self.terminal not in ("lqr", "equality"):
            raise ValueError(f"terminal must be 'lqr' or 'equality', got {self.terminal!r}")
        if self.effort not in ("energy", "deviation"):
            raise ValueError(f"effort must be 'energy' or 'deviation', got {self.effort!r}")
        return self


def speed_problem(intervals: int, speed: float, tracking: SpeedTracking = SpeedTracking(),
                  params: VLWIPParams | None = None, horizon: float = 1.0) -> Problem:
    """T5's planning problem: T1's closed-form flat-ground model and path rows
    (:func:`~vlwip_jax.tasks.drive.fast_drive_problem`), no position goal
    (``DriveData.x_goal`` unused), the cost of ``tracking`` toward ``speed``
    [m/s]; the LQR terminal cost is computed for the knot step ``horizon /
    intervals`` [s] (the plan's data must use the same step). One object per
    set of numbers (they are baked into the cost, so the problem is cached on
    them)."""
    tracking = tracking.validate()
    params = default_params() if params is None else params
    return _speed_problem(int(intervals), float(speed), tracking, param_key(params),
                          float(horizon))


@functools.cache
def _speed_problem(intervals: int, speed: float, tracking: SpeedTracking, pkey: tuple,
                   horizon: float) -> Problem:
    base = fast_drive_problem(intervals)
    if tracking.terminal == "equality":
        def terminal_eq(y, d):
            return jnp.stack([y[Y.theta], y[Y.xd] - speed, y[Y.ld], y[Y.thetad]])

        return dataclasses.replace(base, terminal_eq=terminal_eq)
    params = params_of_key(pkey)
    l_ref = float(params.l_nominal) if tracking.l_ref is None else float(tracking.l_ref)
    y_ref = np.zeros(len(Y))
    y_ref[Y.l], y_ref[Y.xd] = l_ref, speed
    u_ref = hold_control_value(params)
    q = np.array([0.0, tracking.q_l, tracking.q_theta, tracking.q_xd, tracking.q_ld,
                  tracking.q_thetad])
    W = np.asarray(CostWeights().matrix(), float)
    P = lqr_cost_to_go(params, y_ref, u_ref, horizon / intervals, np.diag(q), W)
    u_off = u_ref if tracking.effort == "deviation" else np.zeros(2)
    y_ref_j, q_j, P_j, u_off_j = (jnp.asarray(a) for a in (y_ref, q, P, u_off))

    def stage_cost(y, u, k, d):
        e = (y - y_ref_j.astype(y.dtype)).at[Y.x].set(0.0)
        du = u - u_off_j.astype(u.dtype)
        dt = interval_length(d.dt, k)
        return dt * (du @ d.W @ du + jnp.sum(q_j.astype(y.dtype) * e * e))

    def terminal_cost(y, d):
        e = (y - y_ref_j.astype(y.dtype)).at[Y.x].set(0.0)
        return e @ P_j.astype(y.dtype) @ e

    return dataclasses.replace(base, stage_cost=stage_cost, terminal_cost=terminal_cost,
                               terminal_eq=None)
