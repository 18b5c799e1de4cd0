"""The tuning loop: optax (clip + Adam) on the log-ratios of the controller's
parameters (:mod:`~vlwip_jax.tuning.parameters`: the PD's gains or the MPC's
tracking weights), one progress line
per step, a checkpoint after every step, resume on rerun.

Files in ``out``:

* ``settings.json`` -- the :class:`~vlwip_jax.tuning.settings.TuneSettings`
  (a rerun with other settings is refused);
* ``checkpoint.npz`` -- step, theta, optimiser state, best theta so far, and
  a checksum of them (checked when read back);
* ``history.csv`` -- one row per step (at the parameters *before* its update):
  ``step, loss, grad_norm, falls, fallbacks, dropped, refused, metric, wall_s``
  and the parameters (the PD's six gains, or the MPC's tracking weights);
  ``fallbacks``: control steps of the batch whose controller fell back (an
  MPC step that applied its last plan's policy; 0 for the PD); ``dropped``:
  episodes whose gradient was not finite and was left out of the batch mean
  (a descent blind to them, e.g. to the falls whose gradients are NaN, shows
  here); ``refused``: 1 where the step was refused (below).

A step is *refused* when the parameters it reached are worse in a way the
loss may not show: more training episodes fall than at any accepted
parameters by more than a fall count's noise (:func:`more_falls`), more
episode gradients are not finite than at the last accepted parameters, more
episodes of the held-out batch fall (``TuneSettings.check_seeds``, run
forward; column ``check_falls``; the same noise margin), or the loss or
gradient is not finite (:func:`refusal`).
The next evaluation is then back on the way
from the last accepted parameters with the update halved, and the next
accepted update is scaled likewise (the scale doubles again, up to 1, after
each accepted step); the best parameters are the lowest loss among accepted
steps.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.tuning import gains as gains_lib
from vlwip_jax.tuning.losses import batch_metrics
from vlwip_jax.tuning.objective import check_batch, loss_and_grad, objective, training_batch
from vlwip_jax.tuning.parameters import tunable
from vlwip_jax.tuning.settings import TuneSettings, TuningError

__all__ = ["TuneResult", "optimizer", "tune", "load_checkpoint", "HISTORY_COLUMNS",
           "history_columns", "refusal", "more_falls"]

_norm = getattr(getattr(optax, "tree", None), "norm", None) or optax.global_norm
_STEP_COLUMNS = ("step", "loss", "grad_norm", "falls", "fallbacks", "dropped", "refused", "metric",
                 "wall_s")
STEP_SHRINK = 0.5  # a refused step's update is scaled by this; an accepted one grows it back
FALL_NOISE_SIGMAS = 2.0  # a fall count is refused beyond this many Poisson standard deviations
HISTORY_COLUMNS = _STEP_COLUMNS + gains_lib.GAIN_NAMES  # the PD's


def history_columns(settings: TuneSettings) -> tuple[str, ...]:
    """The columns of ``history.csv``: the step's numbers (``check_falls`` with
    a held-out batch), then the parameters."""
    check = ("check_falls",) if settings.check_seeds else ()
    return _STEP_COLUMNS + check + tunable(settings.controller, settings.task).names


class TuneResult(NamedTuple):
    """``theta``: final log-gains; ``best_theta``/``best_loss``/``best_step``:
    the lowest training loss seen; ``history``: rows of ``history.csv``;
    ``step_times``: wall time of each step run here [s] (the first includes
    compilation)."""

    theta: dict
    best_theta: dict
    best_loss: float
    best_step: int
    history: list
    step_times: list


class Accepted(NamedTuple):
    """What a step is compared with: the fewest training ``falls`` of any
    accepted evaluation, the last accepted one's ``dropped`` (non-finite)
    episode gradients, and the fewest falls of the held-out batch
    (``check_falls``, 0 without one). The fewest, not the last: steps each
    within the noise of the one before must not add up to many more falls."""

    falls: int
    dropped: int
    check_falls: int = 0

    def after(self, falls: int, dropped: int, check_falls: int = 0) -> "Accepted":
        """The comparison after accepting an evaluation with these numbers."""
        return Accepted(min(self.falls, falls), dropped, min(self.check_falls, check_falls))


def more_falls(falls: int, fewest: int) -> bool:
    """Whether ``falls`` exceeds ``fewest`` by more than a fall count's noise:
    ``falls > fewest + 2 sqrt(max(fewest, 1))`` (two standard deviations of a
    Poisson count, at least 2 falls). Which episodes of a fixed batch fall
    changes with small moves of the parameters (moves of 0.03-1 % changed a
    200-episode count by 0-4, `docs/tuning.md`): compared strictly, a step
    is refused by luck, and after one step that fell 0 times every later
    step that falls once is refused."""
    return falls > fewest + FALL_NOISE_SIGMAS * math.sqrt(max(fewest, 1))


def refusal(loss: float, grad_norm: float, falls: int, dropped: int,
            accepted: Accepted | None, check_falls: int = 0) -> str | None:
    """Why the step that reached these numbers is refused, or ``None`` (the
    first evaluation, ``accepted=None``, is only refused when not finite)."""
    if not (math.isfinite(loss) and math.isfinite(grad_norm)):
        return f"loss or gradient not finite (loss {loss}, grad norm {grad_norm})"
    if accepted is None:
        return None
    if more_falls(falls, accepted.falls):
        return f"falls {accepted.falls} -> {falls}"
    if dropped > accepted.dropped:
        return f"non-finite episode gradients {accepted.dropped} -> {dropped}"
    if more_falls(check_falls, accepted.check_falls):
        return f"check falls {accepted.check_falls} -> {check_falls}"
    return None


def optimizer(settings: TuneSettings) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(settings.clip_norm),
                       optax.adam(settings.learning_rate))


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _checksum(leaves) -> str:
    h = hashlib.sha256()
    for a in leaves:
        h.update(np.ascontiguousarray(np.asarray(a, np.float64)).tobytes())
    return h.hexdigest()


def _save_checkpoint(out: Path, step: int, theta, opt_state, best_theta, best_loss, best_step,
                     base_theta=None, accepted: Accepted | None = None, scale: float = 1.0):
    trees = (theta, opt_state, best_theta) + (() if base_theta is None else (base_theta,))
    leaves = jax.tree.leaves(trees)
    arrays = {f"leaf{i:03d}": np.asarray(a) for i, a in enumerate(leaves)}
    meta = dict(step=step, best_loss=best_loss, best_step=best_step, n_leaves=len(leaves),
                checksum=_checksum(leaves), scale=scale,
                accepted=None if accepted is None else list(accepted))
    buf = io.BytesIO()
    np.savez(buf, meta=json.dumps(meta), **arrays)
    _write_atomic(out / "checkpoint.npz", buf.getvalue())


def load_checkpoint(out: Path, template, loop_state: bool = False):
    """``(step, theta, opt_state, best_theta, best_loss, best_step)`` from
    ``out/checkpoint.npz``, shaped like ``template = (theta, opt_state,
    best_theta)``; :class:`TuningError` if its structure or checksum does not
    match. ``loop_state``: the template has a fourth tree, the last accepted
    theta, and ``(base_theta, Accepted or None, scale)`` is appended."""
    z = np.load(Path(out) / "checkpoint.npz")
    meta = json.loads(str(z["meta"]))
    treedef = jax.tree.structure(template)
    tleaves = jax.tree.leaves(template)
    if meta["n_leaves"] != len(tleaves):
        raise TuningError(f"{out}/checkpoint.npz has {meta['n_leaves']} arrays, expected "
                          f"{len(tleaves)}: another optimiser? use another --out or --fresh")
    leaves = [z[f"leaf{i:03d}"] for i in range(len(tleaves))]
    if _checksum(leaves) != meta["checksum"]:
        raise TuningError(f"{out}/checkpoint.npz fails its checksum (corrupt); use --fresh")
    for a, t in zip(leaves, tleaves):
        if np.shape(a) != np.shape(t):
            raise TuningError(f"{out}/checkpoint.npz array shape {np.shape(a)} != {np.shape(t)}")
    leaves = [jnp.asarray(a, jnp.asarray(t).dtype) for a, t in zip(leaves, tleaves)]
    trees = jax.tree.unflatten(treedef, leaves)
    head = (meta["step"], *trees[:3], meta["best_loss"], meta["best_step"])
    if not loop_state:
        return head
    accepted = meta.get("accepted")
    return head + (trees[3], None if accepted is None else Accepted(*accepted),
                   float(meta.get("scale", 1.0)))


def _read_history(out: Path) -> list[dict]:
    path = out / "history.csv"
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [{k: float(v) if k != "step" else int(v) for k, v in r.items()}
                for r in csv.DictReader(f)]


def _write_history(out: Path, rows: list[dict], columns=HISTORY_COLUMNS) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    for r in rows:
        # a column a resumed folder's older rows lack is written as nan
        w.writerow({k: (repr(float(r.get(k, math.nan))) if k != "step" else int(r[k]))
                    for k in columns})
    _write_atomic(out / "history.csv", buf.getvalue().encode())


def _prepare_out(out: Path, settings: TuneSettings, fresh: bool) -> bool:
    """Create ``out``; returns whether a checkpoint of the same settings is there to resume."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "settings.json"
    want = json.loads(json.dumps(settings.to_json()))
    if fresh:
        for name in ("checkpoint.npz", "history.csv"):
            (out / name).unlink(missing_ok=True)
    elif path.exists():
        have = json.loads(path.read_text())
        # ``steps`` may grow: a resumed run can go further
        # a key the folder predates counts as its default value
        default = json.loads(json.dumps(dataclasses.asdict(TuneSettings())))
        diff = sorted(k for k in set(have) | set(want)
                      if k != "steps" and have.get(k, default.get(k)) != want.get(k))
        if diff:
            raise TuningError(f"{out} holds a tuning with other settings (differ: {', '.join(diff)}); "
                              "use another --out or --fresh")
    _write_atomic(path, (json.dumps(want, indent=2) + "\n").encode())
    return (out / "checkpoint.npz").exists()


_GRAD_FNS: dict = {}


def _grad_fn(settings: TuneSettings, robot: VLWIPParams, plan):
    """The jitted ``value_and_grad`` of the objective, reused across calls
    with the same settings (but ``steps``), robot and plan object."""
    key = (dataclasses.replace(settings, steps=1), robot, id(plan))
    try:
        hash(key)
    except TypeError:  # array-valued robot parameters: no reuse
        return jax.jit(loss_and_grad(settings, robot, plan))
    if key not in _GRAD_FNS:
        _GRAD_FNS.clear()  # one at a time: each holds a compiled episode
        _GRAD_FNS[key] = (jax.jit(loss_and_grad(settings, robot, plan)), plan)
    return _GRAD_FNS[key][0]


def tune(settings: TuneSettings, out: Path | str, robot: VLWIPParams | None = None, plan=None,
         progress="stderr", fresh: bool = False, theta0: dict | None = None) -> TuneResult:
    """Run (or resume) a tuning; writes ``settings.json``, ``checkpoint.npz``
    and ``history.csv`` in ``out`` after every step.

    Args:
      settings: validated here.
      out: output folder.
      robot: robot parameters (default :class:`VLWIPParams`).
      plan: the T1 plan ``(t, states, controls)`` (T4 only).
      progress: a text stream for the progress lines, ``None``, or
        ``"stderr"`` (``sys.stderr`` at the time of the call).
      fresh: discard a checkpoint in ``out``.
      theta0: start log-ratios (default: the untuned controller's, all 0).
    """
    settings = settings.validate()
    if isinstance(progress, str) and progress == "stderr":
        progress = sys.stderr
    robot = VLWIPParams() if robot is None else robot
    out = Path(out)
    resume = _prepare_out(out, settings, fresh)
    opt = optimizer(settings)
    param = tunable(settings.controller, settings.task)
    columns = history_columns(settings)
    theta = param.zero(jnp.result_type(float)) if theta0 is None else theta0
    theta = {k: jnp.asarray(v, jnp.result_type(float)) for k, v in theta.items()}
    opt_state = opt.init(theta)
    best_theta, best_loss, best_step, start = theta, math.inf, -1, 0
    # the last accepted evaluation's theta (a refused step goes back towards
    # it), and what a step is compared with (Accepted)
    base_theta, accepted, scale = theta, None, 1.0
    history = []
    if resume:
        (start, theta, opt_state, best_theta, best_loss, best_step, base_theta, accepted,
         scale) = load_checkpoint(out, (theta, opt_state, best_theta, base_theta),
                                  loop_state=True)
        history = _read_history(out)[:start]
        if len(history) != start:
            raise TuningError(f"{out}/history.csv has {len(history)} rows, the checkpoint "
                              f"{start} steps; use --fresh")
        if progress is not None:
            print(f"tune {settings.task}: resuming at step {start} from {out / 'checkpoint.npz'} "
                  f"(best loss {best_loss:.4g} at step {best_step})", file=progress, flush=True)
    batch = training_batch(settings, robot)
    grad_fn = _grad_fn(settings, robot, plan)
    if settings.check_seeds:  # forward only: the held-out batch's falls
        held_out = check_batch(settings, robot)
        forward = jax.jit(objective(settings, robot, plan))
    metric = "mean_abs_thetad" if settings.task == "terrain" else "final_error"
    step_times = []
    for step in range(start, settings.steps):
        t0 = time.perf_counter()
        (loss, recs), grads, dropped = grad_fn(theta, batch)
        dropped = int(dropped)
        loss = float(loss)
        gnorm = float(_norm(grads))
        wall = time.perf_counter() - t0
        step_times.append(wall)
        m = batch_metrics(settings.task, recs)
        falls = int(np.sum(m["fell"]))
        fallbacks = int(np.sum(np.asarray(recs.fallbacks)))
        gains = param.floats(theta, settings.log_bound)
        check = {}
        if settings.check_seeds:
            _, check_recs = forward(theta, held_out)
            check = dict(check_falls=int(np.sum(batch_metrics(settings.task,
                                                              check_recs)["fell"])))
        why = refusal(loss, gnorm, falls, dropped, accepted, **check)
        if why is not None and accepted is None:
            raise TuningError(f"the loss or its gradient is not finite at the start "
                              f"(loss {loss}, grad norm {gnorm})")
        row = dict(step=step, loss=loss, grad_norm=gnorm, falls=falls, fallbacks=fallbacks,
                   dropped=dropped,
                   refused=int(why is not None), metric=float(np.mean(m[metric])), wall_s=wall,
                   **check, **gains)
        history.append(row)
        if why is None:
            if loss < best_loss:
                best_theta, best_loss, best_step = theta, loss, step
            base_theta = theta
            accepted = (Accepted(falls, dropped, **check) if accepted is None
                        else accepted.after(falls, dropped, **check))
            updates, opt_state = opt.update(grads, opt_state, theta)
            updates = jax.tree.map(lambda u: scale * u, updates)
            theta = gains_lib.project(optax.apply_updates(theta, updates), settings.log_bound)
            scale = min(1.0, scale / STEP_SHRINK)
        else:  # back towards the last accepted theta, the update shrunk (inside the box)
            scale *= STEP_SHRINK
            theta = jax.tree.map(lambda a, b: b + STEP_SHRINK * (a - b), theta, base_theta)
        if progress is not None:
            print(f"tune {settings.task} step {step + 1}/{settings.steps}: loss {loss:.4f}, "
                  f"grad norm {gnorm:.3g}, falls {falls}/{settings.train_seeds}, "
                  + (f"check falls {check['check_falls']}/{settings.check_seeds}, "
                     if check else "")
                  + (f"fallbacks {fallbacks}, " if settings.controller == "mpc" else "")
                  + f"{metric} "
                  f"{row['metric']:.4f}, {wall:.1f} s"
                  + (f", {dropped} episode gradient(s) not finite, left out" if dropped else "")
                  + ("" if why is None else f" (refused: {why}; step scale now {scale:g})"),
                  file=progress, flush=True)
        _write_history(out, history, columns)
        _save_checkpoint(out, step + 1, theta, opt_state, best_theta, best_loss, best_step,
                         base_theta, accepted, scale)
    return TuneResult(theta, best_theta, best_loss, best_step, history, step_times)
