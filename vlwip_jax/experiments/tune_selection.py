"""Choosing a finished tuning's parameters in C MuJoCo (``vlwip tune ... --validate-seeds N``).

The tuning descends on the JAX contact simulator, and its refusal rule sees
only the training batch there. Which of its accepted steps is best is decided
here instead, in the simulator the results are judged in: every accepted
step's parameters (``history.csv``, step 0 being the untuned controller) run
the task's sweep (:func:`~vlwip_jax.experiments.sweeps.run_sweep`, the same
code as the held-out test) on *validation* seeds that neither the training
batch nor the sweeps' test seeds use. The step with the fewest falls, then the
lowest mean metric over all validation episodes, is chosen, so the chosen
parameters never fall more often on the validation seeds than the untuned
controller does.

Files in the tuning folder ``out``:

* ``validation/step-KKKK/`` -- one sweep folder per candidate (chunks resume
  while the step's parameters are the same);
* ``validation.json`` -- the seeds, levels, every candidate's falls and means,
  the chosen step;
* ``params.json`` -- rewritten with the chosen step's parameters as
  ``"tuned"`` (``"selected_step"``; ``"best_step"`` stays the lowest training loss).
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np

from vlwip_jax.experiments import sweep_store as store
from vlwip_jax.experiments.sweeps import drive_plan, make_config, run_sweep
from vlwip_jax.experiments.sweep_store import SweepError
from vlwip_jax.tuning.controllers import PARAMS_FILE
from vlwip_jax.tuning.parameters import tunable
from vlwip_jax.tuning.settings import TuneSettings

__all__ = ["VALIDATION_FIRST_SEED", "VALIDATION_FILE", "Candidate", "accepted_steps", "score",
           "choose", "check_request", "validate_tuning"]

VALIDATION_FIRST_SEED = 2000  # clear of the sweeps' test seeds 0.. and the training's 1000..
VALIDATION_FILE = "validation.json"


class Candidate(NamedTuple):
    """One accepted step's validation: ``falls`` of ``episodes``, ``mean``
    of the task's metric over them, ``per_level`` ``{level: (mean, falls)}``."""

    step: int
    params: dict
    falls: int
    episodes: int
    mean: float
    per_level: dict


def accepted_steps(history: Sequence[dict], names: Sequence[str]) -> list[tuple[int, dict]]:
    """``(step, {name: value})`` of every row of ``history.csv`` that was not
    refused (the row's parameters are the ones its loss was evaluated at)."""
    return [(int(r["step"]), {n: float(r[n]) for n in names})
            for r in history if not r.get("refused", 0)]


def score(summary: dict, controller: str, metric: str) -> tuple[int, int, float, dict]:
    """``(falls, episodes, mean, per_level)`` of one controller in a sweep's summary."""
    res = summary["results"][controller]
    falls = sum(int(v["terminated"]) for v in res.values())
    n = sum(int(v[metric]["n"]) for v in res.values())
    mean = sum(v[metric]["mean"] * v[metric]["n"] for v in res.values()) / max(n, 1)
    per_level = {lv: (float(v[metric]["mean"]), int(v["terminated"])) for lv, v in res.items()}
    return falls, n, float(mean), per_level


def choose(candidates: Sequence[Candidate]) -> Candidate:
    """Fewest falls, then the lowest mean (a NaN mean ranks last), then the earliest step."""
    if not candidates:
        raise SweepError("no accepted step to choose from")
    return min(candidates, key=lambda c: (c.falls, c.mean if math.isfinite(c.mean) else math.inf,
                                          c.step))


def check_request(settings: TuneSettings, first_seed: int, seeds: int,
                  levels: Sequence[float] | None = None) -> None:
    """Refuse (:class:`SweepError`, naming the value) validation seeds that are
    not a positive count, or that overlap the training seeds or the sweeps'
    test seeds, and bad levels; before any work."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise SweepError(f"validation seeds must be a positive integer, got {seeds!r}")
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise SweepError(f"the first validation seed must be a non-negative integer, "
                         f"got {first_seed!r}")
    clash = settings.seed_overlap(range(first_seed, first_seed + seeds),
                                  ("training", "check", "sweeps' test"))
    if clash:
        raise SweepError(f"validation seeds {clash}; pick another first seed")
    make_config(settings.task, levels=levels, trials=seeds, seed=first_seed)


def validate_tuning(out: Path | str, settings: TuneSettings, history: Sequence[dict], *,
                    seeds: int, first_seed: int = VALIDATION_FIRST_SEED,
                    levels: Sequence[float] | None = None, physics: str | None = None,
                    robot=None, progress=sys.stderr) -> dict:
    """Run every accepted step of a tuning in the task's sweep on ``seeds``
    validation seeds (``first_seed ..``) at ``levels`` (default: the sweep's),
    choose one (:func:`choose`), write ``validation.json`` and rewrite
    ``params.json`` (module docstring). Returns the ``validation.json`` dict.
    Raises :class:`~vlwip_jax.experiments.sweep_store.SweepError` on seeds that
    overlap the training or test seeds."""
    out = Path(out)
    kind = settings.task
    check_request(settings, first_seed, seeds, levels)
    param = tunable(settings.controller, kind)
    config = make_config(kind, levels=levels, trials=seeds, seed=first_seed, physics=physics,
                         params=robot)
    metric = config.metrics[0]
    controller = f"{settings.controller}-tuned"
    params_path = out / PARAMS_FILE
    base = json.loads(params_path.read_text())
    losses = {int(r["step"]): (float(r["loss"]), int(r["falls"])) for r in history}
    plan_cache = out / "validation" / "plan_t1.npz"
    if kind == "noise":  # one T1 solve (or the cached one) for every candidate's sweep
        drive_plan(config.params, cache=plan_cache)
    candidates = []
    steps = accepted_steps(history, param.names)
    for i, (step, values) in enumerate(steps):
        folder = out / "validation" / f"step-{step:04d}"
        folder.mkdir(parents=True, exist_ok=True)
        # a sweep's chunks resume by controller name: another tuning's step in
        # this folder (after `vlwip tune --fresh`) must not be reused
        old = folder / PARAMS_FILE
        stale = old.exists() and json.loads(old.read_text()).get("tuned") != values
        store.write_atomic(folder / PARAMS_FILE, json.dumps(
            {"controller": settings.controller, "task": kind, "step": step, "tuned": values},
            indent=2) + "\n")
        if kind == "noise":
            shutil.copyfile(plan_cache, folder / "plan_t1.npz")
        if progress is not None:
            print(f"validate {kind}: step {step} ({i + 1}/{len(steps)}), seeds {first_seed}.."
                  f"{first_seed + seeds - 1}, levels {list(config.levels)}", file=progress,
                  flush=True)
        summary = run_sweep(config, [controller], folder, tuned=folder, progress=progress,
                            figures=False, fresh=stale)
        falls, n, mean, per_level = score(summary, controller, metric)
        candidates.append(Candidate(step, values, falls, n, mean, per_level))
        if progress is not None:
            print(f"validate {kind}: step {step}: falls {falls}/{n}, mean {metric} {mean:.4g}",
                  file=progress, flush=True)
    chosen = choose(candidates)
    result = {
        "controller": settings.controller, "task": kind, "metric": metric,
        "seeds": [first_seed, first_seed + seeds - 1], "levels": list(config.levels),
        "physics": config.physics, "rule": "fewest falls, then the lowest mean metric",
        "chosen_step": chosen.step, "best_train_step": base.get("best_step"),
        "candidates": [dict(step=c.step, train_loss=losses[c.step][0],
                            train_falls=losses[c.step][1], falls=c.falls,
                            episodes=c.episodes, mean=c.mean,
                            per_level={lv: {"mean": m, "falls": f}
                                       for lv, (m, f) in c.per_level.items()},
                            params=c.params) for c in candidates],
    }
    store.write_atomic(out / VALIDATION_FILE, json.dumps(result, indent=2) + "\n")
    base.update(tuned=chosen.params, selected_step=chosen.step,
                selected_by=f"validation in C MuJoCo ({VALIDATION_FILE})",
                log_ratio={n: float(np.log(chosen.params[n] / param.reference[n]))
                           for n in param.names})
    store.write_atomic(params_path, json.dumps(base, indent=2) + "\n")
    return result
