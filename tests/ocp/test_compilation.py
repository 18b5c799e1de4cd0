"""planner_jit: the solvers' compile options at top level, a plain jit inside
transformations (JAX refuses compiler options on a nested jit)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.ocp.compilation import PLANNER_COMPILER_OPTIONS, planner_jit


@planner_jit(static_argnames=("power",))
def _f(x, power=2):
    return jnp.sum(jnp.sin(x) ** power)


def _reference(x, power=2):
    return np.sum(np.sin(np.asarray(x, np.float64)) ** power)


X = jnp.linspace(0.0, 1.0, 5)


def test_top_level_call_matches_the_function():
    assert float(_f(X)) == pytest.approx(_reference(X), rel=1e-6)
    assert float(_f(X, power=3)) == pytest.approx(_reference(X, 3), rel=1e-6)


@pytest.mark.parametrize("name, call", [
    ("jit", lambda: jax.jit(_f)(X)),
    ("closure under jit", lambda: jax.jit(lambda: _f(X))()),
    ("eval_shape", lambda: jax.eval_shape(lambda: _f(X))),
    ("vmap", lambda: jax.vmap(_f)(jnp.stack([X, 2 * X]))),
    ("grad", lambda: jax.grad(_f)(X)),
    ("scan", lambda: jax.lax.scan(lambda c, _: (c + _f(X), None), 0.0, None, length=2)[0]),
])
def test_nested_calls_are_accepted(name, call):
    out = call()  # a jit with compiler options nested in a trace raises ValueError
    if name == "grad":
        expected = 2 * np.sin(np.asarray(X)) * np.cos(np.asarray(X))
        np.testing.assert_allclose(out, expected, rtol=1e-6)
    elif name == "vmap":
        np.testing.assert_allclose(out, [_reference(X), _reference(2 * X)], rtol=1e-6)


def test_the_options_are_ones_xla_accepts():
    # an unknown option would fail here, at compile time
    compiled = jax.jit(lambda x: x * 2, compiler_options=PLANNER_COMPILER_OPTIONS).lower(X).compile()
    np.testing.assert_allclose(compiled(X), 2 * X)


def test_ahead_of_time_compile_and_eval_shape_are_reused_by_the_call():
    traces, compiles = [], []

    @planner_jit
    def g(x):
        traces.append(1)
        return jnp.cos(x) * 3.0

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(duration)

    x = jnp.linspace(0.0, 2.0, 7)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        assert g.eval_shape(x).shape == (7,)
        g.lower(jax.ShapeDtypeStruct(x.shape, x.dtype)).compile()
        assert len(traces) == 1 and len(compiles) == 1
        np.testing.assert_allclose(g(x), 3.0 * np.cos(np.asarray(x)), rtol=1e-6)
        assert len(traces) == 1 and len(compiles) == 1  # neither traced nor compiled again
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
