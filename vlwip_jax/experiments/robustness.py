"""Pushes and a wrong model: the controllers' limits in C MuJoCo.

The four controllers (:data:`CONTROLLERS`) are built once, for the nominal
robot; every episode runs one of them in C MuJoCo
(:func:`vlwip_jax.sim.closed_loop.run_mujoco`) on a scene built from the
*simulated* robot's parameters, optionally with a push
(:class:`~vlwip_jax.sim.closed_loop.Push`):

* :func:`push_limits` -- per controller, push time and direction, the
  largest 50 ms force on the body it survives (bisection,
  :class:`~vlwip_jax.tasks.robustness.PushTest`);
* :func:`mismatch` -- per controller and case, the outcome with the
  simulated robot's mass, wheel radius or ``mu`` changed
  (:data:`~vlwip_jax.tasks.robustness.MISMATCH_CASES`,
  :class:`~vlwip_jax.tasks.robustness.ModelMismatch`).

Every episode's outcome is a row of a :class:`ResultStore` (JSON lines,
appended as it is made, read back on a rerun so that finished rows are not
run again); :func:`push_markdown` and :func:`mismatch_markdown` make the
tables of ``docs/reliability.md``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from vlwip_jax.experiments.common import PlanFailed, Progress, RequestError, quiet
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import S
from vlwip_jax.tasks import CONTROL_PERIOD, DriveTask, JumpTask, NoiseSweep, TerrainSweep
from vlwip_jax.tasks.robustness import (JUMP_EPISODES, MISMATCH_CASES, ModelMismatch,
                                        PushTest, mismatch_changes)

__all__ = ["CONTROLLERS", "Bench", "build_benches", "run_case", "bisect_limit",
           "ResultStore", "push_limits", "mismatch", "grid_cases", "push_markdown",
           "mismatch_markdown"]

CONTROLLERS = ("drive-mpc", "drive-pd", "jump-mpc", "jump-track")


class Bench(NamedTuple):
    """A controller under test: ``name`` (in :data:`CONTROLLERS`), ``task``
    (``"drive"`` or ``"jump"``), the :class:`~vlwip_jax.controller.Controller`
    and the nominal episode length [s]."""

    name: str
    task: str
    controller: object
    duration: float


def build_benches(names, params: VLWIPParams | None = None, plan=None,
                  progress: Progress = quiet) -> dict[str, Bench]:
    """The controllers ``names`` for the nominal robot ``params``; ``plan``
    a T3 :class:`~vlwip_jax.control.jump.JumpPlan` (solved here if a jump
    controller needs it and none is given, ~15 s). Raises
    :class:`RequestError` for an unknown name, :class:`PlanFailed` if a
    plan does not converge."""
    from vlwip_jax.control import pd_tracking_controller
    from vlwip_jax.control.jump import jump_controller, jump_plan
    from vlwip_jax.control.jump_mpc import jump_mpc_controller
    from vlwip_jax.control.mpc import drive_plan, mpc_controller

    bad = [n for n in names if n not in CONTROLLERS]
    if bad:
        raise RequestError(f"unknown controller {bad[0]!r}; choose from {', '.join(CONTROLLERS)}")
    params = default_params() if params is None else params
    drive, jump = DriveTask(), JumpTask()
    episode = NoiseSweep().episode
    if plan is None and any(n.startswith("jump") for n in names):
        progress("solving the T3 plan (one multiple-shooting solve, ~15 s) ...")
        try:
            plan = jump_plan(params, jump)
        except RuntimeError as err:
            raise PlanFailed(str(err)) from None
    out = {}
    for name in names:
        if name == "drive-mpc":
            c = mpc_controller("drive", params, period=CONTROL_PERIOD["mpc"], drive_task=drive)
            out[name] = Bench(name, "drive", c, episode)
        elif name == "drive-pd":
            try:
                t, X, U = drive_plan(params, drive)
            except RuntimeError as err:
                raise PlanFailed(str(err)) from None
            c = pd_tracking_controller(params, t, X, U, period=CONTROL_PERIOD["pd"])
            out[name] = Bench(name, "drive", c, episode)
        elif name == "jump-mpc":
            c = jump_mpc_controller(params, plan, period=CONTROL_PERIOD["mpc"], task=jump)
            out[name] = Bench(name, "jump", c, JUMP_EPISODES[name])
        else:
            c = jump_controller(params, plan, period=CONTROL_PERIOD["mpc"], task=jump)
            out[name] = Bench(name, "jump", c, JUMP_EPISODES[name])
    return out


def run_case(bench: Bench, sim_params: VLWIPParams, push=None,
             duration: float | None = None) -> dict:
    """One C MuJoCo episode of ``bench`` on the robot ``sim_params`` (box
    body; flat ground for the drive, the T3 pit for the jump), from the
    task's start on that robot, with an optional
    :class:`~vlwip_jax.sim.closed_loop.Push`. Returns the outcome (JSON-ready):
    ``success`` (T1: :func:`~vlwip_jax.sim.closed_loop.drive_success`; T3:
    :func:`~vlwip_jax.control.jump.jump_metrics`), ``fell`` (``|theta|``
    beyond T5's fall angle at some time), ``error`` (T1's goal error or T3's
    ``|x - x_goal|`` at the end) [m], ``max_abs_theta`` [rad], ``fallbacks``."""
    from vlwip_jax.control.jump import jump_metrics
    from vlwip_jax.sim import closed_loop, mujoco_model

    duration = bench.duration if duration is None else duration
    if bench.task == "drive":
        task = DriveTask()
        scene = mujoco_model.make_scene(sim_params, "flat")
    else:
        task = JumpTask()
        scene = mujoco_model.make_scene(sim_params, "pit", terrain=task.terrain())
    ep = closed_loop.run_mujoco(bench.controller, scene, task.start_state(sim_params), duration,
                                push=push)
    max_theta = float(np.max(np.abs(ep.states[:, S.theta])))
    out = {"fell": bool(not np.all(np.isfinite(ep.states))
                        or max_theta > TerrainSweep().fall_angle),
           "max_abs_theta": max_theta, "fallbacks": int(np.sum(ep.fallback)),
           "final_x": float(ep.states[-1, S.x]), "duration_s": float(ep.t[-1])}
    if bench.task == "drive":
        out.update(success=closed_loop.drive_success(ep.states[-1], task.x_goal),
                   error=closed_loop.goal_error(ep.states[-1], task.x_goal))
    else:
        m = jump_metrics(ep.states, sim_params, task)
        out.update(success=m["success"], error=m["x_error"], cleared=m["cleared"])
    return out


def bisect_limit(survives: Callable[[float], bool], force_max: float,
                 resolution: float) -> tuple[float, float]:
    """``(survived, failed)`` [N]: the bracket, ``resolution`` wide, around
    the smallest force in ``[0, force_max]`` that ``survives(F)`` fails
    (``failed = inf`` if it survives ``force_max``; ``survived = 0`` if it
    fails even without a push). Assumes one threshold."""
    if survives(force_max):
        return force_max, math.inf
    lo, hi = 0.0, float(force_max)
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if survives(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


class ResultStore:
    """Rows (dicts with a ``key``) in a JSON-lines file: each appended and
    flushed as it is made; a rerun reads the finished rows back (a last line
    cut by a crash is dropped and its row run again)."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.rows: dict[str, dict] = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(row, dict) and "key" in row:
                    self.rows[row["key"]] = row
            # rewrite without a cut line, so appends start on a fresh line
            self.path.write_text("".join(json.dumps(r) + "\n" for r in self.rows.values()))

    def get(self, key: str) -> dict | None:
        return self.rows.get(key)

    def add(self, row: dict) -> dict:
        self.rows[row["key"]] = row
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
        return row


def _cached(store: ResultStore, key: str, make: Callable[[], dict]) -> dict:
    row = store.get(key)
    return row if row is not None else store.add({"key": key, **make()})


def push_limits(benches: dict[str, Bench], store: ResultStore,
                params: VLWIPParams | None = None, test: PushTest = PushTest(),
                progress: Progress = quiet) -> list[dict]:
    """Per controller, push time of its task and direction, the survived /
    failed forces (:func:`bisect_limit`); every episode a row of ``store``."""
    from vlwip_jax.sim.closed_loop import Push

    params = default_params() if params is None else params
    limits = []
    for name, bench in benches.items():
        times = test.drive_times if bench.task == "drive" else test.jump_times
        for t_push in times:
            duration = max(bench.duration, t_push + test.recovery)
            for sign in (1.0, -1.0):
                def survives(force, name=name, bench=bench, t_push=t_push, sign=sign,
                             duration=duration):
                    F = sign * force
                    key = f"push/{name}/t={t_push:g}/F={F:+.4g}"
                    row = _cached(store, key, lambda: dict(
                        kind="push", controller=name, t=t_push, force=F,
                        **run_case(bench, params, Push(t_push, test.duration, (F, 0.0)),
                                   duration)))
                    return bool(row["success"])

                ok, bad = bisect_limit(survives, test.force_max, test.resolution)
                row = store.get(f"push/{name}/t={t_push:g}/F={sign * bad:+.4g}")
                how = "" if row is None else ("fell" if row["fell"] else "off the goal")
                limits.append({"controller": name, "t": t_push, "sign": sign,
                               "survived": ok, "failed": bad, "failed_by": how})
                progress(f"push {name} t = {t_push:g} s, {'+' if sign > 0 else '-'}x: "
                         f"survives {ok:g} N, fails {bad:g} N {how}")
    return limits


def mismatch(benches: dict[str, Bench], store: ResultStore, cases: dict | None = None,
             params: VLWIPParams | None = None, progress: Progress = quiet) -> list[dict]:
    """Per case (``name -> {field: factor}``, default the nominal robot and
    :data:`MISMATCH_CASES`) and controller, the episode's outcome on the
    changed robot; every episode a row of ``store``."""
    params = default_params() if params is None else params
    cases = {"nominal": {}, **MISMATCH_CASES} if cases is None else cases
    rows = []
    for case, factors in cases.items():
        sim = params.replace(**mismatch_changes(params, factors))
        for name, bench in benches.items():
            key = f"mismatch/{name}/{case}"
            row = _cached(store, key, lambda: dict(kind="mismatch", controller=name,
                                                   case=case, factors=factors,
                                                   **run_case(bench, sim)))
            rows.append(row)
            progress(f"mismatch {case:>12}: {name:<10} "
                     f"{'ok  ' if row['success'] else 'FAIL'} error {row['error']:.3g} m, "
                     f"max |theta| {row['max_abs_theta']:.2f} rad")
    return rows


def grid_cases(grid: ModelMismatch = ModelMismatch(), params: VLWIPParams | None = None):
    """The finer grid's cases (:meth:`ModelMismatch.cases` for ``params``' ``mu``)."""
    params = default_params() if params is None else params
    return grid.cases(float(params.mu))


def push_markdown(limits: list[dict]) -> str:
    """A table: controller, push time, the survived / failed force each way."""
    def cell(v):
        return "> 400" if not math.isfinite(v) else f"{v:.0f}"

    by = {}
    for r in limits:
        by.setdefault((r["controller"], r["t"]), {})[r["sign"]] = r
    lines = ["| controller | push at [s] | +x survives / fails [N] | -x survives / fails [N] |",
             "| --- | --- | --- | --- |"]
    for (name, t), d in by.items():
        cells = [f"{d[s]['survived']:.0f} / {cell(d[s]['failed'])}"
                 + (f" ({d[s]['failed_by']})" if d[s].get("failed_by") else "")
                 if s in d else "-" for s in (1.0, -1.0)]
        lines.append(f"| {name} | {t:g} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def mismatch_markdown(rows: list[dict]) -> str:
    """A table: case x controller, ``ok`` or ``FAIL`` with the error [m]."""
    names = list(dict.fromkeys(r["controller"] for r in rows))
    cases = list(dict.fromkeys(r["case"] for r in rows))
    cell = {(r["case"], r["controller"]): r for r in rows}
    lines = ["| simulated robot | " + " | ".join(names) + " |",
             "| --- |" + " --- |" * len(names)]
    for case in cases:
        out = []
        for n in names:
            r = cell.get((case, n))
            if r is None:
                out.append("-")
            else:
                out.append(f"{'ok' if r['success'] else '**FAIL**'} "
                           f"({r['error'] * 100:.1f} cm{', fell' if r['fell'] else ''})")
        lines.append(f"| {case} | " + " | ".join(out) + " |")
    lines.append("| succeeded | " + " | ".join(
        f"{sum(cell[(c, n)]['success'] for c in cases if (c, n) in cell)} / "
        f"{sum((c, n) in cell for c in cases)}" for n in names) + " |")
    return "\n".join(lines) + "\n"
