"""Experiments: what the ``vlwip`` commands and the paper's reproduction run,
as library functions.

* :mod:`~vlwip_jax.experiments.scenarios` -- ``simulate``: PD demos in the
  JAX contact simulator;
* :mod:`~vlwip_jax.experiments.planning` -- ``plan``: build, solve, check and
  write a task's plan;
* :mod:`~vlwip_jax.experiments.episodes` -- ``mpc``: one closed-loop episode
  in C MuJoCo or MJX;
* :mod:`~vlwip_jax.experiments.sweeps` -- ``sweep``: the T4 sensor-noise and
  T5 rough-terrain sweeps.
"""

from vlwip_jax.experiments.common import PlanFailed, RequestError, check_writable
from vlwip_jax.experiments.sweeps import (KINDS, METRICS, SweepConfig, SweepError, make_config,
                                          make_controller, run_sweep)

__all__ = ["RequestError", "PlanFailed", "check_writable", "KINDS", "METRICS", "SweepConfig",
           "SweepError", "make_config", "make_controller", "run_sweep"]
