"""Controllers: the paper's PD baseline, the state estimators, the MPC engine
(:mod:`~vlwip_jax.control.mpc_engine`) and its task shells (drive:
:mod:`~vlwip_jax.control.mpc`, jump: :mod:`~vlwip_jax.control.jump_mpc`,
swing-up: :mod:`~vlwip_jax.control.swingup`), and the plan trackers (jump:
:mod:`~vlwip_jax.control.jump`, swing-up: :mod:`~vlwip_jax.control.swingup`).

Every controller is a :class:`vlwip_jax.controller.Controller`."""

from vlwip_jax.control.pd import (pd_control, pd_speed_controller, pd_tracking_controller,
                                  speed_reference)
from vlwip_jax.controller import Controller, StepInfo, clip_to_limits

__all__ = ["Controller", "StepInfo", "clip_to_limits", "pd_control", "pd_speed_controller",
           "pd_tracking_controller", "speed_reference"]
