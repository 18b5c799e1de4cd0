"""The paper's PD baseline (vlwip_jax.control.pd)."""

import jax.numpy as jnp
import numpy as np

from vlwip_jax.control.pd import (pd_control, pd_speed_controller, pd_tracking_controller,
                                  speed_reference)
from vlwip_jax.model.params import default_params
from vlwip_jax.tasks import DriveTask, PDGains

P = default_params()


def test_pd_law_is_the_papers_formula():
    """tau = tau_des - Kp_th e(theta) - Kd_th e(thetad) - Kp_x e(x) - Kd_x e(xd),
    f = f_des + Kp_f e(l) + Kd_f e(ld), e = desired - measured (paper Sec. VI)."""
    g = PDGains()
    rng = np.random.default_rng(0)
    desired, measured, ff = rng.normal(size=10), rng.normal(size=10), rng.normal(size=2)
    e = desired - measured
    tau = ff[0] - g.kp_theta * e[4] - g.kd_theta * e[9] - g.kp_x * e[0] - g.kd_x * e[5]
    f = ff[1] + g.kp_f * e[3] + g.kd_f * e[8]
    np.testing.assert_allclose(pd_control(g, jnp.asarray(desired), jnp.asarray(ff),
                                          jnp.asarray(measured)), [tau, f], rtol=1e-12)


def test_speed_reference_drives_upright_at_the_speed():
    desired, ff = speed_reference(P, 2.0, 1.0, x0=0.5)
    np.testing.assert_allclose(desired, [2.5, P.R_w, 0, P.l_nominal, 0, 1.0, 0, 1.0 / P.R_w,
                                         0, 0], rtol=1e-12)
    np.testing.assert_allclose(ff, [0.0, P.m_b * P.g], rtol=1e-12)


def test_a_non_finite_reading_gives_the_feedforward_flagged_as_a_fallback():
    x0 = jnp.asarray(DriveTask().start_state(P))
    bad = x0.at[4].set(jnp.nan)
    speed = pd_speed_controller(P, 1.0)
    t_plan = jnp.asarray([0.0, 1.0])
    track = pd_tracking_controller(P, t_plan, jnp.stack([x0, x0]), jnp.asarray([[1.0, 40.0]]))
    for c, ff in ((speed, [0.0, P.m_b * P.g]), (track, [1.0, 40.0])):
        state = c.init(x0)
        _, u, info = c.step(state, x0, jnp.asarray(0.5))
        assert not bool(info.fallback) and bool(info.converged)
        _, u, info = c.step(state, bad, jnp.asarray(0.5))
        assert bool(info.fallback) and not bool(info.converged)
        np.testing.assert_allclose(u, ff, rtol=1e-12)
