"""The training tasks: T5 (terrain) and T4 (noise) as batches of
:class:`~vlwip_jax.tuning.episode.EpisodeData` and controller factories.

Training seeds are ``first_seed .. first_seed + n - 1`` (1000+ by default,
never the sweeps' 0-19). Episode ``i`` gets level ``levels[i % len(levels)]``
(T5: terrain height H [m], ``perlin(key(seed), H)`` as in the sweeps; T4:
noise sigma on flat ground) and noise key ``key(seed)``.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model import terrain as terrain_lib
from vlwip_jax.control.mpc import sweep_controller
from vlwip_jax.control.pd import pd_speed_controller, pd_tracking_controller
from vlwip_jax.controller import Controller
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.tasks import DriveTask, PDGains, TerrainSweep
from vlwip_jax.tuning.episode import EpisodeData

__all__ = ["TASKS", "terrain_of", "make_batch", "pd_factory", "mpc_factory",
           "controller_factory"]

TASKS = ("terrain", "noise")


def terrain_of(seed: int, height: float):
    """The T5 terrain of ``seed`` at height ``height`` [m] (the sweeps' Perlin)."""
    ts = TerrainSweep()
    return terrain_lib.perlin(jax.random.key(seed), height, wavelength=ts.wavelength,
                              octaves=ts.octaves, persistence=ts.persistence,
                              flat_until=ts.flat_until)


def make_batch(task: str, robot: VLWIPParams, seeds, levels) -> EpisodeData:
    """A batch (B,) of episodes, ``B = len(seeds)``; ``levels`` cycled over it."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("a batch needs at least one seed")
    lv = [float(levels[i % len(levels)]) for i in range(len(seeds))]
    b = len(seeds)
    start = jnp.asarray(np.tile(DriveTask().start_state(robot), (b, 1)))
    keys = jax.vmap(jax.random.key)(jnp.asarray(seeds, jnp.uint32))
    if task == "terrain":
        terrains = jax.vmap(lambda s, h: terrain_of(s, h))(jnp.asarray(seeds, jnp.uint32),
                                                          jnp.asarray(lv))
        return EpisodeData(start, keys, jnp.zeros(b), terrains)
    flat = terrain_lib.Flat(level=jnp.zeros(b))
    return EpisodeData(start, keys, jnp.asarray(lv), flat)


def pd_factory(task: str, robot: VLWIPParams, plan=None, period: float = 1e-3
               ) -> Callable[[PDGains], Controller]:
    """``gains -> Controller``: the sweeps' PD for ``task`` (T5 speed PD; T4
    tracking PD of the T1 ``plan = (t, states, controls)``)."""
    if task == "terrain":
        speed = TerrainSweep().target_speed
        return lambda gains: pd_speed_controller(robot, speed, gains, period=period)
    if task == "noise":
        if plan is None:
            raise ValueError("the T4 PD needs the T1 plan (t, states, controls)")
        t, states, controls = (jnp.asarray(a) for a in plan)
        return lambda gains: pd_tracking_controller(robot, t, states, controls, gains, period=period)
    raise ValueError(f"task must be one of {TASKS}, got {task!r}")


def mpc_factory(task: str, robot: VLWIPParams, period: float = 1e-2
                ) -> Callable[[dict], Controller]:
    """``weights -> Controller``: the sweeps' MPC for ``task`` (T5 speed
    tracking, T4 goal tracking, :func:`vlwip_jax.control.mpc.sweep_controller`)
    with its tracking weights as data (a dict, may be traced)."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    return lambda weights: sweep_controller(task, robot, period=period, tracking_weights=weights)


def controller_factory(controller: str, task: str, robot: VLWIPParams, plan=None,
                       pd_period: float = 1e-3, mpc_period: float = 1e-2
                       ) -> Callable[[dict], Controller]:
    """``values -> Controller`` for the :class:`~vlwip_jax.tuning.parameters.Tunable`
    of ``controller`` (``"pd"``: the six gains by name; ``"mpc"``: the tracking weights)."""
    if controller == "pd":
        pd = pd_factory(task, robot, plan, period=pd_period)
        return lambda values: pd(PDGains(**values))
    if controller == "mpc":
        return mpc_factory(task, robot, period=mpc_period)
    raise ValueError(f"controller must be 'pd' or 'mpc', got {controller!r}")
