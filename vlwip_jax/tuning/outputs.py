"""What a finished tuning writes: ``params.json`` (the best parameters beside
the untuned ones: the paper's PD gains, the current MPC's weights),
``summary.json`` and ``loss.png``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vlwip_jax.tuning.controllers import PARAMS_FILE
from vlwip_jax.tuning.parameters import tunable
from vlwip_jax.tuning.settings import TuneSettings

__all__ = ["write_outputs", "plot_history"]

_TIMING = ("wall_time_s", "steps_run_here", "first_step_s", "median_step_s")


def plot_history(history: list, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in history]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(steps, [r["loss"] for r in history], "o-")
    ax[0].set_xlabel("step")
    ax[0].set_ylabel("training loss")
    ax[0].grid(alpha=0.3)
    ax[1].semilogy(steps, [r["grad_norm"] for r in history], "o-", color="C1")
    ax[1].set_xlabel("step")
    ax[1].set_ylabel("gradient norm")
    ax[1].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(out: Path, settings: TuneSettings, result, wall: float) -> None:
    """``params.json`` (the best parameters beside the untuned ones:
    ``"default"``, and ``"paper"`` for the PD), ``summary.json`` and
    ``loss.png`` of a finished :func:`~vlwip_jax.tuning.loop.tune`."""
    import jax

    out = Path(out)
    param = tunable(settings.controller, settings.task)
    reference = {"default": dict(param.reference)}
    if settings.controller == "pd":
        reference["paper"] = dict(param.reference)
    params = {
        "controller": settings.controller, "task": settings.task, **reference,
        "tuned": param.floats(result.best_theta, settings.log_bound),
        "log_ratio": {k: float(v) for k, v in result.best_theta.items()},
        "best_step": result.best_step, "best_loss": result.best_loss,
        "settings": settings.to_json(),
    }
    (out / PARAMS_FILE).write_text(json.dumps(params, indent=2) + "\n")
    hist = result.history
    times = result.step_times
    summary = {
        "controller": settings.controller, "task": settings.task,
        "steps": len(hist), "initial_loss": hist[0]["loss"], "best_loss": result.best_loss,
        "best_step": result.best_step, "final_loss": hist[-1]["loss"],
        "initial_falls": hist[0]["falls"], "best_falls": hist[result.best_step]["falls"],
        "initial_metric": hist[0]["metric"], "best_metric": hist[result.best_step]["metric"],
        "metric": "mean_abs_thetad" if settings.task == "terrain" else "final_error",
        "wall_time_s": wall, "steps_run_here": len(times),
        "first_step_s": times[0] if times else None,
        "median_step_s": float(np.median(times[1:])) if len(times) > 1 else None,
        "backend": jax.default_backend(), "settings": settings.to_json(),
    }
    earlier = out / "summary.json"
    if not times and earlier.exists():  # a rerun that ran no step keeps the run's timing
        old = json.loads(earlier.read_text())
        summary.update({k: old[k] for k in _TIMING if k in old})
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot_history(hist, out / "loss.png", f"tune {settings.controller} ({settings.task})")
