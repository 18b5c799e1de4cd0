"""T2 closed loops (vlwip_jax.control.swingup): the success metric on
synthetic episodes, the tracker's lift-off detection and NaN safety (fast, on
a made-up plan), and the swing-up in C MuJoCo from the converged plan (slow:
the plan's continuation, about a minute, dominates) -- the robot with the
real box inertia on support wheels on its leg's outer tube, settled at
theta0 and given 3 m/s."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control import swingup as su
from vlwip_jax.experiments.episodes import swingup_start
from vlwip_jax.model.params import default_params
from vlwip_jax.ocp.realtime import with_rti
from vlwip_jax.model.state import S, Y
from vlwip_jax.sim import closed_loop, mujoco_model
from vlwip_jax.tasks import SwingUpTask

P = default_params()
TASK = SwingUpTask()
TH0 = TASK.theta0


def _episode(theta, xd, dt=0.01):
    """Times and states (S+1, 10) with the given pitch and speed profiles."""
    t = np.arange(len(theta)) * dt
    s = np.zeros((len(t), 10))
    s[:, S.theta], s[:, S.xd], s[:, S.l], s[:, S.z] = theta, xd, 0.5, float(P.R_w)
    return t, s


def test_metrics_ask_for_liftoff_no_fall_back_and_rest_after_T_plus_1s():
    n = 701  # 7 s at 10 ms
    t = np.arange(n) * 0.01
    rise = np.clip((t - 0.5) / 0.5, 0, 1)
    good_theta = TH0 * (1 - rise)  # lying until 0.5 s, upright at 1 s
    good_xd = np.where(t < 5.5, 3.0 * (1 - t / 5.5), 0.0)
    m = su.swingup_metrics(*_episode(good_theta, good_xd), P, TASK, plan_liftoff=0.5)
    assert m["success"] and m["lifted_off"] and not m["fell_back"] and m["settled"]
    assert abs(m["liftoff_time_s"] - 0.51) < 0.02 and m["settle_time_s"] <= 6.0
    # back on the support after the lift-off
    back = np.where((t > 1.0) & (t < 1.5), TH0, good_theta)
    assert su.swingup_metrics(*_episode(back, good_xd), P, TASK)["fell_back"]
    # the support carried load after the lift-off (MuJoCo's contact force)
    force = np.zeros((n - 1, 2))
    force[:50, 1] = 30.0
    ok = su.swingup_metrics(*_episode(good_theta, good_xd), P, TASK, support_force=force)
    assert ok["success"] and abs(ok["support_release_s"] - 0.5) < 1e-9
    force[300, 1] = 20.0
    assert su.swingup_metrics(*_episode(good_theta, good_xd), P, TASK,
                              support_force=force)["fell_back"]
    # still moving at T + 1 s; episode too short; below theta0
    slow = np.where(t < 6.5, 0.2, 0.0)
    assert not su.swingup_metrics(*_episode(good_theta, slow), P, TASK)["settled"]
    assert not su.swingup_metrics(*_episode(good_theta[:580], good_xd[:580]), P,
                                  TASK)["success"]
    low = good_theta.copy()
    low[20] = TH0 - 0.05
    assert not su.swingup_metrics(*_episode(low, good_xd), P, TASK)["success"]
    # never lifted
    assert not su.swingup_metrics(*_episode(np.full(n, TH0), good_xd), P,
                                  TASK)["lifted_off"]


def _made_up_plan():
    """A plan-shaped object (no solve): 20 lying and 80 free intervals, the
    pitch rising after 0.5 s, gains coupling every state."""
    t = np.concatenate([np.linspace(0, 0.5, 21), np.linspace(0.5, 5.0, 81)[1:]])
    Yp = np.zeros((101, 6))
    Yp[:, Y.l], Yp[:, Y.theta] = 0.4, np.where(t <= 0.5, TH0, TH0 * (1 - (t - 0.5) / 4.5))
    U = np.tile([0.5, 30.0], (100, 1))
    K = np.tile(np.arange(12.0).reshape(2, 6) / 10, (100, 1, 1))
    lying = np.arange(100) < 20
    return su.SwingUpPlan(t, Yp, U, K, lying, 0.5, 0.3)


def test_tracker_detects_liftoff_and_is_nan_safe():
    """While lying the pitch deviations are not fed back (the gains' theta
    columns see the support's manifold); an early lift-off starts the plan's
    free part then; a NaN reading gives a finite control flagged as a
    fallback."""
    plan = _made_up_plan()
    c = su.swingup_controller(P, plan, period=0.01, task=TASK)
    step = jax.jit(c.step)
    obs = np.zeros(10)
    obs[S.l], obs[S.theta], obs[S.z] = 0.4, TH0, float(P.R_w)
    state = c.init(jnp.asarray(obs))
    _, u, info = step(state, jnp.asarray(obs), 0.1)
    wobble = obs.copy()
    wobble[S.theta], wobble[S.thetad] = TH0 + 0.005, 0.3  # below the detection threshold
    _, u_w, _ = step(state, jnp.asarray(wobble), 0.1)
    np.testing.assert_allclose(u_w, u, atol=1e-12)
    np.testing.assert_allclose(u, plan.U[4], atol=1e-9)  # on the plan: its control
    up = obs.copy()
    up[S.theta] = TH0 + 0.05
    seen, _, _ = step(state, jnp.asarray(up), 0.2)
    assert bool(seen.events.lifted) and abs(float(seen.events.t_seen) - 0.2) < 1e-12
    state2, u_nan, info_nan = step(seen, jnp.full(10, jnp.nan), 0.21)
    assert np.all(np.isfinite(u_nan)) and bool(info_nan.fallback) and not bool(info.fallback)


def test_mpc_settings_are_validated():
    with pytest.raises(ValueError, match="tolerance"):
        with_rti(su.SwingUpMPCSettings(), tolerance=-1e-3).validate()
    with pytest.raises(ValueError, match="stationarity"):
        with_rti(su.SwingUpMPCSettings(), stationarity=-1.0).validate()
    assert su.SwingUpMPCSettings().validate().rti.tolerance == 1e-3


@pytest.fixture(scope="module")
def plan(swingup_t2_plan):
    return swingup_t2_plan


def _run(controller, seconds=7.0):
    geometry = mujoco_model.RobotGeometry(body_inertia="box", support_pitch=TH0)
    model = mujoco_model.make_scene(P, "flat", geometry=geometry)
    start = swingup_start(model, P, TASK)
    assert abs(start[S.theta] - TH0) < 0.01 and start[S.xd] == TASK.speed
    return closed_loop.run_mujoco(controller, model, start, seconds)


def _assert_swung_up(ep, plan, name):
    m = su.swingup_metrics(ep.t, ep.states, P, TASK, ep.support_force, plan.liftoff_time)
    print(f"\n{name}: {m}, fallbacks {int(ep.fallback.sum())}, unconverged "
          f"{int((~ep.converged).sum())}, {closed_loop.rate_stats(ep.step_time)}")
    assert m["lifted_off"] and abs(m["liftoff_time_s"] - plan.liftoff_time) < 0.15
    assert not m["fell_back"] and m["min_theta_minus_theta0"] >= -su.BELOW_TOL
    after = ep.t >= TASK.horizon + su.SETTLE_AFTER
    assert np.all(np.abs(ep.states[after, S.theta]) < su.UPRIGHT_TOL)
    assert np.all(np.abs(ep.states[after, S.xd]) < su.STILL_TOL)
    assert m["success"]
    assert np.all(np.isfinite(ep.controls))
    hi = np.array([float(P.tau_max), float(P.f_max)])
    assert np.all(np.abs(ep.controls) <= hi + 1e-9)
    return m


@pytest.mark.slow
def test_tracker_swings_up_in_mujoco(plan):
    """The plan's time-varying LQR: lifts off within 0.15 s of the plan, never
    back on the support, upright and still from T + 1 s to the end."""
    m = _assert_swung_up(_run(su.swingup_controller(P, plan, period=0.01, task=TASK)), plan,
                         "track")
    assert m["support_release_s"] <= plan.liftoff_time + 0.05


@pytest.mark.slow
def test_mpc_swings_up_in_mujoco(plan):
    """The MPC re-solving every step with the default settings (iterations to
    a plan feasible to 1e-3 within a budget, phases shifting with time and
    the detected lift-off): the same outcome as the tracker; every step
    either applied a plan within the tolerance or is counted as a fallback,
    and fallbacks are rare (measurements: docs/control.md)."""
    settings = su.SwingUpMPCSettings()
    assert settings.rti.tolerance == 1e-3
    # StepInfo.converged at the tolerance itself: "applied a plan within 1e-3"
    c = su.swingup_mpc_controller(P, plan, period=0.01, task=TASK, settings=with_rti(
        settings, converged_violation=1e-3))
    ep = _run(c)
    _assert_swung_up(ep, plan, "mpc")
    assert np.all(ep.converged != ep.fallback)
    assert np.all((ep.iterations >= 1) & (ep.iterations <= settings.rti.iterations))
    assert np.mean(ep.fallback) < 0.05 and ep.iterations.mean() < 2.0
    # from T on (balancing at rest) every plan converges
    assert not np.any(ep.fallback[ep.t[:-1] >= TASK.horizon])
