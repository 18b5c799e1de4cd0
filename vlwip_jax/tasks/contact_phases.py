"""Take-off and touchdown of a trajectory, read off its contact forces (the
contact-implicit jump, :mod:`vlwip_jax.tasks.contact_jump`, has no phases of
its own): per-interval phase labels in the scheduled T3's convention and the
airborne stretches with their times and positions."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S

__all__ = ["AIRBORNE_FORCE_FRACTION", "Flight", "contact_phases", "main_flight_phases",
           "flights"]

# An interval is airborne when its mean wheel force is below this fraction of
# the robot's weight (the softplus leaves ~1e-6 of it on an open contact).
AIRBORNE_FORCE_FRACTION = 0.01


def contact_phases(wheel_force: np.ndarray, params: VLWIPParams,
                   x: np.ndarray | None = None) -> np.ndarray:
    """Phase labels (N,) from the wheel force (N, ..., 2) [N] per interval
    (averaged over any middle axes): 1 airborne (mean ``|F|`` below
    :data:`AIRBORNE_FORCE_FRACTION` of ``m_t g``), 0 on the ground before the
    main flight, 2 on the ground after it (the labels of the scheduled T3,
    so the plan tracker and the figures read it alike). The main flight is
    the longest in time or, given the knots' wheel position ``x`` (N+1,) [m],
    the one that travels farthest (a hop in place at the start can last
    longer than the jump over a pit)."""
    F = np.asarray(wheel_force, float)
    F = F.reshape(F.shape[0], -1, 2).mean(axis=1)
    weight = float(params.m_t) * float(params.g)
    air = np.linalg.norm(F, axis=1) < AIRBORNE_FORCE_FRACTION * weight
    phase = np.zeros(air.shape[0], np.int64)
    stretches = _stretches(air)
    if not stretches:
        return phase
    first, last = _main(stretches, x)
    phase[last:] = 2
    phase[air] = 1
    phase[:first][air[:first]] = 1
    return phase


def main_flight_phases(phase: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
    """:func:`contact_phases` labels (N,) with only the main flight kept as
    1 (a hop before it counts as ground, 0; one after it as 2): the one
    take-off and touchdown a plan tracker switches on. ``x`` as there."""
    phase = np.asarray(phase)
    stretches = _stretches(phase == 1)
    out = np.zeros(phase.shape[0], np.int64)
    if stretches:
        first, last = _main(stretches, x)
        out[first:last] = 1
        out[last:] = 2
    return out


def _main(stretches: list, x: np.ndarray | None) -> tuple[int, int]:
    """The main flight of ``stretches``: longest, or farthest in ``x``."""
    if x is None:
        return max(stretches, key=lambda ab: ab[1] - ab[0])
    x = np.asarray(x, float)
    return max(stretches, key=lambda ab: abs(x[ab[1]] - x[ab[0]]))


def _stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` of every run of True in ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


class Flight(NamedTuple):
    """One airborne stretch of a trajectory, from its contact forces.

    Attributes:
      takeoff_time, touchdown_time: [s] (the first airborne step, the first
        step in contact again; ``inf`` if it never lands).
      takeoff_x, touchdown_x: wheel-centre x there [m].
      apex_z: highest wheel-centre height in the flight [m].
    """

    takeoff_time: float
    touchdown_time: float
    takeoff_x: float
    touchdown_x: float
    apex_z: float


def flights(t: np.ndarray, states: np.ndarray, wheel_force: np.ndarray,
            params: VLWIPParams, min_duration: float = 0.02) -> list[Flight]:
    """Airborne stretches of at least ``min_duration`` [s] of a trajectory
    sampled at ``t`` (M+1,) with ``states`` (M+1, 10) and the wheel force
    over each step (M, 2) [N]."""
    t, X, F = np.asarray(t, float), np.asarray(states, float), np.asarray(wheel_force, float)
    air = np.linalg.norm(F, axis=1) < AIRBORNE_FORCE_FRACTION * float(params.m_t) * float(
        params.g)
    out = []
    for a, b in _stretches(air):
        if t[b] - t[a] < min_duration:
            continue
        landed = b < air.shape[0]
        out.append(Flight(takeoff_time=float(t[a]), touchdown_time=float(t[b]) if landed
                          else math.inf, takeoff_x=float(X[a, S.x]),
                          touchdown_x=float(X[b, S.x]) if landed else math.nan,
                          apex_z=float(X[a:b + 1, S.z].max())))
    return out
