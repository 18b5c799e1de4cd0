"""The trajectory-optimisation tests run in float64 (see vlwip_jax.ocp.problem).

``double_integrator``: a small generic problem with every kind of constraint
active (box, state inequality, terminal equality), shared by the tests of the
real-time iteration and of the sensitivities."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax import ocp  # noqa: E402

DT, N, UMAX = 0.1, 30, 1.0


def _dynamics(x, u, k, d):  # [p, v], a = u
    return jnp.array([x[0] + DT * x[1] + 0.5 * DT**2 * u[0], x[1] + DT * u[0]])


def _stage_cost(x, u, k, d):
    return 0.5 * DT * (u @ u + d["q"] * x[1] ** 2)


def _terminal_cost(x, d):
    return 0.0 * x[0]


def _speed_limit(x, u, k, d):  # v <= vmax
    return jnp.array([x[1] - d["vmax"]])


def _at_goal(x, d):  # at rest at p = goal
    return x - jnp.array([d["goal"], 0.0])


def _box(k, d):
    return -UMAX * jnp.ones(1), UMAX * jnp.ones(1)


class DoubleIntegrator(NamedTuple):
    problem: ocp.Problem
    data: dict
    horizon: int
    umax: float


_PROBLEM = ocp.Problem(_dynamics, _stage_cost, _terminal_cost, horizon=N, state_dim=2,
                       control_dim=1, stage_ineq=_speed_limit, terminal_eq=_at_goal,
                       control_bounds=_box)


@pytest.fixture(scope="session")
def double_integrator() -> DoubleIntegrator:
    """1.5 m in 3 s from rest to rest, ``|a| <= 1``, ``v <= 0.65``, cost
    ``dt (a^2 + q v^2) / 2``: the box and the speed limit both bind."""
    data = dict(q=jnp.asarray(0.1), vmax=jnp.asarray(0.65), goal=jnp.asarray(1.5))
    return DoubleIntegrator(_PROBLEM, data, N, UMAX)
