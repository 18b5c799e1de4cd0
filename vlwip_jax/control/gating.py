"""One reading gate for every controller: ``gated(controller, gate)``.

A sensor glitch (one reading with ``x = 1e6``, ``theta = inf``, ``xd = 100``)
must not reach a controller: an MPC that plans from it saturates, a PD
kicks, a filter's estimate jumps. :func:`gated` wraps any
:class:`~vlwip_jax.controller.Controller` (PD, drive MPC, jump tracker,
jump MPC, and any later one, e.g. the swing-up's) and checks every reading
it is given -- the step's and, for a controller with ``sense``, each one in
between -- component by component against the gate's own prediction of it:

    s_pred = predict(s_gate, u, t - t_gate)          (template model, applied u)
    accept_i = finite & inside the leg's stops
               & |obs_i - s_pred_i| <= (tol_i + rate_i h) (1 + (blind_i / widen_time)^2)
    s_gate = where(accept, obs, s_pred)               -> what the controller sees

``s_gate`` is the last trusted reading moved forward by the template model
under the control the wrapped controller applied (:func:`model_prediction`:
RK4 of the flight or the ground model by the wheel's height), so a rejected
component is replaced by its prediction: the wrapped controller sees a
finite, plausible reading and needs no gating of its own. ``tol`` is what
a reading can differ from the model beyond it, plus the sensor noise;
``rate`` what the position moves more over ``h = t - t_gate`` when its
velocity jumps by its tolerance. The vertical ones (``zd``, ``ld``) are
wide: at a touchdown the model's prediction over 10 ms misses them by up to
9 m/s in MuJoCo (the wheel stops at once, the leg takes the impact), while
``xd`` and ``thetad`` miss by 0.8 m/s and 0.25 rad/s there; a speed outlier
inside a wide tolerance would pass, and ``xd = 15`` passed at 20 m/s made
both jump controllers fail.

The centre of mass (:func:`com_consistent`): a reading can pass every
component's tolerance and still be impossible. The only external forces are
gravity and the ground's, so the centre of mass's velocity implied by the
reading (``xd``, ``zd``, ``ld``, ``thetad`` through the model's kinematics)
can differ from the gate state's by gravity plus a ground impulse that
pushes (not pulls), stays inside the friction cone of the steepest slope,
and lifts no faster than the leg can or than stopping the fall, nothing
else (plus ``com_speed``, a push of ``push_acceleration`` times the time,
and the noise). In the air -- the wheel and the body clear of the highest ground
before and after -- there is no ground impulse: the velocity is ballistic
(the horizontal one constant whatever the leg does) and so is the
position. A reading that fails it has the component whose prediction alone
would pass it rejected (every such one; none: all of the failing group).
This closes speed outliers inside the wide per-component tolerances in
flight (``xd`` 1 m/s off: 0.17 m/s allowed there over 10 ms) and
horizontal and upward ones on the ground. It keeps the wide tolerances where the
model's prediction is poor: a touchdown is a ground impulse, explained.

Re-acquisition: ``blind_i`` is the time since component ``i`` was last
accepted; its tolerance widens with it (quadratically, as a position's
uncertainty under an unknown bounded acceleration grows), so readings that
the model cannot explain at first -- a push, a collision, a model error --
are accepted again after a while (about 0.1 s for a deviation a few times
``tol``), while a value no motion explains stays out for as long as the
robot could not have got there (``x = 1e3``: 14 s, ``1e6``: 7 min).
The prediction's error grows more slowly than the tolerance for any
acceleration error below ``2 tol / widen_time^2`` (10 m/s^2 on ``x``,
21 rad/s^2 on ``theta`` with the defaults at 1 ms), so the gate cannot
lock out a true state it mispredicts. The first reading (``init``) is trusted.

Each reading with a rejected component counts once in ``StepInfo.rejected``
(summed over the readings since the last control step). Readings the gate
accepts are passed on unchanged, so on clean readings a gated controller
does exactly what it does ungated. Measurements: ``docs/reliability.md``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.controller import Controller
from vlwip_jax.model import dynamics, reduced
from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.model.state import S
from vlwip_jax.ocp.integrators import rk4_step
from vlwip_jax.tasks.common import hold_control_value
from vlwip_jax.tasks.jump_closed_loop import JumpContact

__all__ = ["GateSettings", "ReadingGate", "CoMCheck", "GatedState", "model_prediction",
           "reading_gate", "gate_reading", "gated", "centre_of_mass", "com_consistent",
           "surely_airborne"]


@dataclasses.dataclass(frozen=True)
class GateSettings:
    """The gate's tolerances per sensor reading (beyond the model's prediction).

    Attributes:
      position: ``x``, ``z``, ``l`` [m] (plus their speed's tolerance times
        the interval ``h`` between readings).
      pitch: ``theta`` [rad] (plus ``pitch_rate h``).
      wheel_angle: ``phi`` [rad] (plus ``wheel_rate h``; slips in MuJoCo; no
        controller uses it).
      speed: ``xd`` [m/s].
      impact_speed: ``zd``, ``ld`` [m/s] (touchdown, the leg's stops).
      pitch_rate: ``thetad`` [rad/s].
      wheel_rate: ``phid`` [rad/s] (a wheel spinning in the air meets the ground).
      noise_std: the sensors' noise standard deviation [state units]; every
        tolerance grows by ``noise_sigmas * sqrt(2) * noise_std`` (a reading
        against a prediction from the last, both noisy).
      noise_sigmas: how many standard deviations of noise pass.
      widen_time: blind for this long [s], a tolerance has doubled.
      leg_margin: readings of ``l`` farther than this (plus ``noise_sigmas
        noise_std``) beyond the stops [m] are rejected whatever the prediction.
      com_speed: the centre of mass's velocity [m/s] beyond what gravity and
        the ground explain (:func:`com_consistent`; noise-free MuJoCo misses
        the ballistic one by 1e-3 m/s over 10 ms in flight).
      com_position: in the air, the centre of mass's position [m] beyond the
        ballistic one.
      push_acceleration: an unexplained acceleration of the centre of mass
        that passes [m/s^2] (a push of ``m_t`` times it; the tolerances
        above grow by it times the time blind).
      ground_slope: the steepest ground the robot meets [rad] (0.43: the
        pit's edges met by the wheel's rim; ``pi/2``: any). A ground impulse
        passes within ``atan(mu) + ground_slope`` of straight up (the
        friction cone tilted by the slope; beyond ``pi/2`` the ground may
        pull down, as friction does on a steep slope), and the ground may
        turn the motion upward by up to ``tan(ground_slope)`` times the
        horizontal speed (a wheel meeting a rise).
      lift_acceleration: on the ground, the most the ground accelerates the
        centre of mass upwards [m/s^2] beyond stopping its fall (a plastic
        impact, the leg's stops): the leg's ``f_max`` on ``m_t`` is 33
        m/s^2, the clean take-off 25 m/s^2.
      air_clearance: the robot is surely in the air [m] when the wheel is
        this far above ``ground_top`` (plus ``R_w``) and the body this far
        above it plus ``body_reach`` (plus twice ``noise_sigmas noise_std``),
        before and after: then nothing pushes its centre of mass.
      ground_top: the highest ground the robot can touch [m] (0: flat
        floor and the pit's edges).
      body_reach: no point of the body (box, support wheels) is farther than
        this from its centre of mass [m] (a bound, not a size).
    """

    position: float = 0.05
    pitch: float = 0.1
    wheel_angle: float = 1.0
    speed: float = 3.0
    impact_speed: float = 20.0
    pitch_rate: float = 5.0
    wheel_rate: float = 100.0
    noise_std: float = 0.0
    noise_sigmas: float = 8.0
    widen_time: float = 0.1
    leg_margin: float = 0.05
    com_speed: float = 0.02
    com_position: float = 0.005
    push_acceleration: float = 15.0
    lift_acceleration: float = 60.0
    ground_slope: float = 0.43
    air_clearance: float = 0.03
    ground_top: float = 0.0
    body_reach: float = 0.25

    def validate(self) -> "GateSettings":
        positive = dict(position=self.position, pitch=self.pitch,
                        wheel_angle=self.wheel_angle, speed=self.speed,
                        impact_speed=self.impact_speed,
                        pitch_rate=self.pitch_rate, wheel_rate=self.wheel_rate,
                        noise_sigmas=self.noise_sigmas, widen_time=self.widen_time,
                        leg_margin=self.leg_margin, com_speed=self.com_speed,
                        com_position=self.com_position,
                        push_acceleration=self.push_acceleration,
                        lift_acceleration=self.lift_acceleration,
                        air_clearance=self.air_clearance, body_reach=self.body_reach)
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"gate {name} must be a positive number, got {value!r}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"gate noise_std must be >= 0, got {self.noise_std!r}")
        if not (np.isfinite(self.ground_slope) and 0 <= self.ground_slope <= np.pi / 2):
            raise ValueError(f"gate ground_slope must be an angle in [0, pi/2] rad, got "
                             f"{self.ground_slope!r}")
        if not np.isfinite(self.ground_top):
            raise ValueError(f"gate ground_top must be a finite height, got {self.ground_top!r}")
        return self

    def tolerance(self) -> tuple[np.ndarray, np.ndarray]:
        """``(tol (10,), rate (10,))`` in the order of ``[q, qd]``: a reading
        ``h`` [s] after the last may differ by ``tol + rate h`` from the
        prediction (``rate``: the velocity tolerance on positions, 0 on
        velocities)."""
        tol, rate = np.empty(len(S)), np.zeros(len(S))
        tol[[S.x, S.z, S.l]] = self.position
        tol[S.phi], tol[S.theta] = self.wheel_angle, self.pitch
        tol[S.xd], tol[[S.zd, S.ld]] = self.speed, self.impact_speed
        tol[S.phid], tol[S.thetad] = self.wheel_rate, self.pitch_rate
        rate[:S.xd] = tol[S.xd:]
        return tol + self.noise_sigmas * np.sqrt(2.0) * self.noise_std, rate


class ReadingGate(NamedTuple):
    """A gate (static: closed over by the wrapped controller).

    Attributes:
      predict: ``(s (10,), u (2,), h ()) -> s (10,)``: the state ``h`` [s]
        later under the held control.
      tolerance: (10,) per-reading tolerance [state units].
      tolerance_rate: (10,) its growth with the interval between readings
        [state units / s].
      lower, upper: (10,) plausible readings (``-inf``/``inf`` where free).
      widen_time: [s], see :class:`GateSettings`.
      hold: (2,) the control assumed before the first step [N m, N].
    """

    predict: Callable
    tolerance: np.ndarray
    tolerance_rate: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    widen_time: float
    hold: np.ndarray
    com: "CoMCheck | None" = None


class CoMCheck(NamedTuple):
    """The centre-of-mass check of a gate (static; :func:`com_consistent`).

    Attributes:
      params: the robot (its masses: the centre of mass; ``g``).
      speed, position, acceleration: ``GateSettings.com_speed``,
        ``com_position``, ``push_acceleration``.
      cone_cot: ``cot(atan(mu) + GateSettings.ground_slope)``.
      rise: ``tan(GateSettings.ground_slope)``.
      lift: ``GateSettings.lift_acceleration``.
      wheel_clear: wheel centre height above which the wheel is clear [m].
      body_clear: body height above which the body is clear [m].
      noise: ``noise_sigmas sqrt(2) noise_std`` [state units].
      widen_time: [s], see :class:`GateSettings`.
    """

    params: VLWIPParams
    speed: float
    position: float
    acceleration: float
    cone_cot: float
    rise: float
    lift: float
    wheel_clear: float
    body_clear: float
    noise: float
    widen_time: float


def centre_of_mass(params: VLWIPParams, s) -> tuple[jax.Array, jax.Array]:
    """``(position (2,) [m], velocity (2,) [m/s])`` of the centre of mass,
    ``[x, z]``, of the template state ``s`` (10,)."""
    q, qd = s[:S.xd], s[S.xd:]
    return dynamics.center_of_mass(params, q), dynamics.center_of_mass_velocity(params, q, qd)


def surely_airborne(check: CoMCheck, s) -> jax.Array:
    """() bool: nothing of the robot at ``s`` (10,) can touch the ground."""
    body_z = s[S.z] + s[S.l] * jnp.cos(s[S.theta])
    return (s[S.z] > check.wheel_clear) & (body_z > check.body_clear)


def com_consistent(check: CoMCheck, s_ref, s, h, blind_speed, blind_position, airborne):
    """``(speed_ok, position_ok)`` (() bool each): can the centre of mass have
    gone from the state ``s_ref`` (10,) to the reading ``s`` (10,) in ``h``
    [s] under gravity and the ground?

    The only external forces are gravity and the ground's (an impulse ``P``
    within ``atan(mu) + ground_slope`` of straight up, ``P_z >= cone_cot
    |P_x|``; none
    while ``airborne``), so with ``dv = v - v_ref + (0, g h)`` (velocity
    units, per unit mass): ``dv_z + tol >= cone_cot max(|dv_x| - tol, 0)``
    (with ``cone_cot = 1/2``: ``dv_z >= -tol`` and ``|dv_x| <= tol + 2
    (dv_z + tol)``), and up no more than stopping the fall, turning up the
    horizontal motion and lifting: ``dv_z <= max(-v_ref_z, 0) + rise
    |v_ref_x| + g h + lift b (1 + (b / widen_time)^2) + tol``; in the air, ``|dv| <= tol`` and the position within
    ``tol_p`` of the ballistic one (on the ground: not checked). ``tol = (speed +
    acceleration b) (1 + (b / widen_time)^2)``, ``b = blind_speed`` [s]
    the time the velocity reference is older than the reading (``>= h``),
    ``tol_p`` the same from ``position`` with ``b = blind_position``; both
    plus the sensor noise propagated to the centre of mass. A non-finite
    reference explains anything."""
    p = check.params
    dtype = s.dtype
    airborne = jnp.asarray(airborne, bool)
    p0, v0 = centre_of_mass(p, s_ref)
    p1, v1 = centre_of_mass(p, s)
    gravity = jnp.stack([jnp.zeros((), dtype), jnp.asarray(p.g, dtype) * h])
    dv = v1 - v0 + gravity
    dp = p1 - (p0 + v0 * h - 0.5 * gravity * h)
    noise_v = noise_p = jnp.zeros(2, dtype)
    if check.noise > 0:  # the readings' noise through the centre of mass's map
        jac_p, jac_v = jax.jacfwd(lambda x: centre_of_mass(p, x))(s_ref)
        noise_p = check.noise * jnp.linalg.norm(jac_p, axis=1)
        noise_v = check.noise * jnp.linalg.norm(jac_v, axis=1)
    widen_v = 1.0 + (blind_speed / check.widen_time) ** 2
    widen_p = 1.0 + (blind_position / check.widen_time) ** 2
    tol_v = (check.speed + check.acceleration * blind_speed) * widen_v + noise_v
    tol_p = (check.position + check.speed * blind_position
             + 0.5 * check.acceleration * blind_position ** 2) * widen_p + noise_p
    in_cone = dv[1] + tol_v[1] >= check.cone_cot * jnp.maximum(jnp.abs(dv[0]) - tol_v[0], 0.0)
    lifted = (jnp.maximum(-v0[1], 0.0) + check.rise * jnp.abs(v0[0]) + gravity[1]
              + check.lift * blind_speed * widen_v + tol_v[1])
    in_cone = in_cone & (dv[1] <= lifted)
    in_air = jnp.all(jnp.abs(dv) <= tol_v)
    speed_ok = jnp.where(airborne, in_air, in_cone)
    position_ok = ~airborne | jnp.all(jnp.abs(dp) <= tol_p)
    known = jnp.all(jnp.isfinite(v0)) & jnp.all(jnp.isfinite(p0))
    return speed_ok | ~known, position_ok | ~known


_SPEEDS = (S.xd, S.zd, S.ld, S.thetad)  # what the centre of mass's velocity is made of
_POSITIONS = (S.x, S.z, S.l, S.theta)


def _com_gate(check: CoMCheck, s_ref, reading, pred, accepted, t_trusted, h, t):
    """``accepted`` (10,) with the components :func:`com_consistent` blames
    rejected: the reading (the components the first check accepted, the
    prediction elsewhere) fails it, and replacing one component alone by its
    prediction passes it: that component (every one that does); none
    does: all speeds (or positions) whose check fails."""
    airborne = (surely_airborne(check, s_ref) & surely_airborne(check, reading)
                & surely_airborne(check, pred))
    speeds, positions = jnp.asarray(_SPEEDS), jnp.asarray(_SPEEDS + _POSITIONS)
    blind_v = t - jnp.min(t_trusted[speeds])
    blind_p = t - jnp.min(t_trusted[positions])

    def ok(x):
        return com_consistent(check, s_ref, x, h, blind_v, blind_p, airborne)

    speed_ok, position_ok = ok(reading)
    candidates = _SPEEDS + _POSITIONS
    alone = jnp.stack([jnp.all(jnp.stack(ok(reading.at[i].set(pred[i]))))
                       for i in candidates])
    idx = jnp.asarray(candidates)
    blamed = alone & accepted[idx]
    groups = jnp.concatenate([jnp.full(len(_SPEEDS), ~speed_ok),
                              jnp.full(len(_POSITIONS), ~position_ok)])
    reject = jnp.where(jnp.any(blamed), blamed, groups) & ~(speed_ok & position_ok)
    return accepted.at[idx].set(accepted[idx] & ~reject)


def model_prediction(params: VLWIPParams, airborne_height: float = JumpContact.contact_height):
    """``predict(s, u, h)``: one RK4 step of the template over ``h`` [s],
    the flight model where the wheel is more than ``airborne_height`` [m]
    above ``R_w``, else the ground model (rolling without slip)."""

    def predict(s, u, h):
        flight = rk4_step(lambda x, v: reduced.flight_ode_full(params, x, v), s, u, h)
        ground = rk4_step(lambda x, v: reduced.ground_ode_full(params, x, v), s, u, h)
        return jnp.where(s[S.z] - params.R_w > airborne_height, flight, ground)

    return predict


def reading_gate(params: VLWIPParams, settings: GateSettings = GateSettings(),
                 predict: Callable | None = None) -> ReadingGate:
    """The :class:`ReadingGate` of the robot ``params`` (its leg stops, its
    model as the prediction unless ``predict`` is given)."""
    settings = settings.validate()
    lower, upper = np.full(len(S), -np.inf), np.full(len(S), np.inf)
    margin = settings.leg_margin + settings.noise_sigmas * settings.noise_std
    lower[S.l] = float(params.l_min) - margin
    upper[S.l] = float(params.l_max) + margin
    tol, rate = settings.tolerance()
    noise = settings.noise_sigmas * settings.noise_std
    ground = settings.ground_top + settings.air_clearance + 2.0 * noise
    com = CoMCheck(params=params, speed=float(settings.com_speed),
                   position=float(settings.com_position),
                   acceleration=float(settings.push_acceleration),
                   cone_cot=float(1.0 / np.tan(np.arctan(float(params.mu)) + settings.ground_slope)),
                   rise=float(np.tan(min(settings.ground_slope, np.pi / 2 - 1e-9))),
                   lift=float(settings.lift_acceleration),
                   wheel_clear=float(params.R_w) + ground,
                   body_clear=float(settings.body_reach) + ground,
                   noise=float(np.sqrt(2.0) * noise), widen_time=float(settings.widen_time))
    return ReadingGate(predict=model_prediction(params) if predict is None else predict,
                       tolerance=tol, tolerance_rate=rate, lower=lower, upper=upper,
                       widen_time=float(settings.widen_time),
                       hold=np.asarray(hold_control_value(params), float), com=com)


class GatedState(NamedTuple):
    """The state of :func:`gated` (a pytree).

    Attributes:
      inner: the wrapped controller's state.
      s: (10,) the gate's state ``[q, qd]``: accepted readings, predictions
        where rejected.
      t: () its time [s].
      t_trusted: (10,) when each component was last accepted [s].
      u: (2,) the control applied since the last step.
      rejected: () int32 readings with a rejected component since the last step.
    """

    inner: Any
    s: jax.Array
    t: jax.Array
    t_trusted: jax.Array
    u: jax.Array
    rejected: jax.Array


def gate_reading(gate: ReadingGate, s, t_gate, t_trusted, u, obs, t):
    """One reading through the gate: ``(s (10,), t_trusted (10,), accepted
    (10,) bool)``, ``s`` the reading where accepted and the prediction of the
    gate's state ``s`` at ``t_gate`` [s] moved to ``t`` under ``u`` elsewhere."""
    dtype = s.dtype
    h = jnp.maximum(t - t_gate, 0.0)
    pred = gate.predict(s, u, h)
    pred = jnp.where(jnp.isfinite(pred), pred, s)
    blind = t - t_trusted
    widen = 1.0 + (blind / gate.widen_time) ** 2
    tol = (jnp.asarray(gate.tolerance, dtype) + jnp.asarray(gate.tolerance_rate, dtype) * h) * widen
    in_bounds = (obs >= jnp.asarray(gate.lower, dtype)) & (obs <= jnp.asarray(gate.upper, dtype))
    near = ~jnp.isfinite(pred) | (jnp.abs(obs - pred) <= tol)  # nothing to compare: bootstrap
    accepted = jnp.isfinite(obs) & in_bounds & near
    if gate.com is not None:
        accepted = _com_gate(gate.com, s, jnp.where(accepted, obs, pred), pred, accepted,
                             t_trusted, h, t)
    return (jnp.where(accepted, obs, pred), jnp.where(accepted, t, t_trusted), accepted)


def gated(controller: Controller, gate: ReadingGate) -> Controller:
    """``controller`` behind ``gate`` (see the module docstring): same period,
    name and interface; ``sense`` gated too where the controller has one;
    ``StepInfo.rejected`` adds the gate's count to the controller's own."""

    def init(obs0) -> GatedState:
        obs0 = jnp.asarray(obs0)
        dtype = obs0.dtype
        zero = jnp.zeros((), dtype)
        return GatedState(inner=controller.init(obs0), s=obs0, t=zero,
                          t_trusted=jnp.zeros(len(S), dtype),
                          u=jnp.asarray(gate.hold, dtype), rejected=jnp.zeros((), jnp.int32))

    def through(st: GatedState, obs, t):
        obs = jnp.asarray(obs, st.s.dtype)
        t = jnp.asarray(t, st.s.dtype)
        s, t_trusted, accepted = gate_reading(gate, st.s, st.t, st.t_trusted, st.u, obs, t)
        st = st._replace(s=s, t=t, t_trusted=t_trusted,
                         rejected=st.rejected + (~jnp.all(accepted)).astype(jnp.int32))
        return st, s, t

    def sense(st: GatedState, obs, t) -> GatedState:
        st, reading, t = through(st, obs, t)
        return st._replace(inner=controller.sense(st.inner, reading, t))

    def step(st: GatedState, obs, t):
        st, reading, t = through(st, obs, t)
        inner, u, info = controller.step(st.inner, reading, t)
        info = info._replace(rejected=jnp.asarray(info.rejected, jnp.int32) + st.rejected)
        new = st._replace(inner=inner, u=jnp.asarray(u, st.u.dtype),
                          rejected=jnp.zeros((), jnp.int32))
        return new, u, info

    return Controller(init=init, step=step, period=controller.period, name=controller.name,
                      sense=None if controller.sense is None else sense)
