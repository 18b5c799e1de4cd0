"""The trajectory-optimisation tests run in float64 (see vlwip_jax.ocp.problem)."""

import jax

jax.config.update("jax_enable_x64", True)
