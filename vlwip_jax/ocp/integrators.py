"""Fixed-step integrators as combinators: an ODE in, a discrete step out.

``ode(x, u) -> xdot``; ``rk4(ode)(x, u, dt) -> x+`` with ``u`` held over the
step. Extra leading arguments (parameters) pass through:
``rk4(f)(params, x, u, dt) = step of f(params, ., .)``.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["rk4", "rk4_scan", "euler", "rk4_step", "rk4_scan_step", "euler_step"]


def rk4_step(f: Callable, state: jax.Array, u: jax.Array, dt) -> jax.Array:
    """One classical 4th-order Runge-Kutta step of ``f(state, u)`` over ``dt``."""
    k1 = f(state, u)
    k2 = f(state + 0.5 * dt * k1, u)
    k3 = f(state + 0.5 * dt * k2, u)
    k4 = f(state + dt * k3, u)
    return state + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_scan_step(f: Callable, state: jax.Array, u: jax.Array, dt) -> jax.Array:
    """:func:`rk4_step` with its four stages in a ``lax.scan``: the same
    arithmetic (in the same order), but ``f`` appears once in the compiled
    program instead of four times -- for an ODE whose code is large (a
    constrained model solving a linear system per evaluation) that divides
    the compile time of a solver which traces its step many times."""
    c = jnp.asarray([0.0, 0.5, 0.5, 1.0], state.dtype)
    w = jnp.asarray([1.0, 2.0, 2.0, 1.0], state.dtype)

    def stage(carry, cw):
        acc, k = carry
        k = f(state + cw[0] * dt * k, u)
        return (acc + cw[1] * k, k), None

    zero = jnp.zeros_like(state)
    (acc, _), _ = lax.scan(stage, (zero, zero), (c, w))
    return state + dt / 6.0 * acc


def euler_step(f: Callable, state: jax.Array, u: jax.Array, dt) -> jax.Array:
    """One explicit Euler step (first order; for comparisons only)."""
    return state + dt * f(state, u)


def _combinator(method: Callable) -> Callable[[Callable], Callable]:
    def make(ode: Callable) -> Callable:
        def step(*args):
            *lead, state, u, dt = args
            return method(lambda x, v: ode(*lead, x, v), state, u, dt)
        step.__name__ = f"{method.__name__.removesuffix('_step')}_{getattr(ode, '__name__', 'ode')}"
        return step
    return make


rk4 = _combinator(rk4_step)
rk4.__doc__ = """``rk4(ode)`` -> ``step(*lead, x, u, dt)``: RK4 of ``ode(*lead, x, u)``."""
rk4_scan = _combinator(rk4_scan_step)
rk4_scan.__doc__ = """``rk4_scan(ode)``: :func:`rk4` with the stages in a ``lax.scan`` (:func:`rk4_scan_step`)."""
euler = _combinator(euler_step)
euler.__doc__ = """``euler(ode)`` -> ``step(*lead, x, u, dt)``: explicit Euler of ``ode(*lead, x, u)``."""
