"""experiments.scenarios: the demo starts, and a request of no whole step."""

import numpy as np
import pytest

from vlwip_jax import default_params
from vlwip_jax.experiments import scenarios
from vlwip_jax.experiments.common import RequestError
from vlwip_jax.model.state import S

P = default_params()


def test_scenario_starts():
    drop = scenarios.SCENARIOS["drop"].start(P)
    tilted = scenarios.SCENARIOS["tilted"].start(P)
    assert drop[S.z] == pytest.approx(float(P.R_w) + scenarios.DROP_HEIGHT)
    assert tilted[S.theta] == scenarios.TILT_ANGLE and tilted[S.z] == pytest.approx(P.R_w)
    assert np.all(drop[S.xd:] == 0.0)


def test_a_duration_shorter_than_one_step_is_refused():
    with pytest.raises(RequestError, match="shorter than one step"):
        scenarios.simulate("drop", P, duration=1e-4, dt=1e-3)
