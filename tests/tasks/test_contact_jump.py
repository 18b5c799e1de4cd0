"""Issue 13, the jump through the contact simulator: the planner's dynamics are
the simulator's (bit for bit), their derivatives match finite differences,
the annealing ends at the simulator's own settings, and the phases and
flights are read off contact forces as stated. The full walk over the pit is
a slow test of ``tests/experiments/test_contact_planning.py``."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax.model.contact import ContactParams  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.model.state import S  # noqa: E402
from vlwip_jax.sim.rollout import SimConfig, rollout  # noqa: E402
from vlwip_jax.tasks import contact_jump as cj  # noqa: E402

P = default_params()
TASK = cj.ContactJumpTask()


def _problem(task=TASK):
    return cj.contact_jump_problem(task.intervals, task.substeps, task.physics_step)


def test_annealing_ends_at_the_simulators_own_settings():
    levels = cj.annealing_levels(P, TASK)
    assert len(levels) == len(TASK.annealing.levels) >= 2
    last = levels[-1]
    sim_contact = ContactParams()
    assert float(last.contact.smoothing) == sim_contact.smoothing
    assert float(last.contact.erp) == sim_contact.erp
    assert TASK.physics_step == SimConfig().dt
    # the real terrain: the pit at full depth, the step absent
    pit, step = last.terrain.parts
    assert float(pit.depth) == TASK.pit_depth and float(step.rise) == 0.0
    x = jnp.linspace(-1.0, 4.0, 501)
    np.testing.assert_array_equal(last.terrain.height(x), TASK.terrain().height(x))
    # the walk starts smoother and shallower than it ends
    first = levels[0]
    assert float(first.terrain.parts[0].depth) < TASK.pit_depth
    assert float(first.contact.smoothing) >= sim_contact.smoothing
    bad = dataclasses.replace(TASK.annealing, levels=((0.1, 0.1), (1.0, 0.1)))
    with pytest.raises(ValueError, match="simulator's own settings"):
        bad.validate()


def test_the_knot_dynamics_are_the_simulator_bit_for_bit():
    """The planner's interval (``substeps`` contact steps) against the JAX
    simulator's open-loop rollout at the same control period."""
    d = cj.contact_jump_data(P, TASK)
    prob = _problem()
    rng = np.random.default_rng(0)
    U = np.column_stack([rng.uniform(-3, 3, 12), rng.uniform(0, 150, 12)])
    s0 = jnp.asarray(TASK.start_state(P))
    traj = rollout(P, TASK.terrain(), s0, jnp.asarray(U),
                   SimConfig(dt=TASK.physics_step, substeps=TASK.substeps))

    def planner(U):
        step = lambda s, u: (prob.dynamics(s, u, jnp.int32(0), d),) * 2
        return jax.lax.scan(step, s0, U)[1]

    X = jax.jit(planner)(jnp.asarray(U))
    np.testing.assert_allclose(X, traj.states[1:], rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", ["standing", "flight_over_pit", "rolling_at_rim"])
def test_dynamics_derivatives_match_finite_differences(case):
    """What the iLQR uses (``jacfwd`` of one interval) against central
    differences, where the model is smooth: loaded on the ground (sticking),
    in flight over the pit, and rolling toward the rim with a wider softplus
    (0.02 m/s), each settled onto the ground first."""
    smoothing = 0.02 if case == "rolling_at_rim" else None  # a wider softplus
    d = cj.contact_jump_data(P, TASK, smoothing=smoothing)
    prob = _problem()
    R = float(P.R_w)
    s = np.asarray(TASK.start_state(P), float)
    u = np.array([0.5, 52.0])
    if case == "flight_over_pit":
        s[[S.x, S.z, S.xd, S.zd, S.l]] = [1.2, 0.5, 1.5, 0.3, 0.5]
    elif case == "rolling_at_rim":
        s[[S.x, S.xd]] = [0.9, 1.0]
        s[S.phid] = 1.0 / R
    f = jax.jit(lambda s_, u_: prob.dynamics(s_, u_, jnp.int32(0), d))
    s, u = jnp.asarray(s), jnp.asarray(u)
    on_ground = case != "flight_over_pit"
    if on_ground:  # settle onto the ground first: it rests ~3e-8 m above it (the
        s = f(f(s, u), u)  # softplus), and a step of 1e-9 m stays on that side of the kink
    A, B = jax.jit(jax.jacfwd(f, argnums=(0, 1)))(s, u)
    h = 1e-9 if on_ground else 1e-6
    central = jax.jit(jax.vmap(lambda ds, du: (f(s + ds, u + du) - f(s - ds, u - du)) / (2 * h)))
    fd_A = np.asarray(central(h * jnp.eye(10), jnp.zeros((10, 2)))).T
    fd_B = np.asarray(central(jnp.zeros((2, 10)), h * jnp.eye(2))).T
    # the 1e-9 step's round-off (~1e-16 / 1e-9 times the stiff contact's gain)
    atol, rtol = (2e-5, 5e-3) if on_ground else (1e-7, 1e-4)
    np.testing.assert_allclose(A, fd_A, rtol=rtol, atol=atol)
    np.testing.assert_allclose(B, fd_B, rtol=rtol, atol=atol)
    assert np.max(np.abs(np.asarray(B))) > 1e-4  # the controls act


def test_the_problem_knows_no_schedule():
    prob = _problem()
    assert prob.stage_ineq is None and prob.stage_eq is None and prob.terminal_ineq is None
    d = cj.contact_jump_data(P, TASK)
    s = jnp.asarray(TASK.start_state(P))
    goal = np.asarray(prob.terminal_eq(s.at[S.x].set(TASK.x_goal), d))
    np.testing.assert_array_equal(goal, 0.0)
    assert TASK.substeps == 23 and prob.horizon == 100


def test_phases_and_flights_come_from_the_contact_force():
    weight = float(P.m_t * P.g)
    N, sub = 10, 4
    F = np.zeros((N, sub, 2))
    F[..., 1] = weight
    F[2, :, 1] = 0.0  # a short hop
    F[5:8, :, 1] = 0.0  # the jump
    F[8, :2, 1] = 0.0  # lands half way through interval 8
    phase = cj.contact_phases(F, P)
    assert phase.tolist() == [0, 0, 1, 0, 0, 1, 1, 1, 2, 2]
    assert cj.main_flight_phases(phase).tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 2, 2]
    t = np.arange(N * sub + 1) * 0.01
    X = np.zeros((N * sub + 1, 10))
    X[:, S.x] = t
    X[:, S.z] = float(P.R_w) + np.where((t > 0.2) & (t < 0.34), 0.1, 0.0)
    fl = cj.flights(t, X, F.reshape(-1, 2), P, min_duration=0.05)
    assert len(fl) == 1  # the 0.04 s hop is shorter than min_duration
    assert fl[0].takeoff_time == pytest.approx(0.20)
    assert fl[0].touchdown_time == pytest.approx(0.34)
    assert fl[0].takeoff_x == pytest.approx(0.20) and fl[0].apex_z == pytest.approx(0.27)


@pytest.mark.parametrize("change, named", [
    (dict(horizon=2.3, intervals=99), "whole number"),
    (dict(gap_start=1.5, gap_end=1.0), "gap_end"),
    (dict(x_goal=1.2), "x_goal"),
    (dict(step_height=-0.1), "step_height"),
])
def test_bad_tasks_are_refused(change, named):
    with pytest.raises(ValueError, match=named):
        dataclasses.replace(TASK, **change).validate()


def test_the_step_terrain_replaces_the_pit():
    task = dataclasses.replace(TASK, step_height=0.2).validate()
    t = task.terrain()
    assert float(t.height(0.9)) == 0.0 and float(t.height(1.3)) == pytest.approx(0.2)
    assert float(t.height(2.5)) == pytest.approx(0.2)
    half = task.terrain(0.5)
    assert float(half.height(1.3)) == pytest.approx(0.1)
    # same pytree structure as the pit: one compilation
    assert (jax.tree_util.tree_structure(t)
            == jax.tree_util.tree_structure(TASK.terrain()))
