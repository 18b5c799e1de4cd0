import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import terrain

X = jnp.linspace(-2.0, 8.0, 4001)


def finite_difference_slope(t, x, h=1e-6):
    return (t.height(x + h) - t.height(x - h)) / (2 * h)


@pytest.mark.parametrize("t", [terrain.flat(0.1), terrain.pit(1.0, 1.5, 1.0), terrain.step(1.0, 0.2),
                               terrain.perlin(jax.random.PRNGKey(3), 0.3)])
def test_slope_is_the_derivative_and_profile_is_continuous(t):
    x = jnp.linspace(0.0, 3.0, 301) + 1e-3
    np.testing.assert_allclose(terrain.slope(t, x), finite_difference_slope(t, x), atol=1e-5, rtol=1e-5)
    h = terrain.height(t, X)
    assert np.all(np.isfinite(h))
    dx = float(X[1] - X[0])
    assert float(jnp.max(jnp.abs(jnp.diff(h)))) < 100 * dx  # no jumps at this resolution


def test_pit_is_a_real_hole_with_solid_ground_up_to_its_edges():
    t = terrain.pit(start=1.0, end=1.5, depth=0.8, edge_width=0.02)
    assert float(t.height(1.0)) == 0.0 and float(t.height(1.5)) == 0.0
    assert float(t.height(0.3)) == 0.0 and float(t.height(2.2)) == 0.0
    np.testing.assert_allclose(t.height(jnp.linspace(1.03, 1.47, 20)), -0.8)
    with pytest.raises(terrain.TerrainError, match="end"):
        terrain.pit(start=1.5, end=1.0, depth=1.0)
    with pytest.raises(terrain.TerrainError, match="depth"):
        terrain.pit(1.0, 1.5, depth=-1.0)


def test_step_rises_after_its_position():
    t = terrain.step(position=2.0, rise=0.15)
    assert float(t.height(1.99)) == 0.0
    assert float(t.height(2.5)) == pytest.approx(0.15)


def test_perlin_matches_the_t5_specification():
    H = 0.4
    t = terrain.perlin(jax.random.PRNGKey(0), H)
    x = jnp.linspace(0.0, 30.0, 30001)
    h = t.height(x)
    assert float(jnp.min(h)) >= 0.0 and float(jnp.max(h)) <= H + 1e-12
    assert float(jnp.max(h)) > 0.5 * H  # the range is used, not a flat profile
    np.testing.assert_array_equal(h[x < 0.5], 0.0)
    # Same seed, same terrain; another seed, another terrain.
    np.testing.assert_array_equal(terrain.perlin(jax.random.PRNGKey(0), H).height(x), h)
    assert float(jnp.max(jnp.abs(terrain.perlin(jax.random.PRNGKey(1), H).height(x) - h))) > 0.05
    # Three octaves: the spectrum has content at 1, 2 and 4 cycles per metre.
    assert t.gradients.shape[0] == 3


def test_perlin_terrains_vmap_over_seeds_and_heights():
    keys = jax.random.split(jax.random.PRNGKey(7), 4)
    heights = jnp.array([0.0, 0.1, 0.2, 0.3])
    batch = jax.vmap(terrain.perlin)(keys, heights)
    h = jax.vmap(lambda t: t.height(jnp.linspace(0, 5, 101)))(batch)
    assert h.shape == (4, 101)
    np.testing.assert_allclose(h[0], 0.0)
    np.testing.assert_allclose(h[2], terrain.perlin(keys[2], 0.2).height(jnp.linspace(0, 5, 101)), atol=1e-12)
    assert np.all(np.asarray(jnp.max(h, axis=1)) <= np.asarray(heights) + 1e-12)


def test_perlin_rejects_bad_numbers():
    with pytest.raises(terrain.TerrainError, match="amplitude"):
        terrain.perlin(jax.random.PRNGKey(0), -0.1)
    with pytest.raises(terrain.TerrainError, match="octaves"):
        terrain.perlin(jax.random.PRNGKey(0), 0.1, octaves=0)
    with pytest.raises(terrain.TerrainError, match="wavelength"):
        terrain.perlin(jax.random.PRNGKey(0), 0.1, wavelength=0.0)


def test_a_sum_of_terrains_adds_their_heights_and_slopes():
    pit, rise = terrain.pit(1.0, 1.5, 0.3), terrain.step(2.0, 0.2)
    both = terrain.combine(pit, rise)
    x = jnp.linspace(0.0, 3.0, 601)
    np.testing.assert_array_equal(both.height(x), pit.height(x) + rise.height(x))
    np.testing.assert_allclose(terrain.slope(both, x + 1e-3),
                               finite_difference_slope(both, x + 1e-3), atol=1e-5, rtol=1e-5)
    with pytest.raises(terrain.TerrainError, match="at least one"):
        terrain.combine()
