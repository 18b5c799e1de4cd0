"""The controller interface: the flat-state form of a controller."""

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.controller import Controller, StepInfo, flat_controller


def _counting_controller():
    """A controller with float, int and bool leaves and a ``sense``."""

    def init(obs):
        return {"mean": obs, "count": jnp.zeros((), jnp.int32), "seen": jnp.asarray(False),
                "history": jnp.zeros((3, 2))}

    def step(s, obs, t):
        u = jnp.stack([s["mean"][0] + t, s["count"].astype(obs.dtype)])
        new = {"mean": 0.5 * (s["mean"] + obs), "count": s["count"] + 1,
               "seen": s["seen"] | (obs[0] > 1.0), "history": jnp.roll(s["history"], 1, 0)
               .at[0].set(u)}
        info = StepInfo(converged=jnp.asarray(True), fallback=jnp.asarray(False),
                        iterations=s["count"])
        return new, u, info

    def sense(s, obs, t):
        return {**s, "mean": 0.9 * s["mean"] + 0.1 * obs}

    return Controller(init=init, step=step, period=0.01, name="count", sense=sense)


def test_flat_controller_matches_the_pytree_controller_step_for_step():
    c = _counting_controller()
    rng = np.random.default_rng(0)
    obs = [jnp.asarray(rng.normal(size=10) * 2.0) for _ in range(6)]
    tree = c.init(obs[0])
    flat = flat_controller(c, tree)
    assert flat.state.ndim == 1
    f = flat.state
    step, sense = jax.jit(flat.step), jax.jit(flat.sense)
    for k, o in enumerate(obs):
        t = jnp.asarray(0.01 * k)
        tree, u, info = c.step(tree, o, t)
        f, uf, infof = step(f, o, t)
        np.testing.assert_allclose(u, uf, rtol=1e-12, atol=1e-12)
        assert int(info.iterations) == int(infof.iterations) == k
        tree, f = c.sense(tree, o, t), sense(f, o, t)
    back = flat.unflatten(f)
    for key in tree:
        np.testing.assert_allclose(back[key], tree[key], rtol=1e-12, atol=1e-12)
        assert back[key].dtype == tree[key].dtype
    assert int(back["count"]) == len(obs)
    assert bool(back["seen"]) == bool(tree["seen"])


def test_flat_controller_without_sense_has_none():
    c = _counting_controller()._replace(sense=None)
    assert flat_controller(c, c.init(jnp.zeros(10))).sense is None
