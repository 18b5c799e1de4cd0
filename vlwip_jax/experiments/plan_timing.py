"""What ``vlwip plan`` optimises before its final solve: the jump's timing
(``--optimize-time``, :func:`optimize_timing`) and the swing-up's lift-off
time (:func:`optimize_liftoff`), each by projected gradient descent on the
optimal cost, with its ``timing.png``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from vlwip_jax import tasks as task_lib
from vlwip_jax.experiments.common import Progress, RequestError
from vlwip_jax.experiments.plan_spec import PlanOptions, PlanSpec
from vlwip_jax.model.params import VLWIPParams

__all__ = ["optimize_timing", "optimize_liftoff", "plot_timing", "plot_liftoff"]


def optimize_timing(spec: PlanSpec, params: VLWIPParams, options: PlanOptions,
                     out: Path | None, progress: Progress):
    """Gradient descent on the jump's timing
    (:func:`~vlwip_jax.tasks.jump_timing.optimize_jump_timing`); returns the
    spec at the best converged timing and the history for the summary."""
    from vlwip_jax.tasks import jump_timing

    mode = options.optimize_time
    progress(f"optimising the timing ({mode}) from T = {float(np.sum(spec.dts)):.3f} s, "
             f"{options.timing_steps} steps at most")

    def report(step, r):
        progress(f"  step {step:3d}: T = {r.horizon:.4f} s, durations "
                 f"[{', '.join(f'{v:.4f}' for v in r.durations)}] s, cost {r.cost:.6g}, "
                 f"dJ/dD [{', '.join(f'{v:+.4f}' for v in r.gradient)}], "
                 f"defect {r.defect_max:.2g}, CoM error {r.com_flight_error:.2g} m, "
                 f"{'converged' if r.converged else 'NOT converged'} ({r.solve_time_s:.1f} s)")

    result = jump_timing.optimize_jump_timing(
        params, spec.task, mode=mode, steps=options.timing_steps,
        horizon=float(np.sum(spec.dts)), progress=report)
    history, best = result.history, result.best
    if best is None:
        raise RequestError("--optimize-time: no timing visited gave a converged plan")
    durations = np.asarray(history[best].durations)
    progress(f"best timing: T = {durations.sum():.4f} s, durations "
             f"[{', '.join(f'{v:.4f}' for v in durations)}] s, cost {history[best].cost:.6g} "
             f"({result.stop}: projected gradient {result.projected_gradient:.2g} 1/s, "
             f"{len(history)} solves)")
    data = spec.data._replace(durations=jnp.asarray(durations))
    # the final solve starts from the best timing's plan (the same compiled
    # multiple-shooting solve as the descent's)
    spec = spec._replace(data=data, dts=np.asarray(task_lib.jump_interval_dts(data, spec.task)),
                         warm=result.solution, closed_form=result.closed_form)
    timing = {"mode": mode, "best_index": best, "stop": result.stop,
              "converged": result.stop in ("gradient", "step"),
              "projected_gradient": result.projected_gradient,
              "history": [r._asdict() for r in history]}
    if out is not None:
        progress(f"wrote {plot_timing(Path(out), history, best)}")
    return spec, timing


def plot_timing(out: Path, history, best) -> Path:
    """``out/timing.png``: the cost at the visited timings and its descent."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    T = [r.horizon for r in history]
    J = [r.cost for r in history]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.4))
    ax[0].plot(T, J, "o-", ms=3)
    ax[0].plot(T[best], J[best], "r*", ms=10, label=f"best T = {T[best]:.3f} s")
    ax[0].set(xlabel="T [s]", ylabel="optimal cost J*", title="cost at the visited timings")
    ax[0].legend()
    ax[1].plot(range(len(J)), J, "o-", ms=3)
    ax[1].set(xlabel="optimiser step", ylabel="J*", title="descent")
    fig.tight_layout()
    fig.savefig(out / "timing.png", dpi=120)
    plt.close(fig)
    return out / "timing.png"


def optimize_liftoff(spec: PlanSpec, params: VLWIPParams, options: PlanOptions,
                      out: Path | None, progress: Progress):
    """Projected gradient descent on the lift-off time inside its window
    (:func:`vlwip_jax.tasks.optimize_liftoff`); skipped for a fixed lift-off."""
    task = spec.task
    if task.liftoff_time is not None:
        return spec, None
    progress(f"optimising the lift-off time in [{task.liftoff_window[0]:g}, "
             f"{task.liftoff_window[1]:g}] s from {task.first_liftoff_time():.3f} s, "
             f"{options.timing_steps} steps at most")
    history, best = task_lib.optimize_liftoff(params, task, steps=options.timing_steps,
                                              progress=progress)
    if best is None:
        raise RequestError("no lift-off time visited gave a converged plan")
    data, solution = best
    t_best = float(data.durations[0])
    progress(f"best lift-off time {t_best:.4f} s")
    task = dataclasses.replace(task, liftoff_time=t_best)
    spec = spec._replace(task=task, data=data, warm=solution,
                         dts=np.asarray(task_lib.swingup_interval_dts(data, task)))
    timing = {"mode": "liftoff", "history": [r._asdict() for r in history]}
    if out is not None:
        progress(f"wrote {plot_liftoff(Path(out), history, t_best)}")
    return spec, timing


def plot_liftoff(out: Path, history, t_best: float) -> Path:
    """``out/timing.png``: the cost at the visited lift-off times."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    ok = [r for r in history if r.converged]
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.plot([r.liftoff_time for r in ok], [r.cost for r in ok], "o-", ms=3)
    ax.axvline(t_best, color="r", lw=0.8, label=f"best {t_best:.3f} s")
    ax.set(xlabel="lift-off time [s]", ylabel="optimal cost J*",
           title="swing-up: cost at the visited lift-off times")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "timing.png", dpi=120)
    plt.close(fig)
    return out / "timing.png"
