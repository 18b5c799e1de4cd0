"""The MuJoCo model agrees with the template model; scenes compile and behave.

Agreement tests use the point-mass body (``body_inertia="point"``) with the
box's collision off, so that the MuJoCo robot *is* the template robot up to
MuJoCo's time stepping and soft contact. Rollouts: 0.3 s, controls held for
10 ms, template at its own 1 ms RK4. The real-box mismatch is measured (and
printed) in :func:`test_real_box_inertia_mismatch`, not bounded tightly; its
numbers are in the docstring of :mod:`vlwip_jax.sim.mujoco_model`.
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vlwip_jax import default_params, dynamics, terrain
from vlwip_jax.sim import SimConfig, rollout
from vlwip_jax.sim import mujoco_model as mm

P = default_params()
POINT = mm.RobotGeometry(body_inertia="point", box_collision=False)
CONTROL_PERIOD = 0.01  # s, zero-order hold of the open-loop controls
HORIZON = 0.3  # s
TEMPLATE_DT = 1e-3  # s, template RK4 step
TIMES = np.arange(int(round(HORIZON / CONTROL_PERIOD))) * CONTROL_PERIOD

# Flight: high, tilted, moving; small leg forces keep l inside its range
# (the template's flight model has no end stops).
FLIGHT_START = np.array([0.0, 1.0, 0.3, 0.5, 0.2, 0.5, 1.0, 2.0, 0.3, -1.0])
FLIGHT_CONTROLS = np.stack([2.0 * np.cos(10 * TIMES), -1.0 + 4.0 * np.sin(15 * TIMES)], 1)
# Ground: rolling at 1 m/s, leaning and pitching; the leg holds the body up.
GROUND_START = np.array([0.0, P.R_w, 0.0, 0.5, 0.1, 1.0, 0.0, 1.0 / P.R_w, 0.0, 0.3])
GROUND_CONTROLS = np.stack([3.0 * np.cos(10 * TIMES), P.m_b * P.g + 20.0 * np.sin(15 * TIMES)], 1)


def mj_rollout(model, state0, controls, control_period=CONTROL_PERIOD):
    """C MuJoCo open-loop rollout; template states at the control boundaries, (N+1, 10)."""
    data = mujoco.MjData(model)
    mm.state_from_template(model, data, state0)
    substeps = int(round(control_period / model.opt.timestep))
    states = [mm.qpos_to_state(model, data)]
    for u in controls:
        mm.apply_control(data, u)
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        states.append(mm.qpos_to_state(model, data))
    return np.array(states)


def template_rollout(state0, controls, model):
    config = SimConfig(dt=TEMPLATE_DT, substeps=int(round(CONTROL_PERIOD / TEMPLATE_DT)), model=model)
    return rollout(P, None, jnp.asarray(state0), jnp.asarray(controls), config)


def max_errors(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b)), axis=0)


# -- the MJCF carries the parameters -------------------------------------------------

@pytest.mark.parametrize("params", [P, P.replace(m_b=4.0, R_w=0.2, mu=0.5, g=3.7, tau_max=7.0)])
def test_model_numbers_come_from_params(params):
    m = mm.make_scene(params, "flat")
    wheel, base = m.body("wheel").id, m.body("base").id
    np.testing.assert_allclose(m.body_subtreemass[0], params.m_t, rtol=1e-12)
    np.testing.assert_allclose(m.body_mass[wheel] + m.body_mass[m.body("chassis").id], params.m_w, rtol=1e-12)
    np.testing.assert_allclose(m.body_mass[base], params.m_b, rtol=1e-12)
    np.testing.assert_allclose(m.body_inertia[wheel][1], params.I_w, rtol=1e-12)  # axial (y)
    a, b, c = mm.BASE_SIZE
    np.testing.assert_allclose(m.body_inertia[base][1], params.m_b * (a**2 + c**2) / 12, rtol=1e-12)
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -params.g])
    np.testing.assert_allclose(m.geom("wheel_left").size[0], params.R_w)
    assert m.geom("wheel_left").type == mujoco.mjtGeom.mjGEOM_SPHERE
    np.testing.assert_allclose(m.geom("wheel_left").friction[0], params.mu)
    np.testing.assert_allclose(m.geom("floor").friction[0], params.mu)
    np.testing.assert_allclose(m.jnt_range[m.joint("leg").id], [params.l_min, params.l_max])
    np.testing.assert_allclose(m.actuator_ctrlrange, [[-params.tau_max, params.tau_max], [-params.f_max, params.f_max]])
    np.testing.assert_allclose(m.geom("wheel_left").size[0], params.R_w)
    assert m.opt.timestep == mm.DEFAULT_TIMESTEP


def test_geometry_is_validated():
    with pytest.raises(ValueError, match="support_radius"):
        mm.make_scene(P, "flat", geometry=mm.RobotGeometry(support_radius=1.0))
    with pytest.raises(ValueError, match="scene"):
        mm.make_scene(P, "moon")


# -- sign conventions ----------------------------------------------------------------

def test_accelerations_equal_template_flight_dynamics():
    """Off the ground, MuJoCo's forward dynamics (mass matrix, bias, actuation
    incl. tau on the wheel and -tau on the body) equals the template's."""
    rng = np.random.default_rng(1)
    m = mm.make_scene(P, "flat", geometry=POINT)
    d = mujoco.MjData(m)
    for _ in range(10):
        s = np.concatenate([[0, 2.0, rng.uniform(-3, 3), rng.uniform(P.l_min + 0.01, P.l_max - 0.01),
                             rng.uniform(-1.5, 1.5)], rng.normal(size=5)])
        u = rng.uniform([-P.tau_max, -P.f_max], [P.tau_max, P.f_max])
        mm.state_from_template(m, d, s, forward=False)
        mm.apply_control(d, u)
        mujoco.mj_forward(m, d)
        assert d.ncon == 0
        qdd_mj = mm.template_from_mj(d.qacc, d.qacc)[:5]
        qdd = dynamics.flight_dynamics(P, jnp.asarray(s[:5]), jnp.asarray(s[5:]), jnp.asarray(u))
        # FRAME_INERTIA and POINT_INERTIA (1e-9 kg m^2) against m_b l^2 >= 0.3 kg m^2.
        np.testing.assert_allclose(qdd_mj, qdd, rtol=1e-7, atol=1e-7)


# -- open-loop agreement ---------------------------------------------------------------

def test_flight_rollout_agrees_with_template():
    """0.3 s of flight under varying [tau, f].

    * MuJoCo RK4 at the template's 1 ms step: the same ODE, the same scheme, so
      agreement to 1e-7 (the 1e-9 kg m^2 frame and body inertias).
    * Shipped settings (semi-implicit Euler, 1 ms): first-order error
      ``dt/2 * T * |qdd|``: z: 0.5e-3 * 0.3 * 9.81 = 1.5 mm; phi (|phidd| up to
      tau/I_w = 69 rad/s^2): 1e-2 rad. Tolerances are these bounds.
    """
    ref = np.asarray(template_rollout(FLIGHT_START, FLIGHT_CONTROLS, "flight").states)
    rk4 = mm.make_scene(P, "flat", geometry=POINT, solver=mm.SolverSettings(integrator="RK4"))
    np.testing.assert_allclose(mj_rollout(rk4, FLIGHT_START, FLIGHT_CONTROLS), ref, atol=1e-7)

    err = max_errors(mj_rollout(mm.make_scene(P, "flat", geometry=POINT), FLIGHT_START, FLIGHT_CONTROLS), ref)
    #            x     z     phi   l     theta xd    zd    phid  ld    thetad
    tol = np.array([2e-3, 3e-3, 1e-2, 2e-3, 2e-3, 2e-3, 2e-3, 1e-3, 3e-3, 5e-3])
    assert np.all(err < tol), f"flight errors {err} exceed {tol}"


def test_ground_rollout_agrees_with_rigid_no_slip_template():
    """0.3 s rolling on flat ground against the rigid, no-slip ``"ground"`` model.

    The differences are MuJoCo's soft contact (the wheel sinks ~0.1 mm under the
    robot's weight and creeps: slip below 1 mm/s with elliptic cones,
    impratio 10) and, with the shipped Euler step, the scheme's first-order
    error (as in flight). Measured: RK4 |err| <= 1.4e-4 m (x), 3e-4 rad (theta),
    5e-3 rad/s (phid); Euler 5e-4 m, 1.2e-3 rad, 1.4e-2 rad/s. Tolerances are
    about 3x the measurement.
    """
    ref_traj = template_rollout(GROUND_START, GROUND_CONTROLS, "ground")
    ref = np.asarray(ref_traj.states)
    lam = np.asarray(ref_traj.wheel_force)
    # Preconditions: the template's contact stays inside MuJoCo's friction cone.
    assert np.all(lam[:, 1] > 0) and np.all(np.abs(lam[:, 0]) < 0.5 * P.mu * lam[:, 1])

    #                 x     z     phi   l     theta xd    zd    phid  ld    thetad
    tols = {
        "RK4": np.array([5e-4, 3e-4, 1e-3, 3e-4, 1e-3, 3e-3, 5e-3, 1.5e-2, 5e-3, 5e-3]),
        "Euler": np.array([2e-3, 5e-4, 1e-2, 1e-3, 4e-3, 1e-2, 2e-2, 4e-2, 2e-2, 2e-2]),
    }
    for integrator, tol in tols.items():
        model = mm.make_scene(P, "flat", geometry=POINT, solver=mm.SolverSettings(integrator=integrator))
        states = mj_rollout(model, GROUND_START, GROUND_CONTROLS)
        err = max_errors(states, ref)
        assert np.all(err < tol), f"{integrator}: ground errors {err} exceed {tol}"
        slip = states[:, 5] - P.R_w * states[:, 7]
        assert np.max(np.abs(slip)) < 2e-3, f"{integrator}: slip {np.max(np.abs(slip))} m/s"


def test_real_box_inertia_mismatch(capsys):
    """Not a bound: measures what the template's point mass misses when the body
    is the real box (I_yy = 0.042 kg m^2), and checks the point mass is the closer."""
    out = {}
    for name, start, controls, model in [
        ("flight", FLIGHT_START, FLIGHT_CONTROLS, "flight"),
        ("ground", GROUND_START, GROUND_CONTROLS, "ground"),
    ]:
        ref = np.asarray(template_rollout(start, controls, model).states)
        for geometry in ("point", "box"):
            g = mm.RobotGeometry(body_inertia=geometry, box_collision=False)
            out[name, geometry] = max_errors(mj_rollout(mm.make_scene(P, "flat", geometry=g), start, controls), ref)
        assert out[name, "box"][4] > out[name, "point"][4]  # theta
    with capsys.disabled():
        for key, err in out.items():
            print(f"\n{key}: max |err| [x z phi l theta | xd zd phid ld thetad] = {np.array2string(err, precision=4)}")



def test_the_contact_simulator_with_the_box_inertia_flies_as_the_box_scene():
    """The JAX contact simulator's ``body_inertia`` is the body's pitch inertia:
    with the box's (``mm.body_pitch_inertia``) it follows MuJoCo's box scene
    (both semi-implicit Euler at 1 ms, no contact in flight) to rounding
    (measured 1.8e-9), where the point mass is off by 1.2e-2 rad in theta."""
    box = mm.make_scene(P, "flat", geometry=mm.RobotGeometry(box_collision=False))
    ref = mj_rollout(box, FLIGHT_START, FLIGHT_CONTROLS)
    errs = {}
    for name, inertia in (("box", mm.body_pitch_inertia(P)), ("point", 0.0)):
        config = SimConfig(dt=1e-3, substeps=10, model="contact", body_inertia=inertia)
        ours = rollout(P, terrain.flat(), jnp.asarray(FLIGHT_START), jnp.asarray(FLIGHT_CONTROLS),
                       config).states
        errs[name] = max_errors(ours, ref)
    assert mm.body_pitch_inertia(P) == pytest.approx(P.m_b * (0.1**2 + 0.3**2) / 12)
    assert np.all(errs["box"] < 1e-8), errs["box"]
    assert errs["point"][4] > 1e-3  # theta: the 3 % of the pitch inertia the template lacks


# -- scenes ---------------------------------------------------------------------------

@pytest.mark.parametrize("scene", mm.SCENES)
def test_scene_compiles_and_steps(scene):
    m = mm.make_scene(P, scene)
    d = mujoco.MjData(m)
    for key in ("upright", "lying"):
        mujoco.mj_resetDataKeyframe(m, d, m.key(key).id)
        for i in range(1000):  # 1 s: the upright robot falls over, the lying one rests
            mm.apply_control(d, [0.0, P.m_b * P.g if key == "upright" else 0.0])
            mujoco.mj_step(m, d)
        assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
        assert all(w.number == 0 for w in d.warning), [w.number for w in d.warning]


@pytest.mark.parametrize("scene", ["flat", "pit"])
def test_cylinder_wheels_compile_and_step_in_c_mujoco(scene):
    m = mm.make_scene(P, scene, geometry=mm.RobotGeometry(wheel_collision="cylinder"))
    assert m.geom("wheel_left").type == mujoco.mjtGeom.mjGEOM_CYLINDER
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("upright").id)
    for _ in range(200):
        mm.apply_control(d, [0.0, P.m_b * P.g])
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    np.testing.assert_allclose(d.qpos[1], P.R_w, atol=1e-3)  # standing on its wheels


def test_lying_robot_rests_on_second_wheels_at_minus_half_pi():
    m = mm.make_scene(P, "flat")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("lying").id)
    for _ in range(1000):
        mm.apply_control(d, [0.0, 0.0])
        mujoco.mj_step(m, d)
    s = mm.qpos_to_state(m, d)
    np.testing.assert_allclose(s[4], -math.pi / 2, atol=1e-3)  # soft contacts sink ~0.1 mm
    np.testing.assert_allclose(s[1], P.R_w, atol=1e-3)
    touching = {m.geom(d.contact[i].geom[1]).name for i in range(d.ncon)} | {
        m.geom(d.contact[i].geom[0]).name for i in range(d.ncon)}
    assert {"support_back_left", "support_back_right", "wheel_left", "wheel_right"} <= touching
    assert "base" not in touching
    for i in range(d.ncon):  # the second wheels roll freely: frictionless contacts
        names = {m.geom(g).name for g in d.contact[i].geom}
        assert d.contact[i].dim == (1 if any(n.startswith("support") for n in names) else 3)


def _ray_height(m, d, x, y=0.9, top=3.0):
    """Terrain height [m] under (x, y) by a downward ray (y away from the robot)."""
    geomid = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(m, d, np.array([x, y, top]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    return top - dist


def test_pit_has_no_floor_between_g_minus_and_g_plus():
    pit = terrain.pit(1.0, 1.5, 1.0)
    m = mm.make_scene(P, "pit", terrain=pit)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for x in [-1.0, 0.5, 0.99, 1.51, 2.0, 3.0]:
        np.testing.assert_allclose(_ray_height(m, d, x), 0.0, atol=1e-9)
    for x in [1.01, 1.25, 1.49]:
        np.testing.assert_allclose(_ray_height(m, d, x), -pit.depth, atol=1e-9)
    # A wheel above the pit falls in, one outside does not (1 s, no torque, leg held).
    for x, falls in [(1.25, True), (0.5, False), (2.0, False)]:
        mujoco.mj_resetDataKeyframe(m, d, m.key("upright").id)
        d.qpos[0] = x
        for _ in range(1000):
            mm.apply_control(d, [0.0, P.m_b * P.g])
            mujoco.mj_step(m, d)
        z = d.qpos[1]
        if falls:
            assert z < -0.5 * pit.depth, z
        else:
            assert z > P.R_w - 1e-3, z


_height = jax.jit(lambda t, x: t.height(x))  # module level: one compile for all amplitudes
_max_curvature = jax.jit(lambda t, x: jnp.max(jnp.abs(jax.vmap(jax.grad(jax.grad(t.height)))(x))))
_perlin = jax.jit(terrain.perlin)


@pytest.mark.parametrize("amplitude", [0.1, 0.4])
def test_perlin_heightfield_matches_terrain(amplitude):
    """Rays hit the terrain at the heightfield's columns (float32 data) and,
    between them, the linear interpolant, which is within the resolution error
    ``max |h''| dx^2 / 8`` of the profile."""
    spec = mm.HFieldSpec()
    t = _perlin(jax.random.key(3), amplitude)
    m = mm.make_scene(P, "perlin", terrain=t, hfield=spec, elevation=amplitude)
    assert m.hfield_size[0, 2] == pytest.approx(amplitude)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    nodes = spec.xs[(spec.xs > 0.0) & (spec.xs < 6.0)][::7]
    height = _height
    h_nodes = np.asarray(height(t, jnp.asarray(nodes)))
    ray = np.array([_ray_height(m, d, x) for x in nodes])
    np.testing.assert_allclose(ray, h_nodes, atol=1e-6 * amplitude + 1e-9)
    assert np.ptp(h_nodes) > 0.3 * amplitude  # the test sees real relief
    mids = nodes + 0.5 * spec.spacing
    ray_mid = np.array([_ray_height(m, d, x) for x in mids])
    h_lin = 0.5 * (np.asarray(height(t, jnp.asarray(mids - 0.5 * spec.spacing)))
                   + np.asarray(height(t, jnp.asarray(mids + 0.5 * spec.spacing))))
    np.testing.assert_allclose(ray_mid, h_lin, atol=1e-6 * amplitude + 1e-9)
    curvature = _max_curvature(t, jnp.linspace(0.0, 6.0, 6001))
    np.testing.assert_allclose(ray_mid, np.asarray(height(t, jnp.asarray(mids))),
                               atol=float(curvature) * spec.spacing**2 / 8 + 1e-6)
    # Flat before 0.5 m (T5).
    np.testing.assert_allclose([_ray_height(m, d, x) for x in (-1.0, 0.0, 0.45)], 0.0, atol=1e-9)


def test_hfield_data_batches_and_checks_range():
    spec = mm.HFieldSpec()
    keys = jax.random.split(jax.random.key(0), 3)
    terrains = jax.jit(jax.vmap(lambda k: terrain.perlin(k, 0.2)))(keys)
    batch = jax.jit(jax.vmap(lambda t: mm.hfield_data(t, spec, 0.2)))(terrains)
    assert batch.shape == (3, spec.nrow * spec.ncol)
    one = jax.tree.map(lambda leaf: leaf[1], terrains)
    m = mm.make_scene(P, "perlin", terrain=one, elevation=0.2)
    np.testing.assert_allclose(m.hfield_data, batch[1], atol=1e-7)
    with pytest.raises(ValueError, match="elevation"):
        mm.make_scene(P, "perlin", terrain=one, elevation=0.1)


# -- MJX ---------------------------------------------------------------------------

def _mjx_one_step(model, data_c, other_hfields=()):
    """One ``mjx.step`` from ``data_c``'s state; returns the MJX next data and the
    wall time of the compile. ``other_hfields``: (hfield_data, data) pairs run
    through the same compiled step with the heightfield swapped."""
    from mujoco import mjx

    mx = mjx.put_model(model)
    step = jax.jit(mjx.step)
    t0 = time.perf_counter()
    compiled = step.lower(mx, mjx.put_data(model, data_c)).compile()
    compile_s = time.perf_counter() - t0
    results = [compiled(mx, mjx.put_data(model, data_c))]
    for hdata, d in other_hfields:
        results.append(compiled(mx.replace(hfield_data=jnp.asarray(hdata, mx.hfield_data.dtype)),
                                mjx.put_data(model, d)))
    return results, compile_s


def _height_at_clearance(model, x, clearance, spec=mm.HFieldSpec()):
    """Wheel-centre height [m] at ``x`` whose distance to the heightfield's
    polyline profile is ``clearance`` (bisection on the unsigned distance)."""
    xs = spec.xs
    hs = model.hfield_data[: spec.ncol].astype(float) * model.hfield_size[0, 2]
    a = np.stack([xs[:-1], hs[:-1]], 1)
    ab = np.stack([xs[1:], hs[1:]], 1) - a

    def distance(z):
        p = np.array([x, z])
        t = np.clip(((p - a) * ab).sum(1) / (ab * ab).sum(1), 0.0, 1.0)
        return np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1))

    lo = np.interp(x, xs, hs)
    hi = lo + 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if distance(mid) < clearance else (lo, mid)
    return hi


def _assert_same_next_state(model, data_c, data_x, atol):
    mujoco.mj_step(model, data_c)
    print("MJX - C: qpos", np.abs(np.asarray(data_x.qpos) - data_c.qpos).max(),
          "qvel", np.abs(np.asarray(data_x.qvel) - data_c.qvel).max())
    np.testing.assert_allclose(np.asarray(data_x.qpos), data_c.qpos, atol=atol)
    np.testing.assert_allclose(np.asarray(data_x.qvel), data_c.qvel, atol=atol)


@pytest.mark.slow
def test_mjx_step_matches_c_mujoco_flat():
    """One MJX step on the flat scene (box colliding) in contact equals C MuJoCo's.
    XLA compile ~20-45 s on the 2-core CPU (more when the machine is loaded)."""
    m = mm.make_scene(P, "flat")
    d = mujoco.MjData(m)
    mm.state_from_template(m, d, np.array([0.3, P.R_w - 1e-3, 0.0, 0.5, 0.1, 1.0, 0.0, 1.0 / P.R_w, 0.0, 0.3]))
    mm.apply_control(d, [2.0, 50.0])
    assert d.ncon == 2
    (dx,), compile_s = _mjx_one_step(m, d)
    print(f"\nMJX flat compile {compile_s:.1f} s")
    _assert_same_next_state(m, d, dx, atol=1e-8)


@pytest.mark.slow
def test_mjx_step_matches_c_mujoco_perlin_and_swaps_hfield():
    """One MJX step on the Perlin heightfield (wheel in contact on a slope)
    equals C MuJoCo's to 1e-6 (the two solvers stop at their tolerances on
    different iterates); a second terrain swapped in as ``hfield_data`` runs
    through the same compiled step and matches C MuJoCo with that terrain.
    Box collision off (box-heightfield pairs compile > 75 s in MJX)."""
    geometry = mm.RobotGeometry(box_collision=False)
    terrains = [terrain.perlin(jax.random.key(k), 0.2) for k in (0, 1)]
    models = [mm.make_scene(P, "perlin", terrain=t, geometry=geometry, elevation=0.2) for t in terrains]
    datas = []
    x = 1.3  # on the relief
    for m in models:
        d = mujoco.MjData(m)
        z = _height_at_clearance(m, x, P.R_w - 5e-4)  # wheel 0.5 mm into the terrain
        mm.state_from_template(m, d, np.array([x, z, 0.0, 0.5, 0.1, 1.0, 0.0, 1.0 / P.R_w, 0.0, 0.3]))
        mm.apply_control(d, [2.0, 50.0])
        assert d.ncon > 0
        datas.append(d)
    (dx0, dx1), compile_s = _mjx_one_step(models[0], datas[0], [(models[1].hfield_data, datas[1])])
    print(f"\nMJX perlin compile {compile_s:.1f} s")
    _assert_same_next_state(models[0], datas[0], dx0, atol=1e-6)
    _assert_same_next_state(models[1], datas[1], dx1, atol=1e-6)


# -- T2's support wheels on the leg's outer tube ------------------------------------

THETA0 = -math.pi / 2 + 0.4  # T2's lying pitch (tasks.SwingUpTask.theta0)


def _settle(model, l, f, theta_drop=0.05, z_drop=2e-3, seconds=2.0):
    """Put the robot down from ``theta_drop`` above ``THETA0`` and ``z_drop``
    above the ground, at rest, the wheel free, the leg force ``f`` (a PD on
    ``l`` if ``None``: it holds the body at ``l``); the template state after
    ``seconds``."""
    from vlwip_jax.model.state import S

    d = mujoco.MjData(model)
    s = np.zeros(10)
    s[S.z], s[S.l], s[S.theta] = float(P.R_w) + z_drop, l, THETA0 + theta_drop
    mm.state_from_template(model, d, s)
    hold = float(P.m_b * P.g * math.cos(THETA0))  # the leg's load while lying
    for _ in range(int(round(seconds / model.opt.timestep))):
        q = mm.qpos_to_state(model, d)
        d.ctrl[:] = [0.0, hold + 400.0 * (l - q[S.l]) - 40.0 * q[S.ld] if f is None else f]
        mujoco.mj_step(model, d)
    return mm.qpos_to_state(model, d), d


@pytest.mark.parametrize("inertia", ["box", "point"])
@pytest.mark.parametrize("l,f", [(0.5, None), (0.3, None), (0.5, 0.0)])
def test_tube_support_holds_the_robot_at_theta0(inertia, l, f):
    """Dropped at rest onto flat ground, the robot settles on its wheel and
    the tube's support wheels at theta0 (within 0.01 rad; MuJoCo's soft
    contact sinks ~1e-4 rad), whatever the leg length (f = 0: the body
    slides down to the lower stop), at rest, both contacts loaded."""
    from vlwip_jax.model.state import S
    from vlwip_jax.sim.closed_loop import contact_reading

    model = mm.make_scene(P, "flat", geometry=mm.RobotGeometry(body_inertia=inertia,
                                                                 support_pitch=THETA0))
    s, d = _settle(model, l, f)
    assert abs(s[S.theta] - THETA0) < 0.01
    assert abs(s[S.z] - float(P.R_w)) < 1e-3  # the wheel on the ground
    assert np.max(np.abs(s[5:])) < 1e-2  # at rest
    assert abs(s[S.l] - (float(P.l_min) if f == 0.0 else l)) < 0.02
    reading = contact_reading(model, d)
    assert reading.wheel_force[1] > 1.0 and reading.support_force[1] > 1.0
    # the two normal forces carry the weight (the rolling supports: no friction)
    assert abs(reading.wheel_force[1] + reading.support_force[1] - float(P.m_t * P.g)) < 0.5
    assert abs(reading.support_force[0]) < 1e-6


def test_tube_support_position_touches_below_the_tube_point():
    """At theta0 the support wheel's lowest point is on the ground, straight
    below the outer tube's point at support_distance (the planner's support
    force acts there); above theta0 the wheel is off the ground."""
    r = mm.SUPPORT_RADIUS
    px, pz = mm.tube_support_position(P, r, THETA0)
    d, R = float(P.support_distance), float(P.R_w)

    def centre(theta):  # world offset of the wheel's centre from the axle
        s, c = math.sin(theta), math.cos(theta)
        return np.array([c * px + s * pz, -s * px + c * pz])

    x, z = centre(THETA0)
    assert abs(x - d * math.sin(THETA0)) < 1e-12
    assert abs(R + z - r) < 1e-12  # lowest point at ground level
    assert R + centre(THETA0 + 0.05)[1] - r > 0.02  # lifted off above theta0


def test_default_support_wheels_stay_at_the_base_end():
    """Without support_pitch the scenes are unchanged: the second set of wheels
    on the base's far end (T4/T5 behaviour), no tube-support body."""
    xml = mm.make_scene_xml(P, "flat")
    assert 'name="support_back_left"' in xml and 'name="support"' not in xml
    tube = mm.make_scene_xml(P, "flat", geometry=mm.RobotGeometry(support_pitch=THETA0))
    assert 'body name="support"' in tube and "support_back_left" not in tube
    with pytest.raises(ValueError, match="support_pitch"):
        mm.make_scene(P, "flat", geometry=mm.RobotGeometry(support_pitch=0.3))
