"""The JAX simulator: jit, vmap and grad pass through; inputs are checked."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import default_params, terrain
from vlwip_jax.sim import SimConfig, rollout, rollout_policy

P = default_params()


def state(z=None, speed=0.0, theta=0.0, l=0.5):
    z = P.R_w if z is None else z
    return jnp.array([0.0, z, 0.0, l, theta, speed, 0.0, speed / P.R_w, 0.0, 0.0])


def relative_error(a, b):
    return float(jnp.max(jnp.abs(a - b)) / jnp.maximum(jnp.max(jnp.abs(b)), 1e-12))


def central_difference(f, x, index, eps=1e-6):
    e = jnp.zeros_like(x).at[index].set(eps)
    return (f(x + e) - f(x - e)) / (2 * eps)


def test_vmap_over_initial_states_params_and_terrain_seeds():
    u = jnp.tile(jnp.array([0.0, P.m_b * P.g]), (200, 1))
    heights = jnp.array([0.05, 0.1, 0.2])
    batch = jax.vmap(lambda h: rollout(P, None, state(z=P.R_w + h), u).states[-1])(heights)
    np.testing.assert_allclose(batch[1], rollout(P, None, state(z=P.R_w + 0.1), u).states[-1], atol=1e-12)
    np.testing.assert_allclose(batch[:, 1], P.R_w, atol=1e-4)  # all have landed

    masses = jnp.array([4.0, 5.0, 6.0])
    forces = jax.vmap(lambda m: rollout(P.replace(m_b=m), None, state(), u).wheel_force[-1, 1])(masses)
    # f = 5 g holds a 5 kg body; the others accelerate their bodies, but the
    # wheel then carries the weight the leg pushes with plus its own.
    np.testing.assert_allclose(forces[1], P.m_t * P.g, rtol=1e-3)

    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    terrains = jax.vmap(lambda k: terrain.perlin(k, 0.1, flat_until=-1.0))(keys)
    gaps = jax.vmap(lambda t: rollout(P, t, state(z=0.5), u).wheel_gap)(terrains)
    assert gaps.shape == (3, 200)
    assert len({round(float(g), 6) for g in gaps[:, 50]}) == 3  # different terrains


def test_gradient_in_flight_matches_finite_differences():
    cfg = SimConfig(dt=2e-3, model="flight")
    s0 = jnp.array([0.0, 1.0, 0.0, 0.5, 0.2, 0.5, 1.0, 3.0, 0.3, -0.4])
    u0 = jnp.tile(jnp.array([0.5, 10.0]), (150, 1)) + 0.1 * jnp.sin(jnp.arange(300.0)).reshape(150, 2)

    def final_pitch(u):
        return rollout(P, None, s0, u, cfg).states[-1, 4]

    g = jax.grad(final_pitch)(u0)
    for idx in [(0, 0), (40, 1), (149, 0)]:
        assert relative_error(g[idx], central_difference(final_pitch, u0, idx)) < 1e-4

    def final_x_body(m_b):
        traj = rollout(P.replace(m_b=m_b), None, s0, u0, cfg)
        return traj.states[-1, 0] + traj.states[-1, 3] * jnp.sin(traj.states[-1, 4])

    dm = jax.grad(final_x_body)(5.0)
    assert relative_error(dm, (final_x_body(5.0 + 1e-6) - final_x_body(5.0 - 1e-6)) / 2e-6) < 1e-4


def test_gradient_while_rolling_in_contact_matches_finite_differences():
    s0 = state(speed=0.5)
    u0 = jnp.tile(jnp.array([0.3, P.m_b * P.g]), (200, 1))
    flat = terrain.flat()

    def final_x(u):
        return rollout(P, flat, s0, u).states[-1, 0]

    g = jax.grad(final_x)(u0)
    for idx in [(0, 0), (100, 0), (100, 1)]:
        assert relative_error(g[idx], central_difference(final_x, u0, idx)) < 1e-4

    def final_x_mass(m_w):
        return rollout(P.replace(m_w=m_w), flat, s0, u0).states[-1, 0]

    dm = jax.grad(final_x_mass)(1.0)
    assert relative_error(dm, (final_x_mass(1.0 + 1e-6) - final_x_mass(1.0 - 1e-6)) / 2e-6) < 1e-4


def test_gradient_is_finite_through_landing_on_rough_terrain():
    rough = terrain.perlin(jax.random.PRNGKey(5), 0.1, flat_until=-1.0)
    u0 = jnp.tile(jnp.array([0.5, P.m_b * P.g]), (300, 1))

    def final_height(z0, u):
        return rollout(P, rough, state(z=z0, speed=0.5), u).states[-1, 1]

    dz0, du = jax.grad(final_height, argnums=(0, 1))(0.4, u0)
    assert np.isfinite(float(dz0)) and bool(jnp.all(jnp.isfinite(du)))
    assert float(jnp.max(jnp.abs(du))) > 0.0  # informative, not all zero


def test_controls_are_clipped_to_the_actuator_limits():
    u = jnp.array([[50.0, -900.0], [-11.0, 250.0]])
    traj = rollout(P, None, state(), u)
    np.testing.assert_allclose(traj.controls, [[10.0, -200.0], [-10.0, 200.0]])


def test_policy_rollout_holds_the_control_for_its_period():
    calls = rollout_policy(P, None, state(), lambda s, t: jnp.array([t, P.m_b * P.g]), 5,
                           SimConfig(dt=1e-3, substeps=10))
    np.testing.assert_allclose(calls.t, np.arange(6) * 0.01, atol=1e-15)
    np.testing.assert_allclose(calls.controls[:, 0], np.arange(5) * 0.01, atol=1e-15)


@pytest.mark.parametrize("kwargs, match", [
    (dict(state0=jnp.zeros(9)), "state0"),
    (dict(controls=jnp.zeros((5, 3))), "controls"),
    (dict(config=SimConfig(dt=-1e-3)), "dt"),
    (dict(config=SimConfig(model="pogo")), "model"),
    (dict(config=SimConfig(substeps=0)), "substeps"),
    (dict(config=SimConfig(body_inertia=-1.0)), "body_inertia"),
    (dict(config=SimConfig(body_inertia=float("nan"))), "body_inertia"),
    (dict(config=SimConfig(model="flight", body_inertia=0.1)), "needs model='contact'"),
])
def test_bad_input_is_named(kwargs, match):
    args = dict(params=P, terrain=None, state0=state(), controls=jnp.zeros((5, 2)))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        rollout(**args)
