"""The sweeps' summary figures (paper Fig. 8 and 9): mean and standard deviation
per level, one line per controller, from a sweep's ``summary.json`` dict."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_noise", "plot_terrain"]

_LABELS = {"final_error": "final state error (L2)", "mean_abs_thetad": r"mean $|\dot\theta|$ [rad/s]",
           "duration": "episode duration [s]", "distance": "distance travelled [m]"}


def _series(summary: dict, ctrl: str, metric: str):
    levels = sorted(summary["results"][ctrl], key=float)
    x = np.array([float(v) for v in levels])
    m = np.array([summary["results"][ctrl][v][metric]["mean"] for v in levels])
    s = np.array([summary["results"][ctrl][v][metric]["std"] for v in levels])
    return x, m, s


def _line(ax, summary, metric, xlabel):
    for ctrl in summary["results"]:
        x, m, s = _series(summary, ctrl, metric)
        line, = ax.plot(x, m, "o-", label=ctrl)
        ax.fill_between(x, m - s, m + s, color=line.get_color(), alpha=0.2)
        ax.errorbar(x, m, yerr=s, fmt="none", ecolor=line.get_color(), capsize=3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(_LABELS[metric])
    ax.grid(alpha=0.3)
    ax.legend()


def plot_noise(summary: dict, path: Path) -> None:
    """Paper Fig. 8: final error vs sigma (mean, std band and bars), one line per controller."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    _line(ax, summary, "final_error", r"observation noise $\sigma$")
    ax.set_title("T4: sensor-noise robustness")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_terrain(summary: dict, path: Path) -> None:
    """Paper Fig. 9: (a) mean |thetad| and (b) duration and distance vs H."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
    for ax, metric, tag in zip(axes, ("mean_abs_thetad", "duration", "distance"), "abc"):
        _line(ax, summary, metric, "terrain height H [m]")
        ax.set_title(f"({tag})")
    fig.suptitle("T5: rough terrain")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
