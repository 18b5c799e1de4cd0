"""Corrupt sensor readings vs outcome, per controller: the tables of
``docs/reliability.md`` ("Corrupt readings").

Each controller of ``vlwip mpc`` -- drive (T1): the paper's PD tracking the
T1 plan, the T1 MPC with its Kalman filter; jump (T3, the pit scene): the
plan's LQR tracker, the jump MPC -- runs in C MuJoCo from its task's start,
clean and with corrupt readings injected (:class:`ReadingFault`: one
reading, or every reading for 50 ms), behind the reading gate
(:func:`vlwip_jax.control.gating.gated`, what ``vlwip mpc`` runs) and, with
``--raw``, without it (and the drive MPC without its Kalman filter's
innovation gate, as before issue 14; ``drive-mpc-filter-gate``: with that
gate alone). Each cell records the task's own success, the goal
error, whether it fell, the rejected readings and the distance of the final
``x`` from the clean run's.

    PYTHONPATH=. python scripts/reliability_table.py --out out/reliability
    PYTHONPATH=. python scripts/reliability_table.py --out out/reliability --raw \\
        --rows x=1e3 x=1e6 theta=1e6 xd=100 "burst theta=nan"
    PYTHONPATH=. python scripts/reliability_table.py --out out/rel_after \\
        --controllers jump-track jump-mpc --rows xd=2 xd=true+1 theta=true-0.1 \\
        --before out/rel_before

Rows ``NAME=true+D`` / ``NAME=true-D`` read the true value plus or minus
``D`` at the fault's time (from the clean cell, which records the state
there); ``--before DIR`` also writes OUT/compare.md, DIR's gated cells
beside these (e.g. DIR made with another version of the gate).

Cells are saved to OUT/results.json as they finish (a rerun skips the cells
already there); OUT/table.md is written from that file when read back.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from vlwip_jax.control import pd_tracking_controller  # noqa: E402
from vlwip_jax.control.jump import jump_controller, jump_metrics, jump_plan  # noqa: E402
from vlwip_jax.control.estimation import KalmanSettings  # noqa: E402
from vlwip_jax.control.jump_mpc import jump_mpc_controller  # noqa: E402
from vlwip_jax.control.mpc import MPCSettings, drive_plan, mpc_controller  # noqa: E402
from vlwip_jax.experiments.episodes import EpisodeOptions, gate_readings  # noqa: E402
from vlwip_jax.model.params import default_params  # noqa: E402
from vlwip_jax.model.state import S, STATE_NAMES  # noqa: E402
from vlwip_jax.sim import closed_loop, mujoco_model  # noqa: E402
from vlwip_jax.sim.closed_loop import ReadingFault  # noqa: E402
from vlwip_jax.tasks import CONTROL_PERIOD, DriveTask, JumpTask, NoiseSweep  # noqa: E402

CONTROLLERS = ("drive-pd", "drive-mpc", "jump-track", "jump-mpc")
# raw: the drive MPC without its filter's innovation gate too (as before issue 14), and
# with it alone (the library's default without the wrapper)
RAW_CONTROLLERS = CONTROLLERS + ("drive-mpc-filter-gate",)
BURST = 0.05  # s: the longest burst the controllers must survive (issue 14)
FELL = 1.0  # rad: |theta| at the end beyond this: lying on the support wheels or worse

# row name -> [(component, value)], and whether it lasts BURST (else one reading)
ROWS = {
    "clean": ([], False),
    "x=1e3": ([("x", 1e3)], False),
    "x=1e6": ([("x", 1e6)], False),
    "x=-1e6": ([("x", -1e6)], False),
    "x=1e12": ([("x", 1e12)], False),
    "z=1e6": ([("z", 1e6)], False),
    "l=1e6": ([("l", 1e6)], False),
    "theta=1e3": ([("theta", 1e3)], False),
    "theta=1e6": ([("theta", 1e6)], False),
    "theta=inf": ([("theta", np.inf)], False),
    "xd=100": ([("xd", 100.0)], False),
    "ld=100": ([("ld", 100.0)], False),
    "thetad=100": ([("thetad", 100.0)], False),
    "all=nan": ([(name, np.nan) for name in STATE_NAMES], False),
    "theta=0.3": ([("theta", 0.3)], False),
    "xd=15": ([("xd", 15.0)], False),
    # inside the gate's tolerance (xd: 3 m/s): passed on
    "xd=4": ([("xd", 4.0)], False),
    # single speed and position outliers in flight (issue 14: the flight rows); "true+1":
    # the true value at the fault's time (the clean run's) plus 1
    **{f"{name}={value:g}": ([(name, value)], False)
       for name in ("xd", "zd", "ld", "thetad") for value in (2.0, 4.0, 10.0, 100.0)
       if f"{name}={value:g}" not in ("xd=4", "xd=100", "ld=100", "thetad=100")},
    **{f"{name}=true{sign}{step:g}": ([(name, f"true{sign}{step:g}")], False)
       for name, steps in (("xd", (1.0,)), ("zd", (1.0,)), ("ld", (1.0,)),
                           ("thetad", (1.0,)), ("x", (0.02, 0.05)),
                           ("theta", (0.05, 0.1)))
       for step in steps for sign in "+-"},
    "burst x=1e6": ([("x", 1e6)], True),
    "burst theta=1e3": ([("theta", 1e3)], True),
    "burst theta=nan": ([("theta", np.nan)], True),
    "burst xd=100": ([("xd", 100.0)], True),
    "burst all=nan": ([(name, np.nan) for name in STATE_NAMES], True),
}


def fault_value(value, truth) -> float:
    """A row's value: a number, or ``"true+D"`` / ``"true-D"``: the true
    reading ``truth`` [state units] plus or minus ``D``."""
    if isinstance(value, str):
        offset = float(value[len("true"):])
        return float(truth) + offset
    return float(value)


def faults_of(row: str, t: float, truth=None) -> tuple[ReadingFault, ...]:
    """The faults of ``row`` from ``t`` [s]; ``truth`` (10,): the clean run's
    state at ``t`` (for the rows relative to the true value)."""
    components, burst = ROWS[row]
    return tuple(ReadingFault(t, STATE_NAMES.index(name),
                              fault_value(value, None if truth is None
                                          else truth[STATE_NAMES.index(name)]),
                              BURST if burst else 0.0)
                 for name, value in components)


class Setup:
    """The four controllers (built once: one compilation each), their scenes
    and tasks."""

    def __init__(self, params, progress):
        self.params = params
        drive, jump = DriveTask(), JumpTask()
        progress("solving the T1 plan (PD) and the T3 plan (~1 min) ...")
        t, X, U = drive_plan(params, drive)
        plan = jump_plan(params, jump)
        mpc = CONTROL_PERIOD["mpc"]
        controllers = {
            "drive-pd": pd_tracking_controller(params, t, X, U, period=CONTROL_PERIOD["pd"]),
            "drive-mpc": mpc_controller("drive", params, period=mpc, drive_task=drive),
            "jump-track": jump_controller(params, plan, period=mpc, task=jump),
            "jump-mpc": jump_mpc_controller(params, plan, period=mpc, task=jump),
        }
        clean = EpisodeOptions(sigma=0.0)
        self.gated = {k: gate_readings(c, params, clean) for k, c in controllers.items()}
        no_filter_gate = MPCSettings(kalman=KalmanSettings(gate_distance=np.inf))
        self.raw = dict(controllers, **{
            "drive-mpc": mpc_controller("drive", params, period=mpc, settings=no_filter_gate,
                                        drive_task=drive),
            "drive-mpc-filter-gate": controllers["drive-mpc"]})
        box = mujoco_model.RobotGeometry(body_inertia="box")
        flat = mujoco_model.make_scene(params, "flat", geometry=box)
        pit = mujoco_model.make_scene(params, "pit", terrain=jump.terrain(), geometry=box)
        self.scene = {"drive-pd": (flat, drive), "drive-mpc": (flat, drive),
                      "jump-track": (pit, jump), "jump-mpc": (pit, jump),
                      "drive-mpc-filter-gate": (flat, drive)}

    def run(self, controller: str, gate: bool, faults, duration: float,
            t_fault: float) -> dict:
        """One episode; the cell records its outcome, the faults, and the
        true state at ``t_fault`` [s] (the fault's time: the rows relative to
        the true value read it from the clean cell)."""
        model, task = self.scene[controller]
        c = (self.gated if gate else self.raw)[controller]
        ep = closed_loop.run_mujoco(c, model, task.start_state(self.params), duration,
                                    faults=faults)
        final = ep.states[-1]
        k = int(round(t_fault / (ep.t[1] - ep.t[0])))
        if controller.startswith("drive"):
            success = closed_loop.drive_success(final, task.x_goal)
            error = abs(final[S.x] - task.x_goal)
        else:
            metrics = jump_metrics(ep.states, self.params, task)
            success, error = metrics["success"], metrics["x_error"]
        finite = bool(np.all(np.isfinite(final)))
        return {"success": bool(success), "goal_error_m": float(error) if finite else None,
                "fell": bool((not finite) or abs(final[S.theta]) > FELL),
                "final_x": float(final[S.x]) if finite else None,
                "rejected": int(ep.rejected.sum()), "corrupted": int(ep.corrupted.sum()),
                "fallbacks": int(ep.fallback.sum()),
                "max_abs_u_tau": float(np.max(np.abs(ep.controls[:, 0]))),
                "faults": [[STATE_NAMES[f.component], f.value, f.duration] for f in faults],
                "state_at_fault": [float(v) for v in ep.states[k]]}


def cell_text(cell: dict, clean: dict | None) -> str:
    if cell["goal_error_m"] is None:
        return "FAIL, diverged"
    text = ("ok" if cell["success"] else "FAIL") + f" {1e3 * cell['goal_error_m']:.1f} mm"
    if cell["fell"]:
        text += ", fell"
    if clean is not None and clean.get("final_x") is not None:
        text += f" (Δ {1e3 * abs(cell['final_x'] - clean['final_x']):.1f})"
    return text + f", rej {cell['rejected']}"


def table(results: dict, gate: bool) -> str:
    key = "gated" if gate else "raw"
    names = CONTROLLERS if gate else RAW_CONTROLLERS
    rows = [r for r in ROWS if any(f"{key}|{r}|{c}" in results for c in names)]
    lines = ["| reading | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for r in rows:
        cells = []
        for c in names:
            cell = results.get(f"{key}|{r}|{c}")
            clean = results.get(f"gated|clean|{c.replace('-filter-gate', '')}")
            cells.append("" if cell is None else cell_text(cell, clean))
        lines.append(f"| {r} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def compare_table(before: dict, after: dict, names, rows) -> str:
    """Gated rows of two result files side by side (``before`` / ``after`` a
    change of the gate), with the corrupt value and the true one."""
    head = "| reading | value (true), per controller | " + " | ".join(
        f"{c} before | {c} after" for c in names) + " |"
    lines = [head, "|---|---|" + "---|" * (2 * len(names))]
    for r in rows:
        cells, values = [], {}
        for c in names:
            for results in (before, after):
                cell = results.get(f"gated|{r}|{c}")
                clean = results.get(f"gated|clean|{c}")
                cells.append("" if cell is None else cell_text(cell, clean))
                if cell and cell.get("faults") and clean and len(cell["faults"]) == 1:
                    name, v, _ = cell["faults"][0]
                    true = clean["state_at_fault"][STATE_NAMES.index(name)]
                    values[c] = f"{v:.4g} ({true:.3g})"
        if any(cells):
            value = " / ".join(dict.fromkeys(values[c] for c in names if c in values))
            lines.append(f"| {r} | {value} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/reliability"))
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--controllers", nargs="+", default=list(RAW_CONTROLLERS),
                    choices=RAW_CONTROLLERS, help="drive-mpc-filter-gate: raw runs only")
    ap.add_argument("--raw", action="store_true", help="without the gate (the gated rows "
                    "need not be rerun)")
    ap.add_argument("--drive-time", type=float, default=1.0,
                    help="when the drive's faults start [s] (default: %(default)s)")
    ap.add_argument("--jump-time", type=float, default=1.15,
                    help="when the jump's faults start [s], a control step of the 100 Hz "
                    "controllers (default: %(default)s, in flight)")
    ap.add_argument("--before", type=Path, default=None, metavar="DIR",
                    help="also write OUT/compare.md: the gated rows of DIR/results.json "
                    "(e.g. made before a change of the gate) beside these")
    args = ap.parse_args(argv)

    def progress(msg):
        print(f"[reliability] {msg}", flush=True)

    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "results.json"
    results = json.loads(store.read_text()) if store.exists() else {}
    params = default_params()
    setup = Setup(params, progress)
    durations = {"drive": NoiseSweep().episode, "jump": 3.0}
    rows = ["clean"] + [r for r in args.rows if r != "clean"]
    for gate in ((True, False) if args.raw else (True,)):
        for row in rows:
            for c in args.controllers:
                if gate and c not in CONTROLLERS:
                    continue
                key = f"{'gated' if gate else 'raw'}|{row}|{c}"
                if key in results:
                    continue
                kind = c.split("-")[0]
                t = args.drive_time if kind == "drive" else args.jump_time
                tic = time.perf_counter()
                clean_key = f"gated|clean|{c.replace('-filter-gate', '')}"
                truth = results.get(clean_key, {}).get("state_at_fault")
                if truth is None and any(isinstance(v, str) for _, v in ROWS[row][0]):
                    raise SystemExit(f"row {row!r} needs the clean run of {c} with "
                                     f"state_at_fault first ({clean_key} in {store})")
                results[key] = setup.run(c, gate, faults_of(row, t, truth), durations[kind], t)
                store.write_text(json.dumps(results, indent=1) + "\n")
                clean = results.get(f"gated|clean|{c.replace('-filter-gate', '')}")
                progress(f"{key}: {cell_text(results[key], clean)} "
                         f"({time.perf_counter() - tic:.0f} s)")
    results = json.loads(store.read_text())  # the table from what was saved
    text = ("Behind the gate (`vlwip mpc`'s default):\n\n" + table(results, True)
            + "\n\nRaw readings (`--no-gate`):\n\n" + table(results, False) + "\n")
    (args.out / "table.md").write_text(text)
    print(text)
    if args.before is not None:
        before = json.loads((args.before / "results.json").read_text())
        names = [c for c in args.controllers if c in CONTROLLERS]
        compared = compare_table(before, results, names, rows) + "\n"
        (args.out / "compare.md").write_text(compared)
        print(compared)
    return 0


if __name__ == "__main__":
    sys.exit(main())
