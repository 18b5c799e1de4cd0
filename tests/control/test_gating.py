"""The reading gate's centre-of-mass check (vlwip_jax.control.gating): the
centre of mass against an independent derivation, its ballistic flight in
the model, and readings in flight whose momentum no force explains
rejected, clean and noisy ones accepted. The gate's other checks and its
closed loops: tests/reliability/."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control.gating import (GateSettings, centre_of_mass, com_consistent, gate_reading,
                                      reading_gate, surely_airborne)
from vlwip_jax.model import dynamics, reduced
from vlwip_jax.model.params import default_params
from vlwip_jax.model.state import S, STATE_NAMES, upright_at_rest
from vlwip_jax.ocp.integrators import rk4_step

P = default_params()
GATE = reading_gate(P)
H = 0.01  # s: the 100 Hz controllers' interval between readings
# in flight: the wheel 0.2 m above the floor, the leg tucked, pitching and spinning
FLIGHT = jnp.array([1.2, P.R_w + 0.2, 3.0, 0.33, 0.05, 2.2, 1.9, 8.0, -2.3, -0.9])
U = jnp.array([4.0, 30.0])  # [tau, f]: the wheel spun up, the leg pushed out
_rk4 = jax.jit(lambda s, u, dt: rk4_step(lambda x, v: reduced.flight_ode_full(P, x, v), s, u, dt))
_gate = jax.jit(lambda *args: gate_reading(GATE, *args))


def _fly(s, u, duration, dt=1e-3):
    """The template in flight, RK4 at ``dt`` [s] for ``duration`` [s]."""
    for _ in range(int(round(duration / dt))):
        s = _rk4(s, u, dt)
    return s


def _through(s_ref, reading, gate=None, h=H):
    """One reading ``h`` [s] after ``s_ref`` (everything trusted at ``s_ref``)."""
    if gate is None:
        return _gate(s_ref, 0.0, jnp.zeros(len(S)), U, reading, h)
    return gate_reading(gate, s_ref, 0.0, jnp.zeros(len(S)), U, reading, h)


def test_centre_of_mass_velocity_is_the_momentum_over_the_mass():
    """Independent: ``x`` and ``z`` translate the whole robot, so rows ``x``
    and ``z`` of ``M(q) qd`` are its linear momentum; and the closed form
    ``v_wheel + m_b / m_t (ld (sin, cos) + l thetad (cos, -sin))``."""
    key = jax.random.PRNGKey(3)
    for s in jax.random.uniform(key, (5, len(S)), minval=-2.0, maxval=2.0):
        s = s.at[S.l].set(0.25 + jnp.abs(s[S.l]) / 4)
        pos, vel = centre_of_mass(P, s)
        q, qd = s[:5], s[5:]
        momentum = dynamics.mass_matrix(P, q) @ qd
        np.testing.assert_allclose(vel, momentum[jnp.array([S.x, S.z])] / P.m_t, rtol=1e-12, atol=1e-12)
        r = P.m_b / P.m_t
        l, th, ld, thd = s[S.l], s[S.theta], s[S.ld], s[S.thetad]
        closed = [s[S.xd] + r * (ld * jnp.sin(th) + l * thd * jnp.cos(th)),
                  s[S.zd] + r * (ld * jnp.cos(th) - l * thd * jnp.sin(th))]
        np.testing.assert_allclose(vel, closed, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(pos, [s[S.x] + r * l * jnp.sin(th),
                                         s[S.z] + r * l * jnp.cos(th)], rtol=1e-12)


def test_in_the_models_flight_the_centre_of_mass_is_ballistic_and_passes():
    """Whatever the leg and the wheel do, the flight model keeps the centre of
    mass ballistic (the check's physics): after 0.2 s under ``U`` the
    horizontal velocity is unchanged and the vertical one lost ``g t``;
    every 10 ms reading of it passes the gate."""
    pos0, vel0 = centre_of_mass(P, FLIGHT)
    s = FLIGHT
    for k in range(20):
        nxt = _fly(s, U, H)
        _, _, accepted = _through(s, nxt)
        assert bool(jnp.all(accepted)), (k, accepted)
        s = nxt
    pos, vel = centre_of_mass(P, s)
    t = 20 * H
    np.testing.assert_allclose(vel, vel0 + jnp.array([0.0, -P.g * t]), atol=1e-9)
    np.testing.assert_allclose(pos, pos0 + vel0 * t + jnp.array([0.0, -0.5 * P.g * t**2]),
                               atol=1e-9)
    assert float(jnp.abs(s[S.thetad] - FLIGHT[S.thetad])) > 0.5  # the leg did move


@pytest.mark.parametrize("name,offset", [("xd", 1.0), ("xd", -1.0), ("zd", 1.0), ("ld", 1.0),
                                         ("ld", -1.0), ("thetad", 1.0), ("x", 0.02),
                                         ("theta", 0.05)])
def test_an_in_flight_reading_with_inconsistent_momentum_is_rejected(name, offset):
    """One component off by ``offset`` (inside its own tolerance: 3 m/s, 20
    m/s, 5 rad/s, 0.08 m, 0.15 rad over 10 ms): the centre of mass it implies
    is off the ballistic one, so that component alone is rejected and
    replaced by the prediction."""
    i = STATE_NAMES.index(name)
    truth = _fly(FLIGHT, U, H)
    pred = GATE.predict(FLIGHT, U, H)
    s, t_trusted, accepted = _through(FLIGHT, truth.at[i].add(offset))
    assert not bool(accepted[i])
    assert bool(jnp.all(accepted.at[i].set(True)))
    np.testing.assert_allclose(s[i], pred[i])
    assert float(t_trusted[i]) == 0.0
    # without the centre-of-mass check the offset passes (the case it closes)
    _, _, passed = _through(FLIGHT, truth.at[i].add(offset), GATE._replace(com=None))
    assert bool(jnp.all(passed))


@pytest.mark.parametrize("sigma", [0.01, 0.1, 0.4])
def test_clean_flight_readings_with_noise_are_accepted(sigma):
    """Both the gate's state and the reading noisy at ``sigma`` on all ten
    components (T4's levels go up to 0.4): 200 draws, none rejected."""
    gate = reading_gate(P, GateSettings(noise_std=sigma))
    truth = _fly(FLIGHT, U, H)
    k1, k2 = jax.random.split(jax.random.PRNGKey(int(sigma * 100)))
    ref_noise = sigma * jax.random.normal(k1, (200, len(S)))
    obs_noise = sigma * jax.random.normal(k2, (200, len(S)))

    def one(n_ref, n_obs):
        return gate_reading(gate, FLIGHT + n_ref, 0.0, jnp.zeros(len(S)), U, truth + n_obs, H)[2]

    accepted = jax.jit(jax.vmap(one))(ref_noise, obs_noise)
    assert bool(jnp.all(accepted))


def test_the_noise_allowance_still_rejects_a_large_outlier():
    """At ``sigma = 0.01`` an ``xd`` 1 m/s off in flight is rejected."""
    gate = reading_gate(P, GateSettings(noise_std=0.01))
    truth = _fly(FLIGHT, U, H)
    _, _, accepted = gate_reading(gate, FLIGHT, 0.0, jnp.zeros(len(S)), U,
                                  truth.at[S.xd].add(1.0), H)
    assert not bool(accepted[S.xd])


def test_on_the_ground_friction_bounds_the_horizontal_change():
    """At rest on the ground the ground can push up (the leg lifting: up to
    ``lift_acceleration`` 60 m/s^2, 0.6 m/s over 10 ms) and sideways within
    ``atan(mu) + ground_slope`` of straight up, not more: ``xd`` 1 m/s off with nothing
    vertical is rejected, ``zd`` +0.5 m/s passes the check, +1 m/s does not,
    nor ``zd`` -1 m/s (the ground pulling down); with a cone wider than
    ``pi/2`` (terrain steeper than the friction angle's complement:
    friction may pull down) a downward change that comes with a sideways
    one passes; driving at 1 m/s onto a slope of 1 rad turns the motion up
    by up to ``tan(1)`` = 1.56 m/s (plus the lift), a slope of 0.43 rad by
    0.46 m/s: ``zd`` 1.5 m/s passes the first only."""
    rest = jnp.asarray(upright_at_rest(P, x=0.3))
    assert not bool(surely_airborne(GATE.com, rest))
    for name, offset, passes in (("xd", 1.0, False), ("zd", 0.5, True), ("zd", 1.0, False),
                                 ("zd", -1.0, False)):
        i = STATE_NAMES.index(name)
        ok = com_consistent(GATE.com, rest, rest.at[i].add(offset), H, H, H, False)
        assert bool(jnp.all(jnp.stack(ok))) == passes, (name, offset)
    steep = reading_gate(P, GateSettings(ground_slope=1.4)).com  # a cone of 119 deg
    down_and_sideways = rest.at[S.zd].add(-0.5).at[S.xd].add(1.0)
    for check, passes in ((GATE.com, False), (steep, True)):
        ok = com_consistent(check, rest, down_and_sideways, H, H, H, False)
        assert bool(jnp.all(jnp.stack(ok))) == passes
    driving = rest.at[S.xd].set(1.0)
    onto_a_rise = driving.at[S.zd].set(1.5)  # the wheel turned up a rise, the body follows
    for slope, passes in ((0.43, False), (1.0, True)):
        check = reading_gate(P, GateSettings(ground_slope=slope)).com
        ok = com_consistent(check, driving, onto_a_rise, H, H, H, False)
        assert bool(jnp.all(jnp.stack(ok))) == passes, slope


def test_a_touchdown_is_explained_by_the_ground():
    """The template's plastic touchdown at the floor (the wheel stops, the
    body's velocity is unchanged) passes: the ground's impulse is up, inside
    the friction cone and less than stopping the fall; the wheel is not
    clear of the ground."""
    falling = FLIGHT.at[S.z].set(P.R_w).at[S.zd].set(-2.4)
    landed, impulse = reduced.touchdown_impact(P, falling)
    assert float(impulse[1]) > 0
    assert not bool(surely_airborne(GATE.com, falling))
    ok = com_consistent(GATE.com, falling, landed, 1e-3, 1e-3, 1e-3, False)
    assert bool(jnp.all(jnp.stack(ok)))


def test_a_true_speed_change_is_reacquired_and_a_wild_one_is_not():
    """In flight, ``xd`` read 2 m/s off the prediction for ever (e.g. a push
    the model does not know): rejected at first, accepted within 0.1 s as
    the tolerance widens; 1e3 m/s stays out for a second."""
    for offset, accepted_by in ((2.0, 0.1), (1e3, None)):
        s, t_trusted, t_gate, when, truth = FLIGHT, jnp.zeros(len(S)), 0.0, None, FLIGHT
        for k in range(1, 101):
            t = k * H
            truth = _fly(truth, U, H)
            s, t_trusted, accepted = _gate(s, t_gate, t_trusted, U,
                                           truth.at[S.xd].add(offset), t)
            t_gate = t
            if bool(accepted[S.xd]):
                when = t
                break
        if accepted_by is None:
            assert when is None
        else:
            assert when is not None and H < when <= accepted_by, when


def test_settings_refuse_a_meaningless_centre_of_mass_tolerance():
    for field in ("com_speed", "push_acceleration", "lift_acceleration", "air_clearance"):
        with pytest.raises(ValueError, match=field):
            GateSettings(**{field: -1.0}).validate()
    for angle in (-0.1, np.pi, float("nan")):
        with pytest.raises(ValueError, match="ground_slope"):
            GateSettings(ground_slope=angle).validate()
    with pytest.raises(ValueError, match="ground_top"):
        GateSettings(ground_top=float("nan")).validate()
