"""Whether T2's body can lift off its support (vlwip_jax.tasks.swingup_capability):
the paper's start against the closed-form limits of the pitch equation."""

import math

import pytest

from vlwip_jax import tasks
from vlwip_jax.model.params import default_params

P = default_params()
TASK = tasks.SwingUpTask()


def test_the_papers_start_is_infeasible_and_a_larger_motor_would_not_help():
    """At theta = -pi/2 (leg horizontal) only the motor lifts the body:
    thetadd_max = (tau_max - m_b g l) / (m_b l^2), best at l = l_min, and the
    torque needed is m_b g l_min = 12.26 N m > 10 N m. With any torque,
    lifting inside the friction cone leaves the leg collapsing: the best ldd
    is about 1.4 mu m_t g - 1.2 m_b g l_min / R_w < 0."""
    for tau_max in (10.0, 11.0):
        q = P.replace(tau_max=tau_max)
        cap = tasks.liftoff_capability(q, -math.pi / 2)
        l = float(q.l_min)
        expected = (tau_max - float(q.m_b * q.g) * l) / (float(q.m_b) * l * l)
        assert cap["thetadd_max"] == pytest.approx(expected, abs=1e-9)
        assert cap["thetadd_max"] < 0.0
        assert cap["tau_needed"] == pytest.approx(float(q.m_b * q.g * q.l_min), rel=1e-9)
    for tau_max in (10.0, 100.0):
        cap = tasks.liftoff_capability(P.replace(tau_max=tau_max), -math.pi / 2)
        approx = (1.4 * float(P.mu * P.m_t * P.g)
                  - 1.2 * float(P.m_b * P.g * P.l_min) / float(P.R_w))
        assert cap["ldd_best"] < 0.0 and cap["ldd_best"] == pytest.approx(approx, abs=0.5)
    # tilted 0.4 rad above the horizontal the body can lift
    assert tasks.liftoff_capability(P, TASK.theta0)["thetadd_max"] > 0.0
