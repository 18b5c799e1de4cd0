"""Controllers: the common interface, the paper's PD baseline, and MPC."""

from vlwip_jax.control.base import (Controller, StepInfo, clip_to_limits,
                                    pd_speed_controller, pd_tracking_controller)
from vlwip_jax.control.pd import pd_control, speed_reference

__all__ = ["Controller", "StepInfo", "clip_to_limits", "pd_control", "pd_speed_controller",
           "pd_tracking_controller", "speed_reference"]
