"""Fixed-step integrators for ``state_dot = f(state, u)`` with ``u`` held."""

from __future__ import annotations

from typing import Callable

import jax

__all__ = ["rk4_step", "euler_step"]


def rk4_step(f: Callable, state: jax.Array, u: jax.Array, dt) -> jax.Array:
    """Classical 4th-order Runge-Kutta step of ``f(state, u)`` over ``dt``."""
    k1 = f(state, u)
    k2 = f(state + 0.5 * dt * k1, u)
    k3 = f(state + 0.5 * dt * k2, u)
    k4 = f(state + dt * k3, u)
    return state + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def euler_step(f: Callable, state: jax.Array, u: jax.Array, dt) -> jax.Array:
    """Explicit Euler step (first order; for comparisons only)."""
    return state + dt * f(state, u)
