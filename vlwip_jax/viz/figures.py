"""Figures and animations of VL-WIP trajectories.

* :func:`plot_trajectory` -- a 3 x 5 panel PNG (:func:`trajectory_figure`):
  the five coordinates, their rates, the two controls with their limits and
  the contact forces against time, optionally shaded by phase like the
  paper's Fig. 7; a contact panel without data (``None``) is left out;
* :func:`animate_trajectory` -- a GIF of the planar robot on its terrain;
* :func:`contact_phases` -- ground / flight / post-touchdown labels from the
  wheel gap, for the shading.

Both drawing functions take a :class:`vlwip_jax.sim.Trajectory` (or anything
with its fields) and render off-screen with matplotlib's Agg canvas. They build
:class:`matplotlib.figure.Figure` objects directly instead of going through
``pyplot``, so they neither change nor depend on the global backend and are
safe to call from scripts, tests and notebooks alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from vlwip_jax.model import dynamics
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S

__all__ = ["PHASE_NAMES", "PHASE_COLORS", "contact_phases", "trajectory_figure",
           "plot_trajectory"]

# Phase labels of the paper's Fig. 7 and their shading colours.
# Label 3 is the swing-up's lying phase (on the support wheels).
PHASE_NAMES = ("ground / pre-takeoff", "flight", "post-touchdown", "lying on the support")
PHASE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")

_COORDS = (  # (label, unit) of q = [x, z, phi, l, theta]
    ("x", "m"), ("z", "m"), (r"\phi", "rad"), ("l", "m"), (r"\theta", "rad"),
)
_LIMIT_STYLE = dict(color="0.35", linestyle="--", linewidth=0.9)


# -- phases ------------------------------------------------------------------

def contact_phases(wheel_gap, tolerance: float = 1e-3) -> np.ndarray:
    """Phase label per control interval from the wheel-terrain gap.

    The wheel counts as airborne while its gap exceeds ``tolerance``. Labels
    (the paper's Fig. 7): 0 on the ground before the first lift-off, 1
    airborne, 2 on the ground after a touchdown. A trajectory that starts in
    the air (a drop) thus reads 1, then 2.

    Args:
      wheel_gap: signed wheel-terrain distance per interval [m], (N,).
      tolerance: gap above which the wheel is airborne [m].

    Returns:
      Integer labels in {0, 1, 2}, (N,).
    """
    airborne = np.asarray(wheel_gap) > tolerance
    landed = np.cumsum(airborne) > 0  # at or after the first airborne interval
    return np.where(airborne, 1, np.where(landed, 2, 0)).astype(np.int64)


def _phase_runs(phases: np.ndarray):
    """Contiguous runs ``(label, first, last + 1)`` of a label array (N,)."""
    change = np.flatnonzero(np.diff(phases)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [phases.size]])
    return [(int(phases[s]), int(s), int(e)) for s, e in zip(starts, ends)]


def _check_phases(phases, num_intervals: int) -> np.ndarray:
    phases = np.asarray(phases)
    if phases.shape != (num_intervals,):
        raise ValueError(
            f"phases must have one label per interval, shape ({num_intervals},); "
            f"got {phases.shape}"
        )
    if phases.size and (phases.min() < 0 or phases.max() >= len(PHASE_NAMES)):
        raise ValueError(f"phase labels must lie in 0..{len(PHASE_NAMES) - 1}")
    return phases.astype(np.int64)


# -- the multi-panel figure ----------------------------------------------------

def _as_numpy(traj) -> dict[str, np.ndarray]:
    """The trajectory's fields as NumPy arrays; ``traj`` is a
    :class:`~vlwip_jax.sim.Trajectory` or a mapping (a loaded ``.npz``)."""
    get = traj.get if isinstance(traj, Mapping) else lambda k: getattr(traj, k, None)
    fields = ("t", "states", "controls", "wheel_force", "support_force", "wheel_gap")
    out = {k: None if get(k) is None else np.asarray(get(k)) for k in fields}
    n = out["controls"].shape[0]
    if out["states"].shape != (n + 1, 2 * dynamics.NQ) or out["t"].shape != (n + 1,):
        raise ValueError(
            f"inconsistent trajectory: t {out['t'].shape}, states {out['states'].shape}, "
            f"controls {out['controls'].shape} (want (N+1,), (N+1, 10), (N, 2))"
        )
    return out


@jax.jit
def _kinematics_jit(params: VLWIPParams, q: jax.Array):
    body = jax.vmap(dynamics.body_position, (None, 0))(params, q)
    com = jax.vmap(dynamics.center_of_mass, (None, 0))(params, q)
    return body, com


def _kinematics(params: VLWIPParams, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body point ``[x_b, z_b]`` and centre of mass ``[x_com, z_com]`` [m], each
    (T, 2), of states (T, 10)."""
    body, com = _kinematics_jit(params, jnp.asarray(states[:, : dynamics.NQ]))
    return np.asarray(body), np.asarray(com)


def _shade(ax, t: np.ndarray, phases: np.ndarray | None) -> None:
    if phases is None:
        return
    for label, first, end in _phase_runs(phases):
        ax.axvspan(t[first], t[end], color=PHASE_COLORS[label], alpha=0.12, lw=0)


def _stairs(ax, values: np.ndarray, edges: np.ndarray, **style) -> None:
    """Piecewise-constant ``values`` (N,) over the intervals of ``edges`` (N+1,)
    (a zero-order hold), as one line (cheaper than ``Axes.stairs``' patch)."""
    ax.plot(np.repeat(edges, 2)[1:-1], np.repeat(values, 2), **style)


def _limits(ax, lo, hi, data=None) -> None:
    """Dashed lines at the limits ``lo`` and ``hi``; given the plotted ``data``,
    only at those within half the data's span of it (a far-away limit would
    flatten the curve)."""
    if data is not None:
        d_lo, d_hi = float(np.min(data)), float(np.max(data))
        reach = 0.5 * max(d_hi - d_lo, 1e-9)
    for v in (float(lo), float(hi)):
        if data is None or d_lo - reach <= v <= d_hi + reach:
            ax.axhline(v, **_LIMIT_STYLE)


def _min_span(ax, span: float) -> None:
    """Widen the y-range to at least ``span`` so that a constant signal (or
    round-off around one, ~1e-16) shows as a flat line, not as magnified noise."""
    lo, hi = ax.get_ylim()
    if hi - lo < span:
        mid = 0.5 * (lo + hi) if abs(lo + hi) > span else 0.0
        ax.set_ylim(mid - span / 2, mid + span / 2)


def _clip_peaks(ax, t: np.ndarray, values: np.ndarray, unit: str, floor: float) -> None:
    """Limit the y-range to 1.5 x the 99th percentile of ``|values|`` (at least
    ``floor``), so that impact spikes of a few steps do not flatten the rest,
    and name the largest clipped peak in the panel."""
    bound = 1.5 * max(float(np.percentile(np.abs(values), 99)), floor)
    lo, hi = max(float(values.min()), -bound), min(float(values.max()), bound)
    pad = 0.08 * (hi - lo) if hi > lo else 1.0  # an all-zero force (no contact)
    ax.set_ylim(lo - pad, hi + pad)
    peak = np.unravel_index(np.argmax(np.abs(values)), values.shape)
    if abs(values[peak]) > bound:
        ax.text(0.02, 0.03, f"peak {values[peak]:.3g} {unit} at {t[peak[0]]:.3f} s (off scale)",
                transform=ax.transAxes, va="bottom", fontsize=8, color="0.3")


def plot_trajectory(
    traj,
    params: VLWIPParams,
    path,
    title: str = "VL-WIP trajectory",
    phases: Sequence[int] | np.ndarray | None = None,
    dpi: int = 110,
) -> Path:
    """Save :func:`trajectory_figure` as a PNG at ``path`` (parent folders are
    created); returns the path."""
    fig = trajectory_figure(traj, params, title=title, phases=phases, dpi=dpi)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def trajectory_figure(
    traj,
    params: VLWIPParams,
    title: str = "VL-WIP trajectory",
    phases: Sequence[int] | np.ndarray | None = None,
    dpi: int = 110,
) -> Figure:
    """A 3 x 5 panel figure of a trajectory (off-screen, Agg canvas).

    Columns follow ``q = [x, z, phi, l, theta]``: the top row the coordinates
    (with the body point ``x_b``, ``z_b`` dashed and the joint limits of ``l``
    and ``theta``), the middle row their rates (``xd`` with the no-slip speed
    ``R_w phid`` for comparison). The bottom row: wheel torque ``tau`` [N m]
    and prismatic force ``f`` [N] with the limits ``tau_max``, ``f_max``; the
    world-frame ground force on the wheel and on the body's support wheels
    ``[lam_x, lam_z]`` [N] (with ``+/- mu lam_z``, the friction cone on flat
    ground); and the wheel's penetration ``max(0, -gap)`` [mm]. A force or
    gap that is ``None`` (not recorded, e.g. an MJX episode) leaves its panel
    out rather than drawing it flat; the penetration panel needs both the
    wheel force and the gap.

    Args:
      traj: :class:`vlwip_jax.sim.Trajectory` with N intervals, or a mapping
        with its fields (``t`` (N+1,) [s], ``states`` (N+1, 10), ``controls``,
        ``wheel_force``, ``support_force`` (N, 2) and ``wheel_gap`` (N,) [m];
        the last three may be ``None`` or missing).
      params: the robot's :class:`VLWIPParams` (limits, ``R_w``, ``mu``).
      title: figure title.
      phases: optional label per interval, (N,), in {0, 1, 2}: shades ground /
        pre-takeoff blue, flight orange and post-touchdown green (Fig. 7); see
        :func:`contact_phases`.
      dpi: resolution.

    Returns:
      The :class:`~matplotlib.figure.Figure`.
    """
    d = _as_numpy(traj)
    t, states, controls = d["t"], d["states"], d["controls"]
    n = controls.shape[0]
    phases = None if phases is None else _check_phases(phases, n)
    body, _ = _kinematics(params, states)

    fig = Figure(figsize=(19, 9.5), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 5, sharex=True)
    for ax in axes.flat:
        _shade(ax, t, phases)
        ax.grid(alpha=0.3)
        ax.margins(x=0)

    for k, (name, unit) in enumerate(_COORDS):
        top, mid = axes[0, k], axes[1, k]
        top.plot(t, states[:, k], color="k", lw=1.3, label=f"${name}$")
        top.set_ylabel(f"${name}$ [{unit}]")
        mid.plot(t, states[:, dynamics.NQ + k], color="tab:purple", lw=1.1,
                 label=rf"$\dot{{{name}}}$")
        mid.set_ylabel(rf"$\dot{{{name}}}$ [{unit}/s]")
    axes[0, 0].plot(t, body[:, 0], color="tab:red", ls="--", lw=1.0, label="$x_b$ (body)")
    axes[0, 1].plot(t, body[:, 1], color="tab:red", ls="--", lw=1.0, label="$z_b$ (body)")
    _limits(axes[0, 3], params.l_min, params.l_max, states[:, S.l])
    _limits(axes[0, 4], params.theta_min, params.theta_max, states[:, S.theta])
    axes[1, 0].plot(t, float(params.R_w) * states[:, S.phid], color="tab:gray", ls=":", lw=1.2,
                    label=r"$R_w\dot\phi$ (no slip)")

    ax = axes[2, 0]
    _stairs(ax, controls[:, 0], t, color="tab:blue", lw=1.2)
    _limits(ax, -params.tau_max, params.tau_max)
    ax.set_ylabel(r"$\tau$ [N m]")
    ax = axes[2, 1]
    _stairs(ax, controls[:, 1], t, color="tab:blue", lw=1.2)
    _limits(ax, -params.f_max, params.f_max)
    ax.set_ylabel("$f$ [N]")
    has_data = (d["wheel_force"] is not None, d["support_force"] is not None,
                d["wheel_force"] is not None and d["wheel_gap"] is not None)
    for ax, force, name in ((axes[2, 2], d["wheel_force"], "wheel"),
                            (axes[2, 3], d["support_force"], "support wheels")):
        if force is None:
            continue
        _stairs(ax, force[:, 1], t, color="tab:green", lw=1.1, label=r"$\lambda_z$")
        _stairs(ax, force[:, 0], t, color="tab:brown", lw=1.1, label=r"$\lambda_x$")
        ax.set_ylabel(f"{name} force [N]")
        _clip_peaks(ax, t, force, "N", floor=2 * float(params.m_t * params.g))
    if d["wheel_force"] is not None:
        cone = float(params.mu) * d["wheel_force"][:, 1]
        for sign in (1, -1):
            _stairs(axes[2, 2], sign * cone, t, color="0.5", ls=":", lw=0.9,
                    label=r"$\pm\mu\lambda_z$" if sign > 0 else None)
    if has_data[2]:
        ax = axes[2, 4]
        ax.plot(t[1:], 1e3 * np.maximum(-d["wheel_gap"], 0.0), color="tab:red", lw=1.1)
        ax.set_ylabel("wheel penetration [mm]")
    for ax in axes[:2].flat:
        _min_span(ax, 1e-2)
    for ax in axes[2]:
        ax.set_xlabel("t [s]")
    for col, present in zip(range(2, 5), has_data):
        if not present:  # not recorded: leave the panel out rather than draw it flat
            axes[2, col].remove()
            axes[1, col].tick_params(labelbottom=True)
            axes[1, col].set_xlabel("t [s]")
    for ax in fig.axes:
        if len(ax.get_legend_handles_labels()[0]) > 1:  # one curve: the y label says it
            ax.legend(fontsize=8, loc="best")
    if phases is not None:
        present = sorted(set(phases.tolist()))
        fig.legend(
            [Patch(color=PHASE_COLORS[p], alpha=0.3) for p in present],
            [PHASE_NAMES[p] for p in present],
            loc="outside upper right", ncol=len(present), fontsize=9, frameon=False,
        )
    fig.suptitle(title, fontsize=14)
    return fig
