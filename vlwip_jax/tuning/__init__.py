"""Tuning controllers by gradient descent through closed-loop episodes in the
JAX contact simulator (``vlwip tune``; results in ``docs/tuning.md``).

Modules: :mod:`~vlwip_jax.tuning.episode` (the differentiable closed loop),
:mod:`~vlwip_jax.tuning.losses`, :mod:`~vlwip_jax.tuning.gains` (log-gain
parameterisation), :mod:`~vlwip_jax.tuning.tasks` (training batches),
:mod:`~vlwip_jax.tuning.objective`, :mod:`~vlwip_jax.tuning.loop` (optax,
checkpoints), :mod:`~vlwip_jax.tuning.settings` (every default),
:mod:`~vlwip_jax.tuning.controllers` (tuned gains for the sweeps),
:mod:`~vlwip_jax.tuning.outputs` (what a tuning writes); the command is
:mod:`vlwip_jax.cli.tune` (``vlwip tune``).
"""
