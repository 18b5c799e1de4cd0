"""Batched closed loops: a :class:`~vlwip_jax.control.Controller` plus MuJoCo
physics over a batch of episodes (trials x levels), on two physics paths.

* :func:`mjx_closed_loop` -- the whole batch as **one pure JAX function**
  (``jit(vmap(episode))``): controller and MJX physics stepped through the
  episode with ``lax.scan``, compiled once per (controller, model, batch size).
  The terrain of each episode is *data* (its heightfield, swapped into the MJX
  model per episode), not compiled in.
* :class:`RolloutLoop` -- the controller of the whole batch as **one jitted call
  per control step** (``jit(vmap(controller.step))``) and the physics in C
  MuJoCo through :mod:`mujoco.rollout` (one model per episode, so every episode
  can have its own heightfield; threads across the batch). On a CPU this is
  about 10x faster than MJX per physics step (``docs/benchmarks.md``); the
  paper-scale sweeps with the controllers in the loop, 2.7x (``docs/benchmarks.md``).

Both paths run the same per-episode logic (:func:`observe`, the controller,
:func:`_record`), so they differ only in the physics: MJX against C MuJoCo.
Their results agree statistically, not bit for bit (solver warm starts and
contact counts on heightfields differ, see :mod:`vlwip_jax.sim.mujoco_model`).

One control step ``k`` (``t_k = k * period``) of one episode:

1. observe: ``obs = s_k + sigma * n_j``, ``n_j ~ N(0, I_10)`` drawn from
   ``fold_in(key(seed), j)`` with ``j = k * substeps`` the physics step (the
   sensors are read once per physics step) -- an explicit per-episode seed,
   so the reading at a given physics step is the same for every controller,
   every batch composition and both paths;
2. control: ``controller.step(c, obs, t_k) -> (c, u_k, info)``, ``u_k`` held for
   ``substeps = period / timestep`` physics steps (zero-order hold); a
   controller with ``sense`` (an estimator) gets the readings after each of
   them but the last (``fold_in(key(seed), j)``, ``j = k * substeps + i``);
3. physics to ``s_{k+1}``; record: while the episode is alive, count the step,
   accumulate ``|thetad(s_{k+1})|``, keep ``s_{k+1}`` as the final state; when
   ``|theta(s_{k+1})| > fall_angle`` (or the state is non-finite) the episode
   terminates: its clock stops and its metrics freeze (the batch goes on; the
   fallen robot's physics keeps stepping, unrecorded).

States are the template's ``[x, z, phi, l, theta, xd, zd, phid, ld, thetad]``
(10,) [m, rad, m/s, rad/s]; controls ``[tau, f]`` [N m, N].
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from vlwip_jax.controller import Controller
from vlwip_jax.sim import mujoco_model as mm

__all__ = [
    "LoopConfig", "Episodes", "Outcome", "observe", "hold_period", "mjx_closed_loop", "RolloutLoop",
    "batch_sharding", "default_physics", "PHYSICS",
]

PHYSICS = ("rollout", "mjx")


def default_physics(backend: str | None = None) -> str:
    """``"rollout"`` (C MuJoCo, faster on a CPU) when JAX runs on the CPU,
    ``"mjx"`` on an accelerator."""
    backend = backend or jax.default_backend()
    return "rollout" if backend == "cpu" else "mjx"


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Timing of a batched closed loop.

    Attributes:
      episode: episode length [s]; the loop runs ``round(episode / period)``
        control steps.
      period: control period [s] (the controller's), a whole multiple of the
        model's timestep.
      timestep: physics step [s] (the model's ``opt.timestep``).
      fall_angle: ``|theta|`` [rad] beyond which an episode terminates;
        ``math.inf`` never terminates.
    """

    episode: float
    period: float
    timestep: float
    fall_angle: float = math.inf

    def __post_init__(self):
        if not (self.episode > 0 and self.period > 0 and self.timestep > 0):
            raise ValueError(f"episode, period and timestep must be positive, got {self}")
        if abs(self.substeps * self.timestep - self.period) > 1e-9 * self.period:
            raise ValueError(f"control period {self.period} s is not a whole multiple of the "
                             f"physics timestep {self.timestep} s")
        if not self.fall_angle > 0:
            raise ValueError(f"fall_angle must be positive, got {self.fall_angle}")

    @classmethod
    def for_model(cls, model: mujoco.MjModel, controller: Controller, episode: float,
                  fall_angle: float = math.inf) -> "LoopConfig":
        return cls(episode=float(episode), period=float(controller.period),
                   timestep=float(model.opt.timestep), fall_angle=float(fall_angle))

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return max(1, int(round(self.period / self.timestep)))

    @property
    def steps(self) -> int:
        """Control steps per episode."""
        return max(1, int(round(self.episode / self.period)))


class Episodes(NamedTuple):
    """Per-episode inputs, each with a leading batch axis ``B``.

    Attributes:
      state0: start state (B, 10).
      seed: observation-noise seed (B,) uint32 (``jax.random.key(seed)``).
      sigma: observation-noise standard deviation (B,) [state units].
      hfield: heightfield data of each episode's terrain (B, nrow * ncol)
        (values in [0, 1], :func:`~vlwip_jax.sim.mujoco_model.hfield_data`),
        or ``None`` for the model's own terrain.
    """

    state0: Any
    seed: Any
    sigma: Any
    hfield: Any = None

    @property
    def size(self) -> int:
        return int(np.shape(self.seed)[0])

    def take(self, index) -> "Episodes":
        """The episodes at ``index`` (NumPy indexing on the batch axis)."""
        return jax.tree.map(lambda a: np.asarray(a)[index], self)


class Outcome(NamedTuple):
    """What a closed loop records per episode (leading batch axis ``B``).

    Attributes:
      final_state: true state at the episode's end or at its termination (B, 10).
      steps: control steps completed before the end or termination (B,) int;
        episode duration = ``steps * period``.
      terminated: fell (``|theta| > fall_angle``) or non-finite (B,) bool.
      sum_abs_thetad: sum of ``|thetad|`` [rad/s] at the end of every recorded
        step (B,); mean = ``sum_abs_thetad / steps``.
      fallbacks: recorded steps whose control was a fallback (B,) int.
      unconverged: recorded steps whose controller solve did not converge (B,) int.
      iterations: controller iterations over the recorded steps (B,) int.
      rejected: sensor readings the controller rejected over the recorded
        steps (``StepInfo.rejected``) (B,) int.
    """

    final_state: Any
    steps: Any
    terminated: Any
    sum_abs_thetad: Any
    fallbacks: Any
    unconverged: Any
    iterations: Any
    rejected: Any = None


class _Carry(NamedTuple):
    cstate: Any  # controller state (pytree)
    alive: jax.Array  # () bool
    outcome: Outcome  # unbatched fields


# -- per-episode logic, shared by both paths ---------------------------------------

def observe(seed, j, sigma, state):
    """``state + sigma * n``, ``n ~ N(0, I)`` from ``fold_in(key(seed), j)``:
    the sensor reading at physics step ``j`` (10,)."""
    key = jax.random.fold_in(jax.random.key(seed), j)
    return state + sigma * jax.random.normal(key, state.shape, state.dtype)


def _init(controller: Controller, seed, sigma, state0):
    """Controller state from the (noisy) first observation, and an empty record."""
    state0 = jnp.asarray(state0)
    cstate = controller.init(observe(seed, 0, sigma, state0))
    zero_i = jnp.zeros((), jnp.int32)
    outcome = Outcome(final_state=state0, steps=zero_i, terminated=jnp.asarray(False),
                      sum_abs_thetad=jnp.zeros((), state0.dtype), fallbacks=zero_i,
                      unconverged=zero_i, iterations=zero_i, rejected=zero_i)
    return _Carry(cstate, jnp.asarray(True), outcome)


def _control(controller: Controller, carry: _Carry, k, seed, sigma, state, substeps: int = 1,
             count=True):
    """Control step ``k`` from the true ``state`` (10,) -> ``(carry, u (2,))``
    (the reading of physics step ``k * substeps``). A terminated episode keeps
    its controller state and counters; ``count`` False (the step after the
    episode's last) leaves the counters too."""
    obs = observe(seed, k * substeps, sigma, state)
    t = k * jnp.asarray(controller.period, state.dtype)
    cstate, u, info = controller.step(carry.cstate, obs, t)
    alive = carry.alive
    cstate = jax.tree.map(lambda new, old: jnp.where(alive, new, old), cstate, carry.cstate)
    alive = alive & count
    o = carry.outcome
    o = o._replace(
        fallbacks=o.fallbacks + (alive & info.fallback).astype(jnp.int32),
        unconverged=o.unconverged + (alive & ~info.converged).astype(jnp.int32),
        iterations=o.iterations + jnp.where(alive, info.iterations, 0).astype(jnp.int32),
        rejected=o.rejected + jnp.where(alive, info.rejected, 0).astype(jnp.int32),
    )
    u = jnp.where(jnp.all(jnp.isfinite(u)), u, jnp.zeros_like(u))
    return carry._replace(cstate=cstate, outcome=o), jnp.asarray(u, state.dtype)


def _sense(controller: Controller, carry: _Carry, j, seed, sigma, state, timestep: float):
    """The reading of physics step ``j`` (true ``state`` (10,)) to the
    controller's ``sense`` (a terminated episode's state is kept)."""
    if controller.sense is None:
        return carry
    obs = observe(seed, j, sigma, state)
    cstate = controller.sense(carry.cstate, obs, j * jnp.asarray(timestep, state.dtype))
    cstate = jax.tree.map(lambda new, old: jnp.where(carry.alive, new, old), cstate, carry.cstate)
    return carry._replace(cstate=cstate)


def hold_period(physics_step, data, c, k, substeps: int, sense=None):
    """Control period ``k`` of MJX physics with the control held:
    ``substeps`` calls of ``physics_step(data) -> data``; with ``sense(c, j,
    state) -> c`` the readings after each step but the last go to it
    (``state`` the template state (10,) after physics step ``j = k *
    substeps + i``). Returns ``(data, c)`` after the period."""
    if sense is None or substeps == 1:
        data, _ = jax.lax.scan(lambda x, _: (physics_step(x), None), data, None,
                               length=substeps)
        return data, c

    def sensed(dc, i):
        x, c = dc
        x = physics_step(x)
        return (x, sense(c, k * substeps + i, mm.template_from_mj(x.qpos, x.qvel))), None

    (data, c), _ = jax.lax.scan(sensed, (data, c), jnp.arange(1, substeps))
    return physics_step(data), c


def _record(carry: _Carry, state_next, fall_angle: float) -> _Carry:
    """Account the step that ended in ``state_next`` (10,), if still alive."""
    alive = carry.alive
    o = carry.outcome
    finite = jnp.all(jnp.isfinite(state_next))
    o = o._replace(
        final_state=jnp.where(alive, state_next, o.final_state),
        steps=o.steps + alive.astype(jnp.int32),
        sum_abs_thetad=o.sum_abs_thetad + jnp.where(alive & finite, jnp.abs(state_next[9]), 0.0),
    )
    fell = (jnp.abs(state_next[4]) > fall_angle) | ~finite
    alive = alive & ~fell
    return carry._replace(alive=alive, outcome=o._replace(terminated=~alive))


# -- sharding ---------------------------------------------------------------------------

def batch_sharding(devices: Sequence | None = None):
    """A ``NamedSharding`` splitting axis 0 across ``devices`` (default: all
    of ``jax.devices()``), or ``None`` for a single device."""
    devices = list(jax.devices() if devices is None else devices)
    if len(devices) <= 1:
        return None
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


def _put(tree, sharding):
    if sharding is None:
        return jax.tree.map(jnp.asarray, tree)
    return jax.device_put(jax.tree.map(jnp.asarray, tree), sharding)


def _check_batch(episodes: Episodes, sharding) -> None:
    b = episodes.size
    if b < 1:
        raise ValueError("an empty batch of episodes")
    if sharding is not None:
        n = len(sharding.mesh.devices.flat)
        if b % n:
            raise ValueError(f"batch of {b} episodes does not split over {n} devices; "
                             f"pad it to a multiple of {n}")


# -- the MJX path ---------------------------------------------------------------------

def mjx_closed_loop(controller: Controller, model: mujoco.MjModel, config: LoopConfig,
                    sharding=None):
    """The batched closed loop as one compiled JAX function (MJX physics).

    Args:
      controller: a :class:`Controller` (pure ``init``/``step``).
      model: the scene (``make_scene``); for heightfield scenes with
        different terrain per episode pass ``Episodes.hfield``. Use
        ``RobotGeometry(box_collision=False)`` on heightfields (box-heightfield
        pairs compile for minutes in MJX).
      config: :class:`LoopConfig` (its ``timestep`` must be the model's).
      sharding: from :func:`batch_sharding`, or ``None``.

    Returns:
      ``run(episodes: Episodes) -> Outcome`` (NumPy arrays, batch axis B).
      Compiled once per batch size and ``hfield`` presence; episodes must be
      a multiple of the device count when sharded.
    """
    from mujoco import mjx

    if abs(model.opt.timestep - config.timestep) > 1e-12:
        raise ValueError(f"config timestep {config.timestep} != model timestep {model.opt.timestep}")
    mx = mjx.put_model(model)
    d0 = mjx.put_data(model, mujoco.MjData(model))
    if sharding is not None:  # model and template data replicated on every device
        replicated = jax.sharding.NamedSharding(sharding.mesh, jax.sharding.PartitionSpec())
        mx, d0 = jax.tree.map(lambda a: jax.device_put(a, replicated) if isinstance(a, jax.Array) else a,
                              (mx, d0))
    substeps, steps, fall = config.substeps, config.steps, config.fall_angle
    timestep = config.timestep

    def episode(mx, d0, state0, seed, sigma, hfield):
        m = mx if hfield is None else mx.replace(hfield_data=hfield.astype(mx.hfield_data.dtype))
        qpos, qvel = mm.mj_from_template(state0)
        d = d0.replace(qpos=qpos.astype(d0.qpos.dtype), qvel=qvel.astype(d0.qvel.dtype))
        d = mjx.forward(m, d)  # contacts and derived quantities, in the types mjx.step keeps
        carry = _init(controller, seed, sigma, state0)

        def sense(c, j, state):
            return _sense(controller, c, j, seed, sigma, state, timestep)

        def body(loop, k):
            d, carry = loop
            state = mm.template_from_mj(d.qpos, d.qvel)
            carry, u = _control(controller, carry, k, seed, sigma, state, substeps)
            d = d.replace(ctrl=u.astype(d.ctrl.dtype))
            d, carry = hold_period(lambda x: mjx.step(m, x), d, carry, k, substeps, sense)
            carry = _record(carry, mm.template_from_mj(d.qpos, d.qvel), fall)
            return (d, carry), None

        (_, carry), _ = jax.lax.scan(body, (d, carry), jnp.arange(steps))
        return carry.outcome

    def batched(mx, d0, episodes: Episodes):
        in_axes = (None, None, 0, 0, 0, None if episodes.hfield is None else 0)
        return jax.vmap(episode, in_axes=in_axes)(mx, d0, *episodes)

    compiled = jax.jit(batched)

    def run(episodes: Episodes) -> Outcome:
        _check_batch(episodes, sharding)
        eps = Episodes(np.asarray(episodes.state0, float), np.asarray(episodes.seed, np.uint32),
                       np.asarray(episodes.sigma, float),
                       None if episodes.hfield is None else np.asarray(episodes.hfield, np.float32))
        out = compiled(mx, d0, _put(eps, sharding))
        return jax.tree.map(np.asarray, jax.block_until_ready(out))

    run.compiled = compiled  # for lower()/timing
    return run


# -- the C MuJoCo (mujoco.rollout) path -----------------------------------------------

def _with_hfield(model: mujoco.MjModel, hfield) -> mujoco.MjModel:
    m = copy.copy(model)
    m.hfield_data[:] = np.asarray(hfield, np.float32)
    return m


class RolloutLoop:
    """The batched closed loop with C MuJoCo physics (:mod:`mujoco.rollout`).

    Per control step: one jitted call of the batched controller (observe,
    control, record), then ``mujoco.rollout`` steps every episode's own model
    ``substeps`` physics steps across ``nthread`` threads. The controller's
    jitted functions are compiled once per batch size (reuse the loop across
    chunks of equal size).

    Each rollout call starts the constraint solver cold (``qacc_warmstart = 0``,
    explicit: the rollout API does not return the warm start), so an
    episode's result does not depend on the thread or batch it ran in.

    Args:
      controller: a :class:`Controller`.
      model: the scene; episodes with ``hfield`` get a copy each with that
        heightfield.
      config: :class:`LoopConfig`.
      nthread: rollout threads (default: ``os.cpu_count()``; 1 runs in the
        calling thread).
      sharding: from :func:`batch_sharding` (the controller's batch), or ``None``.
    """

    def __init__(self, controller: Controller, model: mujoco.MjModel, config: LoopConfig,
                 nthread: int | None = None, sharding=None):
        import os

        from mujoco import rollout as _rollout

        if abs(model.opt.timestep - config.timestep) > 1e-12:
            raise ValueError(f"config timestep {config.timestep} != model timestep {model.opt.timestep}")
        mm.check_layout(model)
        if model.na != 0:
            raise ValueError("models with actuator activations are not supported")
        self.model, self.config, self.controller, self.sharding = model, config, controller, sharding
        self.nthread = max(1, int(nthread or os.cpu_count() or 1))
        self._datas = [mujoco.MjData(model) for _ in range(self.nthread)]
        self._rollout = _rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self.nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        if self.nstate != 1 + model.nq + model.nv:
            raise ValueError(f"unexpected full-physics state size {self.nstate}")
        fall, steps, substeps = config.fall_angle, config.steps, config.substeps
        self._window = substeps if controller.sense is not None else 1
        timestep = config.timestep

        def init(seed, sigma, state0):
            carry = _init(controller, seed, sigma, state0)
            return _control(controller, carry, 0, seed, sigma, jnp.asarray(state0), substeps)

        def advance(carry, k, qpos, qvel, seed, sigma):
            # qpos, qvel: (window, nq), (window, nv) after each physics step
            # of control step k; all but the last go to ``sense``
            states = jax.vmap(mm.template_from_mj)(qpos, qvel)

            def sensed(c, i):
                return _sense(controller, c, k * substeps + i + 1, seed, sigma, states[i],
                              timestep), None

            carry, _ = jax.lax.scan(sensed, carry, jnp.arange(states.shape[0] - 1))
            carry = _record(carry, states[-1], fall)
            return _control(controller, carry, k + 1, seed, sigma, states[-1], substeps,
                            count=k + 1 < steps)

        self._init = jax.jit(jax.vmap(init))
        self._advance = jax.jit(jax.vmap(advance, in_axes=(0, None, 0, 0, 0, 0)))

    def close(self) -> None:
        self._rollout.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def run(self, episodes: Episodes, progress=None) -> Outcome:
        """Run a batch of episodes; returns the :class:`Outcome` (NumPy).

        ``progress``: optional ``callable(fraction)`` called about every 5% of
        the episode."""
        _check_batch(episodes, self.sharding)
        b, cfg, m = episodes.size, self.config, self.model
        if episodes.hfield is None:
            models = [m] * b
        else:
            models = [_with_hfield(m, h) for h in np.asarray(episodes.hfield)]
        state0 = np.asarray(episodes.state0, float)
        seed = _put(np.asarray(episodes.seed, np.uint32), self.sharding)
        sigma = _put(np.asarray(episodes.sigma, float), self.sharding)
        carry, u = self._init(seed, sigma, _put(state0, self.sharding))
        qpos, qvel = mm.mj_from_template(state0)
        physics = np.ascontiguousarray(np.concatenate([np.zeros((b, 1)), qpos, qvel], 1))
        controls = np.empty((b, cfg.substeps, m.nu))
        out = np.empty((b, cfg.substeps, self.nstate))
        warm = np.zeros((b, m.nv))
        nq = m.nq
        every = max(1, cfg.steps // 20)
        for k in range(cfg.steps):
            controls[:] = np.asarray(u)[:, None, :]
            self._rollout.rollout(models, self._datas, physics, controls, nstep=cfg.substeps,
                                  initial_warmstart=warm, state=out, skip_checks=True)
            physics = np.ascontiguousarray(out[:, -1])
            window = out[:, -self._window:]
            qp = _put(np.ascontiguousarray(window[..., 1:1 + nq]), self.sharding)
            qv = _put(np.ascontiguousarray(window[..., 1 + nq:]), self.sharding)
            carry, u = self._advance(carry, k, qp, qv, seed, sigma)
            if progress is not None and (k + 1) % every == 0:
                progress((k + 1) / cfg.steps)
        return jax.tree.map(np.asarray, jax.block_until_ready(carry.outcome))
