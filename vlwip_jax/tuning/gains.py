"""The PD's six gains as an unconstrained pytree: log-ratios to the paper's.

``theta = {name: log(gain / paper_gain)}`` (a dict of () arrays); every gain
is ``paper_gain * exp(clip(theta, -bound, bound))``, so it stays positive and
within a factor ``exp(bound)`` of the paper's. ``theta = 0`` is the paper's PD.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from vlwip_jax.tasks import PDGains

__all__ = ["GAIN_NAMES", "zero_theta", "gains_from", "theta_from", "project", "gains_dict"]

GAIN_NAMES = tuple(f.name for f in dataclasses.fields(PDGains))


def zero_theta(dtype=None) -> dict:
    """The paper's PD: every log-ratio 0."""
    return {n: jnp.zeros((), dtype) for n in GAIN_NAMES}


def project(theta: dict, bound: float) -> dict:
    """``theta`` clipped to ``[-bound, bound]`` (the parameter box)."""
    return {n: jnp.clip(v, -bound, bound) for n, v in theta.items()}


def gains_from(theta: dict, reference: PDGains = PDGains()) -> PDGains:
    """The :class:`PDGains` of log-ratios ``theta`` (works on tracers)."""
    return PDGains(**{n: getattr(reference, n) * jnp.exp(theta[n]) for n in GAIN_NAMES})


def theta_from(gains: PDGains, reference: PDGains = PDGains()) -> dict:
    """Inverse of :func:`gains_from`; raises ``ValueError`` naming a gain that is not positive."""
    out = {}
    for n in GAIN_NAMES:
        g = float(getattr(gains, n))
        if not (math.isfinite(g) and g > 0):
            raise ValueError(f"gain {n} must be positive and finite, got {g!r}")
        out[n] = jnp.asarray(math.log(g / getattr(reference, n)))
    return out


def gains_dict(gains: PDGains) -> dict:
    """Plain floats, for JSON."""
    return {n: float(getattr(gains, n)) for n in GAIN_NAMES}
