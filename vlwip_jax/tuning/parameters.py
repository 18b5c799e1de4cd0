"""What a tuning tunes, as one unconstrained pytree of log-ratios.

A :class:`Tunable` is a set of named positive parameters and their reference
values: the paper's PD gains (``"pd"``, :mod:`~vlwip_jax.tuning.gains`) or the
current T5/T4 MPC's tracking weights (``"mpc"``: :class:`~vlwip_jax.tasks.
SpeedTracking` / :class:`~vlwip_jax.tasks.GoalTracking`, data of the MPC).
``theta = {name: log(value / reference)}``; every value is ``reference *
exp(clip(theta, -bound, bound))``, so it stays positive and within a factor
``exp(bound)`` of the reference; ``theta = 0`` is the untuned controller.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from vlwip_jax.control.mpc import NOISE_TRACKING, SPEED_TRACKING
from vlwip_jax.tasks import PDGains
from vlwip_jax.tuning import gains as gains_lib

__all__ = ["Tunable", "tunable", "TUNABLE_CONTROLLERS"]

TUNABLE_CONTROLLERS = ("pd", "mpc")


class Tunable(NamedTuple):
    """``names`` of the parameters and their ``reference`` values (``{name:
    float}``, all positive); ``controller``, ``task`` say whose they are."""

    controller: str
    task: str
    names: tuple[str, ...]
    reference: dict

    def zero(self, dtype=None) -> dict:
        """The untuned controller: every log-ratio 0."""
        return {n: jnp.zeros((), dtype) for n in self.names}

    def values(self, theta: dict, bound: float) -> dict:
        """``{name: value}`` of ``theta`` clipped to ``+-bound`` (works on tracers)."""
        return {n: self.reference[n] * jnp.exp(jnp.clip(theta[n], -bound, bound))
                for n in self.names}

    def floats(self, theta: dict, bound: float) -> dict:
        """:meth:`values` as plain floats (for JSON and CSV)."""
        return {n: float(v) for n, v in self.values(theta, bound).items()}


def tunable(controller: str, task: str) -> Tunable:
    """The :class:`Tunable` of ``controller`` (``"pd"``: the six gains;
    ``"mpc"``: the tracking weights) on ``task`` (``"terrain"``: T5, ``"noise"``: T4)."""
    if task not in ("terrain", "noise"):
        raise ValueError(f"task must be 'terrain' or 'noise', got {task!r}")
    if controller == "pd":
        return Tunable("pd", task, gains_lib.GAIN_NAMES, gains_lib.gains_dict(PDGains()))
    if controller == "mpc":
        ref = (SPEED_TRACKING if task == "terrain" else NOISE_TRACKING).weights()
        return Tunable("mpc", task, tuple(ref), ref)
    raise ValueError(f"controller must be one of {TUNABLE_CONTROLLERS}, got {controller!r}")
