"""Batched closed loops (vlwip_jax.sim.batched): a batch equals its episodes run
one at a time, on both physics paths; early termination freezes one episode
and leaves the others alone.

The C MuJoCo (``mujoco.rollout``) tests are fast (short episodes, PD
controller, a few episodes). The MJX tests compile ``jit(vmap(scan(mjx.step)))``
twice (batch and single episode), about 50 s each on the 2-core CPU: ``slow``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import default_params, terrain
from vlwip_jax.control import pd_speed_controller
from vlwip_jax.sim import batched as bt
from vlwip_jax.sim import mujoco_model as mm

P = default_params()
GEOMETRY = mm.RobotGeometry(box_collision=False)
FALL = math.radians(85.0)
H = 0.2  # m, heightfield elevation of the rough-terrain tests
START = np.array([0.0, float(P.R_w), 0.0, float(P.l_nominal), 0.0, 0, 0, 0, 0, 0])


def _terrains(seeds, height=H, spec=mm.HFieldSpec()):
    keys = jax.vmap(jax.random.key)(jnp.asarray(seeds, jnp.uint32))
    ts = jax.vmap(lambda k: terrain.perlin(k, height))(keys)
    return np.asarray(jax.vmap(lambda t: mm.hfield_data(t, spec, H))(ts), np.float32)


def _episodes(n, hfield=False, theta0=None):
    state0 = np.tile(START, (n, 1))
    if theta0 is not None:
        state0[:, 4] = theta0
    if hfield:  # on the relief, dropped onto it from above its highest point
        state0[:, 0] = 2.0
        state0[:, 1] = float(P.R_w) + H + 0.02
    seeds = np.arange(n, dtype=np.uint32) + 7
    sigma = np.linspace(0.0, 0.3, n)
    return bt.Episodes(state0, seeds, sigma, _terrains(seeds) if hfield else None)


def _scene(kind, solver=None):
    if kind == "flat":
        return mm.make_scene(P, "flat", geometry=GEOMETRY, solver=solver)
    return mm.make_scene(P, "perlin", terrain=terrain.flat(), geometry=GEOMETRY, elevation=H,
                         solver=solver)


def _assert_same(a: bt.Outcome, b: bt.Outcome, atol=1e-9, rtol=0.0):
    for name, x, y in zip(bt.Outcome._fields, a, b):
        np.testing.assert_allclose(np.asarray(x, float), np.asarray(y, float), atol=atol, rtol=rtol,
                                   err_msg=name)


def test_observation_noise_depends_only_on_seed_and_step():
    s = jnp.asarray(START)
    a = bt.observe(3, 5, 0.2, s)
    b = jax.vmap(bt.observe, in_axes=(0, None, None, None))(jnp.array([1, 3], jnp.uint32), 5, 0.2, s)[1]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, bt.observe(3, 6, 0.2, s))
    np.testing.assert_array_equal(bt.observe(3, 5, 0.0, s), s)
    np.testing.assert_allclose(np.std(np.asarray(
        jax.vmap(lambda k: bt.observe(0, k, 0.3, s))(jnp.arange(4000))) - START), 0.3, rtol=0.05)


def test_loop_config_validates():
    with pytest.raises(ValueError, match="multiple"):
        bt.LoopConfig(episode=1.0, period=0.0015, timestep=0.001)
    with pytest.raises(ValueError, match="positive"):
        bt.LoopConfig(episode=-1.0, period=0.001, timestep=0.001)
    cfg = bt.LoopConfig(episode=0.5, period=0.002, timestep=0.001)
    assert (cfg.steps, cfg.substeps) == (250, 2)


@pytest.mark.parametrize("scene", ["flat", "perlin"])
def test_rollout_batch_equals_one_at_a_time(scene):
    """Four episodes in one batch (2 threads) equal each run alone (1 thread):
    same seeds, same noise, same terrain, to floating-point tolerance."""
    model = _scene(scene)
    ctrl = pd_speed_controller(P, 1.0)
    cfg = bt.LoopConfig.for_model(model, ctrl, 0.3, FALL)
    eps = _episodes(4, hfield=scene == "perlin")
    with bt.RolloutLoop(ctrl, model, cfg, nthread=2) as loop:
        batch = loop.run(eps)
    with bt.RolloutLoop(ctrl, model, cfg, nthread=1) as loop:
        alone = [loop.run(eps.take(slice(i, i + 1))) for i in range(4)]
    _assert_same(batch, jax.tree.map(lambda *a: np.concatenate(a), *alone))
    assert np.all(batch.steps == cfg.steps) and not np.any(batch.terminated)
    # the noise and the terrain matter: episodes differ
    assert np.ptp(batch.final_state[:, 0]) > 1e-4
    if scene == "perlin":  # the relief matters (vs the same seeds on flat ground)
        with bt.RolloutLoop(ctrl, model, cfg) as loop:
            flat = loop.run(eps._replace(hfield=np.zeros_like(eps.hfield)))
        assert np.min(np.abs(flat.final_state[:, 1] - batch.final_state[:, 1])) > 1e-3


def test_early_termination_freezes_only_the_falling_episode():
    """Episode 1 starts tilted 1.2 rad and falls past 85 deg; its clock stops and
    its record equals a non-terminating run cut at that time; the others equal
    a batch without it."""
    model = _scene("flat")
    ctrl = pd_speed_controller(P, 0.0)
    cfg = bt.LoopConfig.for_model(model, ctrl, 0.6, FALL)
    eps = _episodes(3)
    state0 = eps.state0.copy()
    state0[1, 4] = 1.2
    eps = eps._replace(state0=state0, sigma=np.zeros(3))
    with bt.RolloutLoop(ctrl, model, cfg) as loop:
        out = loop.run(eps)
    assert out.terminated.tolist() == [False, True, False]
    k = int(out.steps[1])
    assert 0 < k < cfg.steps
    assert abs(out.final_state[1, 4]) > FALL
    others = [0, 2]
    with bt.RolloutLoop(ctrl, model, cfg) as loop:
        ref = loop.run(eps.take(others))
    _assert_same(jax.tree.map(lambda a: a[others], out), ref)
    # the fallen episode's record is that of the same episode cut at its fall
    cut = bt.LoopConfig(episode=k * cfg.period, period=cfg.period, timestep=cfg.timestep)
    with bt.RolloutLoop(ctrl, model, cut) as loop:
        ref1 = loop.run(eps.take([1]))
    np.testing.assert_allclose(out.final_state[1], ref1.final_state[0], atol=1e-9)
    np.testing.assert_allclose(out.sum_abs_thetad[1], ref1.sum_abs_thetad[0], atol=1e-9)
    assert ref1.steps[0] == k and not ref1.terminated[0]  # it fell exactly at the last step


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["perlin"])
def test_mjx_batch_equals_one_at_a_time_and_agrees_with_c(scene):
    """MJX: three episodes (one falling) in one compiled batch equal each run
    alone; C MuJoCo on the same episodes ends within a few mm / mrad (the
    physics paths differ in solver warm start and contact count)."""
    model = _scene(scene, solver=mm.SolverSettings(iterations=4, ls_iterations=8))
    ctrl = pd_speed_controller(P, 1.0)
    cfg = bt.LoopConfig.for_model(model, ctrl, 0.2, FALL)
    eps = _episodes(3, hfield=True)
    state0 = eps.state0.copy()
    state0[2, 4] = 1.5  # past 85 deg: terminates after its first step
    eps = eps._replace(state0=state0)
    run = bt.mjx_closed_loop(ctrl, model, cfg)
    batch = run(eps)
    alone = [run(eps.take(slice(i, i + 1))) for i in range(3)]
    # XLA fuses the batched and the single program differently: rounding-level
    # differences (5e-10 relative on the 200-step sum of |thetad|)
    _assert_same(batch, jax.tree.map(lambda *a: np.concatenate(a), *alone), atol=1e-7, rtol=1e-8)
    assert batch.terminated.tolist() == [False, False, True] and batch.steps.tolist() == [cfg.steps] * 2 + [1]
    with bt.RolloutLoop(ctrl, model, cfg) as loop:
        c = loop.run(eps)
    assert c.terminated.tolist() == [False, False, True]
    np.testing.assert_allclose(batch.final_state[:2, [0, 4]], c.final_state[:2, [0, 4]], atol=2e-2)


def _sensing_probe(period: float, seed: int, sigma: float, tol: float = 0.1):
    """A controller that holds ``u = [0, m_b g]`` (the robot stays at rest at
    ``START``) and checks every reading it gets: a reading at time ``t`` must
    be ``START`` plus the noise of physics step ``j = t / timestep``
    (``observe(seed, j, sigma, 0)``) within ``tol``. Its step reports, as
    ``iterations``, how many readings ``sense`` got since the last step and,
    as ``converged``, that all of them (and its own) passed and came at the
    physics steps in between."""
    from vlwip_jax.controller import Controller, StepInfo

    dt = float(mm.DEFAULT_TIMESTEP)
    hold = jnp.array([0.0, float(P.m_b * P.g)])
    start = jnp.asarray(START)

    def reading_ok(obs, t):
        j = jnp.round(t / dt).astype(jnp.int32)
        noise = bt.observe(seed, j, sigma, jnp.zeros(10))
        return jnp.max(jnp.abs(obs - noise - start)) < tol

    def init(obs0):
        return (jnp.zeros((), jnp.int32), jnp.asarray(True), jnp.zeros(()))

    def sense(c, obs, t):
        n, ok, t_sum = c
        return (n + 1, ok & reading_ok(obs, t), t_sum + t)

    def step(c, obs, t):
        n, ok, t_sum = c
        # the readings in between came at t - period + i dt, i = 1 .. n
        expected = n * (t - period) + dt * n * (n + 1) / 2
        good = ok & reading_ok(obs, t) & (jnp.abs(t_sum - expected) < 1e-9)
        good = good & ((n == round(period / dt) - 1) | (t == 0))
        info = StepInfo(converged=good, fallback=jnp.asarray(False), iterations=n)
        return init(obs), hold, info

    return Controller(init=init, step=step, period=period, name="probe", sense=sense)


@pytest.mark.parametrize("physics", ["rollout", "mujoco", pytest.param("mjx", marks=pytest.mark.slow)])
def test_sensing_controllers_get_every_reading_in_between(physics):
    """A controller with ``sense`` at a 5 ms period gets the four readings
    between its steps, at their physics steps, with the noise of those
    steps, on every closed-loop path (a probe controller checks each one)."""
    from vlwip_jax.sim import closed_loop

    seed, sigma, period, episode = 11, 0.3, 0.005, 0.1
    ctrl = _sensing_probe(period, seed, sigma)
    model = _scene("flat")
    cfg = bt.LoopConfig.for_model(model, ctrl, episode, FALL)
    steps, between = cfg.steps, cfg.substeps - 1
    eps = bt.Episodes(START[None], np.array([seed], np.uint32), np.array([sigma]), None)
    if physics == "mujoco":
        ep = closed_loop.run_mujoco(ctrl, model, START, episode, sigma=sigma, seed=seed)
        assert ep.converged.all() and ep.iterations[1:].tolist() == [between] * (steps - 1)
        return
    if physics == "rollout":
        with bt.RolloutLoop(ctrl, model, cfg, nthread=1) as loop:
            out = loop.run(eps)
    else:
        out = bt.mjx_closed_loop(ctrl, model, cfg)(eps)
    assert out.unconverged.tolist() == [0]
    assert out.iterations.tolist() == [between * (steps - 1)]
    # the probe is not vacuous: a wrong noise index fails it
    wrong = _sensing_probe(period, seed + 1, sigma)
    with bt.RolloutLoop(wrong, model, cfg, nthread=1) as loop:
        assert loop.run(eps).unconverged[0] > 0
