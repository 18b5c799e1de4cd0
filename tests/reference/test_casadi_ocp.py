"""The CasADi reference model agrees with the JAX model (skipped without casadi)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from vlwip_jax import dynamics as dyn  # noqa: E402
from vlwip_jax import tasks as ot  # noqa: E402
from vlwip_jax.tasks import drive as drive_task  # noqa: E402
from vlwip_jax.tasks import jump as jump_task  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.reference import casadi_ocp as co  # noqa: E402

jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module")
def fns():
    return co.step_functions(co.model_from_params(default_params()))


def _cases(n, dim, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = rng.normal(size=dim) * 0.5
        u = np.array([rng.uniform(-10, 10), rng.uniform(-200, 200)])
        out.append((s, u))
    return out


def test_reduced_ground_rk4_and_force_match(fns):
    p = default_params()
    d = ot.drive_data(p)
    y0, U = ot.drive_initial_guess(p)
    cases = [(np.asarray(y0), np.asarray(U[0]))] + _cases(5, 6, 0)
    for y, u in cases:
        y = y.copy()
        y[1] = 0.25 + abs(y[1]) % 0.5  # l inside its range
        ref = np.asarray(drive_task._rk4_kkt(d.params, jnp.asarray(y), jnp.asarray(u), d.dt))
        got = np.asarray(fns["rk4_reduced"](y, u, float(d.dt))).ravel()
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
        lam = np.asarray(ot.ground_force(d.params, jnp.asarray(y), jnp.asarray(u)))
        np.testing.assert_allclose(np.asarray(fns["force_reduced"](y, u)).ravel(), lam,
                                   rtol=1e-12, atol=1e-9)


def test_full_state_steps_and_impact_match(fns):
    d = ot.jump_data(default_params())
    p, dt = d.params, 0.023
    for s, u in _cases(5, 10, 1):
        s = s.copy()
        s[3] = 0.25 + abs(s[3]) % 0.5
        for name, ref_fn in (("rk4_ground10", jump_task._rk4_ground10), ("rk4_flight10", jump_task._rk4_flight10)):
            ref = np.asarray(ref_fn(p, jnp.asarray(s), jnp.asarray(u), dt))
            got = np.asarray(fns[name](s, u, dt)).ravel()
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
        sp_ref, P_ref = dyn.touchdown_impact(p, jnp.asarray(s))
        sp, P = fns["impact"](s)
        np.testing.assert_allclose(np.asarray(sp).ravel(), np.asarray(sp_ref), atol=1e-10)
        np.testing.assert_allclose(np.asarray(P).ravel(), np.asarray(P_ref), atol=1e-10)


def test_drive_nlp_converges_from_naive_guess():
    p = default_params()
    nlp = co.drive_nlp(p)
    y0, U = ot.drive_initial_guess(p)
    X0 = np.tile(np.asarray(y0), (nlp.N + 1, 1))
    r = nlp.solve(X0, np.asarray(U))
    assert r.success, r.status
    assert abs(r.cost - 0.1905) < 2e-3


def test_jump_nlp_with_free_phase_durations():
    """The three phase durations as decision variables: IPOPT converges from
    the naive guess to durations inside their bounds and a cost below the
    fixed 40/20/40 split's optimum; the fixed-duration NLP at those durations,
    started there, is already at its optimum (the same cost, few iterations)."""
    p = default_params()
    nlp = co.jump_nlp(p, free_durations=True, min_phase=0.05)
    s0, U = ot.jump_initial_guess(p)
    X0 = np.tile(np.asarray(s0), (nlp.N + 1, 1))
    r = nlp.solve(X0, np.asarray(U))
    assert r.success, r.status
    D = r.durations
    assert D.shape == (3,) and np.all(D >= 0.05 - 1e-9)
    lo, hi = ot.JumpTask().horizon_bounds
    assert lo - 1e-9 <= D.sum() <= hi + 1e-9
    fixed = co.jump_nlp(p).solve(X0, np.asarray(U))  # the task's 2.3 s
    assert fixed.success and r.cost < fixed.cost - 0.01
    at = co.jump_nlp(p, durations=D).solve(r.X, r.U)
    assert at.success and abs(at.cost - r.cost) < 1e-6 * r.cost and at.iterations < 30
    with pytest.raises(ValueError):  # the guess of the durations is checked in shape
        nlp.solve(X0, np.asarray(U), durations0=[1.0, 1.0])


def test_jump_nlp_fixes_the_given_start_and_the_crude_guess_finds_the_same_optimum():
    """``start`` fixes the first knot whatever the guess holds; from the
    crude ballistic guess (its first knot the task's start state) IPOPT
    reaches the optimum it reaches from the naive guess: a guess whose
    first knot rolled at 0.05 m/s once gave a "cheaper" 0.3294 that was the
    optimum of a moving start."""
    p = default_params()
    nlp = co.jump_nlp(p)
    s0, U, X = ot.jump_initial_guess(p, states=True)
    s0, U, X = np.asarray(s0), np.asarray(U), np.asarray(X)
    np.testing.assert_array_equal(X[0], s0)
    naive = nlp.solve(np.tile(s0, (nlp.N + 1, 1)), U)
    crude = nlp.solve(X, U)
    assert naive.success and crude.success
    assert abs(crude.cost - naive.cost) < 1e-6 * naive.cost
    moving = X.copy()
    moving[0, 5] = 0.05  # rolling at the start, given as the guess's first knot ...
    r = nlp.solve(moving, U, start=s0)  # ... but the start given explicitly wins
    np.testing.assert_array_equal(r.X[0], s0)
    assert r.success and abs(r.cost - naive.cost) < 1e-6 * naive.cost


@pytest.mark.slow  # a T2 solve and an IPOPT solve
def test_swingup_lying_phase_and_ipopt_agree_with_ours():
    """The CasADi lying phase (a 4 x 4 KKT solve) equals the closed form, and
    IPOPT on the same T2 transcription from the start state at every knot
    reaches our plan's cost."""
    p = default_params()
    task = ot.SwingUpTask()
    d = ot.swingup_data(p, task, 0.5)
    y0, U0 = ot.swingup_initial_guess(p, task, d)
    from vlwip_jax.model import reduced
    m = co.model_from_params(p)
    for u in ([1.0, 30.0], [-4.0, 80.0]):
        _, lam, lam_s = m.lying(ca.DM(np.asarray(y0)), ca.DM(u))
        _, lam_ref, lam_s_ref = reduced.lying_dynamics(p, y0, jnp.asarray(u))
        np.testing.assert_allclose(float(lam_s), float(lam_s_ref), rtol=1e-10)
        np.testing.assert_allclose(np.asarray(lam).ravel(), lam_ref, rtol=1e-10, atol=1e-10)
    r = co.swingup_nlp(p, task, 0.5).solve(np.tile(np.asarray(y0), (task.intervals + 1, 1)),
                                           np.asarray(U0))
    assert r.success
    ours = ot.solve_swingup(d, task).solution
    assert abs(r.cost - float(ours.cost)) < 1e-4 * float(ours.cost)
