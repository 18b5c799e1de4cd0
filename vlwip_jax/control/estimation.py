"""State estimation for the MPC: a steady-state Kalman filter on the
planner's reduced ground model, updated at the sensor rate.

The reduced state is ``y = [x, l, theta, xd, ld, thetad]`` (6,) [m, m, rad,
m/s, m/s, rad/s]; the measurement is the same six components (``xd`` fused
with the wheel's ``R_w phid``, see :func:`fused_measurement_std`) with white
noise. The filter is the textbook predictor-corrector with a constant gain:

    y_pred = f(y_est, u, dt)               (RK4 of the planner's model)
    P_pred = A P A^T + Q
    L      = P_pred (P_pred + R)^-1
    y_est  = y_pred + L (z - y_pred),      P = (I - L) P_pred

with ``A`` the model linearised at the operating point (upright at rest, ``u
= [0, m_b g]``) for the step ``dt`` (the sensor period), so the covariance
recursion does not depend on the state (:func:`kalman_update`). It starts
from the task's start state fused with the first reading (or from the first
reading alone, ``P = R``): the gain is large while the estimate is poor and
settles to the steady-state gain (:func:`kalman_gain`, the dual of
the LQR Riccati equation) within about a second. Process noise is white
acceleration noise on the three velocities (how far the template model's
prediction is from the simulated robot over one step), measurement noise is
``KalmanSettings.measurement_std`` on every component.

Measured why the transient matters (T4, C MuJoCo, 20 trials per sigma): with
the steady-state gain from the first step the position gains are about
1e-3 per reading, so the first reading's error (sigma on ``theta``, up to
0.4 rad) persisted for a second and the MPC fell in 1, 1, 3, 4 of 20 trials
at sigma 0.1 .. 0.4, all within 0.8 s.

Why a Kalman filter at the sensor rate: the paper adds noise "to sensor
readings at each timestep of the simulation", i.e. the robot reads its state
once per physics step (1 ms). A PD at 1 kHz sees every reading; an MPC at
100 Hz that looks at one reading per period throws away nine in ten. The
filter uses them all; its gain weighs the position readings (noisy, sigma on
``x``) against the integral of the fused wheel speed (0.17 sigma).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model.reduced import reduced_ode
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.ocp.integrators import rk4

__all__ = ["KalmanSettings", "KalmanModel", "FilteredState", "linearize", "fused_measurement_std",
           "steady_state_kalman_gain", "kalman_gain", "kalman_model", "kalman_update", "predict",
           "filter_start", "filter_update", "reduced_measurement", "kalman_filtered"]


@dataclasses.dataclass(frozen=True)
class KalmanSettings:
    """The noise model behind the steady-state gain.

    Attributes:
      measurement_std: standard deviation of each observed component before
        fusion [m, rad, m/s, rad/s] (the filter's design value, not
        necessarily the true noise; only its ratio to the process noise sets
        the gain).
      acceleration_std: ``(x, l, theta)`` white acceleration noise densities
        [m/s^2/sqrt(Hz), m/s^2/sqrt(Hz), rad/s^2/sqrt(Hz)]: the discrete
        velocity variance per step ``dt`` is ``acceleration_std^2 dt``.
      position_std: a small white noise density on the positions
        [m/sqrt(Hz), rad/sqrt(Hz)] (keeps the Riccati equation well posed).
      prior_std: the first estimate fuses the task's start state with this
        standard deviation on every component (the robot is placed at its
        start) with the first reading; ``None``: the first reading alone.
    """

    measurement_std: float = 0.2
    acceleration_std: tuple[float, float, float] = (1.0, 1.0, 3.0)
    position_std: float = 1e-3
    prior_std: float | None = 0.05

    def validate(self) -> "KalmanSettings":
        vals = (self.measurement_std, *self.acceleration_std, self.position_std,
                *(() if self.prior_std is None else (self.prior_std,)))
        if len(self.acceleration_std) != 3:
            raise ValueError(f"acceleration_std must be (x, l, theta), got {self.acceleration_std!r}")
        if not all(np.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"Kalman noise levels must be finite and > 0, got "
                             f"measurement_std={self.measurement_std!r}, "
                             f"acceleration_std={self.acceleration_std!r}, "
                             f"position_std={self.position_std!r}, "
                             f"prior_std={self.prior_std!r}")
        return self


def predict(params: VLWIPParams, y: jax.Array, u: jax.Array, dt) -> jax.Array:
    """The planner's model moved ``dt`` [s] from ``y`` (6,) under the held
    ``u`` (2,): one RK4 step."""
    return rk4(reduced_ode)(params, y, u, dt)


def linearize(params: VLWIPParams, y_ref, u_ref, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A (6, 6), B (6, 2))``: the Jacobians of :func:`predict` at
    ``(y_ref, u_ref)`` for the step ``dt`` [s], in float64 (NumPy)."""
    with jax.enable_x64(True):
        p64 = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), params)
        f = lambda y, u: predict(p64, y, u, jnp.asarray(dt, jnp.float64))  # noqa: E731
        y0 = jnp.asarray(y_ref, jnp.float64)
        u0 = jnp.asarray(u_ref, jnp.float64)
        return np.asarray(jax.jacfwd(f, 0)(y0, u0)), np.asarray(jax.jacfwd(f, 1)(y0, u0))


def fused_measurement_std(params: VLWIPParams, std: float) -> np.ndarray:
    """Measurement noise std of the six reduced components (6,) when every
    raw component has ``std`` and ``xd`` is fused with ``R_w phid`` by inverse
    variance (``xd`` then has ``std R_w / sqrt(1 + R_w^2)``)."""
    R = float(params.R_w)
    s = np.full(6, float(std))
    s[3] = std * R / np.sqrt(1.0 + R * R)
    return s


def steady_state_kalman_gain(A: np.ndarray, Q: np.ndarray, R: np.ndarray,
                             iterations: int = 200000, tol: float = 1e-12) -> np.ndarray:
    """The steady-state gain ``L`` (n, n) of a filter measuring the whole
    state (``C = I``) of ``y+ = A y + w``, ``w ~ N(0, Q)``, ``z = y + v``,
    ``v ~ N(0, R)``: ``P = A (P - P (P + R)^-1 P) A^T + Q`` (the a-priori
    covariance, by fixed-point iteration), ``L = P (P + R)^-1``."""
    P = np.array(Q, float)
    for _ in range(iterations):
        L = np.linalg.solve((P + R).T, P.T).T
        P_post = P - L @ P
        P_new = A @ P_post @ A.T + Q
        P_new = 0.5 * (P_new + P_new.T)
        done = np.max(np.abs(P_new - P)) <= tol * max(1.0, np.max(np.abs(P_new)))
        P = P_new
        if done:
            break
    else:
        raise RuntimeError("the Kalman Riccati iteration did not converge")
    return np.linalg.solve((P + R).T, P.T).T


class KalmanModel(NamedTuple):
    """The linear noise model of the filter (arrays (6, 6)).

    Attributes:
      A: the state transition over one sensor period.
      Q: process noise covariance per period.
      R: measurement noise covariance (also the first estimate's).
    """

    A: jax.Array
    Q: jax.Array
    R: jax.Array


def kalman_model(params: VLWIPParams, dt: float, settings: KalmanSettings = KalmanSettings(),
                 y_ref=None) -> KalmanModel:
    """The :class:`KalmanModel` (NumPy float64) for the sensor period ``dt``
    [s], linearised upright at rest (``y_ref`` default ``[0, l_nominal, 0, 0,
    0, 0]``, ``u = [0, m_b g]``)."""
    settings = settings.validate()
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"sensor period dt must be a positive number of seconds, got {dt!r}")
    if y_ref is None:
        y_ref = np.array([0.0, float(params.l_nominal), 0.0, 0.0, 0.0, 0.0])
    u_ref = np.array([0.0, float(params.m_b) * float(params.g)])
    A, _ = linearize(params, y_ref, u_ref, dt)
    q = np.concatenate([np.full(3, settings.position_std), np.asarray(settings.acceleration_std)])
    Q = np.diag(q * q * dt)
    Rv = np.diag(fused_measurement_std(params, settings.measurement_std) ** 2)
    return KalmanModel(A, Q, Rv)


def kalman_gain(params: VLWIPParams, dt: float, settings: KalmanSettings = KalmanSettings(),
                y_ref=None) -> np.ndarray:
    """The steady-state gain ``L`` (6, 6) of :func:`kalman_model` (NumPy)."""
    A, Q, Rv = kalman_model(params, dt, settings, y_ref)
    return steady_state_kalman_gain(A, Q, Rv)


def kalman_update(model: KalmanModel, y_pred: jax.Array, P: jax.Array, z: jax.Array,
                  periods=1.0) -> tuple[jax.Array, jax.Array]:
    """One filter update: ``(y_est (6,), P (6, 6))`` from the model's
    prediction ``y_pred`` (6,), the last covariance ``P`` and the reading ``z``
    (6,). ``periods`` () >= 0: how many sensor periods ``y_pred`` is ahead of
    ``P`` (1: the next reading; 0: no prediction; a gap of ``n`` periods,
    readings that were not fed, uses ``A ~ I + n (A - I)`` and ``n Q``)."""
    A, Q, R = (jnp.asarray(a, P.dtype) for a in model)
    n = jnp.asarray(periods, P.dtype)
    A_n = jnp.eye(A.shape[0], dtype=P.dtype) + n * (A - jnp.eye(A.shape[0], dtype=P.dtype))
    P_pred = A_n @ P @ A_n.T + n * Q
    S = P_pred + R
    L = jnp.linalg.solve(S.T, P_pred.T).T  # P_pred S^-1 (both symmetric)
    y = y_pred + L @ (z - y_pred)
    P_new = P_pred - L @ P_pred
    return y, 0.5 * (P_new + P_new.T)


def filter_start(model: KalmanModel, z: jax.Array, y_start=None, prior_std: float | None = None,
                 lo=-jnp.inf, hi=jnp.inf) -> tuple[jax.Array, jax.Array]:
    """The first estimate ``(y (6,), P (6, 6))`` from the first reading ``z``
    (6,): with a prior, ``y_start`` (6,) of std ``prior_std`` on every
    component fused with it; else the reading alone (``P = R``). Projected
    on ``[lo, hi]``."""
    if y_start is None or prior_std is None:
        return jnp.clip(z, lo, hi), model.R
    P_prior = jnp.eye(6, dtype=model.R.dtype) * prior_std**2
    y, P = kalman_update(model, jnp.asarray(y_start, model.R.dtype), P_prior, z, 0.0)
    return jnp.clip(y, lo, hi), P


def filter_update(params: VLWIPParams, model: KalmanModel, y_est, P, t_est, u, z, t,
                  sensor_period: float, lo=-jnp.inf, hi=jnp.inf):
    """The estimate after the reading ``z`` (6,) at ``t`` [s]: ``(y (6,), P
    (6, 6), t_est ())``. Predicts ``y_est`` with the held control ``u`` (2,)
    over ``t - t_est`` (:func:`predict`) and corrects (:func:`kalman_update`);
    a reading at the estimate's own time is the one it already holds (no
    change), a non-finite one only predicts. Projected on ``[lo, hi]``."""
    h = t - t_est
    fresh = h > 0
    y_pred = predict(params, y_est, u, h)
    y_pred = jnp.where(jnp.all(jnp.isfinite(y_pred)) & fresh, y_pred, y_est)
    y, P_new = kalman_update(model, y_pred, P, z, h / sensor_period)
    ok = fresh & jnp.all(jnp.isfinite(z)) & jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(P_new))
    return (jnp.clip(jnp.where(ok, y, y_pred), lo, hi), jnp.where(ok, P_new, P),
            jnp.where(fresh, t, t_est))


def reduced_measurement(params: VLWIPParams, obs: jax.Array, fuse_wheel: bool = True) -> jax.Array:
    """The reduced measurement (6,) of an observation ``[q, qd]`` (10,):
    ``[x, l, theta, xd, ld, thetad]`` with ``xd`` fused with the wheel's ``R_w
    phid`` (no slip: the same velocity; equal noise on both gives the
    inverse-variance weights ``1 : 1/R_w^2``, and the noise std of ``xd`` drops
    from sigma to ``R_w sigma / sqrt(1 + R_w^2)``, 0.17 sigma)."""
    from vlwip_jax.tasks import reduce_ground_state

    y = reduce_ground_state(obs)
    if not fuse_wheel:
        return y
    R = params.R_w
    w = 1.0 / R**2
    return y.at[3].set((y[3] + w * R * obs[7]) / (1.0 + w))


class FilteredState(NamedTuple):
    """The state of :func:`kalman_filtered` (a pytree).

    Attributes:
      inner: the wrapped controller's state.
      y_est: (6,) the estimate ``[x, l, theta, xd, ld, thetad]``.
      P_est: (6, 6) its covariance.
      t_est: () its time [s].
      u_prev: (2,) the control applied since the last step [N m, N].
    """

    inner: Any
    y_est: jax.Array
    P_est: jax.Array
    t_est: jax.Array
    u_prev: jax.Array


def kalman_filtered(controller, params: VLWIPParams, start_state=None,
                    settings: KalmanSettings = KalmanSettings(),
                    sensor_period: float | None = None):
    """``controller`` (a :class:`~vlwip_jax.control.base.Controller` acting
    on ``[q, qd]``) acting on this module's Kalman estimate instead of the raw
    reading: every reading (``sense`` between steps, and the one at each step)
    updates the estimate, and the controller sees it lifted to ``[q, qd]``
    (rolling without slip on flat ground:
    :func:`~vlwip_jax.tasks.lift_ground_state`). The same filter as the
    drive MPC's (:class:`~vlwip_jax.control.mpc.MPCSettings` ``kalman``):
    what a controller gains from the filter alone, e.g. the paper's PD
    (``vlwip sweep noise --controllers pd-kf``).

    Args:
      controller: the controller to wrap.
      params: the filter model's robot parameters.
      start_state: ``[q, qd]`` (10,) the estimate starts from (fused with the
        first reading, ``settings.prior_std``); ``None`` or ``prior_std
        None``: the first reading alone.
      settings: :class:`KalmanSettings`.
      sensor_period: the period the covariance is designed for [s]
        (default: the closed loops' physics step).
    """
    from vlwip_jax.controller import Controller
    from vlwip_jax.tasks import lift_ground_state
    from vlwip_jax.sim.mujoco_model import DEFAULT_TIMESTEP

    settings = settings.validate()
    sensor_period = DEFAULT_TIMESTEP if sensor_period is None else float(sensor_period)
    km_np = kalman_model(params, sensor_period, settings)
    y_lo = np.array([-np.inf, float(params.l_min), float(params.theta_min), -np.inf, -np.inf, -np.inf])
    y_hi = np.array([np.inf, float(params.l_max), float(params.theta_max), np.inf, np.inf, np.inf])
    start = None if start_state is None else np.asarray(start_state, float)
    if start is not None and start.shape != (10,):
        raise ValueError(f"start_state must be [q, qd] (10,), got shape {start.shape}")
    hold = np.array([0.0, float(params.m_b) * float(params.g)])

    def arrays(dtype):
        km = KalmanModel(*(jnp.asarray(a, dtype) for a in km_np))
        return km, jnp.asarray(y_lo, dtype), jnp.asarray(y_hi, dtype)

    def init(obs0):
        obs0 = jnp.asarray(obs0)
        dtype = obs0.dtype
        km, lo, hi = arrays(dtype)
        z = jnp.clip(reduced_measurement(params, obs0), lo, hi)
        y_start = None if start is None else start[[0, 3, 4, 5, 8, 9]]
        y0, P0 = filter_start(km, z, y_start, settings.prior_std, lo, hi)
        return FilteredState(controller.init(lift_ground_state(params, y0)), y0, P0,
                             jnp.zeros((), dtype), jnp.asarray(hold, dtype))

    def update(s: FilteredState, obs, t):
        obs = jnp.asarray(obs, s.y_est.dtype)
        t = jnp.asarray(t, s.y_est.dtype)
        km, lo, hi = arrays(s.y_est.dtype)
        z = jnp.clip(reduced_measurement(params, obs), lo, hi)
        y, P, t_est = filter_update(params, km, s.y_est, s.P_est, s.t_est, s.u_prev, z, t,
                                    sensor_period, lo, hi)
        return s._replace(y_est=y, P_est=P, t_est=t_est)

    def step(s: FilteredState, obs, t):
        s = update(s, obs, t)
        inner, u, info = controller.step(s.inner, lift_ground_state(params, s.y_est), t)
        return s._replace(inner=inner, u_prev=jnp.asarray(u, s.u_prev.dtype)), u, info

    return Controller(init=init, step=step, period=controller.period,
                      name=f"{controller.name}-kf", sense=update)
