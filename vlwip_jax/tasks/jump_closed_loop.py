"""T3 in closed loop: how its controllers see the flight
(:class:`JumpContact`) and its MPC's settings (:class:`JumpMPCSettings`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from vlwip_jax.ocp.realtime import RTISettings

__all__ = ["JumpContact", "JumpMPCSettings"]


@dataclasses.dataclass(frozen=True)
class JumpContact:
    """How T3's controllers see the flight in the observed wheel height
    ``z - ground_z`` (:mod:`vlwip_jax.control.touchdown`), ``ground_z`` the
    wheel centre's height on the ground learnt from the readings before the
    lift (the real wheel's radius, not the model's ``R_w``).

    Gated in time because noise on ``z`` fakes contacts: a lift counts only
    from ``takeoff_window`` before the plan's take-off, a touchdown only
    ``min_flight`` after the lift."""

    airborne_height: float = 0.02  # m: above it the wheel is in the air
    contact_height: float = 0.005  # m: below it the wheel is down again
    takeoff_window: float = 0.1  # s
    min_flight: float = 0.2  # s
    ground_rate: float = 0.2  # per reading: the ground height's exponential average


@dataclasses.dataclass(frozen=True)
class JumpMPCSettings:
    """T3's MPC (:func:`vlwip_jax.control.jump_mpc.jump_mpc_controller`), static.

    The defaults iterate each step to a plan feasible to 1e-3 (budget 8, on
    50 knots): with penalties of at least 10 and a multiplier update whenever
    an inner problem is solved, that takes one or two iterations, lands
    closer to the goal than one fixed iteration on 100 knots and is faster
    (measurements: docs/control.md).

    Attributes:
      intervals: the constant number of knots ``N`` of every re-solve (the
        plan's 40 / 20 / 40 split, scaled).
      post_min: shortest post-touchdown horizon [s] (after ``T`` the horizon
        recedes at this length: balancing at the goal).
      airborne_height, contact_height, takeoff_window, min_flight: contact
        detection (:class:`JumpContact`).
      rti: the real-time iterations (:class:`~vlwip_jax.ocp.realtime.RTISettings`).
        The penalty floor 10: the plan's own penalties (mostly 1) are too
        soft to reach 1e-3 in a few iterations. Multipliers updated after
        every solved inner problem (``"always"`` with ``tolerance``): a
        violation gate left a terminal multiplier stale and the violation
        stuck just above it, and updates after every fixed iteration
        diverged on wrong models (docs/reliability.md). The warm plan is
        anchored at the estimate (no feedback on the first interval).
    """

    intervals: int = 50
    post_min: float = 1.0
    airborne_height: float = JumpContact.airborne_height
    contact_height: float = JumpContact.contact_height
    takeoff_window: float = JumpContact.takeoff_window
    min_flight: float = JumpContact.min_flight
    rti: RTISettings = RTISettings(iterations=8, tolerance=1e-3, stationarity=1e-4,
                                   full_step_first=True, reg=1e-6, penalty_min=10.0,
                                   multiplier_update="always", violation_from_knot=0,
                                   anchor_start=True)

    def validate(self) -> "JumpMPCSettings":
        if not (isinstance(self.intervals, int) and self.intervals >= 3):
            raise ValueError(f"intervals must be an int >= 3, got {self.intervals!r}")
        for name in ("post_min", "airborne_height", "contact_height", "min_flight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        if self.contact_height >= self.airborne_height:
            raise ValueError(f"contact_height {self.contact_height} must be below "
                             f"airborne_height {self.airborne_height}")
        self.rti.validate()
        return self

    def contact(self) -> JumpContact:
        return JumpContact(self.airborne_height, self.contact_height, self.takeoff_window,
                           self.min_flight, JumpContact.ground_rate)
