"""XLA options for the solvers' programs, and the ``jit`` that applies them.

A plan's solve is compiled once and run a few times, so its compile time
weighs more than a few percent of its run time. On XLA:CPU (jaxlib 0.10)
the default code generator for fusions (the "fusion emitters") compiles the
solvers' programs in about 1.5-2x the time of the older elemental emitters,
for solves 2-8 % faster (T1, T2, T3: `docs/benchmarks.md`). The solvers
(:func:`~vlwip_jax.ocp.solve`, :func:`~vlwip_jax.ocp.solve_shooting`, the
continuation, :func:`~vlwip_jax.ocp.ilqr.ilqr`) are therefore jitted with
:func:`planner_jit`. It is no general gain (a tuning's episode gradient
compiled and ran slower with it), so the MPC steps, the simulators and the
tunings keep XLA's defaults. The option is XLA:CPU's; other backends are
not meant to act on it (not checked on a GPU).
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp

__all__ = ["PLANNER_COMPILER_OPTIONS", "planner_jit"]

PLANNER_COMPILER_OPTIONS: dict = {"xla_cpu_use_fusion_emitters": False}
"""XLA options for programs compiled once per plan."""


def _under_transformation(args, kwargs) -> bool:
    """Whether a call is being traced (inside ``jit``, ``grad``, ``vmap``,
    ``scan``, ``eval_shape``...): a traced argument, or a fresh constant that
    is itself a tracer (a call whose arguments are all closed over)."""
    leaves = jax.tree_util.tree_leaves((args, kwargs))
    return (any(isinstance(leaf, jax.core.Tracer) for leaf in leaves)
            or isinstance(jnp.zeros(()), jax.core.Tracer))


def planner_jit(fun: Callable | None = None, **jit_kwargs) -> Callable:
    """``jax.jit(fun, **jit_kwargs)``, compiled with :data:`PLANNER_COMPILER_OPTIONS`
    when called outside any transformation. Inside one (another ``jit``, a
    ``vmap``, a ``grad``) it is the plain ``jit``: JAX accepts compiler
    options on the outermost ``jit`` only, whose options then apply.
    ``planner_jit(**jit_kwargs)`` is the decorator form.

    ``.lower`` and ``.eval_shape`` are the top-level ``jit``'s: a
    ``f.lower(*args).compile()`` (e.g. on another thread: XLA compiles
    without the GIL) or a ``f.eval_shape(*args)`` is reused by the call
    ``f(*args)`` that follows it."""
    if fun is None:
        return functools.partial(planner_jit, **jit_kwargs)
    top = jax.jit(fun, compiler_options=PLANNER_COMPILER_OPTIONS, **jit_kwargs)
    nested = jax.jit(fun, **jit_kwargs)

    @functools.wraps(fun)
    def call(*args, **kwargs):
        return (nested if _under_transformation(args, kwargs) else top)(*args, **kwargs)

    call.lower, call.eval_shape = top.lower, top.eval_shape
    return call
