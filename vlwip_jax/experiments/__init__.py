"""Experiments: the paper's robustness sweeps (T4 sensor noise, T5 rough terrain)."""

from vlwip_jax.experiments.sweeps import (KINDS, METRICS, SweepConfig, SweepError, make_config,
                                          make_controller, run_sweep)

__all__ = ["KINDS", "METRICS", "SweepConfig", "SweepError", "make_config", "make_controller",
           "run_sweep"]
