"""Integrators as combinators (vlwip_jax.ocp.integrators): convergence order
against an exact solution, parameters passed through."""

import jax.numpy as jnp
import numpy as np

from vlwip_jax.ocp.integrators import euler, euler_step, rk4, rk4_step


def oscillator(omega, x, u):
    """Forced harmonic oscillator ``q'' = -omega^2 q + u``, ``x = [q, q']``."""
    return jnp.array([x[1], -omega**2 * x[0] + u[0]])


def exact(omega, x0, u, t):
    """``x(t)`` of :func:`oscillator` under a constant force ``u``."""
    q_eq = u / omega**2
    c, s = np.cos(omega * t), np.sin(omega * t)
    q = q_eq + (x0[0] - q_eq) * c + x0[1] / omega * s
    v = -(x0[0] - q_eq) * omega * s + x0[1] * c
    return np.array([q, v])


def error(step, omega, dt, T=2.0):
    x0, u = jnp.array([1.0, 0.5]), jnp.array([0.3])
    x = x0
    for _ in range(round(T / dt)):
        x = step(omega, x, u, dt)
    return np.max(np.abs(np.asarray(x) - exact(omega, np.asarray(x0), 0.3, T)))


def test_rk4_is_fourth_order():
    step = rk4(oscillator)
    errors = [error(step, 2.0, dt) for dt in (0.1, 0.05, 0.025)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(14.0 < r < 18.0 for r in ratios), ratios
    assert errors[-1] < 1e-6


def test_euler_is_first_order():
    errors = [error(euler(oscillator), 2.0, dt) for dt in (0.01, 0.005)]
    assert 1.8 < errors[0] / errors[1] < 2.2


def test_parameters_pass_through():
    """``rk4(f)(params, x, u, dt)`` is the step of ``f(params, ., .)``; a
    different parameter gives its own trajectory."""
    x, u, dt = jnp.array([0.2, -0.1]), jnp.array([0.4]), 0.05
    for omega in (1.0, 3.0):
        np.testing.assert_array_equal(
            rk4(oscillator)(omega, x, u, dt),
            rk4_step(lambda s, v: oscillator(omega, s, v), x, u, dt))
        np.testing.assert_array_equal(
            euler(oscillator)(omega, x, u, dt),
            euler_step(lambda s, v: oscillator(omega, s, v), x, u, dt))
    assert not np.allclose(rk4(oscillator)(1.0, x, u, dt), rk4(oscillator)(3.0, x, u, dt))
    # no leading arguments: an ODE of (x, u) only
    ode = lambda s, v: oscillator(2.0, s, v)  # noqa: E731
    np.testing.assert_array_equal(rk4(ode)(x, u, dt), rk4(oscillator)(2.0, x, u, dt))
    assert rk4(oscillator).__name__ == "rk4_oscillator"


def test_rk4_scan_is_rk4():
    """The stages in a ``lax.scan`` (one copy of the ODE when compiled) give
    RK4's step to round-off, under jit too, and its order."""
    import jax

    from vlwip_jax.ocp.integrators import rk4_scan

    x, u = jnp.array([0.7, -0.4]), jnp.array([0.25])
    for omega, dt in ((1.0, 0.05), (3.0, 0.2)):
        np.testing.assert_allclose(rk4_scan(oscillator)(omega, x, u, dt),
                                   rk4(oscillator)(omega, x, u, dt), rtol=0, atol=1e-15)
        np.testing.assert_allclose(jax.jit(rk4_scan(oscillator))(omega, x, u, dt),
                                   rk4(oscillator)(omega, x, u, dt), rtol=0, atol=1e-15)
    errors = [error(rk4_scan(oscillator), 2.0, dt) for dt in (0.1, 0.05)]
    assert 14.0 < errors[0] / errors[1] < 18.0
