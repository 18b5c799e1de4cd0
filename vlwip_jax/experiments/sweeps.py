"""The paper's robustness sweeps (Sec. VI), generic over a
:class:`~vlwip_jax.control.Controller`.

* **T4 sensor noise** (``kind="noise"``, :class:`~vlwip_jax.tasks.NoiseSweep`):
  T1 (drive to ``x = 1`` m and stop, :class:`~vlwip_jax.tasks.DriveTask`) in
  closed loop on flat ground for ``NoiseSweep.episode`` = 5 s; at every control
  step ``N(0, sigma^2 I)`` is added to all ten observed components; levels
  ``sigma`` in ``NoiseSweep.sigmas``. Metric ``final_error``: the L2 distance
  between the true final state and the goal ``[x_goal, 0, 0, 0, 0]`` over
  ``[x, theta, xd, ld, thetad]`` (``NoiseSweep.metric_components``) [mixed SI].
  The PD tracks the T1 plan (feed-forward and desired states; the plan is
  solved once and cached as ``plan_t1.npz`` in the output folder).
* **T5 rough terrain** (``kind="terrain"``, :class:`~vlwip_jax.tasks.TerrainSweep`):
  drive at ``target_speed`` = 1 m/s over Perlin terrain of height
  ``H`` in ``TerrainSweep.heights``; the PD has the speed target,
  ``theta* = 0`` and ``f_des = m_b g``. Metrics: ``mean_abs_thetad``
  [rad/s] (mean of ``|thetad|`` over the recorded control steps),
  ``duration`` [s] and ``distance`` [m] (final minus start wheel x).

Both sweeps end an episode early when ``|theta| > TerrainSweep.fall_angle``
(85 deg): the clock stops and the metrics are those of the state it fell in
(T4 included: a T4 episode that falls is scored at its fall; the ``terminated``
column says which). Pass ``fall_angle=math.inf`` to switch it off.

Seeds: trial ``j`` (0-based) of every level uses seed ``seed + j``, for the
observation noise (``jax.random.key``, folded with the control step) and, in
T5, for the terrain (``perlin(key(seed + j), H)``). The same seeds for every
controller and both physics paths (common random numbers: level ``H`` and
``H'`` see the same terrain shape, scaled).

Simulation: the robot is the MuJoCo model of :mod:`vlwip_jax.sim.mujoco_model`
with ``RobotGeometry(box_collision=False)`` (the base box does not collide; the
second set of wheels and the wheels do), 1 ms steps. Physics path
``"rollout"`` (C MuJoCo, MuJoCo's default solver settings) is the default on a
CPU, ``"mjx"`` (MJX, Newton solver capped at ``MJX_SOLVER``'s 4 iterations /
8 line-search iterations, which doubles MJX's throughput) on an
accelerator. T5 terrains are heightfields of one elevation (the largest
level), each episode's profile passed as data.

Chunks, resume, outputs (``out`` folder):

* the trials of one controller, level-major ``(level, trial)``, are cut into
  chunks of ``chunk_size`` episodes (the last one padded, so every chunk has
  one compiled shape); each finished chunk is written at once as
  ``chunks/<controller>-<index>.csv`` (atomically, sealed by a last line with
  its controller, index, row count, the arguments' digest and a SHA-256) and
  ``results.csv`` is rebuilt from all chunk files. A rerun with the same
  arguments skips the chunks already written and whole; a chunk that is cut
  short, emptied, garbled or another sweep's is named and recomputed
  (``config.json`` records the arguments; a rerun with other arguments is
  refused), and no summary is written over fewer episodes than asked.
* ``results.csv``: one row per episode: ``controller, level, trial, seed``,
  the metrics, ``terminated, steps, fallbacks``.
* ``summary.json``: per controller and level, per metric ``mean, std, n``;
  and ``wall_time_s`` (this run), ``episodes_run``, ``episodes_per_s``,
  ``backend``, ``physics``, ``devices``, ``config``.
* figures: T4 ``fig8_noise.png`` (final error vs sigma, one line per
  controller, std band); T5 ``fig9_terrain.png`` (a: mean |thetad|, b:
  duration and distance vs H) and ``fig10_terrains.png`` (example terrains at
  H = 0.1 and 0.4 m).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.control.estimation import kalman_filtered
from vlwip_jax.control.mpc import drive_plan as solve_drive_plan
from vlwip_jax.control.mpc import sweep_controller
from vlwip_jax.control.pd import pd_speed_controller, pd_tracking_controller
from vlwip_jax.controller import Controller
from vlwip_jax.experiments import sweep_store as store
from vlwip_jax.experiments.sweep_figures import plot_noise, plot_terrain
from vlwip_jax.experiments.sweep_store import SweepError
from vlwip_jax.model import terrain as terrain_lib
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S
from vlwip_jax.sim import batched as bt
from vlwip_jax.sim import mujoco_model as mm
from vlwip_jax.tasks import CONTROL_PERIOD, TASKS, DriveTask, NoiseSweep, PDGains, TerrainSweep

__all__ = ["KINDS", "CONTROLLERS", "METRICS", "SWEEP_GEOMETRY", "MJX_SOLVER", "SweepError",
           "SweepConfig", "make_config", "make_controller", "drive_plan", "scene_for",
           "episodes_for", "metrics_from", "run_sweep", "summarize", "plot_noise",
           "plot_terrain", "plot_terrains"]

KINDS = ("noise", "terrain")
METRICS = {"noise": ("final_error",), "terrain": ("mean_abs_thetad", "duration", "distance")}
# the task field that lists a kind's levels, and what a level is
LEVELS = {"noise": ("sigmas", "sigma"), "terrain": ("heights", "terrain height H")}
SWEEP_GEOMETRY = mm.RobotGeometry(box_collision=False)
MJX_SOLVER = mm.SolverSettings(iterations=4, ls_iterations=8)
ROLLOUT_SOLVER = mm.SolverSettings()
PD_PERIOD = CONTROL_PERIOD["pd"]  # s
MPC_PERIOD = CONTROL_PERIOD["mpc"]  # s
DEFAULT_CHUNK = 50  # episodes per chunk (C MuJoCo: per-step overhead amortised at ~50)
EXAMPLE_HEIGHTS = (0.1, 0.4)  # m, Fig. 10
RESULT_COLUMNS = ("controller", "level", "trial", "seed")
TRAILING_COLUMNS = ("terminated", "steps", "fallbacks")


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Everything that determines a sweep's results.

    Attributes:
      kind: ``"noise"`` (T4) or ``"terrain"`` (T5).
      levels: sigma values [state units] or terrain heights H [m], each >= 0.
      trials: episodes per level (seeds ``seed .. seed + trials - 1``).
      seed: first seed.
      episode: episode length [s].
      physics: ``"rollout"`` or ``"mjx"``.
      chunk_size: episodes per chunk.
      fall_angle: ``|theta|`` [rad] that ends an episode (``inf``: never).
      params: robot parameters.
    """

    kind: str
    levels: tuple[float, ...]
    trials: int
    seed: int
    episode: float
    physics: str
    chunk_size: int
    fall_angle: float
    params: VLWIPParams

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["levels"] = list(self.levels)
        d["params"] = self.params.as_dict()
        d["fall_angle"] = None if math.isinf(self.fall_angle) else self.fall_angle
        return d

    @property
    def metrics(self) -> tuple[str, ...]:
        return METRICS[self.kind]


def make_config(kind: str, *, levels: Sequence[float] | None = None, trials: int | None = None,
                seed: int = 0, episode: float | None = None, physics: str | None = None,
                chunk_size: int | None = None, fall_angle: float | None = None,
                params: VLWIPParams | None = None) -> SweepConfig:
    """A validated :class:`SweepConfig`; ``None`` takes the task's default
    (:class:`NoiseSweep` / :class:`TerrainSweep`; ``physics`` from
    :func:`~vlwip_jax.sim.batched.default_physics`)."""
    if kind not in KINDS:
        raise SweepError(f"sweep kind must be one of {KINDS}, got {kind!r}")
    task = TASKS[kind]()
    field, name = LEVELS[kind]
    levels = tuple(float(v) for v in (getattr(task, field) if levels is None else levels))
    if not levels:
        raise SweepError("at least one level is needed")
    if any(not math.isfinite(v) or v < 0 for v in levels):
        raise SweepError(f"every {name} must be finite and non-negative, got {list(levels)}")
    if len(set(levels)) != len(levels):
        raise SweepError(f"levels repeat: {list(levels)}")
    trials = task.trials if trials is None else trials
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise SweepError(f"trials must be a positive integer, got {trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31:
        raise SweepError(f"seed must be an integer in [0, 2^31), got {seed!r}")
    episode = task.episode if episode is None else float(episode)
    if not (math.isfinite(episode) and episode > 0):
        raise SweepError(f"episode must be a positive number of seconds, got {episode!r}")
    physics = bt.default_physics() if physics in (None, "auto") else physics
    if physics not in bt.PHYSICS:
        raise SweepError(f"physics must be 'auto' or one of {bt.PHYSICS}, got {physics!r}")
    chunk_size = DEFAULT_CHUNK if chunk_size is None else chunk_size
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise SweepError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    fall_angle = TerrainSweep().fall_angle if fall_angle is None else float(fall_angle)
    if not fall_angle > 0:
        raise SweepError(f"fall_angle must be positive (inf: never), got {fall_angle!r}")
    params = VLWIPParams() if params is None else params
    return SweepConfig(kind, levels, int(trials), int(seed), episode, physics, int(chunk_size),
                       fall_angle, params)


# -- the T1 plan, the scene, the controllers, the episodes ---------------------------------

def drive_plan(params: VLWIPParams, task: DriveTask = DriveTask(), cache: Path | None = None):
    """The T1 plan for the PD: ``(t (N+2,) [s], states (N+2, 10), controls (N+1, 2))``,
    :func:`vlwip_jax.control.mpc.drive_plan` with ``hold=True`` (the optimal plan
    plus one interval of ``dt`` holding the goal state with the static
    equilibrium control ``[0, m_b g]``), cached: solved unless ``cache`` (an
    ``.npz``) holds one for the same ``params`` and ``task``. Raises :class:`SweepError` if the
    solve does not converge."""
    key = json.dumps({"params": params.as_dict(), "task": dataclasses.asdict(task)}, sort_keys=True)
    if cache is not None and Path(cache).exists():
        z = np.load(cache)
        if str(z["key"]) == key:
            return z["t"], z["states"], z["controls"]
    with jax.enable_x64(True):
        try:
            t, states, controls = solve_drive_plan(params, task, hold=True)
        except RuntimeError as err:
            raise SweepError(str(err)) from None
    if cache is not None:
        Path(cache).parent.mkdir(parents=True, exist_ok=True)
        np.savez(cache, t=t, states=states, controls=controls, key=key)
    return t, states, controls


def scene_for(config: SweepConfig):
    """The MuJoCo model of a sweep: flat ground (T4) or a heightfield of
    elevation ``max(levels)`` (T5; each episode brings its own profile)."""
    solver = MJX_SOLVER if config.physics == "mjx" else ROLLOUT_SOLVER
    if config.kind == "noise":
        return mm.make_scene(config.params, "flat", geometry=SWEEP_GEOMETRY, solver=solver)
    return mm.make_scene(config.params, "perlin", terrain=terrain_lib.flat(), geometry=SWEEP_GEOMETRY,
                         solver=solver, elevation=_elevation(config))


def _elevation(config: SweepConfig) -> float:
    return max(max(config.levels), mm.MIN_ELEVATION)


def _pd(config: SweepConfig, plan, period: float, mpc_period: float, tuned=None,
        gains: PDGains = PDGains()) -> Controller:
    """T4: the PD tracking the T1 ``plan``; T5: the PD at the T5 speed target."""
    p = config.params
    if config.kind == "terrain":
        return pd_speed_controller(p, TerrainSweep().target_speed, gains, period=period)
    if plan is None:
        raise SweepError("the T4 PD controller needs the T1 plan")
    t, states, controls = plan
    return pd_tracking_controller(p, jnp.asarray(t), jnp.asarray(states), jnp.asarray(controls),
                                  gains, period=period)


def _pd_tuned(config: SweepConfig, plan, period: float, mpc_period: float, tuned=None):
    return _pd(config, plan, period, mpc_period, gains=_tuned_gains(tuned, config.kind))


def _mpc(config: SweepConfig, plan, period: float, mpc_period: float, tuned=None) -> Controller:
    return sweep_controller(config.kind, config.params, period=mpc_period)


def _mpc_tuned(config: SweepConfig, plan, period: float, mpc_period: float,
               tuned=None) -> Controller:
    from vlwip_jax.tuning.controllers import read_tuned_weights

    try:
        weights = read_tuned_weights(tuned, config.kind)
    except ValueError as err:
        raise SweepError(str(err)) from None
    c = sweep_controller(config.kind, config.params, period=mpc_period, tracking_weights=weights)
    return c._replace(name="mpc-tuned")


def _pd_kalman(config: SweepConfig, plan, period: float, mpc_period: float,
               tuned=None) -> Controller:
    p = config.params
    return kalman_filtered(_pd(config, plan, period, mpc_period), p,
                           start_state=DriveTask().start_state(p))


_FACTORIES = {"pd": _pd, "mpc": _mpc, "pd-kf": _pd_kalman, "pd-tuned": _pd_tuned,
              "mpc-tuned": _mpc_tuned}
CONTROLLERS = tuple(_FACTORIES)


def make_controller(name: str, config: SweepConfig, plan=None, period: float = PD_PERIOD,
                    mpc_period: float = MPC_PERIOD, tuned=None) -> Controller:
    """The controller ``name`` (``"pd"``, ``"mpc"`` or ``"pd-kf"``) for a sweep.

    ``"pd"``: T4 :func:`~vlwip_jax.control.pd_tracking_controller` of ``plan``
    (``(t, states, controls)`` from :func:`drive_plan`); T5
    :func:`~vlwip_jax.control.pd_speed_controller` at ``TerrainSweep.target_speed``.
    ``"mpc"``: :func:`vlwip_jax.control.mpc.sweep_controller` of the sweep's
    kind. ``"pd-kf"``: the PD acting on the MPC's Kalman estimate instead of
    the raw reading (:func:`~vlwip_jax.control.estimation.kalman_filtered`,
    started from the task's start state), to tell the filter's share of the
    MPC's advantage from the MPC's. ``"pd-tuned"``: the PD with the gains of
    ``tuned/params.json`` (the output of ``vlwip tune pd``,
    :func:`vlwip_jax.tuning.controllers.read_tuned_gains`); ``"mpc-tuned"``:
    the MPC with the tracking weights of ``tuned/params.json`` (``vlwip tune
    mpc``, :func:`~vlwip_jax.tuning.controllers.read_tuned_weights`). Periods [s]:
    ``period`` the PD's, ``mpc_period`` the MPC's."""
    if name not in _FACTORIES:
        raise SweepError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    return _FACTORIES[name](config, plan, period, mpc_period, tuned)


def _tuned_gains(tuned, kind: str) -> PDGains:
    from vlwip_jax.tuning.controllers import read_tuned_gains

    try:
        return read_tuned_gains(tuned, kind)
    except ValueError as err:
        raise SweepError(str(err)) from None


_perlin_batch_cache: dict = {}


def _hfields(config: SweepConfig, levels: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Heightfield data (B, nrow * ncol) float32 of T5 terrains ``perlin(key(seed), H)``."""
    spec, ts = mm.HFieldSpec(), TerrainSweep()
    key = (spec, ts)
    if key not in _perlin_batch_cache:
        def one(seed, height, elevation):
            t = terrain_lib.perlin(jax.random.key(seed), height, wavelength=ts.wavelength,
                                   octaves=ts.octaves, persistence=ts.persistence,
                                   flat_until=ts.flat_until)
            return mm.hfield_data(t, spec, elevation)
        _perlin_batch_cache[key] = jax.jit(jax.vmap(one, in_axes=(0, 0, None)))
    with jax.enable_x64(True):
        out = _perlin_batch_cache[key](jnp.asarray(seeds, jnp.uint32), jnp.asarray(levels, float),
                                       _elevation(config))
    return np.asarray(out, np.float32)


def example_terrain(config: SweepConfig, height: float, trial: int = 0):
    """The T5 terrain of ``trial`` at ``height`` [m] (a :class:`~vlwip_jax.model.terrain.Perlin`)."""
    ts = TerrainSweep()
    return terrain_lib.perlin(jax.random.key(config.seed + trial), height, wavelength=ts.wavelength,
                              octaves=ts.octaves, persistence=ts.persistence, flat_until=ts.flat_until)


def episodes_for(config: SweepConfig, level_index: np.ndarray, trial: np.ndarray) -> bt.Episodes:
    """The :class:`~vlwip_jax.sim.batched.Episodes` of ``(level_index, trial)`` pairs (B,)."""
    level_index, trial = np.asarray(level_index, int), np.asarray(trial, int)
    levels = np.asarray(config.levels, float)[level_index]
    seeds = (config.seed + trial).astype(np.uint32)
    b = level_index.shape[0]
    start = DriveTask().start_state(config.params)  # upright at rest (T1; T5 starts the same)
    state0 = np.tile(start, (b, 1))
    if config.kind == "noise":
        return bt.Episodes(state0, seeds, levels, None)
    return bt.Episodes(state0, seeds, np.zeros(b), _hfields(config, levels, seeds))


def metrics_from(config: SweepConfig, outcome: bt.Outcome, state0: np.ndarray,
                 period: float) -> dict[str, np.ndarray]:
    """Per-episode metrics (B,) from a batch :class:`~vlwip_jax.sim.batched.Outcome`."""
    final = np.asarray(outcome.final_state)
    steps = np.asarray(outcome.steps)
    if config.kind == "noise":
        comp = list(NoiseSweep().metric_components)
        goal = np.zeros(len(S))
        goal[S.x] = DriveTask().x_goal
        return {"final_error": np.linalg.norm(final[:, comp] - goal[comp], axis=1)}
    return {
        "mean_abs_thetad": np.asarray(outcome.sum_abs_thetad) / np.maximum(steps, 1),
        "duration": steps * period,
        "distance": final[:, S.x] - np.asarray(state0)[:, S.x],
    }


# -- running ----------------------------------------------------------------------------

class _Progress:
    """``sweep <kind> [<ctrl>] done/total episodes, elapsed, ~left`` on stderr,
    at most every ``interval`` seconds (and at each chunk's end). The time
    left is estimated from the rate since the first report after the start
    (so the compilation of the first chunk does not count)."""

    def __init__(self, label: str, total: int, stream=None, interval: float = 2.0):
        self.label, self.total, self.stream, self.interval = label, total, stream, interval
        self.start = time.perf_counter()
        self.last = -math.inf
        self.ref = None  # (time, done) of the first report with done > 0

    def __call__(self, done: float, force: bool = False) -> None:
        if self.stream is None:
            return
        now = time.perf_counter()
        if self.ref is None and done > 0:
            self.ref = (now, done)
        if not force and now - self.last < self.interval:
            return
        self.last = now
        elapsed = now - self.start
        left = math.nan
        if self.ref is not None and done > self.ref[1] and now > self.ref[0]:
            left = (now - self.ref[0]) / (done - self.ref[1]) * (self.total - done)
        if done >= self.total:
            left = 0.0
        left_s = f"{left:.0f} s" if math.isfinite(left) else "?"
        print(f"sweep {self.label}: {done:.0f}/{self.total} episodes, {elapsed:.0f} s elapsed, "
              f"~{left_s} left", file=self.stream, flush=True)


def _chunks(config: SweepConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    li, tr = np.meshgrid(np.arange(len(config.levels)), np.arange(config.trials), indexing="ij")
    li, tr = li.ravel(), tr.ravel()
    cs = config.chunk_size
    return [(li[i:i + cs], tr[i:i + cs]) for i in range(0, li.size, cs)]


def _columns(config: SweepConfig) -> tuple[str, ...]:
    return RESULT_COLUMNS + config.metrics + TRAILING_COLUMNS


def run_sweep(config: SweepConfig, controllers: Sequence[str], out: Path | str, *,
              devices: Sequence | None = None, nthread: int | None = None,
              progress=sys.stderr, fresh: bool = False, figures: bool = True,
              on_chunk: Callable[[str, int], None] | None = None, tuned=None) -> dict:
    """Run (or resume) a sweep; writes the outputs described in the module
    docstring and returns the summary dict.

    Args:
      config: from :func:`make_config`.
      controllers: names (``"pd"``, ``"mpc"``), each run on every episode.
      out: output folder.
      devices: JAX devices to shard each chunk's batch across (default: all;
        a chunk is padded to a multiple of their number).
      nthread: ``mujoco.rollout`` threads (rollout path; default: all cores).
      progress: a text stream for the progress line, or ``None``.
      fresh: discard finished chunks in ``out`` and start over.
      figures: draw the PNG figures.
      on_chunk: ``callback(controller, chunk_index)`` after each chunk is
        written (tests use it to interrupt a sweep).
      tuned: folder of a tuning's ``params.json`` (controller ``"pd-tuned"``;
        chunks resume by name: use ``fresh`` or another ``out`` for other
        tuned parameters).
    """
    controllers = list(dict.fromkeys(controllers))
    if not controllers:
        raise SweepError("no controllers given")
    for name in controllers:
        if name not in CONTROLLERS:
            raise SweepError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    out = Path(out)
    store.check_out(out, config, fresh)
    devices = list(jax.devices() if devices is None else devices)
    sharding = bt.batch_sharding(devices)
    plan = None
    if config.kind == "noise":
        if progress is not None and not (out / "plan_t1.npz").exists():
            print("sweep noise: solving the T1 plan (about a minute on 2 CPU cores, "
                  f"cached in {out / 'plan_t1.npz'})", file=progress, flush=True)
        plan = drive_plan(config.params, cache=out / "plan_t1.npz")
    ctrls = {name: make_controller(name, config, plan, tuned=tuned) for name in controllers}  # errors before work
    model = scene_for(config)
    chunks = _chunks(config)
    columns = _columns(config)
    total = len(chunks) * len(controllers)
    wall0 = time.perf_counter()
    ran = 0
    with jax.enable_x64(True):
        for name, ctrl in ctrls.items():
            todo = [i for i in range(len(chunks)) if not store.chunk_is_whole(
                out / "chunks" / f"{name}-{i:05d}.csv",
                store.chunk_expectation(name, i, chunks[i], config), progress)]
            if not todo:
                continue
            n_eps = sum(chunks[i][0].size for i in todo)
            bar = _Progress(f"{config.kind} [{name}, {config.physics}]", n_eps, progress)
            loop_cfg = bt.LoopConfig.for_model(model, ctrl, config.episode, config.fall_angle)
            if config.physics == "mjx":
                runner, closer = bt.mjx_closed_loop(ctrl, model, loop_cfg, sharding), None
            else:
                loop = bt.RolloutLoop(ctrl, model, loop_cfg, nthread=nthread, sharding=sharding)
                runner, closer = loop.run, loop.close
            try:
                done = 0
                bar(0, force=True)
                pad_to = config.chunk_size if len(chunks) > 1 else chunks[0][0].size
                for i in todo:
                    li, tr = chunks[i]
                    target = -(-max(li.size, pad_to) // len(devices)) * len(devices)
                    idx = np.minimum(np.arange(target), li.size - 1)  # pad: repeat the last
                    eps = episodes_for(config, li[idx], tr[idx])
                    if config.physics == "mjx":
                        outcome = runner(eps)
                    else:
                        outcome = runner(eps, progress=lambda f, d=done, n=li.size: bar(d + f * n))
                    outcome = jax.tree.map(lambda a: np.asarray(a)[: li.size], outcome)
                    m = metrics_from(config, outcome, np.asarray(eps.state0)[: li.size], loop_cfg.period)
                    rows = []
                    for j in range(li.size):
                        row = {"controller": name, "level": config.levels[li[j]], "trial": int(tr[j]),
                               "seed": int(config.seed + tr[j])}
                        row.update({k: repr(float(v[j])) for k, v in m.items()})
                        row.update(terminated=bool(outcome.terminated[j]), steps=int(outcome.steps[j]),
                                   fallbacks=int(outcome.fallbacks[j]))
                        rows.append(row)
                    store.write_atomic(out / "chunks" / f"{name}-{i:05d}.csv",
                                  store.seal(store.rows_csv(rows, columns), name, i, li.size, config))
                    store.write_results(out, columns)
                    done += li.size
                    ran += li.size
                    bar(done, force=True)
                    if on_chunk is not None:
                        on_chunk(name, i)
            finally:
                if closer is not None:
                    closer()
    wall = time.perf_counter() - wall0
    results = store.read_results(out)
    for name in controllers:  # never a summary over fewer episodes than asked
        n = sum(r["controller"] == name for r in results)
        if n != len(config.levels) * config.trials:
            raise SweepError(f"{out}: {n} episodes of {name} on disk, "
                             f"{len(config.levels) * config.trials} asked; rerun to complete")
    summary = summarize(config, results)
    summary.update(
        wall_time_s=wall, episodes_run=ran, episodes_per_s=ran / wall if ran else None,
        backend=jax.default_backend(), physics=config.physics, devices=len(devices),
        nthread=nthread or os.cpu_count(), config=config.to_json(),
        chunks_total=total,
    )
    store.write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    if figures:
        if config.kind == "noise":
            plot_noise(summary, out / "fig8_noise.png")
        else:
            plot_terrain(summary, out / "fig9_terrain.png")
            plot_terrains(config, out / "fig10_terrains.png")
    return summary


def summarize(config: SweepConfig, rows: list[dict]) -> dict:
    """``{"results": {controller: {level: {metric: {mean, std, n}, "terminated": k}}}}``
    (``std``: population standard deviation, ``ddof = 0``; levels as strings)."""
    res: dict = {}
    for r in rows:
        res.setdefault(r["controller"], {}).setdefault(r["level"], []).append(r)
    out: dict = {}
    for ctrl, by_level in res.items():
        out[ctrl] = {}
        for level in sorted(by_level):
            rs = by_level[level]
            entry = {}
            for metric in config.metrics:
                v = np.array([r[metric] for r in rs], float)
                entry[metric] = {"mean": float(np.mean(v)), "std": float(np.std(v)), "n": int(v.size)}
            entry["terminated"] = int(sum(r["terminated"] for r in rs))
            out[ctrl][repr(float(level))] = entry
    return {"kind": config.kind, "metrics": list(config.metrics), "results": out}


# -- figures (Fig. 8 and 9 from the summary: experiments/sweep_figures.py) ---------------

def plot_terrains(config: SweepConfig, path: Path, heights: Sequence[float] = EXAMPLE_HEIGHTS,
                  trial: int = 0) -> None:
    """Paper Fig. 10: the T5 terrain of ``trial`` at each of ``heights`` [m],
    with the wheel (radius ``R_w``) at its start for scale."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = np.linspace(-0.5, 6.0, 1301)
    fig, axes = plt.subplots(len(heights), 1, figsize=(9, 1.3 * len(heights) + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    r = float(config.params.R_w)
    with jax.enable_x64(True):
        for ax, h in zip(axes, heights):
            t = example_terrain(config, h, trial)
            z = np.asarray(t.height(jnp.asarray(xs)))
            ax.fill_between(xs, z, -0.1, color="0.6")
            ax.plot(xs, z, color="0.2", lw=1)
            ax.add_patch(plt.Circle((0.0, r), r, fill=False, color="C0"))
            ax.set_aspect("equal")
            ax.set_ylim(-0.1, max(h, 0.1) + 2 * r + 0.05)
            ax.set_ylabel("z [m]")
            ax.set_title(f"H = {h:g} m, seed {config.seed + trial}", fontsize=9)
    axes[-1].set_xlabel("x [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
