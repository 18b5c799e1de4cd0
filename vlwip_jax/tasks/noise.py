"""T4 (paper VI-A): T1 in closed loop under sensor noise, and its MPC's problem.

The MPC re-poses T1 as a stabilising receding-horizon design
(:func:`goal_problem`): T1's model and path rows, a quadratic tracking cost
toward the goal at rest plus T1's minimum-energy term, the LQR cost-to-go at
the goal as terminal cost, no terminal equality (minimum energy with a hard
terminal goal asks nothing of the path and fell under noise;
``docs/control.md``).
"""

from __future__ import annotations

import dataclasses
import functools

import jax.numpy as jnp
import numpy as np

from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import Y
from vlwip_jax.ocp.problem import Problem
from vlwip_jax.tasks.common import (CostWeights, hold_control_value, interval_length, param_key,
                                    params_of_key)
from vlwip_jax.tasks.drive import fast_drive_problem, lqr_cost_to_go

__all__ = ["NoiseSweep", "GoalTracking", "goal_problem"]


@dataclasses.dataclass(frozen=True)
class NoiseSweep:
    """T4 (paper VI-A): T1 in closed loop with observation noise."""

    sigmas: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4)
    trials: int = 20
    episode: float = 5.0  # s
    # Goal components of the metric, as indices into [q, qd]: x, theta, xd, ld, thetad.
    metric_components: tuple[int, ...] = (0, 4, 5, 8, 9)
    mpc_iterations: int = 1  # real-time iterations per MPC step (3 did no better)


@dataclasses.dataclass(frozen=True)
class GoalTracking:
    """The cost of T4's MPC (:func:`goal_problem`), static.

    Stage cost ``dt (u^T W u + e^T Q e)`` with T1's weight ``W`` and the
    deviation ``e = y - [x_goal, l_ref, 0, 0, 0, 0]`` of the reduced state from
    the goal at rest, ``Q = diag(q_x, q_l, q_theta, q_xd, q_ld, q_thetad)``;
    terminal cost ``e_N^T P e_N``, ``P`` the discrete LQR cost-to-go of the
    same stage cost at the goal (``u* = [0, m_b g]``).

    Attributes:
      q_x, q_l, q_theta, q_xd, q_ld, q_thetad: the diagonal of ``Q``.
      l_ref: the leg length held [m]; ``None``: ``params.l_nominal``.
      horizon: a fixed receding horizon [s]; ``None``: T1's shrinking
        horizon ``max(T - t, T_min)``.
    """

    q_x: float = 3.0
    q_l: float = 100.0
    q_theta: float = 30.0
    q_xd: float = 3.0
    q_ld: float = 1.0
    q_thetad: float = 3.0
    l_ref: float | None = None
    horizon: float | None = 1.0

    def validate(self) -> "GoalTracking":
        w = (self.q_x, self.q_l, self.q_theta, self.q_xd, self.q_ld, self.q_thetad)
        if not all(np.isfinite(v) and v >= 0 for v in w):
            raise ValueError(f"tracking weights must be finite and >= 0, got {w}")
        if self.horizon is not None and not (np.isfinite(self.horizon) and self.horizon > 0):
            raise ValueError(f"horizon must be a positive number of seconds or None, "
                             f"got {self.horizon!r}")
        return self


def goal_problem(intervals: int, x_goal: float, tracking: GoalTracking,
                 params: VLWIPParams | None = None, knot_dt: float = 0.05) -> Problem:
    """T4's planning problem: T1's closed-form model and path rows
    (:func:`~vlwip_jax.tasks.drive.fast_drive_problem`) with the cost of
    ``tracking`` toward ``x = x_goal`` [m] at rest; the LQR terminal cost is
    computed for the knot step ``knot_dt`` [s]. One object per set of numbers
    (they are baked into the cost, so the problem is cached on them)."""
    tracking = tracking.validate()
    params = default_params() if params is None else params
    return _goal_problem(int(intervals), float(x_goal), tracking, param_key(params),
                         float(knot_dt))


@functools.cache
def _goal_problem(intervals: int, x_goal: float, tracking: GoalTracking, pkey: tuple,
                  knot_dt: float) -> Problem:
    params = params_of_key(pkey)
    l_ref = float(params.l_nominal) if tracking.l_ref is None else float(tracking.l_ref)
    y_ref = np.zeros(len(Y))
    y_ref[Y.x], y_ref[Y.l] = x_goal, l_ref
    u_ref = hold_control_value(params)
    q = np.array([tracking.q_x, tracking.q_l, tracking.q_theta, tracking.q_xd,
                  tracking.q_ld, tracking.q_thetad])
    W = np.asarray(CostWeights().matrix(), float)
    P = lqr_cost_to_go(params, y_ref, u_ref, knot_dt, np.diag(q), W)
    y_ref_j, q_j, P_j = (jnp.asarray(a) for a in (y_ref, q, P))

    def stage_cost(y, u, k, d):
        e = y - y_ref_j.astype(y.dtype)
        dt = interval_length(d.dt, k)
        return dt * (u @ d.W @ u + jnp.sum(q_j.astype(y.dtype) * e * e))

    def terminal_cost(y, d):
        e = y - y_ref_j.astype(y.dtype)
        return e @ P_j.astype(y.dtype) @ e

    return dataclasses.replace(fast_drive_problem(intervals), stage_cost=stage_cost,
                               terminal_cost=terminal_cost, terminal_eq=None)
