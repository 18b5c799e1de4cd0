"""The MPC engine (vlwip_jax.control.mpc_engine): the warm start's re-sampling
and the engine's settings. The engine's steps run in every shell's tests
(tests/control/test_mpc.py, test_jump_mpc.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control.mpc_engine import Plan, RTISettings, resample
from vlwip_jax.ocp.problem import Multipliers

N, n, m = 5, 3, 2


def _plan(t0=0.0, dt=0.1):
    rng = np.random.default_rng(0)
    t = t0 + dt * np.arange(N + 1)
    mult = Multipliers(jnp.asarray(rng.normal(size=(N, 4))), jnp.asarray(rng.normal(size=(N, 1))),
                       jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=2)))
    return Plan(jnp.asarray(t), jnp.asarray(rng.normal(size=(N + 1, n))),
                jnp.asarray(rng.normal(size=(N, m))), jnp.asarray(rng.normal(size=(N, m, n))),
                mult, mult._replace(stage_ineq=mult.stage_ineq + 10.0))


def test_resample_on_its_own_knots_is_the_plan():
    plan = _plan()
    tail_u, tail_K = jnp.zeros(m), jnp.zeros((m, n))
    r = resample(plan, plan.t, tail_u, tail_K)
    held = (r.U, r.K, r.multipliers, r.penalties)
    for x, y in zip(jax.tree_util.tree_leaves(held),
                    jax.tree_util.tree_leaves((plan.U, plan.K, plan.multipliers, plan.penalties))):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(r.X, plan.X, atol=1e-12)
    np.testing.assert_array_equal(r.t, plan.t)


def test_resample_holds_interval_values_interpolates_states_and_applies_the_tail():
    """Knots shifted by 0.25 of an interval and stretched past the old end:
    each new interval takes the old interval that holds its start, states are
    interpolated (held past the end), and past the end come the tail's
    control and gain; terminal multipliers are kept."""
    plan = _plan()
    t_new = jnp.asarray(0.025 + 0.12 * np.arange(N + 1))  # starts 0.025 .. 0.505, end 0.625
    tail_u, tail_K = jnp.full(m, 7.0), jnp.full((m, n), -3.0)
    r = resample(plan, t_new, tail_u, tail_K)
    starts = np.asarray(t_new[:-1])
    j = np.floor(starts / 0.1 + 1e-9).astype(int)  # the old interval of each new start
    past = starts >= float(plan.t[-1])
    assert past.tolist() == [False] * 4 + [True]  # 0.505 > 0.5
    np.testing.assert_array_equal(r.U[~past], np.asarray(plan.U)[j[~past]])
    np.testing.assert_array_equal(r.K[~past], np.asarray(plan.K)[j[~past]])
    np.testing.assert_array_equal(r.U[past], np.broadcast_to(tail_u, (1, m)))
    np.testing.assert_array_equal(r.K[past], np.broadcast_to(tail_K, (1, m, n)))
    np.testing.assert_array_equal(r.multipliers.stage_ineq,
                                  np.asarray(plan.multipliers.stage_ineq)[np.minimum(j, N - 1)])
    np.testing.assert_array_equal(r.multipliers.terminal_eq, plan.multipliers.terminal_eq)
    for c in range(n):
        np.testing.assert_allclose(r.X[:, c], np.interp(t_new, plan.t, plan.X[:, c]),
                                   atol=1e-12)
    np.testing.assert_allclose(r.X[-1], plan.X[-1], atol=1e-12)  # held past the end


def test_resample_averaging_controls_keeps_their_impulse():
    """average_controls: each new control is the mean of the held old ones
    over its interval (brute-force quadrature), the tail's past the end; on
    its own knots it is the plan's; the gains are still the held ones."""
    plan = _plan()
    tail_u, tail_K = jnp.full(m, 7.0), jnp.full((m, n), -3.0)
    r = resample(plan, plan.t, tail_u, tail_K, average_controls=True)
    np.testing.assert_allclose(r.U, plan.U, atol=1e-12)
    t_new = jnp.asarray(0.025 + 0.12 * np.arange(N + 1))
    r = resample(plan, t_new, tail_u, tail_K, average_controls=True)
    fine = np.linspace(0.0, 0.7, 700001)[:-1] + 0.5e-6  # midpoints of 1 us steps
    held = np.where(fine[:, None] < 0.5, np.asarray(plan.U)[np.minimum(
        (fine / 0.1).astype(int), N - 1)], 7.0)
    for k in range(N):
        inside = (fine >= float(t_new[k])) & (fine < float(t_new[k + 1]))
        np.testing.assert_allclose(r.U[k], held[inside].mean(0), atol=1e-4)
    np.testing.assert_array_equal(r.K, resample(plan, t_new, tail_u, tail_K).K)


@pytest.mark.parametrize("kwargs, match", [
    (dict(iterations=0), "iterations"),
    (dict(alphas=(1.5,)), "alphas"),
    (dict(multiplier_update="sometimes"), "multiplier_update"),
    (dict(reg=-1.0), "reg"),
    (dict(fallback_violation=0.0), "fallback_violation"),
    (dict(violation_from_knot=2), "violation_from_knot"),
    (dict(tolerance=0.0), "tolerance"),
])
def test_settings_are_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RTISettings(**kwargs).validate()


def test_graded_knots_span_the_horizon_with_growing_intervals():
    from vlwip_jax.control.mpc_engine import graded_knots
    t = np.asarray(graded_knots(jnp.asarray(0.7), jnp.asarray(1.5), 30, 0.5))
    assert t.shape == (31,)
    assert t[0] == pytest.approx(0.7) and t[-1] == pytest.approx(2.2)
    dt = np.diff(t)
    assert np.all(np.diff(dt) > 0)  # denser at the start
    # first and last intervals: (1 - c) H / N and (1 + c) H / N up to O(1 / N^2)
    assert dt[0] == pytest.approx(0.5 * 1.5 / 30, rel=0.05)
    assert dt[-1] == pytest.approx(1.5 * 1.5 / 30, rel=0.05)
    uniform = np.asarray(graded_knots(jnp.asarray(0.0), jnp.asarray(3.0), 60, 0.0))
    np.testing.assert_allclose(np.diff(uniform), 0.05, rtol=1e-12)
    with pytest.raises(ValueError, match="grading"):
        graded_knots(jnp.asarray(0.0), jnp.asarray(1.0), 10, 1.0)
