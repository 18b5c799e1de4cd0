"""The state layouts, by name.

Full state ``s = [q, qd]`` (10,) with ``q = [x, z, phi, l, theta]`` [m, m, rad,
m, rad]; on flat ground without slip the planner's reduced state ``y = [x, l,
theta, xd, ld, thetad]`` (6,) (``z = R_w``, ``zd = 0``, ``phid = xd / R_w``).
Index a state as ``s[S.theta]``, ``y[Y.ld]``, never by bare integers.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["FullIndex", "ReducedIndex", "S", "Y", "U", "STATE_NAMES", "REDUCED_NAMES",
           "CONTROL_NAMES", "REDUCED_OF_FULL", "lift_ground_state", "reduce_ground_state",
           "upright_at_rest"]


class FullIndex(NamedTuple):
    """Positions in the full state ``[q, qd]`` (10,)."""

    x: int = 0
    z: int = 1
    phi: int = 2
    l: int = 3  # noqa: E741 (the paper's symbol)
    theta: int = 4
    xd: int = 5
    zd: int = 6
    phid: int = 7
    ld: int = 8
    thetad: int = 9


class ReducedIndex(NamedTuple):
    """Positions in the reduced ground state ``[x, l, theta, xd, ld, thetad]`` (6,)."""

    x: int = 0
    l: int = 1  # noqa: E741
    theta: int = 2
    xd: int = 3
    ld: int = 4
    thetad: int = 5


class ControlIndex(NamedTuple):
    """Positions in the control ``[tau, f]`` (2,) [N m, N]."""

    tau: int = 0
    f: int = 1


S = FullIndex()
Y = ReducedIndex()
U = ControlIndex()
STATE_NAMES = FullIndex._fields
REDUCED_NAMES = ReducedIndex._fields
CONTROL_NAMES = ControlIndex._fields
# where each reduced component sits in the full state
REDUCED_OF_FULL = np.array([getattr(S, name) for name in REDUCED_NAMES])


def reduce_ground_state(state: jax.Array) -> jax.Array:
    """Full ``[q, qd]`` (..., 10) -> reduced ``[x, l, theta, xd, ld, thetad]`` (..., 6)."""
    return state[..., REDUCED_OF_FULL]


def lift_ground_state(params, y: jax.Array) -> jax.Array:
    """Reduced ground state ``y`` (..., 6) -> full ``[q, qd]`` (..., 10), with
    ``z = R_w``, ``zd = 0`` and the wheel rolling, ``phi = x / R_w``."""
    x, l, th, xd, ld, thd = (y[..., i] for i in Y)
    R = params.R_w
    zero = jnp.zeros_like(x)
    return jnp.stack([x, zero + R, x / R, l, th, xd, zero, xd / R, ld, thd], axis=-1)


def upright_at_rest(params, x: float = 0.0, theta: float = 0.0) -> np.ndarray:
    """Full state (10,) of the robot at rest on flat ground at ``x`` [m], leg at
    ``l_nominal``, pitched ``theta`` [rad] (NumPy, from concrete parameters)."""
    s = np.zeros(len(S))
    s[S.x], s[S.z], s[S.l], s[S.theta] = x, float(params.R_w), float(params.l_nominal), theta
    s[S.phi] = x / float(params.R_w)
    return s
