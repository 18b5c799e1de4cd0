"""MuJoCo model of the VL-WIP robot, generated from a :class:`VLWIPParams`.

The MJCF is written from the same parameter pytree the template model uses, so
the physics simulator and the planner's model never disagree on a number.

Robot (paper Sec. V: 6 kg, base 0.3 x 0.4 x 0.1 m, wheels R_w = 0.17 m, 0.15 m
wide), held to the sagittal x-z plane by its joints::

    world
    `-- chassis   slide "x" (+x), slide "z" (+z), hinge "pitch" (+y)      frame at the wheel centre
        |-- wheel hinge "wheel" (+y), RELATIVE to the chassis/leg         mass m_w, axial inertia I_w
        |-- base  slide "leg" (chassis-local +z, from wheel to body)      box of mass m_b, CoM at l
        `-- support  (T2 only, no joint: on the leg's outer tube)         massless support wheels

* ``chassis`` is a massless frame in the template model; MuJoCo needs a
  positive mass and inertia on every moving body, so it carries
  :data:`FRAME_MASS` (taken off the wheel, so the mass at the wheel centre is
  exactly ``m_w``) and :data:`FRAME_INERTIA` (adds ~1e-9 relative to the
  pitch inertia ``m_b l^2``).
* ``wheel``: both wheels on one rigid axle (one hinge, as in the planar
  template), at ``y = +-(base width + wheel width) / 2``. Axial inertia
  ``I_w``; the other two principal moments are those of a thin ring of the
  wheels' width (they never act, the motion is planar). **Collision geoms are
  spheres of radius R_w** (one per wheel): MJX has no cylinder-heightfield
  pair (only sphere, capsule, box, mesh). In the x-z plane through the wheel,
  a sphere and a disc of the same radius have the same profile, and every
  terrain here is uniform along y, so the contact is the disc's. The
  cylinders are visual only (``contype = conaffinity = 0``).
* ``base``: a box of ``base_size`` (body-local x = thickness 0.1 m, y = width
  0.4 m, z = length along the leg 0.3 m) centred, with its centre of mass, at
  distance ``l`` from the wheel centre along the leg, i.e. exactly the template's
  point mass ``x_b = x + l sin(theta)``, ``z_b = z + l cos(theta)``. Its
  rotational inertia is the box's (``body_inertia="box"``) or negligible
  (``"point"``, :data:`POINT_INERTIA`, for the agreement test).
* the **second set of wheels**: frictionless spheres (``condim = 1`` with
  ``priority = 1``, so the contact takes their condim rather than the larger
  one of the terrain; a free rolling, massless wheel exerts only a normal
  force) of radius
  ``support_radius`` at the base's far end (leg-local ``z = +length/2``), on
  both faces, ``R_w - support_radius`` off the leg axis. Lying on flat ground
  with the leg horizontal, the main wheel centre and the leg axis are at
  height ``R_w`` and these spheres touch the ground: the robot rests at
  ``theta = -pi/2`` (lying behind the wheel) or ``+pi/2`` (in front), as the
  template model's bound says, for every ``l``.
* T2's **support wheels on the leg's outer tube** (``RobotGeometry(support_pitch
  = theta0)``, instead of the base-end ones): a ``support`` body of its own,
  welded to the chassis (the pitch frame), below the prismatic joint, so they
  do not slide with the body: two frictionless spheres of ``support_radius``
  on a bracket of the tube at :func:`tube_support_position`, where at
  ``theta0`` they touch the ground straight below the tube's point
  ``support_distance`` from the axle. They hold the robot at ``theta0``
  whatever ``l`` (settling from rest: within 2e-5 rad, the soft contact's
  sink), with the planner's support force (vertical, on ``z`` and ``theta``
  through the Jacobian of ``z + d cos(theta)``); above ``theta0`` they lift
  off. Lying there the robot tips back over them (the wheel leaves the
  ground) once the centre of mass passes the support point, for ``l > d m_t /
  m_b = 0.6 m``: the planner's wheel-force row ``lambda_z >= 0`` excludes it.
* actuators: ``wheel`` motor on the relative wheel hinge (gear 1,
  ``ctrlrange +-tau_max``): a joint torque on a relative hinge acts with
  ``+tau`` on the wheel and ``-tau`` on the chassis, i.e. on the body -- the
  template's ``S^T u = [0, 0, tau, f, -tau]``; ``leg`` motor on the slide
  (``+-f_max``), positive pushing the body away from the wheel. MuJoCo clamps
  ``ctrl`` to ``ctrlrange`` itself.
* robot geoms have ``contype=1, conaffinity=0`` and the terrain
  ``contype=0, conaffinity=1``: the robot collides with the terrain, never
  with itself (the wheel spheres overlap the box's near end).

Sign conventions and coordinates. MuJoCo ``qpos = qvel`` layout (``nq = nv = 5``)
is ``[x, z, theta, alpha, l]`` with ``alpha`` the wheel angle relative to the
chassis. A positive rotation about +y takes +z towards +x, so a positive
``pitch`` is the template's ``theta`` (body leaning towards +x) and a positive
absolute wheel angle is the template's ``phi`` (rolling towards +x). Hence

    template [x, z, phi, l, theta] = [x, z, theta + alpha, l, theta]

(:func:`template_from_mj` / :func:`mj_from_template`; the same linear map for
velocities). The joints' ``ref`` make ``qpos`` the template's absolute
coordinates (``z = qpos[1]`` is the wheel centre height, ``l = qpos[4]``).

Scenes (:func:`make_scene`): ``"flat"`` (a plane at z = 0), ``"pit"`` (the T3
gap: two floor boxes ending at ``g-`` and ``g+`` with nothing between them and
a pit bottom ``depth`` below) and ``"perlin"`` (the T5 terrain as a
heightfield filled from a ``vlwip_jax.model.terrain`` profile sampled along x, see
:func:`hfield_data`).

Time stepping (:class:`SolverSettings`): 1 ms semi-implicit Euler (MuJoCo's
default scheme; MJX supports it). 1 ms is the template rollout's own step, 1/200
of the pendulum's time scale ``sqrt(l/g) ~ 0.2 s``; a 2.4 m/s touchdown moves
2.4 mm per step; the scheme's first-order error in 0.3 s of free fall is
``g T dt / 2 = 1.5 mm``. C MuJoCo runs this model at 20-70 k steps/s on one
loaded core (heightfield slowest), so 1 ms costs little; for MJX batches pass
``SolverSettings(timestep=0.002)`` (MJX throughput on a CPU was measured there,
``docs/simulation.md``).
Contacts: ``solref = (5 ms, 1)``, critically damped and 4x stiffer than
MuJoCo's default 20 ms (``>= 2 dt`` as MuJoCo requires for ``dt <= 2.5 ms``):
the wheel sinks 0.1 mm under the robot's weight instead of 0.5 mm, and the
transient in z after a state reset is 5x smaller (zd error 5e-3 instead of
3e-2 m/s in the rolling test). Elliptic cones with ``impratio = 10`` make
friction nearly hard (MuJoCo's advice against creep): rolling slip < 0.6 mm/s
(pyramidal cones, impratio 1, default solref: 1 cm/s). Newton solver, MuJoCo's
default iterations. All overridable.

How closely this model follows the template, and MJX follows C MuJoCo, is
measured in ``docs/simulation.md``.

Heightfield extent: x in ``FLOOR_X_RANGE = [-2, 10] m`` (T5 drives ~5 m);
beyond it there is no ground. Box floors of the pit scene span the same range.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from vlwip_jax.model import terrain as _terrain
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.sim.mujoco_state import (ACTUATORS, JOINTS, apply_control, check_layout,
                                        mj_from_template, qpos_to_state, state_from_template,
                                        template_from_mj)
from vlwip_jax.tasks.common import PHYSICS_STEP

__all__ = [
    "RobotGeometry", "SolverSettings", "HFieldSpec", "SCENES",
    "robot_xml", "make_scene_xml", "make_scene", "hfield_data", "set_hfield_terrain",
    "tube_support_position", "body_pitch_inertia", "template_from_mj", "mj_from_template", "qpos_to_state", "state_from_template",
    "apply_control", "check_layout", "JOINTS", "ACTUATORS",
    "FRAME_MASS", "FRAME_INERTIA", "POINT_INERTIA",
]

# -- named defaults --------------------------------------------------------------

BASE_SIZE = (0.1, 0.4, 0.3)  # m: full extents, body-local x (thickness), y (width), z (along the leg)
WHEEL_WIDTH = 0.15  # m, each of the two wheels (paper Sec. V)
SUPPORT_RADIUS = 0.05  # m, the second set of wheels
FRAME_MASS = 1e-6  # kg: the massless chassis frame must have mass > mjMINVAL in MuJoCo
FRAME_INERTIA = 1e-9  # kg m^2: ditto; ~1e-9 of the pitch inertia m_b l^2
POINT_INERTIA = 1e-9  # kg m^2: "negligible" body rotational inertia (point-mass body)

DEFAULT_TIMESTEP = PHYSICS_STEP  # s, see the module docstring
DEFAULT_SOLREF = (0.005, 1.0)  # (time constant [s], damping ratio): 4x stiffer than MuJoCo's default
DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's default impedance
DEFAULT_IMPRATIO = 10.0  # friction-to-normal impedance ratio (elliptic cones): near no-slip

FLOOR_HALF_WIDTH = 1.0  # m, terrain half extent along y (wheels reach |y| = 0.35 m)
FLOOR_X_RANGE = (-2.0, 10.0)  # m, extent of box floors and heightfields along x
PIT_BOTTOM_THICKNESS = 0.1  # m
DEFAULT_PERLIN_AMPLITUDE = 0.1  # m, H of the default "perlin" scene (seed 0)
MIN_ELEVATION = 1e-3  # m: MuJoCo needs hfield size[2] > 0; used for an all-flat profile

SCENES = ("flat", "pit", "perlin")

# -- settings ----------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class RobotGeometry:
    """Geometry of the simulated robot that the template model does not have.

    Attributes:
      base_size: full box extents [m] along body-local x (thickness), y (width)
        and z (along the leg).
      wheel_width: width of each of the two wheels [m].
      support_radius: radius of the second set of wheels [m] (``< R_w``).
      body_inertia: ``"box"`` (the box's own rotational inertia) or ``"point"``
        (negligible, the template's point mass).
      box_collision: whether the base box collides with the terrain (switch
        it off for the agreement test and for cheap MJX heightfield scenes:
        box-heightfield pairs are ~10x slower in MJX).
      wheel_collision: ``"sphere"`` (works everywhere, MJX included) or
        ``"cylinder"`` (C MuJoCo only on heightfields).
      support_pitch: ``None``: the second set of wheels at the base's far end
        (they hold the robot at ``theta = +-pi/2``); a pitch ``theta0`` [rad]:
        support wheels on the leg's fixed outer tube instead
        (:func:`tube_support_position`), placed so that they hold the robot at
        ``theta0`` on flat ground (T2's lying start).
    """

    base_size: tuple[float, float, float] = BASE_SIZE
    wheel_width: float = WHEEL_WIDTH
    support_radius: float = SUPPORT_RADIUS
    body_inertia: str = "box"
    box_collision: bool = True
    wheel_collision: str = "sphere"
    support_pitch: float | None = None

    def validate(self, params: VLWIPParams) -> "RobotGeometry":
        if self.body_inertia not in ("box", "point"):
            raise ValueError(f"body_inertia must be 'box' or 'point', got {self.body_inertia!r}")
        if self.wheel_collision not in ("sphere", "cylinder"):
            raise ValueError(f"wheel_collision must be 'sphere' or 'cylinder', got {self.wheel_collision!r}")
        if len(self.base_size) != 3 or min(self.base_size) <= 0:
            raise ValueError(f"base_size must be three positive extents [m], got {self.base_size!r}")
        if self.wheel_width <= 0:
            raise ValueError(f"wheel_width must be positive, got {self.wheel_width!r}")
        if not 0 < self.support_radius <= float(params.R_w):
            raise ValueError(
                f"support_radius must lie in (0, R_w = {float(params.R_w)}], got {self.support_radius!r}"
            )
        if self.support_pitch is not None and not (
                np.isfinite(self.support_pitch) and -math.pi / 2 <= self.support_pitch < 0):
            raise ValueError(f"support_pitch must be None or a pitch in [-pi/2, 0) rad, "
                             f"got {self.support_pitch!r}")
        return self

    @property
    def wheel_offset(self) -> float:
        """|y| of each wheel's mid-plane [m]: the wheels flank the base."""
        return 0.5 * (self.base_size[1] + self.wheel_width)


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """MuJoCo ``<option>`` and contact settings (see the module docstring for why).

    Attributes:
      timestep: physics step [s].
      integrator: MuJoCo integrator name (``"Euler"``, ``"RK4"``, ``"implicitfast"``).
      cone: ``"elliptic"`` or ``"pyramidal"`` friction cone.
      impratio: friction-to-normal impedance ratio (elliptic cones).
      solver: ``"Newton"``, ``"CG"`` or ``"PGS"``.
      iterations, ls_iterations: solver and line-search iteration caps (MJX
        unrolls up to these; 4 / 8 roughly doubled MJX throughput on a CPU).
      tolerance: solver tolerance.
      solref: contact ``(time constant [s], damping ratio)``.
      solimp: contact impedance (MuJoCo's five numbers).
    """

    timestep: float = DEFAULT_TIMESTEP
    integrator: str = "Euler"
    cone: str = "elliptic"
    impratio: float = DEFAULT_IMPRATIO
    solver: str = "Newton"
    iterations: int = 100
    ls_iterations: int = 50
    tolerance: float = 1e-8
    solref: tuple[float, float] = DEFAULT_SOLREF
    solimp: tuple[float, ...] = DEFAULT_SOLIMP


@dataclasses.dataclass(frozen=True)
class HFieldSpec:
    """Sampling of a terrain profile into a MuJoCo heightfield.

    Columns run along x at ``x_min + i * spacing`` (``i = 0 .. ncol-1``);
    ``nrow`` identical rows span ``[-half_width, half_width]`` in y (MuJoCo needs
    at least 2). ``base`` is the depth of the heightfield's solid below z = 0 [m].
    """

    x_min: float = FLOOR_X_RANGE[0]
    x_max: float = FLOOR_X_RANGE[1]
    spacing: float = 0.02  # m: 12 samples per 0.25 m (the finest T5 octave)
    half_width: float = FLOOR_HALF_WIDTH
    nrow: int = 2
    base: float = 0.1

    @property
    def ncol(self) -> int:
        return int(round((self.x_max - self.x_min) / self.spacing)) + 1

    @property
    def xs(self) -> np.ndarray:
        """Sample abscissae [m], (ncol,)."""
        return self.x_min + self.spacing * np.arange(self.ncol)

    @property
    def half_length(self) -> float:
        return 0.5 * self.spacing * (self.ncol - 1)

    @property
    def center(self) -> float:
        return self.x_min + self.half_length


# -- MJCF ---------------------------------------------------------------------------

def _f(*values) -> str:
    """Numbers as an MJCF attribute string (repr precision: no rounding)."""
    return " ".join(repr(float(v)) for v in values)


def _wheel_inertia(params: VLWIPParams, geometry: RobotGeometry) -> tuple[float, float, float]:
    """Principal moments ``(I_xx, I_yy, I_zz)`` [kg m^2] of the two wheels about
    the wheel centre: ``I_yy = I_w``; in-plane moments of two thin rings of
    the wheels' width at ``+-wheel_offset`` (they satisfy the triangle
    inequality for any ``I_w``; planar motion never uses them)."""
    m, w, d = float(params.m_w), geometry.wheel_width, geometry.wheel_offset
    i_axial = float(params.I_w)
    i_radial = 0.5 * i_axial + m * (w**2 / 12.0 + d**2)
    return i_radial, i_axial, i_radial


def _base_inertia(params: VLWIPParams, geometry: RobotGeometry) -> tuple[float, float, float]:
    """Principal moments of the base about its centre [kg m^2]."""
    if geometry.body_inertia == "point":
        return (POINT_INERTIA,) * 3
    m = float(params.m_b)
    a, b, c = geometry.base_size
    return m * (b**2 + c**2) / 12.0, m * (a**2 + c**2) / 12.0, m * (a**2 + b**2) / 12.0


def body_pitch_inertia(params: VLWIPParams, geometry: RobotGeometry | None = None) -> float:
    """The scene's body pitch inertia about its centre [kg m^2] (``I_yy`` of the
    base; the box's ``m_b (a^2 + c^2) / 12`` by default), e.g. for the JAX
    simulator's ``SimConfig.body_inertia``."""
    return float(_base_inertia(params, RobotGeometry() if geometry is None else geometry)[1])


def tube_support_position(params: VLWIPParams, radius: float, pitch: float) -> tuple[float, float]:
    """Leg-frame position ``(p_x, p_z)`` [m] (from the wheel centre; ``z`` along
    the leg, ``x`` across it) of the centre of a support wheel of ``radius``
    on the leg's fixed outer tube that holds the robot at ``pitch`` [rad] on
    flat ground: at that pitch the wheel touches the ground straight below the
    tube's point at ``params.support_distance`` from the axle. A vertical
    force at its contact then acts on ``z`` and ``theta`` through the Jacobian
    of ``z + d cos(theta)``, as the planner's support force does, and
    ``theta`` is held whatever the leg length (the wheel is on the tube, not
    on the sliding body). For ``theta > pitch`` the wheel rises off the
    ground (its height grows as ``-d sin(pitch) (theta - pitch)``)."""
    s, c = math.sin(pitch), math.cos(pitch)
    d, R = float(params.support_distance), float(params.R_w)
    dx, dz = d * s, radius - R  # world offset of the wheel centre from the axle
    return c * dx - s * dz, s * dx + c * dz


def _support_geoms(params: VLWIPParams, geometry: RobotGeometry, robot: str, visual: str) -> tuple[str, str]:
    """``(base geoms, chassis body)``: the second set of wheels as MJCF, either
    on the base (at its far end) or as a body of their own on the pitch frame
    (the outer tube), below the prismatic joint."""
    R = float(params.R_w)
    width, length = geometry.base_size[1], geometry.base_size[2]
    r_s = geometry.support_radius
    sides = (("left", 0.5 * width - r_s), ("right", -(0.5 * width - r_s)))
    contact = f'{robot} condim="1" priority="1"'
    if geometry.support_pitch is None:
        geoms = [f'<geom name="support_{face}_{side}" type="sphere" size="{_f(r_s)}" '
                 f'pos="{_f(sx, y, 0.5 * length)}" {contact} rgba="0.3 0.3 0.3 1"/>'
                 for face, sx in (("back", -(R - r_s)), ("front", R - r_s)) for side, y in sides]
        return "\n        ".join(geoms), ""
    d = float(params.support_distance)
    px, pz = tube_support_position(params, r_s, float(geometry.support_pitch))
    geoms = [f'<geom name="support_bracket" type="capsule" fromto="0 0 0 {_f(px, 0, pz - d)}" '
             f'size="0.012" {visual} rgba="0.5 0.5 0.5 1"/>']
    for side, y in sides:
        geoms.append(f'<geom name="support_{side}" type="sphere" size="{_f(r_s)}" '
                     f'pos="{_f(px, y, pz - d)}" {contact} rgba="0.3 0.3 0.3 1"/>')
    nl = "\n        "
    # no joint: welded to the chassis (the pitch frame); massless (the template has no mass there)
    body = f"""
      <body name="support" pos="0 0 {_f(d)}">
        {nl.join(geoms)}
      </body>"""
    return "", body


def robot_xml(params: VLWIPParams, geometry: RobotGeometry | None = None) -> str:
    """The robot's ``<body>`` tree (MJCF fragment for ``<worldbody>``), at rest
    upright with ``qpos0 = [0, R_w, 0, 0, l_nominal]``."""
    geometry = (geometry or RobotGeometry()).validate(params)
    R, mu = float(params.R_w), float(params.mu)
    l_min, l_max, l_nom = float(params.l_min), float(params.l_max), float(params.l_nominal)
    t, width, length = geometry.base_size
    d, w = geometry.wheel_offset, geometry.wheel_width
    robot = 'contype="1" conaffinity="0"'
    visual = 'contype="0" conaffinity="0" group="1"'
    wheel_type = "sphere" if geometry.wheel_collision == "sphere" else "cylinder"
    wheel_size = _f(R) if wheel_type == "sphere" else _f(R, 0.5 * w)
    wheel_axis = "" if wheel_type == "sphere" else ' zaxis="0 1 0"'
    box_col = robot if geometry.box_collision else visual
    # Visual telescopic leg: an outer tube on the chassis, an inner rod on the base.
    tube = l_min + 0.5 * length
    rod = max(l_max - l_min - 0.5 * length, 0.01)
    wheels = []
    for side, y in (("left", d), ("right", -d)):
        wheels.append(
            f'<geom name="wheel_{side}" type="{wheel_type}" size="{wheel_size}" pos="0 {_f(y)} 0"{wheel_axis} '
            f'{robot} condim="3" friction="{_f(mu, 0, 0)}" rgba="0.2 0.2 0.2 {0.0 if wheel_type == "sphere" else 1.0}"/>\n'
            f'        <geom name="wheel_{side}_visual" type="cylinder" size="{_f(R, 0.5 * w)}" pos="0 {_f(y)} 0" '
            f'zaxis="0 1 0" {visual} rgba="0.15 0.15 0.15 1"/>\n'
            f'        <geom name="wheel_{side}_spoke" type="box" size="{_f(0.9 * R, 0.51 * w, 0.01)}" '
            f'pos="0 {_f(y)} 0" {visual} rgba="0.9 0.6 0.1 1"/>'
        )
    base_supports, tube_supports = _support_geoms(params, geometry, robot, visual)
    i_w = _wheel_inertia(params, geometry)
    i_b = _base_inertia(params, geometry)
    wheel_mass = float(params.m_w) - FRAME_MASS
    nl = "\n        "
    return f"""
    <body name="chassis" pos="0 0 {_f(R)}">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="z" type="slide" axis="0 0 1" ref="{_f(R)}"/>
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 0" mass="{_f(FRAME_MASS)}" diaginertia="{_f(FRAME_INERTIA, FRAME_INERTIA, FRAME_INERTIA)}"/>
      <geom name="leg_tube" type="capsule" fromto="0 0 0 0 0 {_f(tube)}" size="0.02" {visual} rgba="0.5 0.5 0.5 1"/>
      <body name="wheel">
        <joint name="wheel" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="{_f(wheel_mass)}" diaginertia="{_f(*i_w)}"/>
        {nl.join(wheels)}
      </body>
      <body name="base" pos="0 0 {_f(l_nom)}">
        <joint name="leg" type="slide" axis="0 0 1" ref="{_f(l_nom)}" limited="true" range="{_f(l_min, l_max)}"/>
        <inertial pos="0 0 0" mass="{_f(params.m_b)}" diaginertia="{_f(*i_b)}"/>
        <geom name="base" type="box" size="{_f(0.5 * t, 0.5 * width, 0.5 * length)}" {box_col} condim="3" friction="{_f(mu, 0, 0)}" rgba="0.2 0.4 0.8 1"/>
        <geom name="leg_rod" type="capsule" fromto="0 0 0 0 0 {_f(-rod)}" size="0.012" {visual} rgba="0.7 0.7 0.7 1"/>
        {base_supports}
      </body>{tube_supports}
    </body>"""


def _terrain_xml(scene: str, params: VLWIPParams, terrain, spec: HFieldSpec, elevation: float) -> tuple[str, str]:
    """``(asset, worldbody)`` MJCF fragments of the terrain."""
    mu = float(params.mu)
    ground = f'contype="0" conaffinity="1" condim="3" friction="{_f(mu, 0, 0)}" rgba="0.6 0.7 0.6 1"'
    hw = FLOOR_HALF_WIDTH
    if scene == "flat":
        level = float(getattr(terrain, "level", 0.0)) if terrain is not None else 0.0
        return "", f'<geom name="floor" type="plane" size="0 0 0.05" pos="0 0 {_f(level)}" {ground}/>'
    if scene == "pit":
        g_lo, g_hi, depth = float(terrain.start), float(terrain.end), float(terrain.depth)
        x0, x1 = FLOOR_X_RANGE
        def box(name, lo, hi, z_lo, z_hi):
            return (f'<geom name="{name}" type="box" pos="{_f(0.5 * (lo + hi), 0, 0.5 * (z_lo + z_hi))}" '
                    f'size="{_f(0.5 * (hi - lo), hw, 0.5 * (z_hi - z_lo))}" {ground}/>')
        return "", "\n    ".join([
            box("floor_before", x0, g_lo, -depth, 0.0),  # top face z = 0 ends at g-
            box("floor_after", g_hi, x1, -depth, 0.0),  # ... and starts at g+
            box("pit_bottom", g_lo, g_hi, -depth - PIT_BOTTOM_THICKNESS, -depth),
        ])
    # perlin / any profile: a heightfield; data is filled after compiling.
    asset = (f'<hfield name="terrain" nrow="{spec.nrow}" ncol="{spec.ncol}" '
             f'size="{_f(spec.half_length, spec.half_width, elevation, spec.base)}"/>')
    body = f'<geom name="terrain" type="hfield" hfield="terrain" pos="{_f(spec.center, 0, 0)}" {ground}/>'
    return asset, body


def _default_terrain(scene: str):
    from vlwip_jax.tasks import JumpTask, TerrainSweep

    if scene == "flat":
        return _terrain.Flat()
    if scene == "pit":
        task = JumpTask()
        return task.terrain()
    sweep = TerrainSweep()
    build = jax.jit(lambda key: _terrain.perlin(
        key, DEFAULT_PERLIN_AMPLITUDE, wavelength=sweep.wavelength, octaves=sweep.octaves,
        persistence=sweep.persistence, flat_until=sweep.flat_until,
    ))
    return build(jax.random.key(0))


def _elevation(terrain, elevation) -> float:
    if elevation is None:
        elevation = float(np.max(np.asarray(getattr(terrain, "amplitude", 0.0))))
    return max(float(elevation), MIN_ELEVATION)


def make_scene_xml(
    params: VLWIPParams,
    scene: str = "flat",
    *,
    terrain=None,
    geometry: RobotGeometry | None = None,
    solver: SolverSettings | None = None,
    hfield: HFieldSpec | None = None,
    elevation: float | None = None,
) -> str:
    """The MJCF of the robot in a scene.

    Args:
      params: robot parameters (masses, radius, limits, friction, gravity).
      scene: ``"flat"``, ``"pit"`` or ``"perlin"``.
      terrain: for ``"flat"`` a :class:`~vlwip_jax.model.terrain.Flat` (its level);
        for ``"pit"`` a :class:`~vlwip_jax.model.terrain.Pit` (``start`` = g-,
        ``end`` = g+, ``depth``; default: :class:`~vlwip_jax.tasks.JumpTask`'s);
        for ``"perlin"`` any terrain with ``height(x)`` in ``[0, elevation]``
        (default: T5 Perlin, seed 0, H = 0.1 m). Only a heightfield's *size* is
        in the XML; its heights are model data (:func:`make_scene` fills them).
      geometry, solver: see :class:`RobotGeometry`, :class:`SolverSettings`.
      hfield: sampling of the heightfield (``"perlin"`` only).
      elevation: heightfield ``size[2]`` [m], the height of data value 1;
        default: the terrain's ``amplitude`` (``MIN_ELEVATION`` if that is 0).
        Give the largest H of a batch to swap profiles of several H in one model.
    """
    if scene not in SCENES:
        raise ValueError(f"scene must be one of {SCENES}, got {scene!r}")
    if not isinstance(params, VLWIPParams):
        raise TypeError(f"params must be a VLWIPParams, got {type(params).__name__}")
    solver = solver or SolverSettings()
    spec = hfield or HFieldSpec()
    terrain = _default_terrain(scene) if terrain is None else terrain
    asset, ground = _terrain_xml(scene, params, terrain, spec, _elevation(terrain, elevation))
    o = solver
    return f"""<mujoco model="vlwip_{scene}">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{_f(o.timestep)}" gravity="0 0 {_f(-float(params.g))}" integrator="{o.integrator}"
          cone="{o.cone}" impratio="{_f(o.impratio)}" solver="{o.solver}" iterations="{int(o.iterations)}"
          ls_iterations="{int(o.ls_iterations)}" tolerance="{_f(o.tolerance)}"/>
  <default>
    <geom solref="{_f(*o.solref)}" solimp="{_f(*o.solimp)}"/>
  </default>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <asset>{asset}</asset>
  <worldbody>
    <light name="sun" pos="0 -3 4" dir="0 0.6 -0.8" directional="true"/>
    <camera name="side" mode="trackcom" pos="0 -4 0.6" xyaxes="1 0 0 0 0 1"/>
    {ground}
    {robot_xml(params, geometry)}
  </worldbody>
  <actuator>
    <motor name="wheel" joint="wheel" gear="1" ctrllimited="true" ctrlrange="{_f(-float(params.tau_max), float(params.tau_max))}"/>
    <motor name="leg" joint="leg" gear="1" ctrllimited="true" ctrlrange="{_f(-float(params.f_max), float(params.f_max))}"/>
  </actuator>
  <keyframe>
    <key name="upright" qpos="{_f(0, float(params.R_w), 0, 0, float(params.l_nominal))}"/>
    <key name="lying" qpos="{_f(0, float(params.R_w), -math.pi / 2, math.pi / 2, float(params.l_nominal))}"/>
  </keyframe>
</mujoco>
"""


def make_scene(
    params: VLWIPParams,
    scene: str = "flat",
    *,
    terrain=None,
    geometry: RobotGeometry | None = None,
    solver: SolverSettings | None = None,
    hfield: HFieldSpec | None = None,
    elevation: float | None = None,
) -> mujoco.MjModel:
    """Compile :func:`make_scene_xml` into an ``MjModel`` (arguments as there)
    and, for ``"perlin"``, fill the heightfield from ``terrain``."""
    if scene not in SCENES:
        raise ValueError(f"scene must be one of {SCENES}, got {scene!r}")
    terrain = _default_terrain(scene) if terrain is None else terrain
    xml = make_scene_xml(params, scene, terrain=terrain, geometry=geometry, solver=solver,
                         hfield=hfield, elevation=elevation)
    model = mujoco.MjModel.from_xml_string(xml)
    check_layout(model)
    if scene == "perlin":
        set_hfield_terrain(model, terrain, hfield or HFieldSpec())
    return model


# -- heightfield ---------------------------------------------------------------------

def hfield_data(terrain, spec: HFieldSpec, elevation) -> jax.Array:
    """Heightfield data for ``terrain`` [-], (nrow * ncol,): ``h(x_i) / elevation``
    at the columns ``x_i = spec.xs``, the same in every row, clipped to [0, 1].

    Pure ``jax.numpy``: ``jax.vmap(lambda t: hfield_data(t, spec, H))(terrains)``
    gives a batch to swap into an MJX model's ``hfield_data``
    (``mjx_model.replace(hfield_data=...)``). ``elevation`` must equal the
    model's ``hfield_size[0, 2]``.
    """
    profile = jnp.clip(terrain.height(jnp.asarray(spec.xs)) / elevation, 0.0, 1.0)
    return jnp.tile(profile, spec.nrow)


# One compile per (terrain type, HFieldSpec) instead of one per eager primitive.
_heights_jit = jax.jit(lambda terrain, spec: terrain.height(jnp.asarray(spec.xs)), static_argnames=("spec",))


def set_hfield_terrain(model: mujoco.MjModel, terrain, spec: HFieldSpec | None = None) -> None:
    """Fill the model's heightfield (in place) with ``terrain``'s profile.

    Raises ``ValueError`` if the terrain leaves ``[0, size[2]]`` by more than
    float32 rounding (a heightfield cannot hold it)."""
    spec = spec or HFieldSpec()
    if model.nhfield != 1 or model.hfield_ncol[0] != spec.ncol or model.hfield_nrow[0] != spec.nrow:
        raise ValueError("model has no heightfield matching this HFieldSpec")
    elevation = float(model.hfield_size[0, 2])
    heights = np.asarray(terrain.height(jnp.asarray(spec.xs)), dtype=float)
    tol = 1e-6 * max(elevation, 1.0)
    if heights.min() < -tol or heights.max() > elevation + tol:
        raise ValueError(
            f"terrain heights span [{heights.min():.4g}, {heights.max():.4g}] m, outside the "
            f"heightfield's [0, {elevation:.4g}] m: pass a larger elevation"
        )
    model.hfield_data[:] = np.tile(np.clip(heights / elevation, 0.0, 1.0), spec.nrow).astype(np.float32)
