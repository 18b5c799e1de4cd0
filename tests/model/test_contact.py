"""The complementarity-free contact model against physical expectations."""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax import contact, default_params, terrain
from vlwip_jax.control import pd_control, speed_reference
from vlwip_jax.sim import SimConfig, rollout, rollout_policy
from vlwip_jax.tasks import PDGains

P = default_params()
CONFIG = SimConfig(dt=1e-3)


def upright(x=0.0, z=None, speed=0.0, theta=0.0):
    z = P.R_w if z is None else z
    return jnp.array([x, z, 0.0, P.l_nominal, theta, speed, 0.0, speed / P.R_w, 0.0, 0.0])


def balance_at(speed, state, t):
    desired, feedforward = speed_reference(P, t, speed)
    return pd_control(PDGains(), desired, feedforward, state)


def hold(n):
    return jnp.tile(jnp.array([0.0, P.m_b * P.g]), (n, 1))


class Slope(NamedTuple):
    grade: float

    def height(self, x):
        return self.grade * x


def brute_force_gap(t, center, radius):
    s = jnp.linspace(center[0] - 2 * radius, center[0] + 2 * radius, 200001)
    return float(jnp.min(jnp.hypot(s - center[0], t.height(s) - center[1]))) - radius


def test_closest_point_on_a_slope_is_exact():
    t = Slope(0.4)
    c = jnp.array([0.3, 0.5])
    frame = contact.disc_contact(t, c, 0.17)
    expected = (0.5 - 0.4 * 0.3) / np.sqrt(1 + 0.4**2) - 0.17
    assert float(frame.gap) == pytest.approx(expected, abs=1e-12)
    np.testing.assert_allclose(frame.normal, np.array([-0.4, 1.0]) / np.sqrt(1.16), atol=1e-12)
    np.testing.assert_allclose(frame.tangent, np.array([1.0, 0.4]) / np.sqrt(1.16), atol=1e-12)


@pytest.mark.parametrize("center", [(1.005, 0.172), (1.03, 0.15), (1.02, 0.17), (1.2, -0.5), (1.25, -0.82), (1.51, 0.18), (0.99, 0.171)])
def test_closest_point_near_pit_walls_matches_brute_force(center):
    t = terrain.pit(1.0, 1.5, 1.0)
    c = jnp.array(center)
    assert float(contact.disc_contact(t, c, P.R_w).gap) == pytest.approx(brute_force_gap(t, c, P.R_w), abs=1e-6)


def test_resting_normal_force_equals_weight_with_shallow_penetration():
    traj = rollout(P, terrain.flat(), upright(), hold(2000), CONFIG)
    weight = P.m_t * P.g
    np.testing.assert_allclose(traj.wheel_force[-500:, 1], weight, rtol=0.01)
    assert abs(float(jnp.mean(traj.wheel_force[-500:, 0]))) < 1e-6 * weight
    assert float(jnp.min(traj.wheel_gap)) > -2e-3


def test_driven_wheel_rolls_without_slip():
    policy = functools.partial(balance_at, 1.0)
    traj = rollout_policy(P, terrain.flat(), upright(speed=1.0), policy, 2000, CONFIG)
    s = traj.states
    slip = jnp.abs(s[:, 5] - P.R_w * s[:, 7])
    assert float(jnp.max(slip)) < 0.02 * 1.0
    assert float(s[-1, 0]) > 1.5  # it did drive
    assert abs(float(s[-1, 4])) < 0.2  # upright


def test_friction_saturates_at_coulomb_when_the_wheel_spins():
    slippery = P.replace(mu=0.1)
    u = jnp.tile(jnp.array([10.0, P.m_b * P.g]), (300, 1))
    traj = rollout(slippery, terrain.flat(), upright(), u, CONFIG)
    fx, fz = traj.wheel_force[:, 0], traj.wheel_force[:, 1]
    assert bool(jnp.all(jnp.abs(fx) <= 0.1 * fz + 1e-9))
    assert bool(jnp.all(fz >= 0.0))
    s = traj.states
    sliding = jnp.abs(s[1:, 5] - P.R_w * s[1:, 7]) > 0.05
    assert int(jnp.sum(sliding)) > 100
    np.testing.assert_allclose(jnp.abs(fx[sliding]), 0.1 * fz[sliding], rtol=1e-9)


def test_dropped_robot_neither_tunnels_nor_bounces_away():
    traj = rollout(P, terrain.flat(), upright(z=P.R_w + 0.3), jnp.zeros((1500, 2)), CONFIG)
    gap = traj.wheel_gap
    touch = int(jnp.argmax(gap < 1e-3))
    assert 200 < touch < 300  # free fall of 0.3 m takes 0.247 s
    assert float(jnp.min(gap)) > -3e-3
    assert float(jnp.max(gap[touch:])) < 5e-3
    assert abs(float(gap[-1])) < 1e-3


def test_driven_over_the_pit_it_falls_in():
    pit = terrain.pit(start=1.0, end=1.5, depth=1.0)
    policy = functools.partial(balance_at, 1.0)
    traj = rollout_policy(P, pit, upright(theta=0.1), policy, 3000, CONFIG)
    x, z = traj.states[-1, 0], traj.states[-1, 1]
    assert 1.0 < float(x) < 1.5
    assert float(z) == pytest.approx(-1.0 + P.R_w, abs=5e-3)  # on the pit floor
    assert float(jnp.min(traj.wheel_gap)) > -5e-3


def test_on_perlin_terrain_the_wheel_follows_the_surface():
    rough = terrain.perlin(jax.random.PRNGKey(2), 0.1)
    policy = functools.partial(balance_at, 0.8)
    traj = rollout_policy(P, rough, upright(), policy, 3000, CONFIG)
    s = traj.states
    assert float(s[-1, 0]) > 2.0
    assert float(jnp.max(jnp.abs(traj.wheel_gap))) < 2e-3
    for k in (1000, 2000, 3000):
        assert float(traj.wheel_gap[k - 1]) == pytest.approx(
            brute_force_gap(rough, s[k, :2], P.R_w), abs=1e-3)
    np.testing.assert_array_less(-1e-9, traj.wheel_force[:, 1])


def test_lying_robot_rests_on_its_second_wheels():
    lying = upright(theta=-np.pi / 2 + 0.2)
    traj = rollout(P, terrain.flat(), lying, jnp.zeros((1500, 2)), CONFIG)
    s = traj.states[-1]
    assert float(s[4]) == pytest.approx(-np.pi / 2, abs=2e-3)
    total = traj.wheel_force[-200:, 1] + traj.support_force[-200:, 1]
    np.testing.assert_allclose(total, P.m_t * P.g, rtol=0.01)
    assert float(s[3]) >= P.l_min - 2e-3  # leg at or above its end stop


def test_impulses_stay_in_the_friction_cone_for_random_inputs():
    rng = np.random.default_rng(0)
    M = jnp.diag(jnp.array([6.0, 6.0, 0.03, 5.0, 1.2]))
    for _ in range(50):
        out = contact.impulses(
            M, jnp.asarray(rng.normal(size=5) * 3), jnp.asarray(rng.normal(size=2) * 0.01),
            jnp.asarray(rng.normal(size=(2, 5))), jnp.asarray(rng.normal(size=(2, 5))),
            jnp.array([0.8, 0.3]), 1e-3, contact.ContactParams())
        assert bool(jnp.all(out.normal >= 0))
        assert bool(jnp.all(jnp.abs(out.tangential) <= jnp.array([0.8, 0.3]) * out.normal + 1e-12))


_CONTACT_AT_RIMS = """
import sys
import jax
early = sys.argv[1] == "early"
if early:
    jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from vlwip_jax.model import contact, terrain
with jax.enable_x64(True):
    pit = terrain.pit(1.0, 1.5, 1.0)
    for x, z in [(0.98, 0.16), (1.02, 0.15), (1.47, 0.1), (1.53, 0.165)]:
        c = contact.disc_contact(pit, jnp.array([x, z]), 0.17)
        print(*(float(v).hex() for v in (c.gap, *c.point, *c.normal)))
"""


def test_the_contact_frame_does_not_depend_on_when_float64_was_enabled():
    """A caller that enables float64 after importing the package (the CLI's
    scoped ``enable_x64``) gets the contact of one that enabled it first, to
    the bit (the search grids once took the dtype of the moment of import)."""
    import os
    import pathlib
    import subprocess
    import sys

    root = str(pathlib.Path(__file__).resolve().parents[2])  # this checkout's package
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [root, *filter(None, [os.environ.get("PYTHONPATH")])])}

    def run(when):
        out = subprocess.run([sys.executable, "-c", _CONTACT_AT_RIMS, when], env=env,
                             capture_output=True, text=True, check=True, timeout=120)
        return out.stdout.split()

    early, late = run("early"), run("late")
    assert len(early) == 20
    assert late == early


def _drop_onto_end_stop(sweeps, steps=400):
    """Upright at rest on flat ground, no leg force: the body falls 0.25 m onto
    the leg's lower end stop. Returns the leg's ``(l, ld)`` per 1 ms step."""
    from vlwip_jax.model import dynamics
    flat = terrain.flat()
    u = jnp.zeros(2)

    def body(c, _):
        r = dynamics.contact_step(P, flat, c[0], c[1], u, 1e-3, sweeps=sweeps)
        return (r.q, r.qd), jnp.stack([r.q[3], r.qd[3]])

    s0 = upright()
    return np.asarray(jax.jit(lambda q, qd: jax.lax.scan(body, (q, qd), None, length=steps)[1])(
        s0[:5], s0[5:]))


def test_more_sweeps_stop_the_end_stop_bounce():
    """The end stop in series with the ground: after one Gauss-Seidel sweep the
    body still closes on the stop (each visit undoes part of the other's), the
    penetration correction turns that into a rebound; more sweeps converge to
    the plastic impact (an exact two-contact solution: both stop, no rebound)."""
    hit = {}
    for sweeps in (1, 4, 16):
        a = _drop_onto_end_stop(sweeps)
        i = int(np.argmax(a[:, 0] < P.l_min + 5e-4))
        assert 0.2 < i * 1e-3 < 0.25  # free fall of 0.25 m: 0.226 s
        after = a[i:i + 150]
        hit[sweeps] = (after[:, 0].max() - P.l_min, after[:, 1].max(), P.l_min - a[:, 0].min())
        np.testing.assert_allclose(a[-1, 0], P.l_min, atol=5e-4)  # at rest on the stop
    bounce1, rebound1, _ = hit[1]
    assert bounce1 > 0.01 and rebound1 > 0.4  # the one-sweep artefact, 1.6 cm at 0.6 m/s
    assert hit[4][1] < 0.5 * rebound1 and hit[4][0] < 0.2 * bounce1
    assert hit[16][1] < 0.05 and hit[16][0] < 2e-4 and hit[16][2] < 2e-4


def test_sweeps_do_not_change_a_single_contact():
    """One active contact (the wheel driven on flat ground, leg mid-range):
    its block is solved exactly in the first sweep, later sweeps change nothing."""
    from vlwip_jax.model import dynamics
    s = upright(speed=0.5)
    u = jnp.array([1.0, float(P.m_b * P.g) + 3.0])
    one = dynamics.contact_step(P, terrain.flat(), s[:5], s[5:], u, 1e-3)
    four = dynamics.contact_step(P, terrain.flat(), s[:5], s[5:], u, 1e-3, sweeps=4)
    np.testing.assert_allclose(four.qd, one.qd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(four.wheel_force, one.wheel_force, rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="sweeps must be an int >= 1, got 0"):
        dynamics.contact_step(P, terrain.flat(), s[:5], s[5:], u, 1e-3, sweeps=0)
    with pytest.raises(ValueError, match="contact_sweeps"):
        SimConfig(contact_sweeps=0).validate()
