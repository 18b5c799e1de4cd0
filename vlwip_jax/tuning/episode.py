"""A differentiable closed-loop episode in the JAX contact simulator.

One episode: a :class:`~vlwip_jax.control.Controller` stepped at its control
period, the contact simulator (:func:`vlwip_jax.sim.step`, model
``"contact"``) at its physics step ``dt`` in between (zero-order hold), the
sensors read once per physics step with noise ``sigma * N(0, I_10)`` from
``fold_in(key, j)`` (``j`` the physics step; the convention of
:func:`vlwip_jax.sim.batched.observe`). Everything is one ``lax.scan``; the
episode keeps running sums in its carry (:class:`Record`), never the
trajectory, and the scan is cut into segments of ``segment_steps`` control
steps, each rematerialised (``jax.checkpoint``) on the backward pass: memory
is one carry per segment plus one segment's residuals.

``truncate_segments = m`` cuts the gradient through the state (the robot's
and the controller's) every ``m`` segments (truncated backprop through
time); ``None`` keeps it whole.

Shapes: states (10,) ``[x, z, phi, l, theta, xd, zd, phid, ld, thetad]`` [m,
rad, m/s, rad/s], controls (2,) ``[tau, f]`` [N m, N]; vmap
:func:`run_episode` over :class:`EpisodeData` for a batch.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from vlwip_jax.model.contact import ContactParams
from vlwip_jax.controller import Controller
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S
from vlwip_jax.sim import SimConfig, clip_controls, step as physics_step
from vlwip_jax.tasks import PHYSICS_STEP, TerrainSweep

__all__ = ["EpisodeConfig", "EpisodeData", "Record", "run_episode", "smooth_abs", "fall_excess"]


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """Static settings of a differentiable episode (hashable).

    Attributes:
      duration: episode length [s].
      dt: physics step [s] (the closed loops').
      segment_steps: control steps per rematerialised segment.
      truncate_segments: cut the gradient through the state every this many
        segments (``None``: never).
      fall_angle: ``|theta|`` [rad] counted as a fall (the sweeps').
      fall_threshold: ``|theta|`` [rad] where the smooth fall cost starts.
      fall_width: softness of the fall cost [rad].
      body_inertia: the simulated body's own pitch inertia [kg m^2] (0: the
        template's point mass, the controllers' model; the C MuJoCo scene's
        box is :func:`vlwip_jax.sim.mujoco_model.body_pitch_inertia`).
      contact_sweeps: Gauss-Seidel sweeps of the contact impulses
        (:func:`vlwip_jax.model.contact.impulses`).
    """

    duration: float = 5.0
    dt: float = PHYSICS_STEP
    segment_steps: int = 100
    truncate_segments: int | None = None
    fall_angle: float = TerrainSweep.fall_angle
    fall_threshold: float = 0.6
    fall_width: float = 0.05
    body_inertia: float = 0.0
    contact_sweeps: int = 1

    def substeps(self, controller: Controller) -> int:
        n = int(round(controller.period / self.dt))
        if n < 1 or abs(n * self.dt - controller.period) > 1e-9 * controller.period:
            raise ValueError(f"control period {controller.period} s is not a whole multiple of "
                             f"the physics step dt = {self.dt} s")
        return n

    def control_steps(self, controller: Controller) -> int:
        """Control steps per episode, rounded up to whole segments."""
        n = max(1, int(round(self.duration / controller.period)))
        return -(-n // self.segment_steps) * self.segment_steps

    def validate(self) -> "EpisodeConfig":
        if not (self.duration > 0 and self.dt > 0):
            raise ValueError(f"duration and dt must be positive, got {self.duration!r}, {self.dt!r}")
        if not (isinstance(self.segment_steps, int) and self.segment_steps >= 1):
            raise ValueError(f"segment_steps must be an int >= 1, got {self.segment_steps!r}")
        if self.truncate_segments is not None and not (
                isinstance(self.truncate_segments, int) and self.truncate_segments >= 1):
            raise ValueError(f"truncate_segments must be None or an int >= 1, "
                             f"got {self.truncate_segments!r}")
        return self


class EpisodeData(NamedTuple):
    """Per-episode inputs (add a leading batch axis to vmap).

    Attributes:
      state0: start state (10,).
      key: observation-noise key (a ``jax.random.key``).
      sigma: observation-noise standard deviation () [state units].
      terrain: a terrain pytree (:mod:`vlwip_jax.model.terrain`).
    """

    state0: jax.Array
    key: jax.Array
    sigma: jax.Array
    terrain: Any


class Record(NamedTuple):
    """Running sums of an episode (per control step, true state after it).

    Attributes:
      final_state: state at the episode's end (10,).
      sum_thetad2: sum of ``thetad^2`` [rad^2/s^2].
      sum_xd, sum_xd2: sums of ``xd`` [m/s] and ``xd^2`` [m^2/s^2] (speed tracking).
      sum_abs_thetad_alive: sum of ``|thetad|`` over steps before a fall (the
        sweeps' metric) [rad/s].
      fall_cost: sum of ``width * softplus((|theta| - threshold) / width)`` [rad].
      alive_steps: steps before the first fall (); ``fell``: () bool.
      fall_state: state at the first fall, or the final one if none (10,).
      steps: control steps run ().
      fallbacks: control steps whose controller fell back (``StepInfo.fallback``:
        an MPC step that applied its last plan's policy) ().
    """

    final_state: jax.Array
    sum_thetad2: jax.Array
    sum_xd: jax.Array
    sum_xd2: jax.Array
    sum_abs_thetad_alive: jax.Array
    fall_cost: jax.Array
    alive_steps: jax.Array
    fell: jax.Array
    fall_state: jax.Array
    steps: jax.Array
    fallbacks: jax.Array


def smooth_abs(x, eps=1e-3):
    """``sqrt(x^2 + eps^2)``: ``|x|`` with a finite gradient at 0."""
    return jnp.sqrt(x * x + eps * eps)


def fall_excess(theta, config: EpisodeConfig):
    """Smooth ``max(|theta| - threshold, 0)`` [rad]."""
    w = config.fall_width
    return w * jax.nn.softplus((smooth_abs(theta) - config.fall_threshold) / w)


def _observe(key, j, sigma, state):
    noise = jax.random.normal(jax.random.fold_in(key, j), state.shape, state.dtype)
    return state + sigma * noise


def run_episode(controller: Controller, robot: VLWIPParams, data: EpisodeData,
                config: EpisodeConfig = EpisodeConfig(),
                contact: ContactParams | None = None, record_steps=None) -> Record:
    """Run one episode; returns its :class:`Record` (differentiable in any
    array the ``controller`` closes over, e.g. its gains). ``record_steps``
    (an int, may be traced): record only the first that many control steps
    (a shorter horizon without recompiling; the rest is still simulated)."""
    config = config.validate()
    contact = ContactParams() if contact is None else contact
    sim = SimConfig(dt=config.dt, substeps=1, model="contact",
                    body_inertia=config.body_inertia,
                    contact_sweeps=config.contact_sweeps).validate()
    substeps = config.substeps(controller)
    n_steps = config.control_steps(controller)
    n_seg = n_steps // config.segment_steps
    state0 = jnp.asarray(data.state0)
    dtype = state0.dtype
    period = jnp.asarray(controller.period, dtype)

    def control_step(carry, k):
        state, cstate, rec = carry
        obs = _observe(data.key, k * substeps, data.sigma, state)
        cstate, u, info = controller.step(cstate, obs, k * period)
        u = clip_controls(robot, jnp.asarray(u, dtype))

        def physics(c, i):
            s, cs = c
            s = physics_step(robot, data.terrain, s, u, sim, contact)[0]
            if controller.sense is not None:
                j = k * substeps + i + 1
                sensed = controller.sense(cs, _observe(data.key, j, data.sigma, s), j * config.dt)
                cs = jax.tree.map(lambda a, b: jnp.where(i < substeps - 1, a, b), sensed, cs)
            return (s, cs), None

        (state, cstate), _ = jax.lax.scan(physics, (state, cstate), jnp.arange(substeps))
        theta, thetad = state[S.theta], state[S.thetad]
        alive = ~rec.fell
        fell_now = alive & (jnp.abs(theta) > config.fall_angle)
        new = Record(
            final_state=state,
            sum_thetad2=rec.sum_thetad2 + thetad**2,
            sum_xd=rec.sum_xd + state[S.xd],
            sum_xd2=rec.sum_xd2 + state[S.xd] ** 2,
            sum_abs_thetad_alive=rec.sum_abs_thetad_alive
            + jnp.where(alive, jax.lax.stop_gradient(jnp.abs(thetad)), 0.0),
            fall_cost=rec.fall_cost + fall_excess(theta, config),
            alive_steps=rec.alive_steps + alive.astype(jnp.int32),
            fell=rec.fell | fell_now,
            fall_state=jnp.where(alive, jax.lax.stop_gradient(state), rec.fall_state),
            steps=rec.steps + 1,
            fallbacks=rec.fallbacks + jnp.asarray(info.fallback, jnp.int32),
        )
        if record_steps is not None:
            on = k < record_steps
            new = jax.tree.map(lambda a, b: jnp.where(on, a, b), new, rec)
        return (state, cstate, new), None

    @jax.checkpoint
    def segment(carry, ks):
        return jax.lax.scan(control_step, carry, ks)[0]

    def outer(carry, seg):
        if config.truncate_segments is not None:
            # the controller's state too (an MPC's plan and estimate carry the
            # past as much as the robot's state does; the PD's holds no gains)
            state, cstate, rec = carry
            cut = (seg % config.truncate_segments) == 0
            state, cstate = jax.tree.map(lambda a: jnp.where(cut, jax.lax.stop_gradient(a), a),
                                         (state, cstate))
            carry = (state, cstate, rec)
        ks = seg * config.segment_steps + jnp.arange(config.segment_steps)
        return segment(carry, ks), None

    zero = jnp.zeros((), dtype)
    none = jnp.zeros((), jnp.int32)
    rec0 = Record(state0, zero, zero, zero, zero, zero, none, jnp.asarray(False), state0, none,
                  none)
    cstate0 = controller.init(_observe(data.key, 0, data.sigma, state0))
    (_, _, rec), _ = jax.lax.scan(outer, (state0, cstate0, rec0), jnp.arange(n_seg))
    return rec
