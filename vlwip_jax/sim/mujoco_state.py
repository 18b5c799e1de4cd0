"""The MuJoCo model's state and control, in the template's terms.

The scene of :mod:`vlwip_jax.sim.mujoco_model` has five joints, ``qpos =
[x, z, theta, alpha, l]`` (``alpha`` the wheel's angle relative to the leg),
and two actuators, ``ctrl = [tau, f]``. The template's generalised
coordinates are ``q = [x, z, phi, l, theta]`` with ``phi = theta + alpha``
the absolute wheel angle: a fixed linear map, the same for velocities. The
functions take ``mujoco.MjData`` (changed in place) and ``mjx.Data``
(returned replaced) alike.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

__all__ = ["JOINTS", "ACTUATORS", "check_layout", "template_from_mj", "mj_from_template",
           "qpos_to_state", "state_from_template", "apply_control"]

# MuJoCo joint / actuator order. :func:`check_layout` asserts it on a model.
JOINTS = ("x", "z", "pitch", "wheel", "leg")
ACTUATORS = ("wheel", "leg")  # ctrl = [tau, f]

# template q = _T @ qpos, with qpos = [x, z, theta, alpha, l], q = [x, z, phi, l, theta]
_T = np.array([
    [1, 0, 0, 0, 0],
    [0, 1, 0, 0, 0],
    [0, 0, 1, 1, 0],
    [0, 0, 0, 0, 1],
    [0, 0, 1, 0, 0],
], dtype=float)
_T_INV = np.linalg.inv(_T)


def check_layout(model) -> None:
    """Assert the joint/actuator layout the mapping functions rely on."""
    names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt))
    acts = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(model.nu))
    if names != JOINTS or acts != ACTUATORS or model.nq != 5 or model.nv != 5:
        raise ValueError(f"unexpected model layout: joints {names}, actuators {acts}, nq={model.nq}")
    if not (np.array_equal(model.jnt_qposadr, np.arange(5)) and np.array_equal(model.jnt_dofadr, np.arange(5))):
        raise ValueError("joint addresses are not 0..4")


def template_from_mj(qpos, qvel):
    """MuJoCo ``(qpos, qvel)``, each (..., 5) ``[x, z, theta, alpha, l]`` ->
    template state ``[x, z, phi, l, theta, xd, zd, phid, ld, thetad]`` (..., 10)
    with ``phi = theta + alpha`` the absolute wheel angle. NumPy or JAX arrays."""
    xp = jnp if isinstance(qpos, jax.Array) or isinstance(qvel, jax.Array) else np
    return xp.concatenate([qpos @ _T.T, qvel @ _T.T], axis=-1)


def mj_from_template(state):
    """Template state (..., 10) -> MuJoCo ``(qpos, qvel)``, each (..., 5)."""
    return state[..., :5] @ _T_INV.T, state[..., 5:] @ _T_INV.T


def qpos_to_state(model, data) -> np.ndarray:
    """The template state (10,) of a ``mujoco.MjData`` or ``mjx.Data``."""
    del model  # layout fixed by construction (check_layout)
    return template_from_mj(data.qpos, data.qvel)


def state_from_template(model, data, state, forward: bool = True):
    """Set ``data``'s ``qpos, qvel`` from a template state (10,).

    ``mujoco.MjData`` is changed in place (and ``mj_forward`` run if
    ``forward``, so positions and contacts are current); an ``mjx.Data`` is
    returned replaced. Returns the data either way."""
    qpos, qvel = mj_from_template(state)
    if isinstance(data, mujoco.MjData):
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        if forward:
            mujoco.mj_forward(model, data)
        return data
    return data.replace(qpos=jnp.asarray(qpos, data.qpos.dtype), qvel=jnp.asarray(qvel, data.qvel.dtype))


def apply_control(data, u):
    """Set ``ctrl = [tau, f]`` ([N m], [N]); MuJoCo clamps it to ``ctrlrange``.

    ``mujoco.MjData``: in place; ``mjx.Data``: returned replaced."""
    if isinstance(data, mujoco.MjData):
        data.ctrl[:] = u
        return data
    return data.replace(ctrl=jnp.asarray(u, data.ctrl.dtype))
