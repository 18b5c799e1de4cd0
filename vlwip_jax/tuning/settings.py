"""Every default of the tuning in one place (:class:`TuneSettings`)."""

from __future__ import annotations

import dataclasses
import math

from vlwip_jax.tasks import CONTROL_PERIOD, NoiseSweep, TerrainSweep
from vlwip_jax.tuning.episode import EpisodeConfig

__all__ = ["TuneSettings", "TuningError", "CONTROLLERS", "PLANT_INERTIAS", "TASK_DEFAULTS",
           "CONTROLLER_DEFAULTS", "MPC_TASK_DEFAULTS"]

CONTROLLERS = ("pd", "mpc")
PLANT_INERTIAS = ("point", "box")
# Per-task defaults over the dataclass's (docs/tuning.md says why): T5 on rough
# terrain explodes beyond ~0.5 s and is trained with truncated backprop over
# 3 s episodes; T4's loss is the final state only (5 s, the sweep's horizon),
# trained with the whole gradient and per-episode clipping.
TASK_DEFAULTS = {
    "terrain": dict(episode=3.0, truncate_segments=3, episode_clip=None),
    "noise": dict(episode=5.0, truncate_segments=None, episode_clip=2.0),
}
# The MPC's over those: a segment of 10 control steps is 0.1 s at its 10 ms
# period (the PD's 100 steps at 1 ms), so truncation keeps 0.3 s windows; an
# MPC episode's gradient costs ~20x the PD's, hence the smaller batch and
# horizon (docs/tuning.md).
CONTROLLER_DEFAULTS = {
    "mpc": dict(segment_steps=10, train_seeds=16, steps=20, learning_rate=0.1),
}
# ... and per task: T5's on 2 s episodes with the gradient per episode
# (clipped at 10, i.e. only where it explodes; a non-finite one counts as
# zero); T4's as the PD's (5 s, the final error).
MPC_TASK_DEFAULTS = {"terrain": dict(episode=2.0, episode_clip=10.0)}


class TuningError(ValueError):
    """Bad tuning input; the message names the value."""


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """A tuning run (JSON-able; a rerun with other settings is refused).

    Attributes:
      controller: ``"pd"`` (the six gains) or ``"mpc"`` (the T5/T4 MPC's
        tracking weights).
      task: ``"terrain"`` (T5) or ``"noise"`` (T4).
      train_seeds: episodes in the fixed training batch (seeds
        ``first_seed ..``; the sweeps' test seeds are 0-19).
      first_seed: first training seed.
      steps: optimiser steps.
      episode: training horizon [s] (shorter than the sweeps' 5 s: see
        ``docs/tuning.md``).
      levels: T5 heights H [m] or T4 sigmas, cycled over the batch;
        ``None``: the task's non-zero levels.
      learning_rate: Adam step size in log-gain units.
      clip_norm: global-norm gradient clipping.
      log_bound: gains stay within ``exp(+-log_bound)`` of the paper's.
      fall_weight: weight of the time-integrated fall cost [1/(rad s^2)].
      speed_weight: T5 only, weight of the mean squared speed error (0: the
        task's loss, which does not price the speed).
      fall_threshold, fall_width: the fall cost's softplus [rad].
      segment_steps: control steps per rematerialised segment.
      truncate_segments: truncated backprop every this many segments, or ``None``.
      episode_clip: clip each episode's gradient to this norm before the
        batch mean (``None``: off), so a few exploding episodes cannot steer.
      dt: physics step [s].
      pd_period: the PD's control period [s] (the sweeps': every physics step).
      mpc_period: the MPC's control period [s] (the sweeps').
      plant_inertia: the training simulator's body: ``"point"`` (the
        template's point mass, which the controllers model) or ``"box"`` (the
        pitch inertia of the C MuJoCo scene's box, in which the results are
        judged).
      check_seeds: episodes of a held-out batch in the training simulator
        (seeds ``check_first_seed ..``, the training levels cycled), run
        forward at every step: a step whose parameters fall there more often
        than any accepted ones, beyond a count's noise, is refused (0: no
        such batch; ``tuning.loop.more_falls``). A few
        hundred see the fall rates of 1-10 % that a training batch of tens
        does not (``docs/tuning.md``).
      check_first_seed: its first seed (apart from the training seeds and
        the sweeps' test seeds).
    """

    controller: str = "pd"
    task: str = "terrain"
    train_seeds: int = 32
    first_seed: int = 1000
    steps: int = 30
    episode: float = 3.0
    levels: tuple[float, ...] | None = None
    learning_rate: float = 0.05
    clip_norm: float = 1.0
    log_bound: float = math.log(10.0)
    fall_weight: float = 20.0
    speed_weight: float = 0.0
    fall_threshold: float = EpisodeConfig.fall_threshold
    fall_width: float = EpisodeConfig.fall_width
    segment_steps: int = EpisodeConfig.segment_steps
    truncate_segments: int | None = None
    episode_clip: float | None = None
    dt: float = EpisodeConfig.dt
    pd_period: float = 1e-3
    mpc_period: float = CONTROL_PERIOD["mpc"]
    plant_inertia: str = "point"
    check_seeds: int = 0
    check_first_seed: int = 5000

    @classmethod
    def for_task(cls, task: str, **overrides) -> "TuneSettings":
        """The settings of ``task`` (:data:`TASK_DEFAULTS`), the controller's
        (:data:`CONTROLLER_DEFAULTS`, :data:`MPC_TASK_DEFAULTS`), then
        ``overrides`` (``None`` values are ignored)."""
        kw = dict(TASK_DEFAULTS.get(task, {}))
        controller = overrides.get("controller") or "pd"
        kw.update(CONTROLLER_DEFAULTS.get(controller, {}))
        if controller == "mpc":
            kw.update(MPC_TASK_DEFAULTS.get(task, {}))
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(task=task, **kw)

    def resolved_levels(self) -> tuple[float, ...]:
        if self.levels is not None:
            return tuple(float(v) for v in self.levels)
        task = TerrainSweep().heights if self.task == "terrain" else NoiseSweep().sigmas
        return tuple(float(v) for v in task if v > 0)

    def validate(self) -> "TuneSettings":
        if self.controller not in CONTROLLERS:
            raise TuningError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if self.task not in ("terrain", "noise"):
            raise TuningError(f"task must be 'terrain' or 'noise', got {self.task!r}")
        for name in ("train_seeds", "steps", "segment_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise TuningError(f"{name} must be a positive integer, got {v!r}")
        if isinstance(self.first_seed, bool) or not isinstance(self.first_seed, int) or not (
                0 <= self.first_seed and self.first_seed + self.train_seeds < 2**31):
            raise TuningError(f"first_seed must be an integer in [0, 2^31 - train_seeds), "
                              f"got {self.first_seed!r}")
        for name in ("episode", "learning_rate", "clip_norm", "log_bound", "fall_weight",
                     "fall_threshold", "fall_width", "dt", "pd_period", "mpc_period"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise TuningError(f"{name} must be a positive number, got {v!r}")
        if self.truncate_segments is not None and (
                not isinstance(self.truncate_segments, int) or self.truncate_segments < 1):
            raise TuningError(f"truncate_segments must be a positive integer or None, "
                              f"got {self.truncate_segments!r}")
        if self.episode_clip is not None and not (
                isinstance(self.episode_clip, (int, float)) and self.episode_clip > 0):
            raise TuningError(f"episode_clip must be a positive number or None, "
                              f"got {self.episode_clip!r}")
        if not (isinstance(self.speed_weight, (int, float)) and math.isfinite(self.speed_weight)
                and self.speed_weight >= 0):
            raise TuningError(f"speed_weight must be a non-negative number, got {self.speed_weight!r}")
        if self.plant_inertia not in PLANT_INERTIAS:
            raise TuningError(f"plant_inertia must be one of {PLANT_INERTIAS}, "
                              f"got {self.plant_inertia!r}")
        for name in ("check_seeds", "check_first_seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise TuningError(f"{name} must be a non-negative integer, got {v!r}")
        if self.check_seeds:
            check = range(self.check_first_seed, self.check_first_seed + self.check_seeds)
            clash = self.seed_overlap(check, ("training", "sweeps' test"))
            if clash:
                raise TuningError(f"check seeds {clash}")
        levels = self.resolved_levels()
        if not levels or any(not (math.isfinite(v) and v >= 0) for v in levels):
            raise TuningError(f"levels must be finite and non-negative, got {list(levels)}")
        return self

    def seed_ranges(self) -> dict:
        """The seed ranges in use: ``training``, ``check`` (empty without a
        held-out batch) and the sweeps' ``sweeps' test`` seeds."""
        trials = (TerrainSweep() if self.task == "terrain" else NoiseSweep()).trials
        return {"training": range(self.first_seed, self.first_seed + self.train_seeds),
                "check": range(self.check_first_seed, self.check_first_seed + self.check_seeds),
                "sweeps' test": range(0, trials)}

    def seed_overlap(self, seeds: range, names) -> str | None:
        """``"a..b overlap the NAME seeds c..d"`` for the first of the named
        :meth:`seed_ranges` that ``seeds`` overlaps, or ``None``."""
        for name in names:
            other = self.seed_ranges()[name]
            if max(seeds.start, other.start) < min(seeds.stop, other.stop):
                return (f"{seeds.start}..{seeds.stop - 1} overlap the {name} seeds "
                        f"{other.start}..{other.stop - 1}")
        return None

    def plant_body_inertia(self, robot) -> float:
        """The training simulator's body pitch inertia [kg m^2] (``plant_inertia``)."""
        if self.plant_inertia == "point":
            return 0.0
        from vlwip_jax.sim.mujoco_model import body_pitch_inertia

        return body_pitch_inertia(robot)

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["levels"] = list(self.resolved_levels())
        return d
