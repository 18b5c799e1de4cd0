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
from vlwip_jax.tasks.contact_annealing import AnnealingWalk  # noqa: E402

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
    np.testing.assert_array_equal(last.terrain.height(x),
                                  TASK.terrain(planning=True).height(x))
    # the default walk starts on the real pit with the virtual floor over it
    # (priced, stiff), and ends without it; the depth walk starts shallower
    first = levels[0]
    assert float(first.assist.gain) == 1.0 and float(first.assist.stiffness) > 0
    assert float(last.assist.gain) == 0.0 and float(last.assist.price) == 0.0
    assert float(first.contact.smoothing) >= sim_contact.smoothing
    depth = cj.annealing_levels(P, dataclasses.replace(TASK, annealing=cj.DEPTH_ANNEALING))
    assert float(depth[0].terrain.parts[0].depth) < TASK.pit_depth
    assert all(float(d.assist.gain) == 0.0 for d in depth)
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


@pytest.mark.parametrize("change, named", [
    (dict(horizon=2.3, intervals=99), "whole number"),
    (dict(gap_start=1.5, gap_end=1.0), "gap_end"),
    (dict(x_goal=1.2), "x_goal"),
    (dict(step_height=-0.1), "step_height"),
    (dict(landing_margin=-0.01), "landing_margin"),
    (dict(landing_rise=-0.01), "landing_rise"),
    (dict(x_goal=1.55, landing_margin=0.1), "landing_margin"),
])
def test_bad_tasks_are_refused(change, named):
    with pytest.raises(ValueError, match=named):
        dataclasses.replace(TASK, **change).validate()


def test_the_planner_plans_on_the_pit_widened_by_the_landing_margin():
    """The planner's pit reaches ``landing_margin`` past the real far edge
    (its floor and the virtual floor's window with it); the real pit is the
    judge's and the trackers'."""
    task = dataclasses.replace(TASK, landing_margin=0.1).validate()
    m = task.landing_margin
    real, planned = task.terrain(), task.terrain(planning=True)
    x = jnp.linspace(-1.0, 4.0, 5001)
    differ = np.asarray(real.height(x)) != np.asarray(planned.height(x))
    assert differ.any()
    assert np.all((np.asarray(x)[differ] > TASK.gap_end - TASK.edge_width)
                  & (np.asarray(x)[differ] < TASK.gap_end + m))
    # real ground at the far edge, the planner's pit 1 m deep there
    assert float(real.height(TASK.gap_end + 0.5 * m)) == 0.0
    assert float(planned.height(TASK.gap_end + 0.5 * m)) == pytest.approx(-TASK.pit_depth)
    assert float(planned.height(TASK.gap_end + m)) == 0.0
    d = cj.contact_jump_data(P, task)
    np.testing.assert_array_equal(d.terrain.height(x), planned.height(x))
    floor = cj.contact_jump_data(P, task, assist_price=1.0).assist
    assert float(floor.end) == pytest.approx(TASK.gap_end + m)
    # no margin, no rise: the planner's terrain is the real one
    flat = dataclasses.replace(task, landing_margin=0.0, landing_rise=0.0)
    np.testing.assert_array_equal(flat.terrain(planning=True).height(x), real.height(x))
    # a rise: the far ground raised from the top of the pit's far wall on,
    # the near ground and the pit as they were
    up = dataclasses.replace(flat, landing_rise=0.03).validate().terrain(planning=True)
    h, h0, xs = np.asarray(up.height(x)), np.asarray(real.height(x)), np.asarray(x)
    np.testing.assert_allclose(h[xs >= TASK.gap_end], 0.03, atol=1e-12)
    np.testing.assert_array_equal(h[xs <= TASK.gap_end - TASK.edge_width],
                                  h0[xs <= TASK.gap_end - TASK.edge_width])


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


# -- the planning-only assist (the virtual floor) ----------------------------------------

def test_an_assisted_walk_ends_at_the_simulators_settings_without_the_assist():
    smoothing = ContactParams().smoothing
    annealing = cj.ContactAnnealing(levels=((1.0, smoothing, 1.0), (1.0, smoothing, 100.0),
                                            (1.0, smoothing)))
    task = dataclasses.replace(TASK, annealing=annealing).validate()
    first, last = cj.annealing_levels(P, task)[0], cj.annealing_levels(P, task)[-1]
    assert float(first.assist.price) == 1.0 and float(last.assist.price) == 0.0
    assert float(first.assist.stiffness) == annealing.assist_stiffness
    # critically damped on the wheel
    np.testing.assert_allclose(float(first.assist.damping),
                               2 * np.sqrt(annealing.assist_stiffness * float(P.m_w)))
    assert annealing.steps()[-1] == (1.0, smoothing, np.inf, 0.0)
    assert float(last.contact.smoothing) == smoothing
    # bisecting toward "no assist" raises the price tenfold
    walk = AnnealingWalk(annealing)
    for accepted in (True, True, False):
        walk.next()
        walk.report(accepted)
    assert walk.next() == (1.0, smoothing, 1000.0, 0.1 * annealing.assist_stiffness)
    walk.report(True)
    assert walk.next() == annealing.steps()[-1] and walk.final
    for levels in (((1.0, smoothing, 1.0), (1.0, smoothing, 10.0)),  # ends assisted
                   ((1.0, smoothing, 0.0), (1.0, smoothing))):  # a free assist
        with pytest.raises(ValueError, match="simulator's own settings|assist_price"):
            dataclasses.replace(annealing, levels=levels).validate()


def _assisted():
    return cj.contact_jump_assist_problem(TASK.intervals, TASK.substeps, TASK.physics_step)


def test_with_the_assist_off_the_problem_is_the_contact_problem():
    """At an assist price of ``inf`` (the walk's last level: gain 0) the
    assisted problem's dynamics and cost are the plain one's, bit for bit,
    over the pit too; with the floor on, nothing changes before the pit."""
    plain, assisted = _problem(), _assisted()
    off, on = cj.contact_jump_data(P, TASK), cj.contact_jump_data(P, TASK, assist_price=10.0)
    assert float(off.assist.gain) == 0.0 and float(off.assist.price) == 0.0
    u = jnp.asarray([0.7, 60.0])
    dyn = jax.jit(lambda prob_dyn, s, d: prob_dyn(s, u, jnp.int32(0), d), static_argnums=0)
    for x, z in ((0.3, float(P.R_w)), (1.25, float(P.R_w) - 0.01), (1.55, 0.0)):
        s = np.asarray(TASK.start_state(P), float)
        s[[S.x, S.z, S.xd]] = [x, z, 1.2]
        s = jnp.asarray(s)
        np.testing.assert_array_equal(dyn(assisted.dynamics, s, off), dyn(plain.dynamics, s, off))
        assert float(assisted.stage_cost(s, u, 0, off)) == float(plain.stage_cost(s, u, 0, off))
    s = jnp.asarray(TASK.start_state(P)).at[S.xd].set(1.2)
    np.testing.assert_allclose(dyn(assisted.dynamics, s, on), dyn(plain.dynamics, s, on),
                               rtol=0, atol=1e-12)


def test_the_virtual_floor_pushes_the_wheel_up_and_its_derivatives_match_fd():
    """Over the pit, 1 cm below the floor (the rim's height), the floor's
    force is the stated formula; one contact step with it changes the
    vertical momentum (the ``z`` row of ``M qd``) by ``dt F`` more than
    without it; it is priced as stated; and ``jacfwd`` of the assisted
    interval matches central differences there."""
    from vlwip_jax.model import dynamics as dyn

    d = cj.contact_jump_data(P, TASK, assist_price=10.0)
    R, k = float(P.R_w), TASK.annealing.assist_stiffness
    c = 2 * np.sqrt(k * float(P.m_w))  # critical on the wheel
    s = np.asarray(TASK.start_state(P), float)
    s[[S.x, S.z, S.xd, S.zd]] = [1.25, R - 0.01, 1.5, -0.2]
    q, qd = jnp.asarray(s[:5]), jnp.asarray(s[5:])
    push = k * 0.01 + c * 0.2  # N, far above the softplus's 1 N
    w = TASK.annealing.assist_edge  # 0.25 m in from the near edge, more from the far one
    window = (1.0 / (1.0 + np.exp(-0.25 / w))
              / (1.0 + np.exp(-(TASK.planning_gap_end - 1.25) / w)))
    expected = window * push / (1.0 + np.exp(-0.01 / 0.005))
    F = float(cj.assist_force(d.assist, q, qd))
    np.testing.assert_allclose(F, expected, rtol=1e-9)
    u, h = jnp.asarray([0.5, 52.0]), TASK.physics_step
    with_f = dyn.contact_step(P, d.terrain, q, qd, u, h, d.contact,
                              generalized_force=jnp.zeros(5).at[S.z].set(F))
    without = dyn.contact_step(P, d.terrain, q, qd, u, h, d.contact)
    M_z = dyn.mass_matrix(P, q)[S.z]
    np.testing.assert_allclose(float(M_z @ (with_f.qd - without.qd)), h * F, rtol=1e-9)
    extra = _assisted().stage_cost(jnp.asarray(s), u, 0, d) - _problem().stage_cost(
        jnp.asarray(s), u, 0, d)
    np.testing.assert_allclose(float(extra), float(d.dt) * 10.0 * (F / 200.0) ** 2, rtol=1e-9)
    # far above the floor it does nothing
    assert float(cj.assist_force(d.assist, q.at[S.z].set(R + 0.3), qd)) < 1e-12
    # the derivatives the iLQR takes through the floor (no real contact over the pit)
    f = jax.jit(lambda s_, u_: _assisted().dynamics(s_, u_, jnp.int32(0), d))
    s, u = jnp.asarray(s), jnp.asarray(u)
    A, B = jax.jit(jax.jacfwd(f, argnums=(0, 1)))(s, u)
    e = 1e-6
    central = jax.jit(jax.vmap(lambda ds, du: (f(s + ds, u + du) - f(s - ds, u - du)) / (2 * e)))
    fd_A = np.asarray(central(e * jnp.eye(10), jnp.zeros((10, 2)))).T
    fd_B = np.asarray(central(jnp.zeros((2, 10)), e * jnp.eye(2))).T
    np.testing.assert_allclose(A, fd_A, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(B, fd_B, rtol=1e-4, atol=1e-7)
    # the floor acts: the end height depends on the start height less than in free fall
    assert float(A[S.z, S.z]) < 0.99


def test_one_problem_object_per_shape_however_it_is_asked_for():
    """The solvers are jitted with the problem static, hashed by identity: the
    same shape asked for with or without the default sweeps is one object
    (one compilation); another sweep count is another problem."""
    t = TASK
    plain = cj.task_problem(t)
    assert cj.contact_jump_problem(t.intervals, t.substeps, t.physics_step) is plain
    assert cj.contact_jump_problem(t.intervals, t.substeps, t.physics_step, 1) is plain
    assert cj.contact_jump_problem(t.intervals, t.substeps, t.physics_step, 4) is not plain
    assert (cj.contact_jump_assist_problem(t.intervals, t.substeps, t.physics_step)
            is cj.contact_jump_assist_problem(t.intervals, t.substeps, t.physics_step, 1))
    with pytest.raises(ValueError, match="contact_sweeps must be an int >= 1, got 0"):
        dataclasses.replace(t, contact_sweeps=0).validate()
