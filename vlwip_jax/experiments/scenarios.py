"""The ``vlwip simulate`` demos: the JAX contact simulator under the paper's
PD balance controller, from a scenario's start on its terrain.

A scenario is where the robot starts, on what, for how long and at what PD
speed target; its outputs are ``trajectory.npz`` (the
:class:`~vlwip_jax.sim.Trajectory`), ``summary.json``, ``trajectory.png`` and
``animation.gif``. Beyond T1-T5, a few demo constants live here, once.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import numpy as np

from vlwip_jax.control import pd_control, speed_reference
from vlwip_jax.experiments.common import Progress, RequestError, quiet
from vlwip_jax.model import terrain as terrain_lib
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S, STATE_NAMES, upright_at_rest
from vlwip_jax.sim import SimConfig, Trajectory, rollout_policy
from vlwip_jax.tasks import JumpTask, PDGains, TerrainSweep

__all__ = ["Scenario", "SCENARIOS", "Simulation", "pd_policy", "simulate", "write_simulation",
           "PIT_DURATION", "TILT_ANGLE", "TILT_DURATION", "DROP_HEIGHT", "DROP_DURATION",
           "DEFAULT_PERLIN_HEIGHT", "DEFAULT_SEED"]

PIT_DURATION = 3.0  # s: drive 1 m at TerrainSweep.target_speed, fall in, settle
TILT_ANGLE = 0.3  # rad: initial pitch of the "tilted" release
TILT_DURATION = 3.0  # s: the PD recovers within about 1 s, then re-centres x
DROP_HEIGHT = 0.3  # m: wheel clearance above the ground at release
DROP_DURATION = 2.0  # s: fall (0.25 s), impact, settle
DEFAULT_PERLIN_HEIGHT = TerrainSweep().heights[1]  # m: the first non-flat T5 height
DEFAULT_SEED = 0  # Perlin terrain seed


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A closed-loop demo: where the robot starts, on what, for how long.

    Attributes:
      help: one line for ``--help``.
      duration: default episode length [s].
      speed: default PD speed target [m/s].
      terrain: ``(seed, height [m]) -> terrain`` (Perlin uses both).
      start: ``(params) -> state0`` (10,).
    """

    help: str
    duration: float
    speed: float
    terrain: Callable[[int, float], object]
    start: Callable[[VLWIPParams], np.ndarray]


def _upright(params: VLWIPParams, theta: float = 0.0, clearance: float = 0.0) -> np.ndarray:
    """At rest, upright at ``l_nominal`` with pitch ``theta`` [rad], the wheel
    ``clearance`` [m] above flat ground (the T1/T3 start when both are 0)."""
    s = upright_at_rest(params, theta=theta)
    s[S.z] += clearance
    return s


def _pit_terrain(seed: int, height: float):
    return JumpTask().terrain()


def _flat_terrain(seed: int, height: float):
    return terrain_lib.flat()


def _perlin_terrain(seed: int, height: float):
    sweep = TerrainSweep()
    return terrain_lib.perlin(
        jax.random.PRNGKey(seed), height, wavelength=sweep.wavelength,
        octaves=sweep.octaves, persistence=sweep.persistence, flat_until=sweep.flat_until,
    )


SCENARIOS: dict[str, Scenario] = {
    "pit": Scenario(
        "drive at the T5 speed into the T3 pit (JumpTask gap and depth) without jumping",
        PIT_DURATION, TerrainSweep().target_speed, _pit_terrain, _upright),
    "tilted": Scenario(
        f"released at rest at theta = {TILT_ANGLE} rad on flat ground, PD recovers",
        TILT_DURATION, 0.0, _flat_terrain, functools.partial(_upright, theta=TILT_ANGLE)),
    "perlin": Scenario(
        "drive at the T5 speed over seeded T5 Perlin terrain of height --height",
        TerrainSweep().episode, TerrainSweep().target_speed, _perlin_terrain, _upright),
    "drop": Scenario(
        f"dropped upright from {DROP_HEIGHT} m above flat ground, PD balances",
        DROP_DURATION, 0.0, _flat_terrain, functools.partial(_upright, clearance=DROP_HEIGHT)),
}


def pd_policy(state, t, *, params: VLWIPParams, gains: PDGains, speed: float):
    """The paper's PD law tracking :func:`~vlwip_jax.control.speed_reference`
    at ``speed`` [m/s]: ``state`` (10,), ``t`` [s] -> ``u = [tau, f]`` (2,)."""
    desired, feedforward = speed_reference(params, t, speed)
    return pd_control(gains, desired, feedforward, state)


class Simulation(NamedTuple):
    """One simulated scenario.

    Attributes:
      scenario: its name in :data:`SCENARIOS`.
      trajectory: the :class:`~vlwip_jax.sim.Trajectory` (NumPy arrays).
      terrain: the ground it ran on.
      summary: what ``summary.json`` holds (plain Python types).
    """

    scenario: str
    trajectory: Trajectory
    terrain: object
    summary: dict

    @property
    def diverged(self) -> bool:
        return not bool(np.all(np.isfinite(self.trajectory.states)))


def simulate(name: str, params: VLWIPParams, *, duration: float | None = None,
             speed: float | None = None, dt: float = SimConfig().dt, seed: int = DEFAULT_SEED,
             height: float = DEFAULT_PERLIN_HEIGHT, progress: Progress = quiet) -> Simulation:
    """Simulate scenario ``name`` under the PD for ``duration`` [s] (default:
    the scenario's) in steps of ``dt`` [s], PD speed target ``speed`` [m/s]
    (default: the scenario's); Perlin terrain from ``seed`` and ``height`` [m].
    Raises :class:`RequestError` for an unknown scenario or no whole step."""
    if name not in SCENARIOS:
        raise RequestError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    scenario = SCENARIOS[name]
    duration = scenario.duration if duration is None else duration
    speed = scenario.speed if speed is None else speed
    intervals = int(round(duration / dt))
    if intervals < 1:
        raise RequestError(f"--duration {duration:g} s is shorter than one step --dt {dt:g} s")
    terrain = scenario.terrain(seed, height)
    state0 = scenario.start(params)
    config = SimConfig(dt=dt)
    policy = functools.partial(pd_policy, params=params, gains=PDGains(), speed=speed)

    progress(f"simulate {name}: {duration:g} s in {intervals} steps of {dt * 1e3:g} ms, "
             f"PD speed target {speed:g} m/s")
    start = time.perf_counter()
    traj = rollout_policy(params, terrain, state0, policy, intervals, config)
    traj = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(traj))
    wall = time.perf_counter() - start
    progress(f"simulated in {wall:.2f} s wall time (JIT compilation included)")
    summary = _summary(name, seed, traj, params, terrain, config, speed, wall)
    return Simulation(name, traj, terrain, summary)


def _summary(name, seed, traj, params, terrain, config, speed, wall) -> dict:
    from vlwip_jax.viz import PHASE_NAMES, contact_phases  # matplotlib: only when drawing

    phases = contact_phases(traj.wheel_gap)
    return {
        "scenario": name,
        "seed": seed,
        "duration_s": float(traj.t[-1]),
        "intervals": int(traj.controls.shape[0]),
        "dt_s": config.dt,
        "speed_target_m_s": speed,
        "terrain": {"type": type(terrain).__name__,
                    **{k: np.asarray(v).tolist() for k, v in terrain._asdict().items()
                       if np.ndim(v) == 0}},
        "final_state": dict(zip(STATE_NAMES, traj.states[-1].tolist())),
        "max_penetration_m": float(np.max(np.maximum(-traj.wheel_gap, 0.0))),
        "max_wheel_force_n": float(np.max(np.linalg.norm(traj.wheel_force, axis=1))),
        "time_in_phase_s": {
            PHASE_NAMES[p]: float(np.sum(phases == p) * config.control_period)
            for p in range(len(PHASE_NAMES))
        },
        "sim_wall_time_s": wall,
        "params": params.as_dict(),
    }


def write_simulation(out: Path, sim: Simulation, params: VLWIPParams, *, gif: bool = True,
                     fps: float = 30.0, progress: Progress = quiet) -> list[Path]:
    """``trajectory.npz``, ``summary.json``, ``trajectory.png`` and (``gif``)
    ``animation.gif`` in ``out``; returns the paths."""
    from vlwip_jax import viz  # matplotlib: only when drawing

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    traj = sim.trajectory
    np.savez(out / "trajectory.npz", **traj._asdict())
    (out / "summary.json").write_text(json.dumps(sim.summary, indent=2) + "\n")
    progress(f"wrote {out / 'trajectory.npz'} and {out / 'summary.json'}")
    title = f"vlwip simulate --scenario {sim.scenario}"
    phases = viz.contact_phases(traj.wheel_gap)
    viz.plot_trajectory(traj, params, out / "trajectory.png", title=title, phases=phases)
    progress(f"wrote {out / 'trajectory.png'}")
    paths = [out / "trajectory.npz", out / "summary.json", out / "trajectory.png"]
    if gif:
        start = time.perf_counter()
        viz.animate_trajectory(traj, params, sim.terrain, out / "animation.gif", fps=fps,
                               title=title)
        progress(f"wrote {out / 'animation.gif'} ({time.perf_counter() - start:.1f} s)")
        paths.append(out / "animation.gif")
    return paths
