"""The differentiable episode: gradients match central differences; the
record agrees with a plain rollout; checkpointed segments change nothing."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.model import terrain as terrain_lib
from vlwip_jax.control.pd import pd_speed_controller
from vlwip_jax.sim import rollout_policy, SimConfig
from vlwip_jax.tuning import gains as gains_lib
from vlwip_jax.tuning.episode import EpisodeConfig, run_episode
from vlwip_jax.tuning.tasks import make_batch

CFG = EpisodeConfig(duration=0.2, segment_steps=20)


def _data(robot, sigma=0.05, seed=3):
    return make_batch("noise", robot, [seed], [sigma])


def _loss(robot, data, config=CFG):
    def f(theta):
        ctrl = pd_speed_controller(robot, 1.0, gains_lib.gains_from(theta))
        rec = jax.vmap(lambda d: run_episode(ctrl, robot, d, config))(data)
        return jnp.mean(rec.sum_thetad2 / rec.steps + rec.final_state[0])
    return f


_GRADS = {}


def _grad(robot, config=CFG):
    """The jitted gradient on the default batch, compiled once per config."""
    if config not in _GRADS:
        _GRADS[config] = jax.jit(jax.grad(_loss(robot, _data(robot), config)))
    return _GRADS[config]


def test_gradient_matches_central_differences(robot):
    f = _loss(robot, _data(robot))
    theta = {k: jnp.asarray(0.1 * i - 0.2) for i, k in enumerate(gains_lib.GAIN_NAMES)}
    g = _grad(robot)(theta)
    fj = jax.jit(f)
    h = 1e-5
    for k in gains_lib.GAIN_NAMES:
        up = dict(theta, **{k: theta[k] + h})
        dn = dict(theta, **{k: theta[k] - h})
        fd = (float(fj(up)) - float(fj(dn))) / (2 * h)
        assert abs(float(g[k]) - fd) <= 1e-5 * max(1.0, abs(fd)), (k, float(g[k]), fd)
    assert max(abs(float(v)) for v in g.values()) > 1e-3  # informative


def test_record_matches_a_plain_rollout_without_noise(robot):
    gains = gains_lib.gains_from(gains_lib.zero_theta())
    ctrl = pd_speed_controller(robot, 1.0, gains)
    data = jax.tree.map(lambda a: a[0], _data(robot, sigma=0.0))
    rec = run_episode(ctrl, robot, data, CFG)
    x0 = float(data.state0[0])
    traj = rollout_policy(robot, terrain_lib.flat(), data.state0,
                          lambda s, t: ctrl.step(x0, s, t)[1], 200, SimConfig())
    np.testing.assert_allclose(rec.final_state, traj.states[-1], atol=1e-10)
    np.testing.assert_allclose(rec.sum_thetad2, jnp.sum(traj.states[1:, 9] ** 2), rtol=1e-9)
    assert int(rec.steps) == 200 and not bool(rec.fell)


def test_a_body_inertia_reaches_the_simulated_plant(robot):
    """With ``body_inertia`` the episode is the plain rollout with the same
    ``SimConfig.body_inertia`` (and differs from the point mass's)."""
    ctrl = pd_speed_controller(robot, 1.0, gains_lib.gains_from(gains_lib.zero_theta()))
    data = jax.tree.map(lambda a: a[0], _data(robot, sigma=0.0))
    x0 = float(data.state0[0])
    cfg = EpisodeConfig(duration=0.2, segment_steps=20, body_inertia=0.2)
    rec = run_episode(ctrl, robot, data, cfg)
    traj = rollout_policy(robot, terrain_lib.flat(), data.state0,
                          lambda s, t: ctrl.step(x0, s, t)[1], 200, SimConfig(body_inertia=0.2))
    np.testing.assert_allclose(rec.final_state, traj.states[-1], atol=1e-10)
    point = run_episode(ctrl, robot, data, CFG)
    assert abs(float(rec.final_state[9] - point.final_state[9])) > 1e-4  # thetad


def test_record_counts_the_controllers_fallbacks(robot):
    """``Record.fallbacks`` sums ``StepInfo.fallback``: a stand-in PD that
    reports a fallback at every third control step (its step counter in its
    state); the PD itself reports none."""
    from vlwip_jax.controller import Controller

    pd = pd_speed_controller(robot, 1.0, gains_lib.gains_from(gains_lib.zero_theta()))

    def step(state, obs, t):
        k, inner = state
        inner, u, info = pd.step(inner, obs, t)
        return (k + 1, inner), u, info._replace(fallback=(k % 3) == 0)

    flaky = Controller(init=lambda obs: (jnp.zeros((), jnp.int32), pd.init(obs)), step=step,
                       period=pd.period, name="flaky")
    data = _data(robot)
    rec = jax.vmap(lambda d: run_episode(flaky, robot, d, CFG))(data)
    steps = int(rec.steps[0])
    assert int(rec.fallbacks[0]) == len(range(0, steps, 3)) > 0
    assert int(jax.vmap(lambda d: run_episode(pd, robot, d, CFG))(data).fallbacks[0]) == 0


def test_segments_and_checkpointing_do_not_change_the_gradient(robot):
    theta = gains_lib.zero_theta()
    g1 = _grad(robot)(theta)
    g2 = _grad(robot, EpisodeConfig(duration=0.2, segment_steps=200))(theta)
    for k in g1:
        np.testing.assert_allclose(g1[k], g2[k], rtol=1e-9, atol=1e-12)


def test_truncation_cuts_the_gradient_through_the_state(robot):
    theta = gains_lib.zero_theta()
    full = _grad(robot)(theta)
    cut = _grad(robot, EpisodeConfig(duration=0.2, segment_steps=20, truncate_segments=1))(theta)
    assert any(abs(float(full[k] - cut[k])) > 1e-6 for k in full)
    assert all(np.isfinite(float(v)) for v in cut.values())


@pytest.mark.parametrize("kwargs, match", [
    (dict(segment_steps=0), "segment_steps"),
    (dict(duration=-1.0), "duration"),
    (dict(truncate_segments=0), "truncate_segments"),
    (dict(body_inertia=-0.1), "body_inertia"),
])
def test_bad_config_is_named(robot, kwargs, match):
    ctrl = pd_speed_controller(robot, 1.0)
    data = jax.tree.map(lambda a: a[0], _data(robot))
    with pytest.raises(ValueError, match=match):
        run_episode(ctrl, robot, data, EpisodeConfig(**kwargs))


@pytest.mark.slow
def test_mpc_episode_gradient_matches_central_differences(robot):
    """The T5 MPC (3 real-time iterations per 10 ms step, tracking weights as
    data) in a 0.2 s episode: reverse mode through its fixed iterations
    matches central differences of the same function to 1e-5, and the full
    derivative (whose first plan, a converged solve, also moves with the
    weights; the gradient leaves that out) to a cosine of 0.99."""
    from vlwip_jax.control.mpc import SPEED_TRACKING, sweep_controller
    from vlwip_jax.controller import Controller

    ref = SPEED_TRACKING.weights()
    data = _data(robot, sigma=0.02)
    config = EpisodeConfig(duration=0.2, segment_steps=10)

    def loss(theta, init_follows=False):
        w = {k: ref[k] * jnp.exp(theta[k]) for k in ref}
        mpc = sweep_controller("terrain", robot, tracking_weights=w)
        first = mpc if init_follows else sweep_controller("terrain", robot)
        ctrl = Controller(init=first.init, step=mpc.step, period=mpc.period, name="mpc")
        rec = jax.vmap(lambda d: run_episode(ctrl, robot, d, config))(data)
        return jnp.mean(rec.sum_thetad2 / rec.steps + (rec.final_state[:, 5] - 1.0) ** 2)

    theta = {k: jnp.asarray(0.1 * i - 0.2) for i, k in enumerate(ref)}
    g = jax.jit(jax.grad(loss))(theta)
    f_same = jax.jit(loss)
    f_full = jax.jit(lambda th: loss(th, True))
    h = 1e-4
    fd_same, fd_full = {}, {}
    for k in ref:
        up, dn = dict(theta, **{k: theta[k] + h}), dict(theta, **{k: theta[k] - h})
        fd_same[k] = (float(f_same(up)) - float(f_same(dn))) / (2 * h)
        fd_full[k] = (float(f_full(up)) - float(f_full(dn))) / (2 * h)
    a = np.array([float(g[k]) for k in ref])
    b, c = np.array([fd_same[k] for k in ref]), np.array([fd_full[k] for k in ref])
    assert np.max(np.abs(a)) > 1e-3  # informative
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 * np.max(np.abs(b)))
    assert a @ c / (np.linalg.norm(a) * np.linalg.norm(c)) > 0.99


@pytest.mark.slow
def test_t4_mpc_gradient_is_finite_where_a_line_search_trial_diverges(robot):
    """The T4 MPC at softened tracking weights (those a T4 tuning reached at
    its step 9: q_l 42.9, q_theta 13.4), training episode seed 1013 at sigma
    0.3, 0.1 s: at its second step the full-step trial of the line search
    diverges (rejected). The episode gradient was NaN there (the rejected
    trial's zero cotangent met its infinite Jacobians); now it is finite and
    matches central differences of the same function (first plan held)."""
    from vlwip_jax.control.mpc import NOISE_TRACKING, sweep_controller
    from vlwip_jax.controller import Controller
    from vlwip_jax.tuning.losses import episode_loss

    ref = NOISE_TRACKING.weights()
    soft = dict(q_x=5.01332986413269, q_l=42.93829814763058, q_theta=13.435850826135894,
                q_xd=6.402678316843109, q_ld=1.378035695501344, q_thetad=1.7699594518291546)
    data = make_batch("noise", robot, [1013], [0.3])
    config = EpisodeConfig(duration=0.1, segment_steps=10)
    first = sweep_controller("noise", robot, tracking_weights=soft)

    def loss(theta):
        mpc = sweep_controller("noise", robot,
                               tracking_weights={k: soft[k] * jnp.exp(theta[k]) for k in ref})
        ctrl = Controller(init=first.init, step=mpc.step, period=mpc.period, name="mpc",
                          sense=mpc.sense)
        rec = jax.vmap(lambda d: run_episode(ctrl, robot, d, config))(data)
        return jnp.mean(jax.vmap(lambda r: episode_loss("noise", r, 20.0))(rec))

    theta = {k: jnp.zeros(()) for k in ref}
    g = jax.jit(jax.grad(loss))(theta)
    assert all(np.isfinite(float(v)) for v in g.values())
    f, h = jax.jit(loss), 1e-5
    for k in ("q_l", "q_theta", "q_ld"):
        fd = (float(f(dict(theta, **{k: h}))) - float(f(dict(theta, **{k: -h})))) / (2 * h)
        assert abs(float(g[k]) - fd) <= 1e-5 * max(abs(fd), 1e-2), (k, float(g[k]), fd)
