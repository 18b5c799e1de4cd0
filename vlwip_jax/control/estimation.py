"""State estimation for the MPCs: a Kalman filter at the sensor rate on the
planner's reduced ground model, a fixed-gain observer, or none.

The reduced state is ``y = [x, l, theta, xd, ld, thetad]`` (6,) [m, m, rad,
m/s, m/s, rad/s]; the measurement is the same six components (``xd`` fused
with the wheel's ``R_w phid``) with white noise. The filter predicts with RK4
of the planner's model under the held control and corrects with the gain of
a covariance recursion on the model linearised upright at rest, so the
recursion does not depend on the state (:func:`kalman_update`):

    y_pred = f(y_est, u, dt),              P_pred = A P A^T + Q
    L      = P_pred (P_pred + R)^-1
    y_est  = y_pred + L (z - y_pred),      P = (I - L) P_pred

Innovation gate: a reading component whose innovation ``z_i - y_pred_i``
exceeds ``gate_distance`` standard deviations of its prediction
(``sqrt((P_pred + R)_ii)``) is left out of the update (the update of the
remaining components is the exact one with those rows of ``C = I``
removed); a left-out component is only predicted, so its covariance grows
and the gate widens until a reading is explained again (re-acquisition).
Far beyond the noise (30 sigma by default), it keeps glitches out and
never touches good readings.

It starts from the task's start state fused with the first reading, so the
gain is large while the estimate is poor and settles to the steady-state gain
(:func:`kalman_gain`) within about a second. Why at the sensor rate: the
robot reads its sensors once per physics step (1 ms); an MPC at 100 Hz that
looks at one reading per period throws away nine in ten. Measurements:
``docs/control.md``.

An :class:`Estimator` is what the MPC engine (:mod:`vlwip_jax.control.mpc_engine`)
fuses its projected readings with: :func:`kalman_estimator`,
:func:`observer_estimator` or :func:`no_estimator`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.controller import Controller
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S, Y, lift_ground_state, reduce_ground_state
from vlwip_jax.tasks.common import SENSOR_PERIOD, hold_control_value
from vlwip_jax.tasks.drive import linearize, reduced_step

__all__ = ["KalmanSettings", "KalmanModel", "FilteredState", "Estimate", "Estimator",
           "linearize", "fused_measurement_std", "steady_state_kalman_gain", "kalman_gain",
           "kalman_model", "kalman_update", "kalman_correct", "predict", "filter_start",
           "filter_update",
           "reduced_measurement", "reduced_bounds", "kalman_estimator", "observer_estimator",
           "no_estimator", "kalman_filtered"]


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
      gate_distance: the innovation gate (module docstring), in standard
        deviations of the predicted innovation; ``inf``: no gate.
    """

    measurement_std: float = 0.2
    acceleration_std: tuple[float, float, float] = (1.0, 1.0, 3.0)
    position_std: float = 1e-3
    prior_std: float | None = 0.05
    gate_distance: float = 30.0

    def validate(self) -> "KalmanSettings":
        vals = (self.measurement_std, *self.acceleration_std, self.position_std,
                *(() if self.prior_std is None else (self.prior_std,)))
        if len(self.acceleration_std) != 3:
            raise ValueError(f"acceleration_std must be (x, l, theta), "
                             f"got {self.acceleration_std!r}")
        if not all(np.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"Kalman noise levels must be finite and > 0, got "
                             f"measurement_std={self.measurement_std!r}, "
                             f"acceleration_std={self.acceleration_std!r}, "
                             f"position_std={self.position_std!r}, "
                             f"prior_std={self.prior_std!r}")
        if not self.gate_distance > 0:
            raise ValueError(f"gate_distance must be > 0 (inf: no gate), "
                             f"got {self.gate_distance!r}")
        return self


def predict(params: VLWIPParams, y: jax.Array, u: jax.Array, dt) -> jax.Array:
    """The planner's model moved ``dt`` [s] from ``y`` (6,) under the held
    ``u`` (2,): one RK4 step."""
    return reduced_step(params, y, u, dt)


def fused_measurement_std(params: VLWIPParams, std: float) -> np.ndarray:
    """Measurement noise std of the six reduced components (6,) when every
    raw component has ``std`` and ``xd`` is fused with ``R_w phid`` by inverse
    variance (``xd`` then has ``std R_w / sqrt(1 + R_w^2)``)."""
    R = float(params.R_w)
    s = np.full(len(Y), float(std))
    s[Y.xd] = std * R / np.sqrt(1.0 + R * R)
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
        y_ref = np.zeros(len(Y))
        y_ref[Y.l] = float(params.l_nominal)
    A, _ = linearize(params, y_ref, hold_control_value(params), dt)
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
    readings that were not fed, uses ``A ~ I + n (A - I)`` and ``n Q``).
    Ungated (:func:`kalman_correct` gates)."""
    y, P_new, _ = kalman_correct(model, y_pred, P, z, periods)
    return y, P_new


def kalman_correct(model: KalmanModel, y_pred: jax.Array, P: jax.Array, z: jax.Array,
                   periods=1.0, gate_distance=np.inf, z_gate=None):
    """:func:`kalman_update` with the innovation gate: ``(y (6,), P (6, 6),
    accepted (6,) bool)``. Component ``i`` of ``z`` enters the update where
    ``z_gate`` (default ``z``: the reading before any projection) is finite
    and ``|z_gate_i - y_pred_i| <= gate_distance sqrt((P_pred + R)_ii)``; the
    others are left out (only predicted). All accepted: the plain update."""
    A, Q, R = (jnp.asarray(a, P.dtype) for a in model)
    n = jnp.asarray(periods, P.dtype)
    A_n = jnp.eye(A.shape[0], dtype=P.dtype) + n * (A - jnp.eye(A.shape[0], dtype=P.dtype))
    P_pred = A_n @ P @ A_n.T + n * Q
    z_gate = z if z_gate is None else z_gate
    spread = jnp.sqrt(jnp.diag(P_pred + R))
    accepted = (jnp.isfinite(z_gate) & jnp.isfinite(z)
                & (jnp.abs(z_gate - y_pred) <= gate_distance * spread))
    m = accepted.astype(P.dtype)  # C = I with the rejected rows removed
    P_m = P_pred * m[None, :]
    S = P_m * m[:, None] + R
    L = jnp.linalg.solve(S.T, P_m.T).T  # P_pred C^T (C P_pred C^T + R)^-1
    y = y_pred + L @ jnp.where(accepted, z - y_pred, 0.0)
    P_new = P_pred - L @ (m[:, None] * P_pred)
    return y, 0.5 * (P_new + P_new.T), accepted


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
                  sensor_period: float, lo=-jnp.inf, hi=jnp.inf, gate_distance=np.inf):
    """The estimate after the reading ``z`` (6,) at ``t`` [s]: ``(y (6,), P
    (6, 6), t_est (), rejected () bool)``. Predicts ``y_est`` with the held
    control ``u`` (2,) over ``t - t_est`` (:func:`predict`) and corrects with
    ``z`` projected on ``[lo, hi]`` (:func:`kalman_correct`: components that
    are not finite or fail the innovation gate on the unprojected ``z`` only
    predict; ``rejected``: some did); a reading at the estimate's own time is
    the one it already holds (no change). Projected on ``[lo, hi]``."""
    h = t - t_est
    fresh = h > 0
    y_pred = predict(params, y_est, u, h)
    y_pred = jnp.where(jnp.all(jnp.isfinite(y_pred)) & fresh, y_pred, y_est)
    y, P_new, accepted = kalman_correct(model, y_pred, P, jnp.clip(z, lo, hi),
                                        h / sensor_period, gate_distance, z_gate=z)
    ok = fresh & jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(P_new))
    return (jnp.clip(jnp.where(ok, y, y_pred), lo, hi), jnp.where(ok, P_new, P),
            jnp.where(fresh, t, t_est), fresh & ~jnp.all(accepted))


def reduced_measurement(params: VLWIPParams, obs: jax.Array, fuse_wheel: bool = True) -> jax.Array:
    """The reduced measurement (6,) of an observation ``[q, qd]`` (10,), with
    ``xd`` fused with the wheel's ``R_w phid`` (no slip: the same velocity;
    equal noise on both gives the inverse-variance weights ``1 : 1/R_w^2`` and
    the std of ``xd`` drops from sigma to ``R_w sigma / sqrt(1 + R_w^2)``)."""
    y = reduce_ground_state(obs)
    if not fuse_wheel:
        return y
    R = params.R_w
    w = 1.0 / R**2
    return y.at[Y.xd].set((y[Y.xd] + w * R * obs[S.phid]) / (1.0 + w))


def reduced_bounds(params: VLWIPParams) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` (6,) of the reduced state: the leg's stops and the
    pitch limits, the rest free. The true state is inside them (the prismatic
    stops and the second set of wheels), so the projection of a noisy reading
    on them is never farther from the truth than the reading itself."""
    lo, hi = np.full(len(Y), -np.inf), np.full(len(Y), np.inf)
    lo[Y.l], hi[Y.l] = float(params.l_min), float(params.l_max)
    lo[Y.theta], hi[Y.theta] = float(params.theta_min), float(params.theta_max)
    return lo, hi


class Estimate(NamedTuple):
    """An estimator's state (a pytree).

    Attributes:
      y: (n,) the estimate in planner coordinates (the MPC's start state).
      P: (n, n) its covariance (the Kalman filter's; carried unchanged by the
        others).
      t: () its time [s].
      u_prev: (m,) the control held since the last control step.
      rejected: () int32, readings the estimator left out (in part) since
        the last control step (the engine reports and resets it).
    """

    y: jax.Array
    P: jax.Array
    t: jax.Array
    u_prev: jax.Array
    rejected: jax.Array = np.int32(0)


class Estimator(NamedTuple):
    """``start(z0, u0) -> Estimate`` from the first projected reading ``z0``
    (n,) and a control ``u0`` (m,); ``update(estimate, z, t, first) ->
    Estimate`` by the reading ``z`` at ``t`` [s] (``first``: () bool, no
    control step before this one); ``senses``: readings between control
    steps are fused too (``Controller.sense``)."""

    start: Callable[[jax.Array, jax.Array], Estimate]
    update: Callable[[Estimate, jax.Array, jax.Array, jax.Array], Estimate]
    senses: bool


def kalman_estimator(params: VLWIPParams, settings: KalmanSettings = KalmanSettings(),
                     sensor_period: float = SENSOR_PERIOD, lower=-np.inf, upper=np.inf,
                     y_start=None) -> Estimator:
    """The Kalman filter on the reduced model, fed every reading (``sensor_period``
    [s] apart), readings and estimates projected on ``[lower, upper]`` (6,);
    the first estimate fuses ``y_start`` (6,) (std ``settings.prior_std``) with
    the first reading, or (``None``) is that reading."""
    settings = settings.validate()
    model_np = kalman_model(params, float(sensor_period), settings)
    start_np = None if y_start is None else np.asarray(y_start, float)

    def arrays(dtype):
        model = KalmanModel(*(jnp.asarray(a, dtype) for a in model_np))
        return model, jnp.asarray(lower, dtype), jnp.asarray(upper, dtype)

    def start(z0, u0):
        model, lo, hi = arrays(z0.dtype)
        y_prior = None if start_np is None else jnp.asarray(start_np, z0.dtype)
        y, P = filter_start(model, jnp.clip(z0, lo, hi), y_prior, settings.prior_std, lo, hi)
        return Estimate(y, P, jnp.zeros((), z0.dtype), jnp.asarray(u0, z0.dtype),
                        jnp.zeros((), jnp.int32))

    def update(est: Estimate, z, t, first):
        model, lo, hi = arrays(est.y.dtype)
        y, P, t_est, rejected = filter_update(params, model, est.y, est.P, est.t, est.u_prev,
                                              z, t, float(sensor_period), lo, hi,
                                              settings.gate_distance)
        return est._replace(y=y, P=P, t=t_est,
                            rejected=jnp.asarray(est.rejected, jnp.int32)
                            + rejected.astype(jnp.int32))

    return Estimator(start=start, update=update, senses=True)


def observer_estimator(params: VLWIPParams, gain: float, period: float, lower=-np.inf,
                       upper=np.inf) -> Estimator:
    """A fixed-gain observer on one reading per control step: ``y = y_pred + gain
    (z - y_pred)``, ``y_pred`` the last estimate moved one ``period`` [s] with
    the applied control (not on the first step), projected on ``[lower,
    upper]``; gain 1 passes the reading through."""

    def start(z0, u0):
        y = jnp.clip(z0, jnp.asarray(lower, z0.dtype), jnp.asarray(upper, z0.dtype))
        return Estimate(y, jnp.eye(z0.shape[0], dtype=z0.dtype), jnp.zeros((), z0.dtype),
                        jnp.asarray(u0, z0.dtype), jnp.zeros((), jnp.int32))

    def update(est: Estimate, z, t, first):
        dtype = est.y.dtype
        lo, hi = jnp.asarray(lower, dtype), jnp.asarray(upper, dtype)
        z_ok = jnp.all(jnp.isfinite(z))
        y_pred = predict(params, est.y, est.u_prev, jnp.asarray(period, dtype))
        y_pred = jnp.where(jnp.all(jnp.isfinite(y_pred)) & ~first, y_pred, est.y)
        y_new = y_pred + float(gain) * (jnp.clip(jnp.where(z_ok, z, y_pred), lo, hi) - y_pred)
        ok = z_ok & jnp.all(jnp.isfinite(y_new))
        return est._replace(y=jnp.clip(jnp.where(ok, y_new, y_pred), lo, hi), t=t)

    return Estimator(start=start, update=update, senses=False)


def no_estimator() -> Estimator:
    """The projected reading itself is the estimate."""

    def start(z0, u0):
        n = z0.shape[0]
        return Estimate(z0, jnp.zeros((n, n), z0.dtype), jnp.zeros((), z0.dtype),
                        jnp.asarray(u0, z0.dtype), jnp.zeros((), jnp.int32))

    def update(est: Estimate, z, t, first):
        return est._replace(y=z, t=t)

    return Estimator(start=start, update=update, senses=False)


class FilteredState(NamedTuple):
    """The state of :func:`kalman_filtered` (a pytree).

    Attributes:
      inner: the wrapped controller's state.
      y_est: (6,) the estimate ``[x, l, theta, xd, ld, thetad]``.
      P_est: (6, 6) its covariance.
      t_est: () its time [s].
      u_prev: (2,) the control applied since the last step [N m, N].
      rejected: () int32 readings the filter's gate left out since the last step.
    """

    inner: Any
    y_est: jax.Array
    P_est: jax.Array
    t_est: jax.Array
    u_prev: jax.Array
    rejected: jax.Array = np.int32(0)


def kalman_filtered(controller: Controller, params: VLWIPParams, start_state=None,
                    settings: KalmanSettings = KalmanSettings(),
                    sensor_period: float | None = None) -> Controller:
    """``controller`` (acting on ``[q, qd]``) acting on the drive MPC's Kalman
    estimate instead of the raw reading, lifted to ``[q, qd]`` (rolling without
    slip on flat ground): what a controller gains from the filter alone, e.g.
    the paper's PD (``vlwip sweep noise --controllers pd-kf``).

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
    sensor_period = SENSOR_PERIOD if sensor_period is None else float(sensor_period)
    start = None if start_state is None else np.asarray(start_state, float)
    if start is not None and start.shape != (len(S),):
        raise ValueError(f"start_state must be [q, qd] (10,), got shape {start.shape}")
    lo, hi = reduced_bounds(params)
    kf = kalman_estimator(params, settings, sensor_period, lo, hi,
                          None if start is None else reduce_ground_state(start))
    hold = hold_control_value(params)

    def measure(obs):
        return reduced_measurement(params, obs)

    def init(obs0):
        obs0 = jnp.asarray(obs0)
        est = kf.start(measure(obs0), jnp.asarray(hold, obs0.dtype))
        return FilteredState(controller.init(lift_ground_state(params, est.y)), est.y, est.P,
                             est.t, est.u_prev, est.rejected)

    def update(s: FilteredState, obs, t):
        obs = jnp.asarray(obs, s.y_est.dtype)
        t = jnp.asarray(t, s.y_est.dtype)
        est = kf.update(Estimate(s.y_est, s.P_est, s.t_est, s.u_prev, s.rejected),
                        measure(obs), t, False)
        return s._replace(y_est=est.y, P_est=est.P, t_est=est.t, rejected=est.rejected)

    def step(s: FilteredState, obs, t):
        s = update(s, obs, t)
        inner, u, info = controller.step(s.inner, lift_ground_state(params, s.y_est), t)
        info = info._replace(rejected=jnp.asarray(info.rejected, jnp.int32) + s.rejected)
        return s._replace(inner=inner, u_prev=jnp.asarray(u, s.u_prev.dtype),
                          rejected=jnp.zeros((), jnp.int32)), u, info

    return Controller(init=init, step=step, period=controller.period,
                      name=f"{controller.name}-kf", sense=update)
