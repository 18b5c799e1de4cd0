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
from vlwip_jax.ocp.problem import Problem
from vlwip_jax.tasks.common import (CostWeights, TrackingWeights, check_weights, hold_control_value,
                                    interval_length, param_key, params_of_key, weight_vector)
from vlwip_jax.tasks.drive import (TrackingCost, fast_drive_problem, tracking_cost,
                                   tracking_cost_of)

__all__ = ["NoiseSweep", "GoalTracking", "GOAL_WEIGHTS", "goal_problem", "goal_cost"]


@dataclasses.dataclass(frozen=True)
class NoiseSweep:
    """T4 (paper VI-A): T1 in closed loop with observation noise."""

    sigmas: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4)
    trials: int = 20
    episode: float = 5.0  # s
    # Goal components of the metric, as indices into [q, qd]: x, theta, xd, ld, thetad.
    metric_components: tuple[int, ...] = (0, 4, 5, 8, 9)
    mpc_iterations: int = 1  # real-time iterations per MPC step (3 did no better)


GOAL_WEIGHTS = ("q_x", "q_l", "q_theta", "q_xd", "q_ld", "q_thetad")
"""The names of T4's tracking weights (:meth:`GoalTracking.weights`)."""


@dataclasses.dataclass(frozen=True)
class GoalTracking(TrackingWeights):
    """The cost of T4's MPC (:func:`goal_problem`, :func:`goal_cost`).

    Stage cost ``dt (u^T W u + e^T Q e)`` with T1's weight ``W`` and the
    deviation ``e = y - [x_goal, l_ref, 0, 0, 0, 0]`` of the reduced state from
    the goal at rest, ``Q = diag(q_x, q_l, q_theta, q_xd, q_ld, q_thetad)``;
    terminal cost ``e_N^T P e_N``, ``P`` the discrete LQR cost-to-go of the
    same stage cost at the goal (``u* = [0, m_b g]``).

    The weights are data (``Q`` and ``P`` in the problem's data,
    :func:`goal_cost`): one compiled MPC serves any weights; these fields are
    the defaults (:meth:`weights`).

    Attributes:
      q_x, q_l, q_theta, q_xd, q_ld, q_thetad: the diagonal of ``Q``.
      l_ref: the leg length held [m]; ``None``: ``params.l_nominal``.
      horizon: a fixed receding horizon [s]; ``None``: T1's shrinking
        horizon ``max(T - t, T_min)``.
    """

    WEIGHT_NAMES = GOAL_WEIGHTS  # the weights (data); the other fields are static

    q_x: float = 3.0
    q_l: float = 100.0
    q_theta: float = 30.0
    q_xd: float = 3.0
    q_ld: float = 1.0
    q_thetad: float = 3.0
    l_ref: float | None = None
    horizon: float | None = 1.0

    def validate(self) -> "GoalTracking":
        check_weights(self.weights(), GOAL_WEIGHTS)
        if self.horizon is not None and not (np.isfinite(self.horizon) and self.horizon > 0):
            raise ValueError(f"horizon must be a positive number of seconds or None, "
                             f"got {self.horizon!r}")
        return self


def goal_cost(tracking: GoalTracking, params: VLWIPParams | None, x_goal: float,
              knot_dt: float = 0.05, weights: dict | None = None) -> TrackingCost:
    """The data of :func:`goal_problem`'s cost (``DriveData.cost``): ``Q`` of
    ``weights`` (a dict of :data:`GOAL_WEIGHTS`, may be traced; ``None``:
    ``tracking``'s) and ``P``, the LQR cost-to-go at the goal ``x_goal`` [m]
    for the knot step ``knot_dt`` [s], differentiable in the weights."""
    tracking = tracking.validate()
    params = default_params() if params is None else params
    w = check_weights(tracking.weights() if weights is None else weights, GOAL_WEIGHTS)
    q = weight_vector([w[n] for n in GOAL_WEIGHTS])
    W = np.asarray(CostWeights().matrix(), float)
    return tracking_cost(params, tracking.target(params, x=float(x_goal)),
                         hold_control_value(params), float(knot_dt), q, W)


def goal_problem(intervals: int, x_goal: float, tracking: GoalTracking,
                 params: VLWIPParams | None = None) -> Problem:
    """T4's planning problem: T1's closed-form model and path rows
    (:func:`~vlwip_jax.tasks.drive.fast_drive_problem`) with the cost of
    ``tracking`` toward ``x = x_goal`` [m] at rest, its weights and terminal
    matrix read from ``DriveData.cost`` (:func:`goal_cost`). One object per
    static part of the settings (not per weights: one compile serves them)."""
    tracking = tracking.validate()
    params = default_params() if params is None else params
    return _goal_problem(int(intervals), float(x_goal), tracking.static(), param_key(params))


@functools.cache
def _goal_problem(intervals: int, x_goal: float, tracking: GoalTracking, pkey: tuple) -> Problem:
    # a NumPy constant: the problem is cached and may first be built under a trace
    y_ref_j = tracking.target(params_of_key(pkey), x=x_goal)

    def stage_cost(y, u, k, d):
        e = y - jnp.asarray(y_ref_j, y.dtype)
        dt = interval_length(d.dt, k)
        return dt * (u @ d.W @ u + jnp.sum(tracking_cost_of(d).q.astype(y.dtype) * e * e))

    def terminal_cost(y, d):
        e = y - jnp.asarray(y_ref_j, y.dtype)
        return e @ tracking_cost_of(d).P.astype(y.dtype) @ e

    return dataclasses.replace(fast_drive_problem(intervals), stage_cost=stage_cost,
                               terminal_cost=terminal_cost, terminal_eq=None)
