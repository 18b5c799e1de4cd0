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
from vlwip_jax.tasks.common import (CostWeights, TrackingWeights, check_weights, hold_control_value,
                                    interval_length, param_key, params_of_key, weight_vector)
from vlwip_jax.tasks.drive import (TrackingCost, fast_drive_problem, tracking_cost,
                                   tracking_cost_of)

__all__ = ["TerrainSweep", "SpeedTracking", "SPEED_WEIGHTS", "speed_problem", "speed_cost"]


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


SPEED_WEIGHTS = ("q_l", "q_theta", "q_xd", "q_ld", "q_thetad")
"""The names of T5's tracking weights (:meth:`SpeedTracking.weights`)."""


@dataclasses.dataclass(frozen=True)
class SpeedTracking(TrackingWeights):
    """The cost of T5's MPC (:func:`speed_problem`, :func:`speed_cost`).

    Stage cost ``dt (du^T W du + e^T Q e)``: T1's weight ``W`` on ``du = u``
    (``effort="energy"``, the paper's term) or ``u - [0, m_b g]``
    (``"deviation"``), and the tracking error ``e = [l - l_ref, theta, xd -
    speed, ld, thetad]`` with ``Q = diag(q_l, q_theta, q_xd, q_ld, q_thetad)``
    (``x`` is free: speed, not position, is tracked). Terminal cost
    ``terminal="lqr"``: ``(y_N - y*)^T P (y_N - y*)``, ``P`` the discrete LQR
    cost-to-go at the target; ``"equality"``: minimum energy alone with the
    hard terminal equality ``[theta, xd - speed, ld, thetad] = 0`` (the
    previous design, kept for comparison; it falls).

    The weights are data: the problem is built from the rest (static) and
    reads ``Q`` and ``P`` from its data (:func:`speed_cost`), so one compiled
    MPC serves any weights and they can be differentiated; these fields are
    the defaults (:meth:`weights`).

    Attributes:
      q_l, q_theta, q_xd, q_ld, q_thetad: the diagonal of ``Q`` [1/(m^2 s),
        1/(rad^2 s), s/m^2, s/m^2, s/rad^2].
      l_ref: the leg length held [m]; ``None``: ``params.l_nominal``.
      terminal: ``"lqr"`` or ``"equality"``.
      effort: ``"energy"`` or ``"deviation"``.
    """

    WEIGHT_NAMES = SPEED_WEIGHTS  # the weights (data); the other fields are static

    q_l: float = 100.0
    q_theta: float = 30.0
    q_xd: float = 3.0
    q_ld: float = 1.0
    q_thetad: float = 0.1
    l_ref: float | None = None
    terminal: str = "lqr"
    effort: str = "energy"

    def validate(self) -> "SpeedTracking":
        check_weights(self.weights(), SPEED_WEIGHTS)
        if self.terminal not in ("lqr", "equality"):
            raise ValueError(f"terminal must be 'lqr' or 'equality', got {self.terminal!r}")
        if self.effort not in ("energy", "deviation"):
            raise ValueError(f"effort must be 'energy' or 'deviation', got {self.effort!r}")
        return self


def speed_cost(tracking: SpeedTracking, params: VLWIPParams | None, speed: float,
               knot_dt: float, weights: dict | None = None) -> TrackingCost | None:
    """The data of :func:`speed_problem`'s cost (``DriveData.cost``): ``Q`` of
    ``weights`` (a dict of :data:`SPEED_WEIGHTS`, may be traced; ``None``:
    ``tracking``'s) and ``P``, the LQR cost-to-go at the target ``speed``
    [m/s] for the knot step ``knot_dt`` [s] (the plan's data must use the
    same step), differentiable in the weights. ``None`` for
    ``terminal="equality"`` (minimum energy: no tracking data)."""
    tracking = tracking.validate()
    if tracking.terminal == "equality":
        return None
    params = default_params() if params is None else params
    w = check_weights(tracking.weights() if weights is None else weights, SPEED_WEIGHTS)
    q = weight_vector([0.0] + [w[n] for n in SPEED_WEIGHTS])
    W = np.asarray(CostWeights().matrix(), float)
    return tracking_cost(params, tracking.target(params, xd=float(speed)),
                         hold_control_value(params), float(knot_dt), q, W)


def speed_problem(intervals: int, speed: float, tracking: SpeedTracking = SpeedTracking(),
                  params: VLWIPParams | None = None) -> Problem:
    """T5's planning problem: T1's closed-form flat-ground model and path rows
    (:func:`~vlwip_jax.tasks.drive.fast_drive_problem`), no position goal
    (``DriveData.x_goal`` unused), the cost of ``tracking`` toward ``speed``
    [m/s] with its weights and terminal matrix read from ``DriveData.cost``
    (:func:`speed_cost`). One object per static part of the settings (not
    per weights: one compile serves them all)."""
    tracking = tracking.validate()
    params = default_params() if params is None else params
    return _speed_problem(int(intervals), float(speed), tracking.static(), param_key(params))


@functools.cache
def _speed_problem(intervals: int, speed: float, tracking: SpeedTracking,
                   pkey: tuple) -> Problem:
    base = fast_drive_problem(intervals)
    if tracking.terminal == "equality":
        def terminal_eq(y, d):
            return jnp.stack([y[Y.theta], y[Y.xd] - speed, y[Y.ld], y[Y.thetad]])

        return dataclasses.replace(base, terminal_eq=terminal_eq)
    params = params_of_key(pkey)
    y_ref = tracking.target(params, xd=speed)
    u_off = hold_control_value(params) if tracking.effort == "deviation" else np.zeros(2)
    # NumPy constants: the problem is cached and may first be built under a trace
    y_ref_j, u_off_j = y_ref, u_off

    def stage_cost(y, u, k, d):
        c = tracking_cost_of(d)
        e = (y - jnp.asarray(y_ref_j, y.dtype)).at[Y.x].set(0.0)
        du = u - jnp.asarray(u_off_j, u.dtype)
        dt = interval_length(d.dt, k)
        return dt * (du @ d.W @ du + jnp.sum(c.q.astype(y.dtype) * e * e))

    def terminal_cost(y, d):
        e = (y - jnp.asarray(y_ref_j, y.dtype)).at[Y.x].set(0.0)
        return e @ tracking_cost_of(d).P.astype(y.dtype) @ e

    return dataclasses.replace(base, stage_cost=stage_cost, terminal_cost=terminal_cost,
                               terminal_eq=None)
