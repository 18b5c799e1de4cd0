"""The map between the MuJoCo model's joints and the template's state, and
the control: checked against MuJoCo's own kinematics and actuation."""

from __future__ import annotations

import math

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vlwip_jax import default_params, dynamics
from vlwip_jax.sim import mujoco_model as mm
from vlwip_jax.sim import mujoco_state as ms

P = default_params()
POINT = mm.RobotGeometry(body_inertia="point", box_collision=False)


def test_state_map_round_trip_and_kinematics():
    """template -> MuJoCo -> template is the identity, and MuJoCo's own
    kinematics put the wheel at (x, z) turned by the absolute phi and the body's
    centre of mass at (x + l sin theta, z + l cos theta)."""
    rng = np.random.default_rng(0)
    m = mm.make_scene(P, "flat")
    d = mujoco.MjData(m)
    for _ in range(5):
        s = rng.uniform(-1, 1, 10) + np.array([0, 1, 0, 0.5, 0, 0, 0, 0, 0, 0])
        s[3] = rng.uniform(P.l_min, P.l_max)
        ms.state_from_template(m, d, s)
        np.testing.assert_allclose(ms.qpos_to_state(m, d), s, atol=1e-14)
        x, z, phi, l, th = s[:5]
        np.testing.assert_allclose(d.xpos[m.body("wheel").id][[0, 2]], [x, z], atol=1e-14)
        R = d.xmat[m.body("wheel").id].reshape(3, 3)
        np.testing.assert_allclose(math.atan2(R[0, 2], R[0, 0]), math.remainder(phi, 2 * math.pi), atol=1e-12)
        np.testing.assert_allclose(d.xipos[m.body("base").id][[0, 2]], [x + l * np.sin(th), z + l * np.cos(th)], atol=1e-14)
        # Body velocity: MuJoCo's CoM velocity of the base equals the template's.
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, m.body("base").id, vel, 0)
        np.testing.assert_allclose(vel[3:][[0, 2]], dynamics.body_velocity(P, jnp.asarray(s[:5]), jnp.asarray(s[5:])), atol=1e-12)
    # JAX arrays map too (for MJX), with batch dimensions.
    batch = jnp.asarray(rng.normal(size=(3, 10)))
    np.testing.assert_allclose(ms.template_from_mj(*ms.mj_from_template(batch)), batch, atol=1e-14)


def test_apply_control_is_clamped_to_limits():
    m = mm.make_scene(P, "flat", geometry=POINT)
    d = mujoco.MjData(m)
    ms.state_from_template(m, d, np.array([0, 2.0, 0, 0.5, 0, 0, 0, 0, 0, 0]))
    ms.apply_control(d, [1e3, -1e4])
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.actuator_force, [P.tau_max, -P.f_max])


def test_check_layout_refuses_another_model():
    ms.check_layout(mm.make_scene(P, "flat"))  # the project's own scene passes
    other = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint name="x" type="slide"/><geom size="0.1"/></body>'
        '</worldbody></mujoco>')
    with pytest.raises(ValueError, match="unexpected model layout"):
        ms.check_layout(other)
