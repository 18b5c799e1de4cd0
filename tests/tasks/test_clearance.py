"""tasks.clearance: a pit is cleared when the wheel's disc never touched the
pit's walls or floor below the rim, judged on hand-built wheel paths against
the geometry of a disc on a corner."""

import math

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from vlwip_jax.model import terrain as _terrain  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.model.state import S  # noqa: E402
from vlwip_jax.tasks.clearance import CONTACT_TOLERANCE, RIM_MARGIN, pit_clearance  # noqa: E402

R = float(default_params().R_w)
GS, GE, DEPTH = 1.0, 1.5, 1.0
PIT = _terrain.pit(GS, GE, DEPTH)


def _states(x, z):
    s = np.zeros((len(x), 10))
    s[:, S.x], s[:, S.z] = x, z
    return s


def test_a_wheel_rolling_over_the_far_rim_corner_cleared_the_pit():
    """It flies at rim height, lands with its front on the far corner with
    its centre a = 9.35 cm short of the edge, at sqrt(R^2 - a^2) = 0.142 m
    (2.8 cm below the rim with x inside the gap: the old judge's fail), and
    rolls over the corner onto the far ground."""
    a = 0.0935
    z_land = math.sqrt(R ** 2 - a ** 2)
    fly = np.linspace(0.8, GE - a, 400)
    zf = np.where(fly < GS, R, R + (z_land - R) * (fly - GS) / (GE - a - GS))
    roll = np.linspace(GE - a, GE, 200)
    zr = np.sqrt(R ** 2 - (GE - roll) ** 2)
    on = np.linspace(GE, 2.5, 200)
    judge = pit_clearance(_states(np.r_[fly, roll, on], np.r_[zf, zr, np.full(200, R)]),
                          R, PIT, GS, GE)
    assert judge.min_z_over_gap == pytest.approx(z_land, abs=1e-9)
    assert judge.min_z_over_gap < R - RIM_MARGIN  # the old judge said "not cleared"
    assert judge.cleared
    # what it touched is the corner's first millimetres: the smoothed wall
    # (quintic over 2 cm) is 10 (d / 2 cm)^3 m deep at d inside the edge, and
    # the disc (+ tolerance) reaches points a few mm deep there, far from the
    # 2 cm of the pit's wall
    assert 0.0 < judge.contact_depth < 3 * CONTACT_TOLERANCE < RIM_MARGIN
    assert judge.contact_x == pytest.approx(GE, abs=2e-3)


def test_a_wheel_that_drops_into_the_gap_and_climbs_out_over_the_wall_did_not():
    """Its centre drops to z = 0.05 m in the middle of the gap and goes on
    at that height to the far wall, then up over the edge: the disc scrapes
    the wall down to about 0.05 - R below the rim."""
    x = np.linspace(0.8, 2.5, 1701)
    z = np.interp(x, [0.8, GS, 1.25, GE - 0.01, GE + 0.06, 2.5], [R, R, 0.05, 0.05, R, R])
    judge = pit_clearance(_states(x, z), R, PIT, GS, GE)
    assert not judge.cleared
    assert judge.min_z_over_gap == pytest.approx(0.05, abs=1e-3)
    assert judge.contact_depth > RIM_MARGIN
    # at x = GE - 0.01 the disc reaches the wall (at ~GE) down to
    # 0.05 - sqrt(R^2 - 0.01^2) below the rim
    assert judge.contact_depth >= R - 0.05 - 2e-3
    assert GS < judge.contact_x <= GE


def test_a_wheel_on_the_pit_floor_touched_it_at_its_depth():
    x = np.linspace(1.2, 1.3, 11)
    judge = pit_clearance(_states(x, np.full(11, R - DEPTH - 5e-4)), R, PIT, GS, GE)
    assert not judge.cleared
    assert judge.contact_depth == pytest.approx(DEPTH, abs=1e-9)


def test_a_wheel_that_stays_home_did_not_clear_and_never_touched_the_pit():
    x = np.linspace(0.0, 0.5, 51)
    judge = pit_clearance(_states(x, np.full(51, R)), R, PIT, GS, GE)
    assert not judge.cleared and math.isnan(judge.contact_depth)
    assert math.isnan(judge.min_z_over_gap)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="states"):
        pit_clearance(np.zeros(10), R, PIT, GS, GE)
    with pytest.raises(ValueError, match="gap_end"):
        pit_clearance(np.zeros((3, 10)), R, PIT, GE, GS)
