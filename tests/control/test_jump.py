"""The T3 plan tracker (vlwip_jax.control.jump): the converged jump plan tracked
with its LQR feedback in C MuJoCo's pit scene (no floor between g- = 1.0 and
g+ = 1.5, 1 m deep), the simulated robot with the real box inertia.

The plan's solve (continuation, 1-3 min on a loaded CPU) dominates; the
5 s episode itself takes ~4 s."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control.jump import jump_controller, jump_metrics
from vlwip_jax.model.params import default_params
from vlwip_jax.sim import closed_loop, mujoco_model
from vlwip_jax.tasks import JumpTask

P = default_params()
TASK = JumpTask()


@pytest.fixture(scope="module")
def plan(jump_t3_plan):
    return jump_t3_plan


def _scene(inertia):
    return mujoco_model.make_scene(
        P, "pit", terrain=TASK.terrain(),
        geometry=mujoco_model.RobotGeometry(body_inertia=inertia))


@pytest.mark.slow
@pytest.mark.parametrize("sigma", [0.0])
def test_jump_clears_the_pit_and_rests_at_the_goal(plan, sigma):
    """Box inertia, 5 s at 100 Hz, noise-free. (Under observation noise the
    tracker is not robust: with one draw per physics step it succeeds in 2
    of 4 seeds at sigma 0.02 and 0.05, ``vlwip_jax.control.jump``.)"""
    c = jump_controller(P, plan, period=0.01, task=TASK)
    ep = closed_loop.run_mujoco(c, _scene("box"), TASK.start_state(P), 5.0, sigma=sigma)
    m = jump_metrics(ep.states, P, TASK)
    R = float(P.R_w)
    print(f"\nsigma {sigma}: {m}, step ms median {1e3 * np.median(ep.step_time):.3f}")
    # over the gap the wheel never sank below the rim (it flew over the pit)
    assert m["min_z_over_gap"] >= R - 0.02
    assert m["airborne_steps"] > 20  # a real flight (plan: 0.46 s)
    assert ep.states[-1, 0] > TASK.gap_end
    assert m["x_error"] <= 0.1
    assert abs(m["final_theta"]) <= 0.3
    assert m["success"] and m["cleared"]
    assert not np.any(ep.fallback)
    assert np.all(np.isfinite(ep.controls))
    hi = np.array([float(P.tau_max), float(P.f_max)])
    assert np.all(np.abs(ep.controls) <= hi + 1e-9)


@pytest.mark.slow
def test_touchdown_switch_and_nan_safety(plan):
    """The post-touchdown part starts at the detected touchdown; a NaN
    observation gives a finite control, flagged as a fallback."""
    c = jump_controller(P, plan, period=0.01, task=TASK)
    step = jax.jit(c.step)
    R = float(P.R_w)
    x_td = jnp.asarray(plan.X[60])
    s = c.init(jnp.asarray(plan.X[0]))
    # a (noisy) height on the ground long before the take-off is not a flight
    s, u, info = step(s, jnp.asarray(plan.X[20]).at[1].set(R + 0.05), 0.5)
    assert not bool(s.airborne)
    s, u, info = step(s, jnp.asarray(plan.X[50]).at[1].set(R + 0.3), 1.0)  # airborne
    assert bool(s.airborne) and not bool(s.landed)
    s, u, info = step(s, x_td.at[1].set(R), 1.1)  # too soon after lift-off: noise
    assert not bool(s.landed)
    s, u, info = step(s, x_td.at[1].set(R), 1.25)  # lands early
    assert bool(s.landed) and float(s.t_td) == pytest.approx(1.25)
    s2, u, info = step(s, jnp.full(10, jnp.nan), 1.3)
    assert np.all(np.isfinite(np.asarray(u))) and bool(info.fallback)


def _plan_with_numbered_gains():
    """A plan of 60 intervals of 50 ms (take-off at 0.5 s, touchdown at 1.0 s,
    T = 3 s) whose interval ``k`` feeds ``theta`` back into ``tau`` with gain ``k``."""
    from vlwip_jax.control.jump import JumpPlan

    N, dt = 60, 0.05
    K = np.zeros((N, 2, 10))
    K[:, 0, 4] = np.arange(N)
    X = np.zeros((N + 1, 10))
    X[:, 1] = float(P.R_w)
    return JumpPlan(t=np.arange(N + 1) * dt, X=X, U=np.zeros((N, 2)), K=K,
                    phase=np.repeat([0, 1, 2], [10, 10, 40]))


def _lifted(c, plan, ground_until, lift_at):
    """``c`` stepped at the plan's start on the ground every 10 ms until
    ``ground_until`` [s] (the ground height is learnt), then one reading 0.3 m
    up at ``lift_at``: ``(jitted step, state, the start reading)``."""
    step = jax.jit(c.step)
    obs = jnp.asarray(plan.X[0])
    s = c.init(obs)
    for t in np.arange(0.0, ground_until - 1e-9, 0.01):
        s, _, _ = step(s, obs, t)
    s, _, _ = step(s, obs.at[1].set(float(P.R_w) + 0.3), lift_at)
    return step, s, obs


@pytest.mark.parametrize("impact_intervals", [0, 1, 3])
def test_a_late_airborne_wheel_holds_the_flight_interval_before_the_impact_ones(
        impact_intervals):
    """Past the plan's touchdown and still in the air, the tracker uses the gains of
    the last flight interval (19 here), or of the one ``impact_intervals`` before it."""
    plan = _plan_with_numbered_gains()
    c = jump_controller(P, plan, period=0.01, task=TASK, impact_intervals=impact_intervals)
    step, s, obs = _lifted(c, plan, ground_until=0.5, lift_at=0.6)
    R = float(P.R_w)
    assert bool(s.airborne) and not bool(s.landed)
    theta = 0.01
    s, u, _ = step(s, obs.at[1].set(R + 0.2).at[4].set(theta), 1.2)  # late: still airborne
    assert not bool(s.landed)
    assert float(u[0]) == pytest.approx(theta * (19 - impact_intervals), rel=1e-9)


@pytest.mark.parametrize("bad, named", [(-1, "int >= 0"), (1.5, "int >= 0"),
                                        (10, "leaves none")])
def test_impact_intervals_that_leave_no_flight_are_refused(bad, named):
    with pytest.raises(ValueError, match=named):
        jump_controller(P, _plan_with_numbered_gains(), period=0.01, task=TASK,
                        impact_intervals=bad)


def _plan_with_numbered_controls():
    """A plan of 60 intervals of 50 ms whose run-up rises at 2 m/s from x = 0
    (take-off at 0.5 s, x = 1 m; touchdown at 1.0 s), no gains, and whose
    interval ``k`` commands leg force ``k`` [N]: ``u[1]`` says which interval
    the tracker is in."""
    from vlwip_jax.control.jump import JumpPlan

    N, dt = 60, 0.05
    t = np.arange(N + 1) * dt
    X = np.zeros((N + 1, 10))
    X[:, 0] = 2.0 * np.minimum(t, 0.5)
    X[:, 1] = float(P.R_w)
    U = np.zeros((N, 2))
    U[:, 1] = np.arange(N)
    return JumpPlan(t=t, X=X, U=U, K=np.zeros((N, 2, 10)),
                    phase=np.repeat([0, 1, 2], [10, 10, 40]))


def _run_up(c, lead, until, period=0.01):
    """Step ``c`` on the plan's run-up with the wheel ``lead`` [s] ahead of
    the plan (x = 2 (t + lead)), the clock from 0 to ``until``; the last
    ``(state, u)``."""
    step = jax.jit(c.step)
    obs = jnp.asarray(_plan_with_numbered_controls().X[0])
    s = c.init(obs)
    for t in [*np.arange(0.0, until - 1e-9, period), until]:
        s, u, _ = step(s, obs.at[0].set(2.0 * (t + lead)), t)
    return s, u


@pytest.mark.parametrize("window, lead, interval", [
    (0.0, 0.03, 6),     # the clock (0.325 s): interval 6 whatever x
    (0.3, 0.03, 7),     # 30 ms ahead: where the plan is at that x (0.355 s)
    (0.3, -0.03, 5),    # 30 ms behind (0.295 s)
])
def test_the_run_up_is_retimed_by_position(window, lead, interval):
    plan = _plan_with_numbered_controls()
    c = jump_controller(P, plan, period=0.01, task=TASK, retime_window=window)
    s, u = _run_up(c, lead, 0.325)
    assert float(u[1]) == pytest.approx(interval)
    assert float(s.offset) == pytest.approx(lead if window else 0.0, abs=1e-9)


def test_before_the_window_the_clock_rules():
    """The window is the run-up's last 0.3 s (from 0.2 s, x = 0.4 m): at
    0.125 s with the wheel 30 ms ahead, still interval 2."""
    c = jump_controller(P, _plan_with_numbered_controls(), period=0.01, task=TASK,
                        retime_window=0.3)
    s, u = _run_up(c, 0.03, 0.125)
    assert float(u[1]) == pytest.approx(2) and float(s.offset) == 0.0


def test_an_absurd_position_moves_the_plan_by_one_period_at_most():
    """In the run-up, one reading of x = 1e6 m (the plan's take-off is at 1 m)
    moves the plan time by one period, not to the take-off."""
    c = jump_controller(P, _plan_with_numbered_controls(), period=0.01, task=TASK,
                        retime_window=0.3)
    s, _ = _run_up(c, 0.0, 0.3)
    obs = jnp.asarray(_plan_with_numbered_controls().X[0]).at[0].set(1e6)
    s, u, _ = jax.jit(c.step)(s, obs, 0.31)
    assert float(s.offset) == pytest.approx(0.01) and not bool(s.passed)
    assert float(u[1]) == pytest.approx(6)  # plan time 0.32 s


def test_the_take_off_offset_holds_through_the_flight():
    """The wheel runs 50 ms ahead of the plan: once it is airborne the plan
    time stays 50 ms ahead of the clock."""
    plan = _plan_with_numbered_controls()
    c = jump_controller(P, plan, period=0.01, task=TASK, retime_window=0.3)
    s, _ = _run_up(c, 0.05, 0.44)
    assert float(s.offset) == pytest.approx(0.05)
    step = jax.jit(c.step)
    R = float(P.R_w)
    obs = jnp.asarray(plan.X[0])
    s, u, _ = step(s, obs.at[0].set(1.05).at[1].set(R + 0.3), 0.48)  # airborne
    assert bool(s.airborne) and bool(s.passed)
    assert float(u[1]) == pytest.approx(10)  # plan time 0.53 s: flight interval 10
    s, u, _ = step(s, obs.at[0].set(1.6).at[1].set(R + 0.3), 0.72)
    assert float(u[1]) == pytest.approx(15)  # 0.77 s


@pytest.mark.parametrize("field, bad", [("retime_window", -0.1), ("retime_window", float("nan")),
                                        ("landing_rise", float("inf"))])
def test_a_bad_retime_window_or_landing_rise_is_refused(field, bad):
    with pytest.raises(ValueError, match=field):
        jump_controller(P, _plan_with_numbered_controls(), period=0.01, task=TASK,
                        **{field: bad})


@pytest.mark.parametrize("rise, lands", [(0.2, True), (0.0, False)])
def test_a_touchdown_on_a_step_is_seen_against_its_rise(rise, lands):
    """A wheel 0.2 m above the take-off ground, 1 mm over a 0.2 m step's top,
    has landed when the tracker knows the rise, and is still airborne when it
    does not."""
    plan = _plan_with_numbered_controls()
    c = jump_controller(P, plan, period=0.01, task=TASK, landing_rise=rise)
    step, s, obs = _lifted(c, plan, ground_until=0.3, lift_at=0.5)
    R = float(P.R_w)
    s, _, _ = step(s, obs.at[1].set(R + 0.2 + 0.001), 0.9)
    assert bool(s.airborne) and bool(s.landed) == lands


def test_the_step_judge_shares_the_pit_judges_rule():
    """A synthetic episode: run to the step, 3 steps in the air, land on top at
    the goal, upright. On the top it succeeds; the same states 5 cm lower (the
    wheel in the step's face) or tipped past 0.3 rad do not."""
    from vlwip_jax.control.jump import step_jump_metrics
    from vlwip_jax.model.state import S

    P = default_params()
    R, H, x_step, x_goal = float(P.R_w), 0.2, 1.0, 2.5
    x = np.array([0.0, 0.5, 0.95, 1.2, 1.6, 2.0, 2.5])
    z = np.array([R, R, R + 0.15, R + 0.3, R + 0.25, R + H, R + H])
    s = np.zeros((len(x), len(S)))
    s[:, S.x], s[:, S.z] = x, z
    m = step_jump_metrics(s, P, x_step, H, x_goal)
    assert m["success"] and m["cleared"] and m["x_error"] == 0.0
    assert m["airborne_steps"] == 3  # 0.95 over the floor; 1.2 and 1.6 over the top
    assert set(m) >= set(jump_metrics(s, P, JumpTask())) - {"gap"}
    low = s.copy()
    low[-2:, S.z] -= 0.05
    assert not step_jump_metrics(low, P, x_step, H, x_goal)["cleared"]
    tipped = s.copy()
    tipped[-1, S.theta] = 0.31
    t = step_jump_metrics(tipped, P, x_step, H, x_goal)
    assert t["cleared"] and not t["success"]
