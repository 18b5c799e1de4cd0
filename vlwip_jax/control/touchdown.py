"""Lift-off and touchdown of the wheel from its observed height, relative to
the ground height *learnt* from the readings (not the nominal radius).

The jump's controllers (the plan tracker :mod:`vlwip_jax.control.jump` and
the MPC :mod:`vlwip_jax.control.jump_mpc`) switch phases on these events.
The wheel centre's height on the ground is the simulated (real) wheel's
radius plus the floor level, which the controller's model does not know: a
wheel 10 % larger than the model's stands 1.7 cm higher, above a 5 mm
contact threshold measured from the nominal radius, so a detector that
compares ``z`` with ``R_w`` never sees the touchdown. Here the ground height
``ground_z`` starts at the model's ``R_w`` and follows the observed ``z``
(an exponential average, ``JumpContact.ground_rate`` per reading) until
``takeoff_window`` before the plan's take-off (the wheel is surely on the
ground until then; a rising wheel must not drag it up); heights are taken
above it:

* **lift**: ``z - ground_z > airborne_height``, counted only from
  ``takeoff_window`` before the plan's take-off (noise on ``z`` fakes lifts);
* **touchdown**: after a lift, ``z - ground_z < contact_height``, counted
  only ``min_flight`` after the lift.

A non-finite reading changes nothing. Pure functions of a pytree
(:class:`ContactTrack`, () leaves): jit/vmap them in a controller's step.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from vlwip_jax.model.state import S
from vlwip_jax.ocp.pytree import all_finite
from vlwip_jax.tasks.jump_closed_loop import JumpContact

__all__ = ["ContactTrack", "contact_start", "contact_update"]


class ContactTrack(NamedTuple):
    """The detector's state (() arrays).

    Attributes:
      ground_z: the wheel centre's height on the ground, learnt [m].
      airborne: the wheel has been seen in the air.
      t_air: when it was first seen in the air [s] (``inf`` before).
      landed: a touchdown was detected after the lift.
      t_land: when [s] (``inf`` before).
    """

    ground_z: jax.Array
    airborne: jax.Array
    t_air: jax.Array
    landed: jax.Array
    t_land: jax.Array


def contact_start(R_w, dtype=None) -> ContactTrack:
    """On the ground, ``ground_z = R_w`` (the model's radius [m]), nothing seen."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    inf = jnp.asarray(jnp.inf, dtype)
    return ContactTrack(ground_z=jnp.asarray(R_w, dtype), airborne=jnp.asarray(False),
                        t_air=inf, landed=jnp.asarray(False), t_land=inf)


def contact_update(contact: JumpContact, track: ContactTrack, obs, t,
                   t_takeoff, rise=0.0) -> tuple[ContactTrack, jax.Array, jax.Array]:
    """One reading ``obs`` (10,) at ``t`` [s]; ``t_takeoff`` [s] the plan's
    take-off; ``rise`` [m] the landing ground's height above the take-off
    ground (a step up). Returns ``(track, lift, touch)``: the new state and
    whether this reading is the lift (the first seen in the air) or the
    touchdown."""
    ok = all_finite(obs)
    z = obs[S.z]
    # on the ground for sure only until the take-off window opens
    learn = ok & ~track.airborne & (t < t_takeoff - contact.takeoff_window)
    ground_z = jnp.where(learn, track.ground_z + contact.ground_rate * (z - track.ground_z),
                         track.ground_z)
    h = z - ground_z
    lift = (~track.airborne & ok & (h > contact.airborne_height)
            & (t >= t_takeoff - contact.takeoff_window))
    airborne = track.airborne | lift
    t_air = jnp.where(lift, t, track.t_air)
    touch = (airborne & ~track.landed & ok & (h - rise < contact.contact_height)
             & (t >= t_air + contact.min_flight))
    landed = track.landed | touch
    t_land = jnp.where(touch, t, track.t_land)
    return ContactTrack(ground_z, airborne, t_air, landed, t_land), lift, touch
