"""tasks.contact_phases: take-off and touchdown read off the contact force."""

import numpy as np
import pytest

from vlwip_jax.model.params import default_params
from vlwip_jax.model.state import S
from vlwip_jax.tasks import contact_phases as cp

P = default_params()


def test_phases_and_flights_come_from_the_contact_force():
    weight = float(P.m_t * P.g)
    N, sub = 10, 4
    F = np.zeros((N, sub, 2))
    F[..., 1] = weight
    F[2, :, 1] = 0.0  # a short hop
    F[5:8, :, 1] = 0.0  # the jump
    F[8, :2, 1] = 0.0  # lands half way through interval 8
    phase = cp.contact_phases(F, P)
    assert phase.tolist() == [0, 0, 1, 0, 0, 1, 1, 1, 2, 2]
    assert cp.main_flight_phases(phase).tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 2, 2]
    # a long hop in place at the start and a short jump far ahead: given the
    # knots' x, the main flight is the one that travels
    F2 = np.zeros((N, sub, 2))
    F2[..., 1] = weight
    F2[0:4, :, 1] = 0.0  # 4 intervals, in place
    F2[6:8, :, 1] = 0.0  # 2 intervals, 0.4 m
    x = np.zeros(N + 1)
    x[7:] = np.arange(N - 6) * 0.2
    assert cp.contact_phases(F2, P).tolist()[:5] == [1, 1, 1, 1, 2]  # longest: the hop
    by_x = cp.contact_phases(F2, P, x)
    assert by_x.tolist() == [1, 1, 1, 1, 0, 0, 1, 1, 2, 2]
    assert cp.main_flight_phases(by_x, x).tolist() == [0, 0, 0, 0, 0, 0, 1, 1, 2, 2]
    t = np.arange(N * sub + 1) * 0.01
    X = np.zeros((N * sub + 1, 10))
    X[:, S.x] = t
    X[:, S.z] = float(P.R_w) + np.where((t > 0.2) & (t < 0.34), 0.1, 0.0)
    fl = cp.flights(t, X, F.reshape(-1, 2), P, min_duration=0.05)
    assert len(fl) == 1  # the 0.04 s hop is shorter than min_duration
    assert fl[0].takeoff_time == pytest.approx(0.20)
    assert fl[0].touchdown_time == pytest.approx(0.34)
    assert fl[0].takeoff_x == pytest.approx(0.20) and fl[0].apex_z == pytest.approx(0.27)
