import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import ParameterError, VLWIPParams, default_params, dynamics


def test_defaults_are_the_tasks_md_robot():
    p = default_params()
    assert (p.m_b, p.m_w, p.R_w, p.g, p.mu) == (5.0, 1.0, 0.17, 9.81, 0.8)
    assert p.I_w == pytest.approx(p.m_w * p.R_w**2)
    assert (p.l_min, p.l_max, p.l_nominal) == (0.25, 0.75, 0.5)
    assert (p.theta_min, p.theta_max) == (-math.pi / 2, math.pi / 2)
    assert (p.tau_max, p.f_max) == (10.0, 200.0)
    assert p.m_t == 6.0


@pytest.mark.parametrize(
    "field, value",
    [("m_b", -1.0), ("m_w", 0.0), ("R_w", -0.1), ("I_w", 0.0), ("mu", -0.2),
     ("g", -9.81), ("tau_max", 0.0), ("f_max", -5.0), ("m_b", float("nan")),
     ("R_w", float("inf"))],
)
def test_bad_value_names_the_field(field, value):
    with pytest.raises(ParameterError, match=field):
        VLWIPParams(**{field: value})


def test_inverted_ranges_are_rejected():
    with pytest.raises(ParameterError, match="l_min"):
        VLWIPParams(l_min=0.8, l_max=0.5, l_nominal=0.6)
    with pytest.raises(ParameterError, match="l_nominal"):
        VLWIPParams(l_nominal=0.9)
    with pytest.raises(ParameterError, match="theta_min"):
        VLWIPParams(theta_min=1.0, theta_max=-1.0)
    with pytest.raises(ParameterError, match="m_w"):
        VLWIPParams(m_w=np.array([1.0, -1.0]))
    with pytest.raises(ParameterError, match="m_b"):
        VLWIPParams(m_b="heavy")


def test_replace_revalidates_and_keeps_inertia_consistent():
    p = default_params().replace(R_w=0.2)
    assert p.I_w == pytest.approx(1.0 * 0.2**2)
    assert default_params().replace(I_w=0.5).replace(R_w=0.2).I_w == 0.5
    with pytest.raises(ParameterError, match="mu"):
        default_params().replace(mu=-1.0)


def test_params_are_a_pytree_that_vmaps_and_differentiates():
    q = jnp.array([0.0, 0.17, 0.0, 0.5, 0.3])
    batch = VLWIPParams(m_b=jnp.array([4.0, 5.0, 6.0]))
    assert batch.I_w == pytest.approx(0.17**2)
    G = jax.vmap(lambda m: dynamics.gravity_vector(default_params().replace(m_b=m), q))(
        jnp.array([4.0, 5.0, 6.0])
    )
    np.testing.assert_allclose(G[:, 1], 9.81 * (jnp.array([4.0, 5.0, 6.0]) + 1.0))
    # jit re-creates the pytree from tracers without re-validating.
    G2 = jax.jit(dynamics.gravity_vector)(default_params(), q)
    np.testing.assert_allclose(G2, dynamics.gravity_vector(default_params(), q))
    dG = jax.grad(lambda p: dynamics.gravity_vector(p, q)[4])(default_params())
    assert isinstance(dG, VLWIPParams)
    assert dG.m_b == pytest.approx(-9.81 * 0.5 * math.sin(0.3))
    assert dG.m_w == 0.0
