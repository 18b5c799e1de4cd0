"""Whether a wheel cleared a pit, judged by contact geometry.

A pit is cleared when the wheel's disc (radius ``R_w`` about the wheel
centre) never touched the pit's walls or floor: no terrain point deeper than
:data:`RIM_MARGIN` below the rim came within ``R_w +``
:data:`CONTACT_TOLERANCE` of the wheel centre, and the wheel ended beyond the
far edge. A wheel resting on, or rolling over, the far rim's corner is
cleared although its centre is then below ``R_w`` while its x is still
inside the gap (at horizontal distance ``a`` before the corner the centre is
at ``sqrt(R_w^2 - a^2)``); the older test on the wheel centre's height over
the gap (``min_z_over_gap``) flagged it. One judge for the JAX re-simulation
of a contact-implicit plan and the MuJoCo episodes
(:func:`vlwip_jax.control.jump.jump_metrics`). NumPy, not traced.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from vlwip_jax.model.state import S

__all__ = ["RIM_MARGIN", "CONTACT_TOLERANCE", "PROFILE_STEP", "PitClearance",
           "pit_clearance", "on_step_top"]

# m: terrain deeper than this below the rim is the pit's wall or floor (the
# rim's rounding of the 2 cm smoothed edges and the contact model's
# penetration under load, ~0.5 mm, are shallower)
RIM_MARGIN = 0.02
# m: a terrain point this close to the wheel's disc counts as touched (the
# profile's sampling and the soft contact's reach; penetration is < 0)
CONTACT_TOLERANCE = 1e-3
# m: the terrain profile is sampled at this x spacing (a 1 m wall smoothed
# over 2 cm rises <= 9.4 mm per sample: a disc between two samples misses
# them by <= 0.07 mm, far under CONTACT_TOLERANCE)
PROFILE_STEP = 1e-4
_CHUNK = 256  # states per distance block (memory: chunk x profile points)


class PitClearance(NamedTuple):
    """The judge's numbers (plain Python).

    Attributes:
      cleared: no touch deeper than :data:`RIM_MARGIN` and the final x beyond
        the far edge.
      contact_depth: the deepest terrain point the wheel's disc came within
        :data:`CONTACT_TOLERANCE` of, over the pit and its edges, in m below
        the rim (0: it touched only the level ground around the pit; ``nan``:
        it never came near the pit).
      contact_x: that point's x [m] (``nan`` as above).
      min_z_over_gap: the older number, the lowest wheel-centre height while
        ``gap_start < x < gap_end`` [m] (``nan``: never over the gap).
    """

    cleared: bool
    contact_depth: float
    contact_x: float
    min_z_over_gap: float


def pit_clearance(states, R_w: float, terrain, gap_start: float, gap_end: float,
                  rim_height: float = 0.0) -> PitClearance:
    """Judge ``states`` (M, >= 2) (columns ``S.x``, ``S.z``: the wheel centre
    [m]) on ``terrain`` (a :mod:`vlwip_jax.model.terrain` profile with
    ``height(x)``) for the pit ``[gap_start, gap_end]`` whose rim is at
    ``rim_height`` [m] (:class:`PitClearance`). The profile is sampled every
    :data:`PROFILE_STEP` over ``[gap_start - R_w, gap_end + R_w]`` (padded by
    the tolerance); only states whose disc can reach it are compared."""
    s = np.asarray(states, float)
    if s.ndim != 2 or s.shape[1] <= max(S.x, S.z):
        raise ValueError(f"states must be (M, >= {max(S.x, S.z) + 1}), got {s.shape}")
    if not gap_end > gap_start:
        raise ValueError(f"gap_end {gap_end!r} must exceed gap_start {gap_start!r}")
    R = float(R_w)
    x, z = s[:, S.x], s[:, S.z]
    over = (x > gap_start) & (x < gap_end)
    min_z = float(z[over].min()) if over.any() else math.nan
    reach = R + CONTACT_TOLERANCE
    lo, hi = gap_start - reach, gap_end + reach
    px = np.arange(lo, hi + PROFILE_STEP, PROFILE_STEP)
    ph = np.asarray(terrain.height(jnp.asarray(px)), float) - rim_height
    finite = np.isfinite(x) & np.isfinite(z)
    near = np.flatnonzero(finite & (x > lo - reach) & (x < hi + reach)
                          & (z < ph.max() + reach))
    depth, at = -math.inf, math.nan
    for i in range(0, near.size, _CHUNK):
        idx = near[i:i + _CHUNK]
        d2 = ((x[idx, None] - px[None, :]) ** 2
              + (z[idx, None] - rim_height - ph[None, :]) ** 2)
        touched = d2 <= reach ** 2
        if touched.any():
            below = np.where(touched, -ph[None, :], -math.inf)
            j = np.unravel_index(np.argmax(below), below.shape)[1]
            if -ph[j] > depth:
                depth, at = float(-ph[j]), float(px[j])
    depth = math.nan if depth == -math.inf else max(depth, 0.0)
    final_beyond = bool(finite[-1] and x[-1] > gap_end)
    ok = bool(final_beyond and not (depth > RIM_MARGIN))
    return PitClearance(cleared=ok, contact_depth=depth, contact_x=at, min_z_over_gap=min_z)


def on_step_top(state, R_w: float, step_position: float, step_height: float) -> bool:
    """Whether ``state`` (>= 2 entries, ``S.x``, ``S.z``: the wheel centre
    [m]) stands on a step up of ``step_height`` at ``step_position`` [m]:
    beyond its face and the wheel centre no lower than ``R_w + step_height``
    minus :data:`RIM_MARGIN`."""
    s = np.asarray(state, float)
    return bool(np.isfinite(s[S.x]) and np.isfinite(s[S.z]) and s[S.x] > step_position
                and s[S.z] >= R_w + step_height - RIM_MARGIN)
