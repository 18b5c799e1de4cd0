"""Single-episode closed loops: any :class:`~vlwip_jax.controller.Controller`
driving the MuJoCo robot, in C MuJoCo or in MJX.

One control step ``k`` (``t_k = k * period``):

1. observe: ``obs_k = s_k + sigma * n_j``, ``n_j ~ N(0, I_10)`` from
   ``fold_in(key(seed), j)``, ``j = k * substeps`` the physics step (the
   convention of :mod:`vlwip_jax.sim.batched`: the sensors are read once per
   physics step, so a reading is the same for every controller and both
   simulators), ``s_k`` the template state of the simulated robot
   (:func:`vlwip_jax.sim.mujoco_model.qpos_to_state`);
2. control: ``controller.step(c, obs_k, t_k) -> (c, u_k, info)``;
3. physics: ``u_k`` held (zero-order hold) for ``substeps = period /
   timestep`` MuJoCo steps; a controller with ``sense`` gets the reading
   after each of them but the last.

Faults: ``faults``, a sequence of :class:`ReadingFault`, overwrites chosen
components of chosen readings (NaN, inf or any value, for an explicit time
window) before the controller sees them: how gating and recovery are tested
(``docs/reliability.md``); in MJX they are arrays indexed by the reading
(:func:`fault_arrays`), inside the compiled loop.

* :func:`run_mujoco` -- a Python loop over the control steps with
  ``mujoco.mj_step`` in between; the controller step is jitted once and the
  wall time from observation to applied control is recorded per step (the
  MPC rate). It also logs MuJoCo's own contact forces
  (:func:`contact_reading`, ``mj_contactForce``) after every physics step.
* :func:`run_mjx` -- the whole episode as one jitted ``lax.scan`` (controller
  and ``mjx.step``); :func:`mjx_episode` is the pure function underneath
  (vmap-able over start states, seeds and noise levels).

The simulated robot is whatever ``model`` is (by default
:func:`vlwip_jax.sim.mujoco_model.make_scene` has the real box inertia: the
template mismatch the MPC must absorb).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from vlwip_jax.controller import Controller, flat_controller
from vlwip_jax.model.state import S
from vlwip_jax.sim import mujoco_model as mm
# one noise model for single and batched episodes (same seeds, same draws)
from vlwip_jax.sim.batched import hold_period, observe

__all__ = ["Episode", "ReadingFault", "Push", "faulty_readings", "fault_arrays", "ContactReading", "contact_reading",
           "observe", "substeps_of", "settled_state",
           "run_mujoco", "run_mjx", "mjx_episode", "goal_error", "drive_success",
           "DRIVE_GOAL_COMPONENTS", "rate_stats", "summarize", "write_outputs", "STATE_NAMES"]

DRIVE_GOAL_COMPONENTS = (0, 4, 5, 8, 9)  # x, theta, xd, ld, thetad (T4's metric)


class Episode(NamedTuple):
    """One closed-loop episode with ``S`` control steps (NumPy arrays).

    Attributes:
      t: (S+1,) times of the control steps and the end [s].
      states: (S+1, 10) true template state ``[q, qd]`` of the simulated robot
        at those times.
      controls: (S, 2) applied ``[tau, f]`` [N m, N] (held over each step).
      observations: (S, 10) what the controller saw.
      converged, fallback: (S,) bool, from the controller's ``StepInfo``.
      iterations: (S,) int.
      step_time: (S,) wall time of each controller step [s], observation to
        applied control (NaN for MJX, where the whole episode is one call).
      sim: ``"mujoco"`` or ``"mjx"``.
      wheel_force: (S, 2) world-frame ground force ``[F_x, F_z]`` on the
        wheel [N], mean over the physics steps of each control step (MuJoCo's
        own, :func:`contact_reading`); ``None`` where not logged (MJX).
      support_force: (S, 2) the same on the rest of the robot (the body's
        second set of wheels, and the box if it collides); ``None`` for MJX.
      wheel_penetration: (S,) deepest wheel penetration ``max(0, -dist)`` [m]
        over each control step; ``None`` for MJX.
      rejected: (S,) int, readings the controller rejected per step
        (``StepInfo.rejected``).
      corrupted: (S,) int, readings a :class:`ReadingFault` overwrote per
        step (those the controller was given: the step's and the sensed).
    """

    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    observations: np.ndarray
    converged: np.ndarray
    fallback: np.ndarray
    iterations: np.ndarray
    step_time: np.ndarray
    sim: str
    wheel_force: np.ndarray | None = None
    support_force: np.ndarray | None = None
    wheel_penetration: np.ndarray | None = None
    rejected: np.ndarray | None = None
    corrupted: np.ndarray | None = None


class ReadingFault(NamedTuple):
    """Corrupt sensor readings: component ``component`` of ``[q, qd]`` (an
    index, e.g. ``S.x``) reads ``value`` (any float: NaN, inf, 1e6) in every
    reading from time ``t`` [s] on for ``duration`` [s]; 0: the one reading
    at ``t`` (rounded to the physics step)."""

    t: float
    component: int
    value: float
    duration: float = 0.0


def faulty_readings(faults, timestep: float) -> dict[int, list[tuple[int, float]]]:
    """``{physics step j: [(component, value), ...]}`` of the readings that
    ``faults`` (:class:`ReadingFault`) overwrite (readings are taken at
    ``j * timestep``); ``ValueError`` naming a malformed fault."""
    out: dict[int, list[tuple[int, float]]] = {}
    for fault in faults:
        fault = ReadingFault(*fault)
        if not (isinstance(fault.component, (int, np.integer)) and 0 <= fault.component < len(S)):
            raise ValueError(f"fault component must be an index into [q, qd] (0..{len(S) - 1}), "
                             f"got {fault.component!r}")
        if not (np.isfinite(fault.t) and fault.t >= 0 and np.isfinite(fault.duration)
                and fault.duration >= 0):
            raise ValueError(f"fault time and duration must be finite and >= 0, got "
                             f"t={fault.t!r}, duration={fault.duration!r}")
        j0 = int(round(fault.t / timestep))
        n = max(1, int(round(fault.duration / timestep)))
        for j in range(j0, j0 + n):
            out.setdefault(j, []).append((int(fault.component), float(fault.value)))
    return out


def fault_arrays(faults, timestep: float, readings: int) -> tuple[np.ndarray, np.ndarray]:
    """``(mask (N, 10) bool, values (N, 10))`` of :func:`faulty_readings`
    for the readings ``j = 0 .. N-1`` (``N = readings``): reading ``j``'s
    component ``i`` reads ``values[j, i]`` where ``mask[j, i]`` (the form a
    compiled loop indexes by step; faults beyond the episode are dropped)."""
    mask = np.zeros((readings, len(S)), bool)
    values = np.zeros((readings, len(S)))
    for j, items in faulty_readings(faults, timestep).items():
        if j < readings:
            for component, value in items:
                mask[j, component], values[j, component] = True, value
    return mask, values


def _corrupt(obs, faults_at):
    """``obs`` with the faults of its reading applied (a NumPy copy), or as is."""
    if not faults_at:
        return obs
    bad = np.array(obs, float)
    for component, value in faults_at:
        bad[component] = value
    return jnp.asarray(bad, obs.dtype)


class Push(NamedTuple):
    """An external force on the robot's body (MuJoCo's ``xfrc_applied``): a push.

    Attributes:
      start: when it begins [s] (episode time).
      duration: how long it lasts [s]; it acts on every physics step that
        starts in ``[start, start + duration)``.
      force: ``(F_x, F_z)`` world-frame force on the body's centre of mass [N].
      body: the MuJoCo body pushed (``"base"``: the body box).
    """

    start: float
    duration: float
    force: tuple
    body: str = "base"

    def wrench(self, t: float) -> np.ndarray:
        """The 6-vector ``xfrc_applied`` row at physics time ``t`` [s]."""
        w = np.zeros(6)
        if self.start - 1e-12 <= t < self.start + self.duration - 1e-12:
            w[0], w[2] = float(self.force[0]), float(self.force[1])
        return w


class ContactReading(NamedTuple):
    """MuJoCo's contact forces on the robot after one physics step.

    Attributes:
      wheel_force: (2,) world-frame ``[F_x, F_z]`` of the ground on the wheel [N].
      support_force: (2,) the same on every other robot geom (support wheels, box).
      wheel_penetration: deepest wheel contact ``max(0, -dist)`` [m] (0 in the air).
    """

    wheel_force: np.ndarray
    support_force: np.ndarray
    wheel_penetration: float


def contact_reading(model: mujoco.MjModel, data: mujoco.MjData,
                    wheel_body: int | None = None) -> ContactReading:
    """Sum ``mj_contactForce`` over ``data.contact`` per robot part
    (``wheel_body``: the id of the body ``"wheel"``, looked up if not given).

    After ``mj_step`` the contacts and constraint forces are those of the step
    just taken (computed at its start), so this is the force that acted over it.
    A contact's force acts on ``geom2`` along ``+frame`` (the normal points from
    ``geom1`` to ``geom2``) and on ``geom1`` with the opposite sign.
    """
    if wheel_body is None:
        wheel_body = model.body("wheel").id
    wheel, support = np.zeros(3), np.zeros(3)
    penetration = 0.0
    local = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        mujoco.mj_contactForce(model, data, i, local)
        world = c.frame.reshape(3, 3).T @ local[:3]
        for geom, sign in ((c.geom2, 1.0), (c.geom1, -1.0)):
            body = model.geom_bodyid[geom]
            if body == 0:  # the world: the terrain
                continue
            if body == wheel_body:
                wheel += sign * world
                penetration = max(penetration, -float(c.dist))
            else:
                support += sign * world
    return ContactReading(wheel[[0, 2]], support[[0, 2]], penetration)


def settled_state(model: mujoco.MjModel, state0, control, duration: float) -> np.ndarray:
    """The template state (10,) after ``duration`` [s] of C MuJoCo from
    ``state0`` (10,) under the constant ``control`` ``[tau, f]``: e.g. the
    robot put down at rest on its support wheels and left to settle into
    its contacts before an episode starts from there."""
    state0 = np.asarray(state0, dtype=float)
    if state0.shape != (10,) or not np.all(np.isfinite(state0)):
        raise ValueError(f"state0 must be a finite template state [q, qd] (10,), got {state0!r}")
    data = mujoco.MjData(model)
    mm.state_from_template(model, data, state0)
    mm.apply_control(data, np.asarray(control, float))
    for _ in range(int(round(duration / float(model.opt.timestep)))):
        mujoco.mj_step(model, data)
    return np.asarray(mm.qpos_to_state(model, data), float)


def _push_body(model: mujoco.MjModel, push: Push) -> int:
    """The id of the pushed body; ``ValueError`` naming a bad field."""
    if not isinstance(push, Push):
        raise TypeError(f"push must be a Push, got {type(push).__name__}")
    force = np.asarray(push.force, float)
    if force.shape != (2,) or not np.all(np.isfinite(force)):
        raise ValueError(f"push force must be finite (F_x, F_z) [N], got {push.force!r}")
    if not (np.isfinite(push.start) and np.isfinite(push.duration) and push.duration > 0):
        raise ValueError(f"push start and duration must be finite, duration > 0 s, got "
                         f"start {push.start!r}, duration {push.duration!r}")
    try:
        return model.body(push.body).id
    except KeyError:
        raise ValueError(f"push body {push.body!r} is not a body of the model") from None


def substeps_of(model: mujoco.MjModel, period: float) -> int:
    """MuJoCo steps per control period; ``ValueError`` unless ``period`` is a
    whole multiple (>= 1) of ``model.opt.timestep``."""
    dt = float(model.opt.timestep)
    n = int(round(period / dt))
    if n < 1 or abs(n * dt - period) > 1e-9 * max(period, 1.0):
        raise ValueError(f"control period {period} s is not a whole multiple of the "
                         f"MuJoCo timestep {dt} s")
    return n


def _check(controller, state0, duration):
    if not isinstance(controller, Controller):
        raise TypeError(f"controller must be a Controller, got {type(controller).__name__}")
    state0 = np.asarray(state0, dtype=float)
    if state0.shape != (10,) or not np.all(np.isfinite(state0)):
        raise ValueError(f"state0 must be a finite template state [q, qd] (10,), got {state0!r}")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    steps = int(round(duration / controller.period))
    if steps < 1:
        raise ValueError(f"duration {duration} s is shorter than one control period")
    return state0, steps


def run_mujoco(controller: Controller, model: mujoco.MjModel, state0, duration: float, *,
               sigma: float = 0.0, seed: int = 0, faults=(),
               push: Push | None = None) -> Episode:
    """Run one episode in C MuJoCo.

    Args:
      controller: any :class:`Controller` (its ``period`` a multiple of the timestep).
      model: the scene (:func:`vlwip_jax.sim.mujoco_model.make_scene`).
      state0: start template state (10,).
      duration: episode length [s] (``round(duration / period)`` control steps).
      sigma: observation-noise standard deviation (all ten components).
      seed: noise seed.
      faults: :class:`ReadingFault` s applied to the readings (after the noise).
      push: an optional :class:`Push` on the body (``None``: none).

    The controller's ``init`` (e.g. the MPC's full solve) runs on the first
    observation before the clock of step 0; ``step`` is ``jax.jit``-ed once
    per call and compiled before the episode (not timed).
    """
    state0, steps = _check(controller, state0, duration)
    sub = substeps_of(model, controller.period)
    data = mujoco.MjData(model)
    mm.state_from_template(model, data, state0)
    dtype = jnp.result_type(float)
    obs_fn = jax.jit(observe)
    timestep = float(model.opt.timestep)
    bad = faulty_readings(faults, timestep)
    obs0 = _corrupt(obs_fn(seed, 0, sigma, jnp.asarray(state0, dtype)), bad.get(0))
    # the state as one buffer: a Python-side call dispatches per leaf
    flat = flat_controller(controller, controller.init(obs0))
    cstate = flat.state
    step = jax.jit(flat.step)
    sense = None if flat.sense is None else jax.jit(flat.sense)
    jax.block_until_ready(step(cstate, obs0, jnp.zeros((), dtype)))  # compile
    if sense is not None:
        jax.block_until_ready(sense(cstate, obs0, jnp.zeros((), dtype)))
    period = float(controller.period)
    n_steps = steps
    states = np.empty((n_steps + 1, 10))
    obs_log = np.empty((n_steps, 10))
    controls = np.empty((n_steps, 2))
    conv = np.empty(n_steps, bool)
    fb = np.empty(n_steps, bool)
    its = np.empty(n_steps, np.int64)
    rejected = np.zeros(n_steps, np.int64)
    corrupted = np.zeros(n_steps, np.int64)
    wall = np.empty(n_steps)
    wheel_force = np.zeros((n_steps, 2))
    support_force = np.zeros((n_steps, 2))
    penetration = np.zeros(n_steps)
    wheel_body = model.body("wheel").id
    pushed = None if push is None else _push_body(model, push)
    for k in range(n_steps):
        s = np.asarray(mm.qpos_to_state(model, data), float)
        states[k] = s
        obs = _corrupt(obs_fn(seed, k * sub, sigma, jnp.asarray(s, dtype)), bad.get(k * sub))
        corrupted[k] = int(k * sub in bad)
        t_k = jnp.asarray(k * period, dtype)
        # the estimator's updates since the last step were dispatched
        # asynchronously: finish them before the clock starts, or their work
        # is timed as the step's
        jax.block_until_ready((obs, cstate))
        tic = time.perf_counter()
        cstate, u, info = step(cstate, obs, t_k)
        u = np.asarray(u, float)
        mm.apply_control(data, u)
        wall[k] = time.perf_counter() - tic
        obs_log[k] = np.asarray(obs)
        controls[k] = u
        conv[k], fb[k], its[k] = bool(info.converged), bool(info.fallback), int(info.iterations)
        rejected[k] = int(info.rejected)
        for i in range(1, sub + 1):
            if pushed is not None:
                data.xfrc_applied[pushed] = push.wrench((k * sub + i - 1) * timestep)
            mujoco.mj_step(model, data)
            contact = contact_reading(model, data, wheel_body)
            wheel_force[k] += contact.wheel_force / sub
            support_force[k] += contact.support_force / sub
            penetration[k] = max(penetration[k], contact.wheel_penetration)
            if sense is not None and i < sub:  # the reading that ends the period is step k+1's
                s_i = jnp.asarray(np.asarray(mm.qpos_to_state(model, data), float), dtype)
                j = k * sub + i
                corrupted[k] += int(j in bad)
                cstate = sense(cstate, _corrupt(obs_fn(seed, j, sigma, s_i), bad.get(j)),
                               jnp.asarray(j * timestep, dtype))
    states[n_steps] = np.asarray(mm.qpos_to_state(model, data), float)
    return Episode(t=np.arange(n_steps + 1) * period, states=states, controls=controls,
                   observations=obs_log, converged=conv, fallback=fb, iterations=its,
                   step_time=wall, sim="mujoco", wheel_force=wheel_force,
                   support_force=support_force, wheel_penetration=penetration,
                   rejected=rejected, corrupted=corrupted)


def mjx_episode(controller: Controller, mjx_model, mjx_data0, cstate0, steps: int,
                substeps: int, sigma, seed, faults=None):
    """The pure MJX episode (``lax.scan`` over control steps, an inner scan of
    ``substeps`` ``mjx.step``); jit/vmap it (``controller``, ``steps``,
    ``substeps`` static). ``faults``: ``None`` or ``(mask, values)`` of
    :func:`fault_arrays` over the ``steps * substeps + 1`` readings (data,
    not static: one compilation for any faults). Returns ``(states (S+1,
    10), controls (S, 2), observations (S, 10), converged (S,), fallback
    (S,), iterations (S,), rejected (S,))``."""
    from mujoco import mjx

    period = controller.period
    dtype = mjx_data0.qpos.dtype
    timestep = jnp.asarray(mjx_model.opt.timestep, dtype)

    def read(j, state):
        obs = observe(seed, j, sigma, state)
        if faults is None:
            return obs
        mask, values = faults
        return jnp.where(mask[j], jnp.asarray(values[j], obs.dtype), obs)

    def sense_reading(c, j, state):
        return controller.sense(c, read(j, state), j * timestep)

    sense = None if controller.sense is None else sense_reading

    def body(carry, k):
        d, c = carry
        s = mm.template_from_mj(d.qpos, d.qvel)
        obs = read(k * substeps, s)
        c, u, info = controller.step(c, obs, k * jnp.asarray(period, dtype))
        u = jnp.where(jnp.all(jnp.isfinite(u)), u, jnp.zeros_like(u))
        d = d.replace(ctrl=jnp.asarray(u, d.ctrl.dtype))
        d, c = hold_period(lambda x: mjx.step(mjx_model, x), d, c, k, substeps, sense)
        return (d, c), (s, u, obs, info.converged, info.fallback, info.iterations,
                        jnp.asarray(info.rejected, jnp.int32))

    d0 = mjx.forward(mjx_model, mjx_data0)  # contacts etc. in the types mjx.step keeps
    (d, _), (s, u, obs, conv, fb, its, rejected) = jax.lax.scan(
        body, (d0, cstate0), jnp.arange(steps))
    s_end = mm.template_from_mj(d.qpos, d.qvel)
    return jnp.concatenate([s, s_end[None]]), u, obs, conv, fb, its, rejected


def run_mjx(controller: Controller, model: mujoco.MjModel, state0, duration: float, *,
            sigma: float = 0.0, seed: int = 0, faults=()) -> Episode:
    """Run one episode in MJX as one jitted call (arguments as :func:`run_mujoco`;
    ``faults`` become arrays indexed by the reading, :func:`fault_arrays`).
    XLA compiles ``mjx.step`` with the controller: tens of seconds on a CPU."""
    from mujoco import mjx

    state0, steps = _check(controller, state0, duration)
    sub = substeps_of(model, controller.period)
    data = mujoco.MjData(model)
    mm.state_from_template(model, data, state0)
    mx = mjx.put_model(model)
    dx = mjx.put_data(model, data)
    dtype = dx.qpos.dtype
    timestep = float(model.opt.timestep)
    mask, values = fault_arrays(faults, timestep, steps * sub + 1)
    obs0 = observe(seed, 0, sigma, jnp.asarray(state0, dtype))
    obs0 = jnp.where(mask[0], jnp.asarray(values[0], dtype), obs0)
    cstate = controller.init(obs0)
    run = jax.jit(mjx_episode, static_argnums=(0, 4, 5))
    fault_data = (jnp.asarray(mask), jnp.asarray(values, dtype)) if mask.any() else None
    states, u, obs, conv, fb, its, rejected = jax.block_until_ready(
        run(controller, mx, dx, cstate, steps, sub, jnp.asarray(sigma, dtype), seed, fault_data))
    # the readings the controller was given per step: the step's, and those it sensed
    hit = mask.any(axis=1)[: steps * sub].reshape(steps, sub)
    corrupted = hit[:, 0] + (hit[:, 1:].sum(axis=1) if controller.sense is not None else 0)
    period = float(controller.period)
    return Episode(t=np.arange(steps + 1) * period, states=np.asarray(states, float),
                   controls=np.asarray(u, float), observations=np.asarray(obs, float),
                   converged=np.asarray(conv, bool), fallback=np.asarray(fb, bool),
                   iterations=np.asarray(its, np.int64), step_time=np.full(steps, np.nan),
                   sim="mjx", rejected=np.asarray(rejected, np.int64),
                   corrupted=np.asarray(corrupted, np.int64))


def goal_error(state, x_goal: float) -> float:
    """L2 distance of ``[x - x_goal, theta, xd, ld, thetad]`` (T4's metric) for
    a template state (10,)."""
    s = np.asarray(state, float)
    e = s[list(DRIVE_GOAL_COMPONENTS)].copy()
    e[0] -= x_goal
    return float(np.linalg.norm(e))


def drive_success(state, x_goal: float, position_tol: float = 0.05,
                  angle_tol: float = 0.05, speed_tol: float = 0.05) -> bool:
    """T1 done: ``|x - x_goal| <= position_tol`` [m], upright ``|theta| <=
    angle_tol`` [rad] and still: ``|xd|, |ld|`` [m/s] and ``|thetad|`` [rad/s]
    ``<= speed_tol``."""
    s = np.asarray(state, float)
    return bool(np.all(np.isfinite(s)) and abs(s[S.x] - x_goal) <= position_tol
                and abs(s[S.theta]) <= angle_tol
                and max(abs(s[S.xd]), abs(s[S.ld]), abs(s[S.thetad])) <= speed_tol)


def rate_stats(step_time) -> dict:
    """MPC rate ``1 / step_time`` [Hz]: mean, std, 5th percentile (and the
    median step time [ms]) over the finite entries; ``None`` if there are none."""
    st = np.asarray(step_time, float)
    st = st[np.isfinite(st) & (st > 0)]
    if st.size == 0:  # e.g. MJX: the episode is one call, no per-step times
        return {"rate_hz_mean": None, "rate_hz_std": None, "rate_hz_p05": None,
                "step_ms_median": None}
    r = 1.0 / st
    return {"rate_hz_mean": float(r.mean()), "rate_hz_std": float(r.std()),
            "rate_hz_p05": float(np.percentile(r, 5)),
            "step_ms_median": float(1e3 * np.median(st))}


STATE_NAMES = ("x", "z", "phi", "l", "theta", "xd", "zd", "phid", "ld", "thetad")


def summarize(ep: Episode, x_goal: float, controller: str) -> dict:
    """The summary of a T1 episode (JSON-ready): success (:func:`drive_success`),
    final state, goal error (:func:`goal_error`), rate statistics
    (:func:`rate_stats`), fallbacks and unconverged steps, the readings the
    controller rejected and those a fault corrupted (``None`` for MJX), sim,
    controller."""
    final = ep.states[-1]
    return {
        "success": drive_success(final, x_goal),
        "final_state": dict(zip(STATE_NAMES, map(float, final))),
        "goal_error": goal_error(final, x_goal),
        "x_goal": float(x_goal),
        **rate_stats(ep.step_time),
        "fallbacks": int(np.sum(ep.fallback)),
        "rejected_readings": None if ep.rejected is None else int(np.sum(ep.rejected)),
        "corrupted_readings": None if ep.corrupted is None else int(np.sum(ep.corrupted)),
        "unconverged": int(np.sum(~ep.converged)),
        "steps": int(ep.controls.shape[0]),
        "period_s": float(ep.t[1] - ep.t[0]),
        "duration_s": float(ep.t[-1]),
        "max_abs_theta": float(np.max(np.abs(ep.states[:, S.theta]))),
        "sim": ep.sim,
        "controller": controller,
    }


def write_outputs(out, ep: Episode, params, summary: dict, *, gif: bool = True,
                  fps: float = 30.0, title: str = "closed loop", terrain=None,
                  support=None) -> list:
    """Write ``out/log.npz`` (the :class:`Episode`'s arrays: ``t``, ``states``,
    ``controls``, ``observations``, ``converged``, ``fallback``, ``iterations``,
    ``step_time`` and, where logged, ``wheel_force``, ``support_force``,
    ``wheel_penetration``), ``out/summary.json``, ``out/closed_loop.png`` and
    (``gif``) ``out/closed_loop.gif`` (2-D drawing, :mod:`vlwip_jax.viz`);
    returns the paths. Without logged forces (MJX) the plot leaves its contact
    panels out. ``terrain`` (a :mod:`vlwip_jax.model.terrain` profile, default
    flat) is drawn under the robot and gives the wheel's height above ground;
    ``support`` (``(p_x, p_z, radius)``, support wheels on the leg's outer
    tube, :func:`vlwip_jax.viz.animate_trajectory`) is drawn in the GIF."""
    import json
    from pathlib import Path

    from vlwip_jax.model import terrain as terrain_lib
    from vlwip_jax import viz
    from vlwip_jax.sim import Trajectory

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in ep._asdict().items() if k != "sim" and v is not None}
    np.savez(out / "log.npz", **arrays)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    terrain = terrain_lib.flat() if terrain is None else terrain
    if ep.wheel_force is None:  # not logged (MJX): no contact panels, no force arrows
        traj = Trajectory(ep.t, ep.states, ep.controls, None, None, None)
    else:  # the gap: MuJoCo's penetration in contact, else the height above the profile
        ground = np.asarray(terrain_lib.height(terrain, ep.states[1:, 0]))
        height = np.maximum(ep.states[1:, 1] - float(params.R_w) - ground, 0.0)
        gap = np.where(ep.wheel_penetration > 0, -ep.wheel_penetration, height)
        traj = Trajectory(ep.t, ep.states, ep.controls, ep.wheel_force, ep.support_force, gap)
    paths = [out / "log.npz", out / "summary.json",
             viz.plot_trajectory(traj, params, out / "closed_loop.png", title=title)]
    if gif:
        paths.append(viz.animate_trajectory(traj, params, terrain, out / "closed_loop.gif",
                                            fps=fps, title=title, support=support))
    return paths
