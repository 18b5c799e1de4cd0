"""Whether T2's body can lift off its support at a start pitch at all: the
actuator box and the friction cone at rest on the support, solved as tiny
LPs by vertex enumeration (NumPy). Behind ``vlwip plan swingup --theta0``'s
refusal of the paper's ``theta0 = -pi/2`` (only the motor can lift the body
there, and a larger motor would not help: friction)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model import reduced
from vlwip_jax.model.params import VLWIPParams, default_params

__all__ = ["liftoff_capability"]


def liftoff_capability(params: VLWIPParams | None = None, theta0: float = -math.pi / 2,
                       samples: int = 11) -> dict:
    """Can the body lift off its support at ``theta0`` at all?

    Over ``l`` in ``[l_min, l_max]`` (``samples`` values), at rest on the
    support (``thetad = 0``), with the wheel inside its friction cone:

    * ``thetadd_max``: the largest pitch acceleration the actuator box gives
      (``<= 0``: the body never lifts, whatever the planner);
    * ``tau_needed``: the smallest ``|tau|`` that gives ``thetadd >= 0``
      ignoring the torque limit (at ``theta0 = -pi/2`` the wheel's
      acceleration does not enter the pitch equation: ``m_b g l``);
    * ``ldd_best``: with any torque, the best leg acceleration ``ldd`` compatible
      with lift-off and friction (negative: the leg collapses onto its stop,
      so a larger motor would not help either).

    Each value is the best over ``l`` (the most favourable leg length).
    """
    params = default_params() if params is None else params
    p = params
    best_thdd, best_tau, best_ldd = -np.inf, np.inf, -np.inf
    ode = jax.jit(lambda y, u: reduced.reduced_ground_dynamics(p, y, u))
    for l in np.linspace(float(p.l_min), float(p.l_max), samples):
        y = jnp.asarray([0.0, l, theta0, 0.0, 0.0, 0.0])

        def affine(u):  # accelerations and ground force, affine in u at fixed y
            acc, lam = ode(y, jnp.asarray(u, float))
            return np.concatenate([np.asarray(acc), np.asarray(lam)])

        v0 = affine([0.0, 0.0])
        A = np.stack([affine([1.0, 0.0]) - v0, affine([0.0, 1.0]) - v0])  # (2, 5): d(.)/du
        _, a_ldd, a_thdd, a_lx, a_lz = A.T
        _, c_ldd, c_thdd, c_lx, c_lz = v0
        mu = float(p.mu)
        # rows a.u <= b: friction cone (lam_z >= 0, |lam_x| <= mu lam_z), |f| <= f_max
        physics = [(a_lx - mu * a_lz, mu * c_lz - c_lx), (-a_lx - mu * a_lz, mu * c_lz + c_lx),
                   (-a_lz, c_lz), (np.array([0.0, 1.0]), float(p.f_max)),
                   (np.array([0.0, -1.0]), float(p.f_max))]
        box = [(np.array([1.0, 0.0]), float(p.tau_max)), (np.array([-1.0, 0.0]), float(p.tau_max))]
        unlimited = [(np.array([1.0, 0.0]), 1e6), (np.array([-1.0, 0.0]), 1e6)]
        lift = [(-a_thdd, c_thdd)]  # thetadd >= 0
        best_thdd = max(best_thdd, _lp_max(a_thdd, c_thdd, physics + box))
        best_ldd = max(best_ldd, _lp_max(a_ldd, c_ldd, physics + unlimited + lift))
        for sign in (1.0, -1.0):  # min |tau| = min over tau >= 0 and tau <= 0 of sign tau
            half = [(np.array([-sign, 0.0]), 0.0)]
            t = -_lp_max(np.array([-sign, 0.0]), 0.0, physics + unlimited + lift + half)
            best_tau = min(best_tau, t)
    return {"thetadd_max": float(best_thdd), "tau_needed": float(best_tau),
            "ldd_best": float(best_ldd), "theta0": float(theta0)}


def _vertices(rows):
    """Vertices of the 2-D polygon ``{u : a.u <= b for (a, b) in rows}``."""
    out = []
    for i in range(len(rows)):
        for j in range(i + 1, len(rows)):
            M = np.stack([rows[i][0], rows[j][0]])
            if abs(np.linalg.det(M)) < 1e-12:
                continue
            u = np.linalg.solve(M, [rows[i][1], rows[j][1]])
            if all(a @ u <= b + 1e-9 * (1 + abs(b)) for a, b in rows):
                out.append(u)
    return out


def _lp_max(c, c0, rows) -> float:
    """``max c.u + c0`` over the polygon (``-inf`` if empty)."""
    vs = _vertices(rows)
    return max((float(c @ u + c0) for u in vs), default=-np.inf)


def _min_abs_tau(a, a0, rows) -> float:
    """Smallest ``|tau|`` with ``a.u + a0 >= 0`` inside the polygon (``inf`` if none)."""
    vs = _vertices(rows + [(-a, a0)])
    return min((abs(float(u[0])) for u in vs), default=np.inf)
