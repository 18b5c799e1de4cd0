"""The drive MPCs (vlwip_jax.control.mpc): T1, T4 and T5 shells of the engine."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import tasks as ocp_tasks
from vlwip_jax.control.mpc import (NOISE_SETTINGS, NOISE_TRACKING, SPEED_TRACKING,
                                   TERRAIN_SETTINGS, GoalTracking, MPCSettings, goal_problem,
                                   mpc_controller, sweep_controller)
from vlwip_jax.tasks.noise import goal_cost
from vlwip_jax.ocp.realtime import with_rti
from vlwip_jax.model.params import default_params
from vlwip_jax.tasks import DriveTask

P = default_params()


@pytest.fixture(scope="module")
def mpc():
    """The default T1 MPC, its jitted step and its state after init at the start."""
    c = mpc_controller("drive", P, period=0.01)
    obs0 = jnp.asarray(DriveTask().start_state(P))
    return c, jax.jit(c.step), c.init(obs0), obs0


def test_step_applies_plan_and_tracks_perturbation(mpc):
    """The planner's reaction to the observed state: with the observation
    passed straight through (``kalman=None``, ``observer_gain=1``; the
    default Kalman filter weighs one reading against the start state)."""
    _, _, _, obs0 = mpc
    c = mpc_controller("drive", P, period=0.01,
                       settings=MPCSettings(kalman=None, observer_gain=1.0))
    step, s0 = jax.jit(c.step), c.init(obs0)
    state, u, info = step(s0, obs0, 0.0)
    assert bool(info.converged) and not bool(info.fallback)
    np.testing.assert_allclose(u, s0.U[0], atol=0.05 * 10)  # near the converged plan's first control
    # a pitch disturbance forward: the wheel must accelerate forward (tau > plan's)
    obs = obs0.at[4].set(0.05)
    _, u_p, info_p = step(s0, obs, 0.0)
    assert not bool(info_p.fallback)
    assert float(u_p[0]) > float(u[0]) + 0.1
    assert np.all(np.abs(np.asarray(u_p)) <= [P.tau_max, P.f_max])


def test_nan_observation_falls_back_and_is_counted(mpc):
    c, step, s0, obs0 = mpc
    s1, u1, _ = step(s0, obs0, 0.0)
    bad = obs0.at[4].set(jnp.nan)
    s2, u2, info = step(s1, bad, c.period)
    assert bool(info.fallback) and not bool(info.converged)
    assert np.all(np.isfinite(np.asarray(u2)))
    assert int(s2.fallbacks) == 1 and int(s2.steps) == 2
    assert np.all(np.isfinite(np.asarray(s2.X)))
    # the fallback is the previous plan's control at this time
    j = int(np.floor(c.period / float(s1.dt) + 1e-9))
    np.testing.assert_allclose(u2, s1.U[j], atol=1e-12)
    # recovers on the next good observation
    _, u3, info3 = step(s2, obs0, 2 * c.period)
    assert not bool(info3.fallback) and np.all(np.isfinite(np.asarray(u3)))


def test_step_is_vmappable(mpc):
    c, _, s0, obs0 = mpc
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), s0)
    obs = jnp.stack([obs0, obs0.at[4].set(0.05)])
    # one period on: the Kalman filter fuses the new reading (at t = 0 it
    # holds the first one already)
    states, u, info = jax.jit(jax.vmap(c.step, in_axes=(0, 0, None)))(batch, obs, c.period)
    assert u.shape == (2, 2) and info.fallback.shape == (2,)
    assert float(u[1, 0]) > float(u[0, 0])


def test_bad_input():
    with pytest.raises(NotImplementedError, match="jump_mpc_controller"):
        mpc_controller("jump", P)
    with pytest.raises(NotImplementedError, match="swingup_mpc_controller"):
        mpc_controller("swingup", P)
    with pytest.raises(ValueError, match="task"):
        mpc_controller("fly", P)
    with pytest.raises(ValueError, match="period"):
        mpc_controller("drive", P, period=0.0)
    with pytest.raises(ValueError, match="iterations"):
        mpc_controller("drive", P, settings=with_rti(MPCSettings(), iterations=0))
    with pytest.raises(ValueError, match="horizon_min"):
        mpc_controller("drive", P, settings=dataclasses.replace(MPCSettings(), horizon_min=5.0))
    c = mpc_controller("drive", P)
    with pytest.raises(ValueError, match="obs0"):
        c.init(jnp.zeros(6))


@pytest.mark.slow
def test_noisy_closed_loop_reaches_goal_without_falling(mpc):
    """T1's minimum-energy MPC at sigma = 0.1 (seed 0), C MuJoCo, 5 s: it does
    not fall, never applies a non-finite control and ends near the goal. A
    step whose plan does not reach 1e-3 of feasibility within its budget
    falls back to the last converged plan's policy (how often, per seed:
    docs/control.md); the robot still stops near the goal."""
    from vlwip_jax.sim import mujoco_model as mm
    from vlwip_jax.sim.closed_loop import goal_error, run_mujoco

    c, _, _, obs0 = mpc
    ep = run_mujoco(c, mm.make_scene(P, "flat"), np.asarray(obs0), 5.0, sigma=0.1, seed=0)
    assert np.all(np.isfinite(ep.controls))
    assert np.max(np.abs(ep.states[:, 4])) < 0.5
    assert goal_error(ep.states[-1], DriveTask().x_goal) < 0.15
    assert abs(ep.states[-1, 0] - DriveTask().x_goal) < 0.1
    assert np.mean(ep.fallback) < 0.25
    assert np.all(ep.converged | ep.fallback)  # an applied plan is a converged one


def test_sweep_controller_kinds():
    c = sweep_controller("noise", P)
    assert c.name == "mpc" and c.period == 0.01
    t5 = sweep_controller("terrain", P, period=0.01)
    obs0 = jnp.asarray(DriveTask().start_state(P))
    s0 = t5.init(obs0)
    assert float(s0.violation) < 1e-2  # the 1 s plan converged, inside the bounds
    # a tracking plan (no terminal equality): from rest it is well on its way
    # to 1 m/s after the 1 s horizon, upright, the leg held near nominal
    assert 0.8 < float(s0.X[-1, 3]) < 1.05
    assert abs(float(s0.X[-1, 2])) < 0.1 and abs(float(s0.X[-1, 1]) - P.l_nominal) < 0.02
    assert s0.multipliers.terminal_eq.shape == (0,)
    np.testing.assert_allclose(float(s0.dt), 1.0 / TERRAIN_SETTINGS.intervals)
    s1, u, info = jax.jit(t5.step)(s0, obs0, 0.5)
    assert np.all(np.isfinite(np.asarray(u))) and not bool(info.fallback)
    np.testing.assert_allclose(float(s1.dt), float(s0.dt))  # receding, not shrinking
    with pytest.raises(ValueError, match="kind"):
        sweep_controller("jump", P)


@pytest.mark.parametrize("kind", ["terrain", pytest.param("noise", marks=pytest.mark.slow)])
def test_tracking_weights_are_data_of_one_compiled_step(kind):
    """The T5/T4 MPC with its default weights passed as (traced) data steps
    as the default MPC (to the 1e-11 by which the traced weights' terminal
    matrix, by doubling, differs from the value iteration's); other weights
    change the control through the same compiled step (no retrace), and a
    bad weight is named."""
    default = sweep_controller(kind, P)
    ref = (SPEED_TRACKING if kind == "terrain" else NOISE_TRACKING).weights()
    obs0 = jnp.asarray(DriveTask().start_state(P))
    s0 = default.init(obs0)
    obs = obs0.at[4].add(0.05).at[9].add(0.2)  # leaning and pitching forward
    traces = []

    @jax.jit
    def step(weights, state, obs, t):
        traces.append(1)
        return sweep_controller(kind, P, tracking_weights=weights).step(state, obs, t)

    _, u_ref, _ = jax.jit(default.step)(s0, obs, 0.01)
    _, u_data, _ = step(ref, s0, obs, 0.01)
    np.testing.assert_allclose(np.asarray(u_data), np.asarray(u_ref), rtol=1e-8, atol=1e-8)
    _, u_other, _ = step(dict(ref, q_theta=10 * ref["q_theta"], q_thetad=10 * ref["q_thetad"]),
                         s0, obs, 0.01)
    assert len(traces) == 1
    # concrete default weights: the same controller as the default, bit for bit
    explicit = sweep_controller(kind, P, tracking_weights=ref)
    _, u_same, _ = jax.jit(explicit.step)(explicit.init(obs0), obs, 0.01)
    assert np.array_equal(np.asarray(u_same), np.asarray(u_ref))
    assert np.all(np.isfinite(np.asarray(u_other)))
    assert abs(float(u_other[0] - u_ref[0])) > 1e-3  # stiffer pitch weights, another torque
    with pytest.raises(ValueError, match="q_theta"):
        sweep_controller(kind, P, tracking_weights=dict(ref, q_theta=-1.0))
    with pytest.raises(ValueError, match="keys"):
        sweep_controller(kind, P, tracking_weights={"q_theta": 1.0})


@pytest.mark.slow
def test_terrain_mpc_drives_upright_on_flat_ground_in_mujoco():
    """T5's MPC on flat ground, C MuJoCo, noise-free, 3 s: upright and at
    1 m/s. The previous T5 MPC (minimum energy + terminal equality, 1 RTI
    iteration) lowered the body onto the leg's stop and fell at 0.9 s; this
    one (tracking cost, LQR terminal cost, 3 iterations) measured max |theta|
    0.18 rad, xd 0.99 m/s at 3 s, x 2.29 m, no fallback."""
    from vlwip_jax.experiments.sweeps import SWEEP_GEOMETRY
    from vlwip_jax.sim import mujoco_model as mm
    from vlwip_jax.sim.closed_loop import run_mujoco

    c = sweep_controller("terrain", P, period=0.01)
    obs0 = np.asarray(DriveTask().start_state(P))
    ep = run_mujoco(c, mm.make_scene(P, "flat", geometry=SWEEP_GEOMETRY), obs0, 3.0)
    assert np.all(np.isfinite(ep.controls))
    assert np.max(np.abs(ep.states[:, 4])) < 0.3
    assert abs(ep.states[-1, 5] - 1.0) < 0.2
    assert np.all(np.abs(ep.states[:, 3] - P.l_nominal) < 0.1)  # never near the leg's stops
    assert ep.states[-1, 0] > 1.5
    assert np.mean(ep.fallback) < 0.02


def test_goal_problem_is_tracking_with_lqr_terminal_cost():
    """T4's problem: no terminal equality, an LQR terminal cost positive
    definite on all six reduced states (``x`` included) and zero at the goal;
    the T1 MPC without ``tracking`` keeps T1's terminal equality."""
    prob = goal_problem(20, 1.0, GoalTracking(), P)
    assert prob.terminal_eq is None
    d = ocp_tasks.drive_data(P)._replace(dt=jnp.asarray(0.05),
                                         cost=goal_cost(GoalTracking(), P, 1.0, 0.05))
    goal = jnp.asarray([1.0, P.l_nominal, 0.0, 0.0, 0.0, 0.0])
    assert abs(float(prob.terminal_cost(goal, d))) < 1e-12
    assert np.all(np.linalg.eigvalsh(np.asarray(jax.hessian(prob.terminal_cost)(goal, d))) > 0)
    obs0 = jnp.asarray(DriveTask().start_state(P))
    s_t1 = mpc_controller("drive", P).init(obs0)
    assert s_t1.multipliers.terminal_eq.shape[0] > 0
    c = sweep_controller("noise", P)
    s0 = c.init(obs0)
    assert s0.multipliers.terminal_eq.shape == (0,)
    np.testing.assert_allclose(float(s0.dt), NOISE_TRACKING.horizon / NOISE_SETTINGS.intervals)
    assert float(s0.X[-1, 0]) > 0.1  # on its way to the goal after the 1 s horizon
    assert np.all(s0.X[:, 1] >= P.l_min - 1e-6)
    s1, u, info = jax.jit(c.step)(s0, obs0, 0.01)
    assert np.all(np.isfinite(np.asarray(u))) and not bool(info.fallback)
    with pytest.raises(ValueError, match="horizon"):
        mpc_controller("drive", P, tracking=GoalTracking(horizon=0.0))


@pytest.mark.slow
def test_noise_mpc_beats_the_pd_at_sigma_04_in_mujoco():
    """T4's MPC (``sweep_controller("noise")``: tracking cost, LQR terminal
    cost, 1 s receding horizon, 1 RTI iteration, a Kalman filter fed every
    1 ms reading), C MuJoCo, 5 s: noise-free it reaches the goal within 5 cm;
    with sigma = 0.4 on all ten observed components it stays upright and
    ends closer to the goal than the paper's PD on the same readings (seeds
    0 and 3; measured in the sweep: MPC 0.22 and 0.24, PD 0.95 and 0.78). The
    previous T4 MPC (fixed-gain observer on one reading per 10 ms) fell in 1
    of 4 seeds at sigma = 0.4 and ended about 2.5 times farther than the PD."""
    from vlwip_jax.control.pd import pd_tracking_controller
    from vlwip_jax.control.mpc import drive_plan
    from vlwip_jax.sim import mujoco_model as mm
    from vlwip_jax.sim.closed_loop import goal_error, run_mujoco

    c = sweep_controller("noise", P)
    pd = pd_tracking_controller(P, *drive_plan(P))
    model = mm.make_scene(P, "flat")
    obs0 = np.asarray(DriveTask().start_state(P))
    ep = run_mujoco(c, model, obs0, 5.0)
    assert goal_error(ep.states[-1], DriveTask().x_goal) < 0.05
    assert np.max(np.abs(ep.states[:, 4])) < 0.5
    for seed in (0, 3):
        ep = run_mujoco(c, model, obs0, 5.0, sigma=0.4, seed=seed)
        ref = run_mujoco(pd, model, obs0, 5.0, sigma=0.4, seed=seed)
        assert np.all(np.isfinite(ep.controls))
        assert np.max(np.abs(ep.states[:, 4])) < 0.5, seed
        assert np.mean(ep.fallback) < 0.05
        err, err_pd = (goal_error(e.states[-1], DriveTask().x_goal) for e in (ep, ref))
        assert err < 0.4 and err < err_pd, (seed, err, err_pd)
