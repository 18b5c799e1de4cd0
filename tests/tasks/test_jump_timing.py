"""The jump's timing by gradient (vlwip_jax.tasks.jump_timing): the secant
step rule against the closed-form minimiser of quadratics, and the per-phase
descent run to convergence against IPOPT with the phase durations free (the
``[reference]`` extra; that part is skipped without casadi)."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax.tasks import jump_timing as timing  # noqa: E402


def _descend(transform, grad, x, steps):
    state = transform.init(x)
    xs = [x]
    for _ in range(steps):
        updates, state = transform.update(grad(x), state, x)
        x = optax.apply_updates(x, updates)
        xs.append(x)
    return xs


def test_barzilai_borwein_first_step_length_then_the_secant_minimiser():
    """1-D quadratic ``a (x - c)^2 / 2``: the first step has the asked
    length, the second is the secant (= Newton) step onto ``c`` exactly."""
    a, c = 3.0, 2.0
    xs = _descend(timing.scale_by_barzilai_borwein(initial_step=0.1),
                  lambda x: a * (x - c), jnp.asarray([0.0]), 2)
    assert abs(float(xs[1][0]) - 0.1) < 1e-12  # downhill, length 0.1
    assert abs(float(xs[2][0]) - c) < 1e-12


def test_secant_descent_converges_on_an_ill_conditioned_quadratic_and_clips():
    H = jnp.diag(jnp.asarray([1.0, 10.0, 0.3]))
    c = jnp.asarray([1.0, -2.0, 0.5])
    xs = _descend(timing.secant_descent(initial_step=0.1, max_step=0.5),
                  lambda x: H @ (x - c), jnp.zeros(3), 60)
    steps = [float(jnp.linalg.norm(b - a)) for a, b in zip(xs[:-1], xs[1:])]
    assert max(steps) <= 0.5 + 1e-12
    assert float(jnp.linalg.norm(xs[-1] - c)) < 1e-6


def test_bad_requests_are_refused():
    with pytest.raises(ValueError, match="mode"):
        timing.optimize_jump_timing(mode="sideways")
    with pytest.raises(ValueError, match="6"):
        timing.optimize_jump_timing(horizon=6.0)
    with pytest.raises(ValueError, match="durations"):
        timing.optimize_jump_timing(mode="phases", durations=[0.01, 1.0, 1.0])
    with pytest.raises(ValueError, match="phases"):
        timing.optimize_jump_timing(mode="total", durations=[1.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="params"):
        timing.scale_by_barzilai_borwein().update(jnp.ones(1), timing.scale_by_barzilai_borwein()
                                                  .init(jnp.ones(1)))


@pytest.mark.slow  # compiles the multiple-shooting solve (30-40 s on one core)
def test_phase_durations_converge_to_ipopts_free_duration_optimum():
    """``mode="phases"`` from the task's 40/20/40 split of 2.3 s: the descent
    stops on its gradient test, every accepted visit is converged and checked,
    the cost falls below the fixed split's optimum, and the durations and cost
    are those of IPOPT solving the same transcription with the three durations
    as free variables from the naive guess."""
    from vlwip_jax import tasks
    from vlwip_jax.model.params import default_params

    result = timing.optimize_jump_timing(mode="phases", steps=40)
    assert result.stop == "gradient", result.stop
    hist = result.history
    best = hist[result.best]
    assert result.projected_gradient < 1e-3
    assert hist[0].converged and best.cost < hist[0].cost - 0.05
    for r in hist:
        if r.accepted:
            assert r.converged and r.defect_max < 5e-3 and r.com_flight_error < 1e-4
            assert min(r.durations) >= 0.05 - 1e-12
    accepted = [r.cost for r in hist if r.accepted]
    assert all(b <= a * (1 + 1e-6) for a, b in zip(accepted[:-1], accepted[1:]))  # monotone
    # the warm-started solution at the best timing is a plan of that timing
    assert bool(result.solution.converged)
    assert abs(float(result.solution.cost) - best.cost) < 1e-12

    co = pytest.importorskip("vlwip_jax.reference.casadi_ocp", exc_type=ImportError)
    p = default_params()
    nlp = co.jump_nlp(p, free_durations=True)
    s0, U0 = tasks.jump_initial_guess(p)
    ref = nlp.solve(np.tile(np.asarray(s0), (nlp.N + 1, 1)), np.asarray(U0))
    assert ref.success, ref.status
    np.testing.assert_allclose(best.durations, ref.durations, atol=5e-3)
    assert abs(best.cost - ref.cost) < 1e-4 * ref.cost
