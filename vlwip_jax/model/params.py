"""Physical parameters of the VL-WIP robot as one validated pytree.

Every physical number of the robot (the paper's, and the choices the paper
leaves open: the mass split, friction, leg range) lives here, once. The pytree can be
``vmap``-ed (give array-valued fields) and differentiated (``jax.grad`` with
respect to a ``VLWIPParams``). Validation runs when a user constructs the
object; JAX's own re-construction of the pytree (inside ``jit``, ``vmap`` or
``grad``) bypasses it, so tracers are never inspected.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import numpy as np

__all__ = ["VLWIPParams", "ParameterError", "default_params"]


class ParameterError(ValueError):
    """A parameter value is physically meaningless; the message names the field."""


@dataclasses.dataclass(frozen=True, init=False)
class VLWIPParams:
    """Parameters of the Variable-Length Wheeled Inverted Pendulum (SI units).

    Attributes:
      m_b: body point mass [kg].
      m_w: wheel mass, both wheels together [kg].
      R_w: wheel radius [m].
      I_w: wheel inertia about its axle [kg m^2]; defaults to ``m_w R_w^2``
        (the paper's choice, Appendix).
      g: gravitational acceleration [m/s^2], acting along -z.
      mu: Coulomb friction coefficient between wheel and ground [-].
      l_min, l_max: prismatic joint range [m].
      l_nominal: nominal leg length [m], used by default start states.
      theta_min, theta_max: pitch range [rad] (the body rests on its second set
        of wheels at -pi/2).
      tau_max: wheel torque limit, ``|tau| <= tau_max`` [N m].
      f_max: prismatic force limit, ``|f| <= f_max`` [N].
      support_distance: distance [m] from the wheel axle, along the leg's
        fixed outer tube, of the support wheels on which the robot lies and
        drives on four wheels (they touch the ground only while it lies).
    """

    m_b: Any
    m_w: Any
    R_w: Any
    I_w: Any
    g: Any
    mu: Any
    l_min: Any
    l_max: Any
    l_nominal: Any
    theta_min: Any
    theta_max: Any
    tau_max: Any
    f_max: Any
    support_distance: Any

    def __init__(
        self,
        m_b=5.0,
        m_w=1.0,
        R_w=0.17,
        I_w=None,
        g=9.81,
        mu=0.8,
        l_min=0.25,
        l_max=0.75,
        l_nominal=0.5,
        theta_min=-math.pi / 2,
        theta_max=math.pi / 2,
        tau_max=10.0,
        f_max=200.0,
        support_distance=0.5,
    ):
        if I_w is None:  # plain arithmetic: works for floats, arrays and tracers
            I_w = m_w * R_w**2
        values = dict(
            m_b=m_b, m_w=m_w, R_w=R_w, I_w=I_w, g=g, mu=mu, l_min=l_min,
            l_max=l_max, l_nominal=l_nominal, theta_min=theta_min,
            theta_max=theta_max, tau_max=tau_max, f_max=f_max,
            support_distance=support_distance,
        )
        _validate(values)
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @property
    def m_t(self):
        """Total mass ``m_b + m_w`` [kg]."""
        return self.m_b + self.m_w

    def replace(self, **changes) -> "VLWIPParams":
        """A copy with some fields changed (validated). ``I_w`` follows
        ``m_w R_w^2`` unless it is given or was set independently before."""
        current = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        traced = any(isinstance(v, jax.core.Tracer) for v in current.values())
        follows = traced or np.allclose(
            np.asarray(current["I_w"]),
            np.asarray(current["m_w"]) * np.asarray(current["R_w"]) ** 2,
        )
        if "I_w" not in changes and follows and ({"m_w", "R_w"} & changes.keys()):
            current["I_w"] = None
        current.update(changes)
        return VLWIPParams(**current)

    def as_dict(self) -> dict:
        """Plain-Python view (for JSON summaries)."""
        return {
            f.name: np.asarray(getattr(self, f.name)).tolist()
            for f in dataclasses.fields(self)
        }


def _flatten(p: VLWIPParams):
    return tuple(getattr(p, f.name) for f in dataclasses.fields(p)), None


def _unflatten(_, leaves) -> VLWIPParams:
    # JAX rebuilds pytrees with tracers or sentinels as leaves: skip validation.
    p = object.__new__(VLWIPParams)
    for f, leaf in zip(dataclasses.fields(VLWIPParams), leaves):
        object.__setattr__(p, f.name, leaf)
    return p


jax.tree_util.register_pytree_node(VLWIPParams, _flatten, _unflatten)


def default_params() -> VLWIPParams:
    """The project's robot: 5 kg body, 1 kg wheels, ``R_w = 0.17`` m, ``mu = 0.8``,
    ``l`` in [0.25, 0.75] m, ``|tau| <= 10`` N m, ``|f| <= 200`` N."""
    return VLWIPParams()


_POSITIVE = ("m_b", "m_w", "R_w", "I_w", "l_min", "l_max", "tau_max", "f_max",
             "support_distance")
_NON_NEGATIVE = ("g", "mu")


def _validate(values: dict) -> None:
    arrays = {}
    for name, value in values.items():
        if isinstance(value, jax.core.Tracer):
            return  # constructed inside a trace: values are not concrete
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be a real number, got {value!r}") from None
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f"{name} must be finite, got {value!r}")
        arrays[name] = arr

    for name in _POSITIVE:
        if np.any(arrays[name] <= 0):
            raise ParameterError(f"{name} must be positive, got {values[name]!r}")
    for name in _NON_NEGATIVE:
        if np.any(arrays[name] < 0):
            raise ParameterError(f"{name} must be non-negative, got {values[name]!r}")
    if np.any(arrays["l_min"] >= arrays["l_max"]):
        raise ParameterError(
            f"l_min must be below l_max, got l_min={values['l_min']!r} >= "
            f"l_max={values['l_max']!r}"
        )
    if np.any(arrays["l_nominal"] < arrays["l_min"]) or np.any(
        arrays["l_nominal"] > arrays["l_max"]
    ):
        raise ParameterError(
            f"l_nominal must lie in [l_min, l_max] = [{values['l_min']!r}, "
            f"{values['l_max']!r}], got {values['l_nominal']!r}"
        )
    if np.any(arrays["theta_min"] >= arrays["theta_max"]):
        raise ParameterError(
            f"theta_min must be below theta_max, got theta_min="
            f"{values['theta_min']!r} >= theta_max={values['theta_max']!r}"
        )
