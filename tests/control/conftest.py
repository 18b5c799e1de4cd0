"""The converged T3 plan, solved once per session (continuation, 1-3 min on a
loaded CPU) for the jump tracker's and the jump MPC's closed-loop tests."""

import pytest

from vlwip_jax.control.jump import jump_plan
from vlwip_jax.model.params import default_params
from vlwip_jax.tasks import JumpTask


@pytest.fixture(scope="session")
def jump_t3_plan():
    return jump_plan(default_params(), JumpTask())
