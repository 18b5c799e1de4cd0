"""The MPC's Kalman filter (vlwip_jax.control.estimation) and its use through
``Controller.sense``."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control import estimation as est
from vlwip_jax.control.mpc import NOISE_SETTINGS, MPCSettings, mpc_controller, sweep_controller
from vlwip_jax.model.params import default_params
from vlwip_jax.tasks import DriveTask

P = default_params()
DT = 1e-3


def test_scalar_random_walk_gain_matches_closed_form():
    """x+ = x + w (var q), z = x + v (var r): the a-priori steady-state
    variance solves p^2 - q p - q r = 0, the gain is p / (p + r)."""
    for q, r in [(1e-4, 1e-2), (1.0, 1.0), (0.3, 4.0)]:
        p = 0.5 * (q + np.sqrt(q * q + 4 * q * r))
        L = est.steady_state_kalman_gain(np.eye(1), np.array([[q]]), np.array([[r]]))
        np.testing.assert_allclose(L[0, 0], p / (p + r), rtol=1e-7)


def test_time_varying_updates_settle_to_the_steady_state_gain():
    """Starting from P = R, the covariance recursion of ``kalman_update``
    converges to the steady-state gain of ``kalman_gain``."""
    model = est.kalman_model(P, DT)
    L_ss = est.kalman_gain(P, DT)
    with jax.enable_x64(True):
        m64 = est.KalmanModel(*(jnp.asarray(a, jnp.float64) for a in model))
        step = jax.jit(lambda Pc: est.kalman_update(m64, jnp.zeros(6), Pc, jnp.zeros(6),
                                                    1.0)[1])
        Pc = m64.R
        for _ in range(20000):
            Pc = step(Pc)
        P_pred = np.asarray(m64.A @ Pc @ m64.A.T + m64.Q)
    L = P_pred @ np.linalg.inv(P_pred + model.R)
    np.testing.assert_allclose(L, L_ss, atol=1e-6)
    # the filter trusts the fused wheel speed more than the raw positions
    assert L_ss[3, 3] > L_ss[0, 0]
    assert np.all(np.linalg.eigvals(np.eye(6) - L_ss).real < 1.0)


def test_filter_error_matches_its_covariance_on_the_linear_model():
    """A simulated linear system with exactly the filter's noise (the VL-WIP
    linearised upright, stabilised by an LQR so the simulation stays
    bounded; the filter's ``A`` is the closed loop's): the estimate's error
    variance after the transient matches the filter's posterior covariance
    (velocities within 10 %; positions, whose errors stay correlated over
    about a thousand readings so that 18 s hold few independent samples,
    within a factor 1.6) and is below the measurement noise."""
    from vlwip_jax.tasks.drive import lqr_cost_to_go as _lqr_cost_to_go

    y_ref = np.array([0.0, float(P.l_nominal), 0, 0, 0, 0])
    u_ref = np.array([0.0, float(P.m_b * P.g)])
    A, B = est.linearize(P, y_ref, u_ref, DT)
    Qc, Wc = np.diag([1.0, 100, 30, 3, 1, 3]), np.diag([1.0, 1e-3])
    Pl = _lqr_cost_to_go(P, y_ref, u_ref, DT, Qc, Wc)
    K = np.linalg.solve(DT * Wc + B.T @ Pl @ B, B.T @ Pl @ A)
    A_cl = A - B @ K
    _, Q, R = est.kalman_model(P, DT)
    rng = np.random.default_rng(0)
    n = 20000
    w = rng.multivariate_normal(np.zeros(6), Q, size=n)
    v = rng.multivariate_normal(np.zeros(6), R, size=n)
    xs = np.empty((n, 6))
    x = np.zeros(6)
    for i in range(n):
        x = A_cl @ x + w[i]
        xs[i] = x
    zs = xs + v
    with jax.enable_x64(True):
        m64 = est.KalmanModel(*(jnp.asarray(a, jnp.float64) for a in (A_cl, Q, R)))

        def run(carry, z):
            y, Pc = carry
            y, Pc = est.kalman_update(m64, m64.A @ y, Pc, z, 1.0)
            return (y, Pc), y

        (_, Pc), ys = jax.lax.scan(run, (jnp.zeros(6), m64.R), jnp.asarray(zs))
    err = np.asarray(ys)[2000:] - xs[2000:]
    var = np.var(err, axis=0)
    p_post = np.diag(np.asarray(Pc))
    np.testing.assert_allclose(var[3:], p_post[3:], rtol=0.10)
    assert np.all((var[:3] > p_post[:3] / 1.6) & (var[:3] < 1.6 * p_post[:3])), (var, p_post)
    assert np.all(var < 0.7 * np.diag(R))


def test_settings_validate():
    with pytest.raises(ValueError, match="measurement_std"):
        est.KalmanSettings(measurement_std=-1.0).validate()
    with pytest.raises(ValueError, match="acceleration_std"):
        est.KalmanSettings(acceleration_std=(1.0, 1.0)).validate()
    with pytest.raises(ValueError, match="prior_std"):
        est.KalmanSettings(prior_std=0.0).validate()
    with pytest.raises(ValueError, match="sensor period"):
        est.kalman_gain(P, 0.0)
    with pytest.raises(ValueError, match="sensor_period"):
        mpc_controller("drive", P, settings=MPCSettings(kalman=est.KalmanSettings(),
                                                        sensor_period=-1e-3))


def test_mpc_with_a_kalman_filter_senses_between_steps():
    """``sense`` moves the estimate toward a reading, advances its clock and
    shrinks its covariance; a non-finite component only predicts; the
    fixed-gain observer (``kalman=None``) has no ``sense``."""
    assert mpc_controller("drive", P, settings=MPCSettings(kalman=None)).sense is None
    assert sweep_controller("terrain", P).sense is None  # T5: the observer
    assert sweep_controller("noise", P).sense is not None and NOISE_SETTINGS.kalman is not None
    # without the prior the filter starts at the first reading's covariance
    c = sweep_controller("noise", P, settings=dataclasses.replace(
        NOISE_SETTINGS, kalman=est.KalmanSettings(prior_std=None)))
    obs0 = jnp.asarray(DriveTask().start_state(P))
    s0 = c.init(obs0)
    sense = jax.jit(c.sense)
    off = obs0.at[4].add(0.05)  # a reading 0.05 rad ahead in pitch
    s1 = sense(s0, off, 1e-3)
    assert 0.0 < float(s1.y_est[2] - s0.y_est[2]) < 0.05
    assert float(s1.t_est) == pytest.approx(1e-3)
    assert float(jnp.trace(s1.P_est)) < float(jnp.trace(s0.P_est))
    s_nan = sense(s0, obs0.at[0].set(jnp.nan), 1e-3)
    assert np.all(np.isfinite(np.asarray(s_nan.y_est)))
    # the non-finite x only predicts (its variance grows), the rest is fused
    assert float(s_nan.P_est[0, 0]) >= float(s0.P_est[0, 0])
    assert np.all(np.diag(s_nan.P_est)[1:] < np.diag(s0.P_est)[1:])
    assert int(s_nan.estimate.rejected) == 1
    # a reading at the estimate's own time is not fused again
    s_same = sense(s0, off, 0.0)
    np.testing.assert_allclose(s_same.y_est, s0.y_est)


def test_prior_pulls_a_noisy_first_reading_toward_the_start():
    c = sweep_controller("noise", P)
    obs0 = jnp.asarray(DriveTask().start_state(P))
    noisy = obs0.at[4].add(0.3)
    assert abs(float(c.init(noisy).y_est[2])) < 0.05
    no_prior = dataclasses.replace(NOISE_SETTINGS,
                                   kalman=est.KalmanSettings(prior_std=None))
    c2 = sweep_controller("noise", P, settings=no_prior)
    assert float(c2.init(noisy).y_est[2]) == pytest.approx(0.3)


def test_update_without_prediction_is_the_static_fusion():
    """``periods = 0``: two independent estimates of one state fused by
    inverse covariance (scalar per component here: diagonal ``P`` and ``R``)."""
    model = est.kalman_model(P, DT)
    with jax.enable_x64(True):
        m64 = est.KalmanModel(*(jnp.asarray(a, jnp.float64) for a in model))
        Pp = jnp.eye(6) * 0.05**2
        y, Pn = est.kalman_update(m64, jnp.zeros(6), Pp, jnp.ones(6), 0.0)
    r = np.diag(np.asarray(model.R))
    p = 0.05**2
    np.testing.assert_allclose(y, p / (p + r), rtol=1e-12)
    np.testing.assert_allclose(np.diag(Pn), p * r / (p + r), rtol=1e-12)


def test_kalman_filtered_pd_acts_on_the_estimate():
    """The wrapper feeds the PD the lifted estimate: a single reading 0.1 rad
    off in pitch moves the PD's torque by the filter's gain times the PD's
    (not the whole 0.1 rad); ``sense`` updates the estimate between steps;
    the raw PD has no ``sense``."""
    from vlwip_jax.control.pd import pd_speed_controller

    pd = pd_speed_controller(P, 0.0)
    assert pd.sense is None
    start = DriveTask().start_state(P)
    c = est.kalman_filtered(pd, P, start_state=start)
    assert c.sense is not None and c.name == "pd-kf" and c.period == pd.period
    obs0 = jnp.asarray(start)
    s0 = c.init(obs0)
    np.testing.assert_allclose(s0.y_est, np.asarray(start)[[0, 3, 4, 5, 8, 9]], atol=1e-12)
    step = jax.jit(c.step)
    _, u_rest, _ = step(s0, obs0, 1e-3)
    _, u_off, _ = step(s0, obs0.at[4].add(0.1), 1e-3)
    _, u_raw, _ = jax.jit(pd.step)(pd.init(obs0), obs0.at[4].add(0.1), 1e-3)
    _, u_raw0, _ = jax.jit(pd.step)(pd.init(obs0), obs0, 1e-3)
    d_kf, d_raw = float(u_off[0] - u_rest[0]), float(u_raw[0] - u_raw0[0])
    assert d_raw > 1.0 and 0.0 < d_kf < 0.5 * d_raw
    s1 = jax.jit(c.sense)(s0, obs0.at[4].add(0.1), 1e-3)
    assert float(s1.y_est[2]) > 0.0 and float(s1.t_est) == pytest.approx(1e-3)
    with pytest.raises(ValueError, match="start_state"):
        est.kalman_filtered(pd, P, start_state=np.zeros(6))
