"""Robustness tests beyond the paper: pushes on the body and a simulated
robot that differs from the controllers' model (the numbers; the runner is
:mod:`vlwip_jax.experiments.robustness`).

* :class:`PushTest` -- a 50 ms horizontal force on the body's centre of mass
  at a given time; a controller *survives* a push if it still meets its task
  (T1: at the goal and still; T3: the pit cleared, upright near the goal) at
  least ``recovery`` seconds after it. The limit is the largest force, found
  by bisection to ``resolution``, that it survives.
* :class:`ModelMismatch` -- the controllers are built for the nominal robot
  (:func:`~vlwip_jax.model.params.default_params`); the simulated robot has
  its body mass, wheel radius or friction coefficient changed
  (:data:`MISMATCH_CASES`, and one axis at a time over a finer grid).
"""

from __future__ import annotations

import dataclasses

__all__ = ["PushTest", "ModelMismatch", "MISMATCH_CASES", "mismatch_changes", "JUMP_EPISODES"]

JUMP_EPISODES = {"jump-mpc": 3.5, "jump-track": 5.0}
"""Episode length [s] of each jump controller (the plan ends at 2.3 s), as in
its own closed-loop test: the tracker's LQR at the goal is slower to settle
after a landing that slid (5 s), the MPC stops at the goal by 3.5 s."""


@dataclasses.dataclass(frozen=True)
class PushTest:
    """A push: ``F_x`` [N] on the body for ``duration`` [s] from time ``t``.

    Attributes:
      duration: how long each push lasts [s].
      drive_times: push times of the drive (T1, goal at 3 s) [s]: while
        driving, and balancing at the goal.
      jump_times: push times of the jump (T3; the plan takes off at 0.92 s
        and lands at 1.38 s) [s]: on the ground before the take-off, in the
        flight, on the ground after the landing.
      recovery: the episode lasts until at least ``t + recovery`` [s].
      force_max: the largest force tried [N].
      resolution: the bisection stops when the bracket is this narrow [N].
    """

    duration: float = 0.05
    drive_times: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5, 4.0)
    jump_times: tuple[float, ...] = (0.5, 1.15, 2.0)
    recovery: float = 3.0
    force_max: float = 400.0
    resolution: float = 5.0


# name -> changes of the simulated robot, relative to the nominal (factors)
MISMATCH_CASES: dict[str, dict[str, float]] = {
    "mass x0.8": {"m_b": 0.8}, "mass x0.9": {"m_b": 0.9},
    "mass x1.1": {"m_b": 1.1}, "mass x1.2": {"m_b": 1.2},
    "radius x0.9": {"R_w": 0.9}, "radius x1.1": {"R_w": 1.1},
    "mu 0.5": {"mu": 0.5 / 0.8}, "mu 0.3": {"mu": 0.3 / 0.8},
}
"""The eight cases of issue 14: body mass, wheel radius and ``mu`` (the
nominal 0.8) changed one at a time."""


@dataclasses.dataclass(frozen=True)
class ModelMismatch:
    """The finer grid, one parameter at a time (factors on the nominal
    body mass and wheel radius; absolute ``mu``)."""

    mass_factors: tuple[float, ...] = (0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3)
    radius_factors: tuple[float, ...] = (0.9, 0.95, 1.0, 1.05, 1.1)
    mu_values: tuple[float, ...] = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)

    def cases(self, mu_nominal: float = 0.8) -> dict[str, dict[str, float]]:
        """``name -> {field: factor}`` over the grid (the nominal once)."""
        out = {"nominal": {}}
        out.update({f"mass x{f:g}": {"m_b": f} for f in self.mass_factors if f != 1.0})
        out.update({f"radius x{f:g}": {"R_w": f} for f in self.radius_factors if f != 1.0})
        out.update({f"mu {m:g}": {"mu": m / mu_nominal} for m in self.mu_values
                    if m != mu_nominal})
        return out


def mismatch_changes(params, factors: dict[str, float]) -> dict[str, float]:
    """The ``params.replace`` keywords of a case: each field times its factor
    (``I_w`` follows ``m_w R_w^2``)."""
    return {name: float(getattr(params, name)) * float(f) for name, f in factors.items()}
