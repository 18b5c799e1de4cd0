"""Controllers: the paper's PD baseline, the state estimators, and the MPC.

Every controller is a :class:`vlwip_jax.controller.Controller`."""

from vlwip_jax.control.pd import (pd_control, pd_speed_controller, pd_tracking_controller,
                                  speed_reference)
from vlwip_jax.controller import Controller, StepInfo, clip_to_limits

__all__ = ["Controller", "StepInfo", "clip_to_limits", "pd_control", "pd_speed_controller",
           "pd_tracking_controller", "speed_reference"]
