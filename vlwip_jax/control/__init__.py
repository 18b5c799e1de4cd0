"""Controllers: the paper's PD baseline (MPC arrives with the MPC issue)."""

from vlwip_jax.control.pd import pd_control, speed_reference

__all__ = ["pd_control", "speed_reference"]
