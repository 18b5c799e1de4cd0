"""Tests run in float64: the physics checks compare against tolerances of 1e-6."""

import jax

jax.config.update("jax_enable_x64", True)
