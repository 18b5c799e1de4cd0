"""A GIF of the planar robot moving over its terrain (:func:`animate_trajectory`),
rendered off-screen with matplotlib's Agg canvas."""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon
from PIL import Image

from vlwip_jax.model import contact
from vlwip_jax.model import terrain as terrain_lib
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S

from vlwip_jax.viz.figures import (PHASE_COLORS, PHASE_NAMES, _as_numpy, _kinematics,
                                   contact_phases)

__all__ = ["animate_trajectory"]


# -- the animation -------------------------------------------------------------

class _GifWriter(animation.AbstractMovieWriter):
    """A matplotlib movie writer for GIFs, like
    :class:`~matplotlib.animation.PillowWriter` but (1) it grabs the canvas as
    the caller last drew it, so that a frame can be blitted instead of
    re-rendered (:class:`_Blitter`); (2) it quantises each frame to its own
    palette as it comes (fast octree, no dithering: flat colours stay flat,
    about 5x faster than Pillow's median cut at save time); (3) it stores the
    exact frame delay ``period`` [s], where ``PillowWriter`` truncates
    ``1000 / fps`` ms."""

    def __init__(self, period: float):
        super().__init__(fps=1.0 / period)
        self.delay_ms = int(round(1000 * period))
        self.frames: list[Image.Image] = []

    def setup(self, fig, outfile, dpi=None):
        super().setup(fig, outfile, dpi=dpi)
        self.frames = []

    def grab_frame(self, **savefig_kwargs):
        canvas = self.fig.canvas
        image = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(),
                                 "raw", "RGBA", 0, 1)
        self.frames.append(image.convert("RGB").quantize(
            method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))

    def finish(self):
        self.frames[0].save(self.outfile, save_all=True, append_images=self.frames[1:],
                            duration=self.delay_ms, loop=0)


def _gif_frame_period(fps: float) -> float:
    """The frame delay [s] a GIF actually stores for ``fps``: Pillow truncates
    ``1000 / fps`` ms to whole centiseconds (30 fps is stored as 30 ms)."""
    return max(int(1000 / fps) // 10, 1) / 100.0


def _frame_indices(t: np.ndarray, period: float) -> np.ndarray:
    """State indices nearest to the frame times ``0, period, 2 period, ...``
    over ``t`` (N+1,), always ending with the last state."""
    times = np.arange(t[0], t[-1] + 1e-9, period)
    idx = np.clip(np.searchsorted(t, times), 0, t.size - 1)
    return np.unique(np.concatenate([idx, [t.size - 1]]))


def _box_corners(center: np.ndarray, theta: np.ndarray, size) -> np.ndarray:
    """Corners (T, 4, 2) of a box ``size = (length, height)`` [m] centred on
    ``center`` (T, 2), long side perpendicular to the leg ``(sin th, cos th)``."""
    along = np.stack([np.cos(theta), -np.sin(theta)], -1)[:, None, :]  # T,1,2
    up = np.stack([np.sin(theta), np.cos(theta)], -1)[:, None, :]
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    half = 0.5 * np.asarray(size, float)
    return center[:, None, :] + signs[:, :1] * half[0] * along + signs[:, 1:] * half[1] * up


@jax.jit
def _contact_points_jit(terrain, radius, centers):
    return jax.vmap(lambda c: contact.disc_contact(terrain, c, radius).point)(centers)


def _contact_points(terrain, params: VLWIPParams, centers: np.ndarray,
                    radius: float | None = None) -> np.ndarray:
    """Closest terrain points (T, 2) [m] of discs of ``radius`` (default
    ``R_w``) at centres (T, 2)."""
    radius = params.R_w if radius is None else radius
    return np.asarray(_contact_points_jit(terrain, radius, jnp.asarray(centers)))


def _expand_to_aspect(lo: np.ndarray, hi: np.ndarray, lo_aspect: float, hi_aspect: float):
    """Grow the box ``[lo, hi]`` (each ``[x, z]``) about its centre until its
    width / height lies in ``[lo_aspect, hi_aspect]``."""
    mid, size = 0.5 * (lo + hi), hi - lo
    size = np.array([max(size[0], lo_aspect * size[1]), max(size[1], size[0] / hi_aspect)])
    return mid - size / 2, mid + size / 2


def _camera_window(extent: np.ndarray, camera: str, follow_width: float, margin: float):
    """``(follow, lo, hi)``: whether the camera follows the centre of mass, and
    the window ``[x, z]`` corners [m] (for a following camera, ``x`` is relative
    to the centre of mass). ``extent`` (M, 2): every point that is drawn."""
    lo, hi = extent.min(0) - margin, extent.max(0) + margin
    follow = camera == "follow" or (camera == "auto" and hi[0] - lo[0] > follow_width + 1.0)
    if follow:
        lo, hi = np.array([-follow_width / 2, lo[1]]), np.array([follow_width / 2, hi[1]])
    return (follow, *_expand_to_aspect(lo, hi, 4 / 3, 16 / 9))


_height_jit = jax.jit(terrain_lib.height)


def _draw_terrain(ax, terrain, x_lo: float, x_hi: float, z_floor: float) -> list:
    """Terrain profile over ``[x_lo, x_hi]`` [m], filled down to ``z_floor``;
    returns its artists."""
    # 2 mm resolves the pits' 2 cm edges; capped for (diverged) very long motions.
    xs = np.linspace(x_lo, x_hi, min(int((x_hi - x_lo) / 2e-3), 20_000) + 2)
    hs = np.asarray(_height_jit(terrain, jnp.asarray(xs)))
    fill = ax.fill_between(xs, hs, min(hs.min(), z_floor), color="#b08d57", lw=0, zorder=1)
    line, = ax.plot(xs, hs, color="#5b4526", lw=1.6, zorder=2)
    return [fill, line]


class _Blitter:
    """Renders the frames of a figure in which only the ``moving`` artists
    change: everything else is drawn once, and each frame restores that
    background and draws the moving artists on it, in z-order (several times
    cheaper than a full draw, which spends most of its time on text)."""

    def __init__(self, fig, moving):
        self.fig = fig
        self.moving = sorted(moving, key=lambda a: a.get_zorder())
        for artist in self.moving:
            artist.set_animated(True)  # left out of canvas.draw()
        fig.canvas.draw()
        self.background = fig.canvas.copy_from_bbox(fig.bbox)

    def render(self) -> None:
        self.fig.canvas.restore_region(self.background)
        for artist in self.moving:
            self.fig.draw_artist(artist)


class _RobotArtists:
    """The matplotlib artists of one robot drawing, updated in place per frame."""

    _SPOKES = np.arange(4) * np.pi / 2  # spoke angles relative to phi [rad]

    def __init__(self, ax, radius: float, support_radius: float | None = None,
                 tube_support: bool = False):
        self.radius = radius
        patch = ax.add_patch
        self.trail = ax.add_collection(LineCollection([], linewidths=1.8, zorder=3))
        if tube_support:  # a real wheel on a bracket of the leg's outer tube
            self.support = patch(Circle((0, 0), support_radius, fc="0.45", ec="k", lw=1.2,
                                        zorder=6))
        else:  # the second set of wheels at the body, drawn faint
            self.support = patch(Circle((0, 0), radius, fill=False, ec="0.3", ls="--", lw=1.0,
                                        alpha=0.45, zorder=4))
        self.bracket, = ax.plot([], [], color="0.5", lw=2.5, zorder=5)
        self.leg, = ax.plot([], [], color="0.3", lw=5, solid_capstyle="round", zorder=5)
        self.box = patch(Polygon(np.zeros((4, 2)), closed=True, fc="#3a6ea5", ec="#1d3b5c",
                                 lw=1.5, zorder=6))
        self.disc = patch(Circle((0, 0), radius, fc="0.25", ec="k", lw=1.5, zorder=7))
        self.spokes, = ax.plot([], [], color="0.8", lw=1.6, zorder=8)
        self.marker, = ax.plot([], [], color="tab:red", lw=2.6, zorder=9)
        self.hub = patch(Circle((0, 0), 0.12 * radius, fc="0.85", ec="k", lw=1.0, zorder=10))
        self.com, = ax.plot([], [], "o", ms=7, mfc="w", mec="tab:red", mew=2, zorder=11)
        self.arrows = [
            ax.annotate("", (0, 0), (0, 0), zorder=12, arrowprops=dict(
                arrowstyle="-|>,head_width=0.3", color=c, lw=2.2, shrinkA=0, shrinkB=0))
            for c in ("#1a9850", "#7b3294")
        ]

    def legend(self, ax, force_scale: float) -> None:
        """A legend of the arrows and the trail, with the force scale."""
        newtons = 50.0 * round(0.25 / force_scale / 50.0) or 50.0  # a round force ~0.25 m long
        handles = [
            Line2D([], [], color=self.arrows[0].arrow_patch.get_edgecolor(), lw=2.2),
            Line2D([], [], color=self.arrows[1].arrow_patch.get_edgecolor(), lw=2.2),
            Line2D([], [], color="tab:red", lw=1.8, marker="o", mfc="w", mew=2),
        ]
        ax.legend(handles, [
            f"ground force on wheel ({newtons:.0f} N = {newtons * force_scale:.2f} m)",
            "ground force on support wheels", "centre of mass",
        ], loc="upper right", fontsize=8, framealpha=0.9)

    @property
    def artists(self) -> list:
        return [self.trail, self.support, self.bracket, self.leg, self.box, self.disc, self.spokes,
                self.marker, self.hub, self.com, *self.arrows]

    def update(self, wheel, phi, body, corners, trail, com, forces, support=None,
               mount=None) -> None:
        """Move the robot: ``wheel``, ``body``, ``com`` (2,) [m], ``phi`` [rad],
        box ``corners`` (4, 2), ``trail`` (K, 2) of past CoM positions,
        ``forces`` a list of ``(point (2,), tip (2,), visible)`` arrows and,
        for support wheels on the tube, their centre ``support`` (2,) and the
        bracket's ``mount`` (2,) on the leg."""
        (xc, zc), r = wheel, self.radius
        ends = r * np.stack([np.sin(phi + self._SPOKES), np.cos(phi + self._SPOKES)], -1)
        hub = np.full(4, np.nan)  # NaN separators: four spokes in one line artist
        self.spokes.set_data(np.ravel(np.stack([xc + ends[:, 0], np.full(4, xc), hub], -1)),
                             np.ravel(np.stack([zc + ends[:, 1], np.full(4, zc), hub], -1)))
        self.marker.set_data([xc, xc + 0.92 * ends[0, 0]], [zc, zc + 0.92 * ends[0, 1]])
        self.disc.center = self.hub.center = (xc, zc)
        self.support.center = tuple(body if support is None else support)
        if mount is not None:  # the outer tube from the axle to the bracket, and the bracket
            self.bracket.set_data([wheel[0], mount[0], support[0]],
                                  [wheel[1], mount[1], support[1]])
        self.leg.set_data([xc, body[0]], [zc, body[1]])
        self.box.set_xy(corners)
        segments = np.stack([trail[:-1], trail[1:]], 1) if len(trail) > 1 else np.zeros((0, 2, 2))
        self.trail.set_segments(segments)
        alpha = np.linspace(0.0, 0.9, len(segments))
        self.trail.set_color([(0.84, 0.15, 0.16, a) for a in alpha])
        self.com.set_data([com[0]], [com[1]])
        for arrow, (point, tip, visible) in zip(self.arrows, forces):
            arrow.set_visible(bool(visible))
            arrow.xy, arrow.xyann = tuple(tip), tuple(point)


def _force_arrows(terrain, params: VLWIPParams, centers: np.ndarray, forces: np.ndarray,
                  scale: float, longest: float, radius: float | None = None):
    """Arrows of the ground forces ``forces`` (F, 2) [N] on discs of ``radius``
    (default ``R_w``) at ``centers`` (F, 2) [m]: ``(tail (F, 2), tip (F, 2),
    visible (F,))``, tails at the contact points, ``scale`` [m/N], at most
    ``longest`` [m]."""
    tail = _contact_points(terrain, params, centers, radius)
    magnitude = np.hypot(*forces.T)[:, None]
    length = np.minimum(scale * magnitude, longest)
    tip = tail + length * forces / np.maximum(magnitude, 1e-12)
    return tail, tip, magnitude[:, 0] > 1.0


def _trail(points: np.ndarray, i: int, length: int, stride: int) -> np.ndarray:
    """Every ``stride``-th of the ``length`` points up to and including ``i``."""
    return points[max(i - length, 0) : i + 1][::-1][::stride][::-1]


class _Scene(NamedTuple):
    """The animation's figure: ``robot`` and ``hud`` change per frame; with a
    following camera (``follow``) the x-window ``[lo[0], hi[0]]`` is relative
    to the centre of mass, and the terrain and x axis move too (``moving``)."""

    fig: Figure
    ax: Any
    robot: _RobotArtists
    hud: Any
    moving: list
    follow: bool
    lo: np.ndarray
    hi: np.ndarray


def _scene(terrain, extent: np.ndarray, x_start: float, params: VLWIPParams, *, camera: str,
           follow_width: float, title: str | None, force_scale: float, dpi: int,
           support=None) -> _Scene:
    """Figure, camera window, terrain, robot artists and text for a motion that
    covers the points ``extent`` (M, 2) [m] and starts with the centre of mass
    at ``x_start`` [m]."""
    follow, lo, hi = _camera_window(extent, camera, follow_width, margin=0.25)
    width_in = 8.0
    fig = Figure(figsize=(width_in, width_in * (hi[1] - lo[1]) / (hi[0] - lo[0]) + 0.8), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.09, 0.08, 0.89, 0.84) if title else (0.09, 0.08, 0.89, 0.9))
    ax.set_aspect("equal", adjustable="box")
    ax.set(xlabel="x [m]", ylabel="z [m]", facecolor="#eef4fb")
    ax.grid(alpha=0.3, lw=0.6)
    if title:
        ax.set_title(title, fontsize=12)
    span = hi[0] - lo[0]
    ground = _draw_terrain(ax, terrain, extent[:, 0].min() - span, extent[:, 0].max() + span,
                           lo[1] - 1.0)
    robot = _RobotArtists(ax, float(params.R_w), None if support is None else support[2],
                          tube_support=support is not None)
    robot.legend(ax, force_scale)
    hud = ax.text(0.015, 0.975, "", transform=ax.transAxes, va="top", ha="left",
                  family="monospace", fontsize=10, zorder=13,
                  bbox=dict(boxstyle="round,pad=0.4", fc="w", ec="0.7", lw=2, alpha=0.9))
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlim(lo[0] + (x_start if follow else 0.0), hi[0] + (x_start if follow else 0.0))
    moving = [*robot.artists, hud]
    if follow:  # the scene scrolls: the x axis, its grid and the terrain move too
        moving += [ax.xaxis, *ground, *ax.spines.values()]
    return _Scene(fig, ax, robot, hud, moving, follow, lo, hi)


def animate_trajectory(
    traj,
    params: VLWIPParams,
    terrain,
    path,
    fps: float = 30,
    *,
    title: str | None = None,
    camera: str = "auto",
    follow_width: float = 3.0,
    playback: float = 1.0,
    body_size: tuple[float, float] = (0.3, 0.1),
    force_scale: float = 0.004,
    max_arrow: float = 0.6,
    trail: float = 2.0,
    dpi: int = 100,
    support: tuple[float, float, float] | None = None,
) -> Path:
    """Save a GIF of the planar robot moving over its terrain.

    Drawn per frame: the terrain profile filled below (a pit is a real hole);
    the wheel (radius ``R_w``) with four spokes, one red, so that ``phi`` is
    visible; the leg from the wheel centre to the body, a box of ``body_size``
    centred on the body point and tilted with ``theta``; the body's second set
    of wheels (a faint disc of radius ``R_w`` at the body point); the ground
    forces on the wheel (green) and on the support wheels (purple) as arrows
    from their contact points; a fading trail of the centre of mass over the
    last ``trail`` seconds; and time, forward speed, pitch and contact phase
    (:func:`contact_phases`; the text box takes the phase's colour).

    Frames are the states nearest to a uniform time grid at the GIF's real
    frame delay (a GIF stores whole centiseconds), so the GIF plays at
    ``playback`` times real time. Rendering blits: the static background is
    drawn once.

    Args:
      traj: :class:`vlwip_jax.sim.Trajectory` (or a mapping with its fields);
        forces or gap ``None`` (not recorded): no arrows, phases from the
        wheel's height above ``terrain``.
      params: the robot's :class:`VLWIPParams`.
      terrain: the terrain the trajectory was simulated on (``height(x)``).
      path: output file (GIF); parent folders are created.
      fps: frames per second of the GIF, in (0, 50].
      title: text above the scene.
      camera: ``"fixed"`` (one window covering the whole motion), ``"follow"``
        (a ``follow_width`` [m] wide window centred on the centre of mass) or
        ``"auto"`` (fixed if the motion fits ``follow_width + 1`` m).
      follow_width: window width of the following camera [m].
      playback: playback speed relative to real time (0.5: slow motion).
      body_size: (length, height) of the body box [m]; the sagittal section
        of the paper's 0.3 x 0.4 x 0.1 m body.
      force_scale: arrow length per newton of contact force [m/N].
      max_arrow: longest force arrow [m] (impact forces are capped to it).
      trail: length of the centre-of-mass trail [s].
      dpi: resolution (the figure is 8 inches wide).
      support: ``None``: the second set of wheels at the body (drawn faint,
        radius ``R_w``); ``(p_x, p_z, radius)`` [m]: support wheels on the
        leg's fixed outer tube, centred at ``(p_x, p_z)`` in the leg's frame
        (``z`` along the leg from the wheel centre, ``x`` across it: T2's,
        :func:`vlwip_jax.sim.mujoco_model.tube_support_position`), drawn on
        their bracket with their contact force from their own contact point.

    Returns:
      The path written.
    """
    if not 0 < fps <= 50:
        raise ValueError(f"fps must lie in (0, 50] (GIF frame delays), got {fps!r}")
    if camera not in ("auto", "fixed", "follow"):
        raise ValueError(f"camera must be 'auto', 'fixed' or 'follow', got {camera!r}")
    if playback <= 0:
        raise ValueError(f"playback must be positive, got {playback!r}")
    d = _as_numpy(traj)
    t, states = d["t"], d["states"]
    period = _gif_frame_period(fps)
    frames = _frame_indices(t, period * playback)
    interval = np.minimum(frames, d["controls"].shape[0] - 1)  # the interval a frame starts

    wheel = states[:, :2]
    body, com = _kinematics(params, states)
    corners = _box_corners(body, states[:, S.theta], body_size)
    th = states[:, S.theta]
    across = np.stack([np.cos(th), -np.sin(th)], -1)  # the leg frame's x and z in the world
    along = np.stack([np.sin(th), np.cos(th)], -1)
    if support is None:
        supports, mounts, r_support = body, None, float(params.R_w)
    else:
        p_x, p_z, r_support = (float(v) for v in support)
        supports = wheel + p_x * across + p_z * along
        mounts = wheel + np.hypot(p_x, p_z) * along  # the bracket leaves the tube there
    no_force = np.zeros((d["controls"].shape[0], 2))  # not recorded: no arrow drawn
    arrows = [_force_arrows(terrain, params, centers[frames],
                            (no_force if force is None else force)[interval], force_scale,
                            max_arrow, radius)
              for centers, force, radius in ((wheel, d["wheel_force"], None),
                                             (supports, d["support_force"], r_support))]
    gap = d["wheel_gap"]
    if gap is None:  # not recorded: the wheel's height above the terrain profile
        gap = states[1:, 1] - float(params.R_w) - np.asarray(
            _height_jit(terrain, jnp.asarray(states[1:, 0])))
    phase = contact_phases(gap)[interval]
    if support is not None and d["support_force"] is not None:  # lying on the tube's wheels
        phase = np.where(np.hypot(*d["support_force"][interval].T) > 1.0, 3, phase)
    dt = float(t[1] - t[0])
    trail_len, trail_stride = max(round(trail / dt), 1), max(round(0.01 / dt), 1)  # ~10 ms

    R = float(params.R_w)
    extent = np.concatenate([wheel - R, wheel + R, body - R, body + R, corners.reshape(-1, 2)])
    if support is not None:
        extent = np.concatenate([extent, supports - r_support, supports + r_support])
    scene = _scene(terrain, extent, com[0, 0], params, camera=camera, follow_width=follow_width,
                   title=title, force_scale=force_scale, dpi=dpi, support=support)

    def draw(k):
        i = frames[k]
        scene.robot.update(wheel[i], states[i, 2], body[i], corners[i],
                           _trail(com, i, trail_len, trail_stride), com[i],
                           [(tail[k], tip[k], on[k]) for tail, tip, on in arrows],
                           supports[i], None if mounts is None else mounts[i])
        scene.hud.set_text(
            f"t = {t[i]:5.2f} s\n"
            f"v = {states[i, 5]:+5.2f} m/s\n"
            f"\u03b8 = {np.degrees(states[i, 4]):+5.1f}\u00b0\n"
            f"{PHASE_NAMES[phase[k]]}"
        )
        scene.hud.get_bbox_patch().set_edgecolor(PHASE_COLORS[phase[k]])
        if scene.follow:
            scene.ax.set_xlim(com[i, 0] + scene.lo[0], com[i, 0] + scene.hi[0])

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blitter = _Blitter(scene.fig, scene.moving)
    writer = _GifWriter(period)
    with writer.saving(scene.fig, path, dpi=scene.fig.dpi):
        for k in range(len(frames)):
            draw(k)
            blitter.render()
            writer.grab_frame()
    return path
