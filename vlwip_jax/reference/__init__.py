"""Reference implementations with third-party solvers (optional extras).

Nothing in the rest of :mod:`vlwip_jax` imports this package; it needs the
``reference`` extra (``pip install vlwip_jax[reference]``, i.e. CasADi).
"""
