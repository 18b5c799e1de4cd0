"""Model predictive control on the template model (paper Sec. III-B, Fig. 2).

At every control step the planner replans from the observed state and the
first control of the new plan is applied (zero-order hold until the next
step). The step is one pure function of ``(solver state, observation, t)``,
jit- and vmap-able (:class:`vlwip_jax.control.base.Controller`).

**T1 drive: shrinking horizon, then balancing.** The plan always has the same
number of knots ``N`` (static: one compilation) and its goal stays the task's
goal at the task's end time ``T``: at time ``t`` the horizon is
``T_h = max(T - t, T_min)`` and the step ``dt = T_h / N``. Until ``T - T_min``
this *is* the T1 problem re-solved from the current state over the remaining
time (the paper's "recede the time horizon by the elapsed time"); from then
on the horizon stops shrinking and recedes at ``T_min``: the goal (``x =
x_goal``, upright, at rest) is held, i.e. the robot keeps balancing on the
spot after ``T``. Why not a receding fixed horizon from the start: a fixed
``T_h`` plans to reach the goal ``T_h`` ahead at every step, so the goal keeps
running away (the robot arrives later than ``T``, whatever ``T_h``) and a
short ``T_h`` asks for an aggressive, high-energy start; the shrinking
horizon reproduces the minimum-energy T1 plan when nothing disturbs it and
needs no second tuning knob besides ``T_min`` (a too short ``T_min`` makes the
final balancing stiff, the dt small and the pitch dynamics less damped by the
plan; 1 s, 20 knots of 50 ms, is the default).

**Real-time iteration.** :meth:`init` solves the full problem to convergence
from the first observation (:func:`vlwip_jax.ocp.augmented_lagrangian.solve`);
every :meth:`step` then runs a fixed number of AL-iLQR iterations
(:func:`vlwip_jax.ocp.realtime.rti_solve`, default 1) warm-started from the
previous plan shifted to the new knot times -- controls, feedback gains and
stage multipliers are looked up at the new knot times (zero-order hold),
states linearly interpolated, the terminal multipliers and all penalties
carried over -- and one multiplier update. The first rollout of the warm start
follows the previous plan *with its feedback gains*, so a perturbed
observation does not make the open-loop rollout of an unstable plan diverge.
The planner model is T1's (:func:`vlwip_jax.ocp.realtime.fast_drive_problem`:
the reduced, rigid, no-slip ground model with the body a point mass).

**Observation noise (T4).** Before planning, the observation is turned
into the planner's start state by (1) fusing the two measurements of the
wheel speed, ``xd`` and ``R_w phid`` (inverse-variance weights, no slip), (2)
projecting ``l`` and ``theta`` onto their bounds, and (3) a Kalman filter
on the planner's model (:mod:`vlwip_jax.control.estimation`, the default
``MPCSettings.kalman``) fed *every* sensor reading: the closed loops read the
sensors once per physics step (1 ms) and pass the readings between control
steps to ``Controller.sense``, so the 100 Hz MPC uses the same 1 kHz stream
the PD sees (the paper adds noise "to sensor readings at each timestep of the
simulation"). The filter starts from the task's start state fused with the
first reading. With ``MPCSettings(kalman=None)``, the previous fixed-gain
observer on one reading per control step: ``y_est = y_pred + L (y_meas -
y_pred)``, ``y_pred`` the last estimate moved one period with the applied
control (``MPCSettings.observer_gain`` ``L``, 0.3; 1 feeds the measurement
straight through). The planner's dynamics floor ``l`` at ``l_min / 2``
(:func:`vlwip_jax.ocp.realtime._guard`; the model is singular at ``l = 0``
and a noisy start made rollouts diverge to NaN within a few knots), and the
warm-start rollout falls back to open loop where the feedback rollout
diverges. Diagnosis that led here (sigma = 0.1, seed 0, C MuJoCo, the
previous defaults): the first fallback came at step 1 -- the warm rollout
from a start with ``l`` 0.1 below the plan (which rides on ``l_min``) went
through ``l = 0`` to NaN; the PHR updates on one-iteration plans from noisy
states moved the terminal ``thetad`` multiplier from 0 to -12.6 in two
updates, after which every fresh plan violated the goal by 20 .. 90 and was
rejected; the rejected steps applied the stale plan, whose reference drifted
ever farther from the robot: 497 of 500 steps fell back and the robot fell.

**Fallback (real-time iteration, Diehl).** The fresh control is applied
unless the observation is not finite, the RTI result is not finite (or a
backward pass was ill-posed), or the new plan's largest constraint violation
*excluding knot 0's rows* (:func:`_path_violation`) exceeds
``fallback_violation`` (default ``inf``: an unconverged but finite iterate is
still the best available plan). Otherwise the step counts as a fallback
(``StepInfo.fallback``, ``MPCState.fallbacks``): the applied control is the
previous plan's at this time, ``u = U(t) + K(t) (y - X(t))`` (without the
feedback term if the observation is not finite), clipped to the limits, and
the previous plan is kept (shifted). A NaN is never applied.

``StepInfo.converged``: the fresh plan was accepted and its largest
constraint violation (terminal goal rows in m, rad, m/s; contact rows as a
fraction of the weight) is at most ``converged_violation``. With a fixed
iteration count this is the honest real-time notion of convergence; the
violation is what one iteration leaves, not a KKT tolerance.

**T4 (sensor noise): tracking, not minimum energy.** ``mpc_controller("drive",
tracking=GoalTracking(...))`` (what ``sweep_controller("noise")`` uses, with
:data:`NOISE_TRACKING` and :data:`NOISE_SETTINGS`) keeps T1's model and path
rows but replaces the minimum-energy cost with hard terminal goal equality
by a stabilising design (as T5's :func:`speed_problem`): stage cost ``dt
(u^T W u + e^T Q e)`` on the deviation from the goal at rest, LQR
cost-to-go at the goal as terminal cost, no terminal equality, a fixed 1 s
receding horizon and 3 iterations per step (:func:`goal_problem`). Measured
table and tuning in :data:`NOISE_SETTINGS`: no fall up to sigma = 0.3 (the
previous T4 MPC fell from 0.1), final error still about twice the PD's.

**Measured** (T1, C MuJoCo, box inertia, 5 s at 100 Hz, seed 0, loaded CPU):
see ``MPCSettings`` and the test ``test_noisy_closed_loop_reaches_goal_without_falling``.
Previous defaults (multiplier update every step, no observer, fallback at
violation 1): noise-free goal error 2e-4 at 1185 +- 202 Hz; fell from
sigma = 0.02.

``init`` solves from the observed state and, if that solve fails (a noisy
first observation: the held-control guess falls over), from the task's
nominal start; the real-time steps then pull the plan to the observed state.

**T2 swing-up and T3 jump** (designed, not available until their planners
converge, :func:`mpc_controller` raises): the same scheme on
:func:`vlwip_jax.tasks.swingup_problem` (shrinking horizon as T1) and
:func:`vlwip_jax.tasks.jump_problem` with a constant number of knots
per phase while the phase durations shrink with the elapsed time (paper:
"updates the phases and limits of the planner"): before take-off
``T_pre <- T_pre - elapsed``, in flight the pre-take-off phase has zero
length and ``T_flight`` shrinks, after touchdown only ``T_post`` shrinks
down to ``T_min``, and then it keeps balancing as T1 does after ``T``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.controller import Controller, StepInfo, clip_to_limits
from vlwip_jax.control.estimation import (KalmanModel, KalmanSettings, filter_start,
                                          filter_update, kalman_model, linearize, predict,
                                          reduced_measurement)
from vlwip_jax import tasks as ocp_tasks
from vlwip_jax.ocp.augmented_lagrangian import constraint_values, solve
from vlwip_jax.ocp.problem import Multipliers, Problem, SolverOptions
from vlwip_jax.ocp.realtime import DEFAULT_ALPHAS, rti_solve
from vlwip_jax.tasks.drive import fast_drive_problem
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.sim.mujoco_model import DEFAULT_TIMESTEP
from vlwip_jax.tasks import CostWeights, DriveTask

__all__ = ["MPCSettings", "MPCState", "mpc_controller", "sweep_controller", "speed_problem",
           "SpeedTracking", "SPEED_TRACKING", "TERRAIN_SETTINGS",
           "GoalTracking", "goal_problem", "NOISE_TRACKING", "NOISE_SETTINGS", "drive_plan", "MPC_TASKS"]

MPC_TASKS = ("drive", "swingup", "jump")


@dataclasses.dataclass(frozen=True)
class MPCSettings:
    """Settings of the MPC (static: changing them recompiles).

    Attributes:
      intervals: knots ``N`` of every plan.
      horizon_min: ``T_min`` [s], the shortest horizon (balancing after
        ``T - T_min``).
      iterations: AL-iLQR iterations per control step (real-time iteration).
      alphas: line-search step sizes tried in parallel per iteration.
      fallback_violation: a fresh plan violating a constraint (knot 0's rows
        left out) by more than this is not applied (fallback); default
        ``inf``: only non-finite plans fall back (real-time iteration).
      converged_violation: ``StepInfo.converged`` threshold on the violation.
      init_options: :class:`SolverOptions` of the full solve in ``init``.
      multiplier_update: ``"always"`` (one PHR update per step),
        ``"gated"`` (only when the fresh plan's violation is ``<=
        multiplier_gate``) or ``"never"`` (the default: the multipliers
        of ``init``'s converged solve, shifted in time). Measured on T1 in C MuJoCo, 5 s:
        no noise -- "always" goal error 2e-4, "gated" 1e-2, "never" 3e-2;
        observation noise sigma = 0.02 on all ten components -- "always" and
        "gated" end in a cascade of fallbacks and the robot falls, "never"
        reaches the goal (error 0.06); sigma = 0.1 -- all three fall. The MPC
        is not yet robust to T4's noise levels (open problem: one iteration
        from a noisy state yields plans violating the goal by > 1, and the
        multiplier updates on those unconverged iterates drift). With the
        observer / RTI defaults of this version (seed 0, 5 s): sigma = 0 goal
        error 0.031; sigma = 0.1 0.285, no fall, no fallback; sigma = 0.2 falls
        with ``observer_gain`` 0.3 (232 non-finite steps) but not with 0.15
        (error 1.29); sigma = 0.4 falls with both (PD: 0.0015, 0.25, 0.53,
        0.95).
      multiplier_gate: the violation threshold of ``"gated"``.
      multiplier_bound: clip every multiplier to ``[-bound, bound]`` after
        an update (``inf``: no clip).
      clip_observation: project the observed ``l`` and ``theta`` onto their
        bounds before planning.
      observer_gain: ``L`` in (0, 1] of the fixed-gain observer
        ``y_est = y_pred + L (y_meas - y_pred)`` (1: no filtering).
      fuse_wheel: fuse ``xd`` with ``R_w phid`` (inverse-variance weights).
      reg: constant regularisation of ``Q_uu`` in the real-time iterations.
      kalman: a :class:`~vlwip_jax.control.estimation.KalmanSettings`
        (default): a Kalman filter on the planner's model, started from the
        task's start state and fed every sensor reading (``Controller.sense``
        between control steps, and the one at each step; ``observer_gain``
        unused). ``None``: the fixed-gain observer above, once per control
        step (T5's :data:`TERRAIN_SETTINGS`, noise-free, was measured with it).
        Measured on T1 (min-energy MPC, C MuJoCo, 5 s, seed 0): with the
        filter sigma = 0.1 ends 0.045 from the goal and sigma = 0.2 0.075,
        no fallback; with the observer sigma = 0.1 ends 0.29 and sigma = 0.2
        falls.
      sensor_period: the sensor's period [s] the Kalman gain is designed
        for (the physics step of the closed loops, 1 ms).
      penalty_min: floor on every row's augmented-Lagrangian penalty after the
        initial solve (which stops at small penalties, 1-10, once the
        multipliers carry the constraints). Measured on T1 in MuJoCo: 1 (no
        floor) is best; 100 doubles the unconverged steps and 1000 makes the
        single iteration overshoot and the robot fall.
    """

    intervals: int = 20
    horizon_min: float = 1.0
    iterations: int = 1
    alphas: tuple[float, ...] = DEFAULT_ALPHAS
    fallback_violation: float = np.inf
    converged_violation: float = 1e-2
    init_options: SolverOptions = SolverOptions()
    penalty_min: float = 1.0
    multiplier_update: str = "never"
    multiplier_gate: float = 1e-2
    multiplier_bound: float = np.inf
    clip_observation: bool = True
    observer_gain: float = 0.3
    fuse_wheel: bool = True
    reg: float = 0.0
    kalman: KalmanSettings | None = KalmanSettings()
    sensor_period: float = DEFAULT_TIMESTEP

    def validate(self) -> "MPCSettings":
        if not (isinstance(self.intervals, int) and self.intervals >= 2):
            raise ValueError(f"intervals must be an int >= 2, got {self.intervals!r}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"iterations must be an int >= 1, got {self.iterations!r}")
        if not (np.isfinite(self.horizon_min) and self.horizon_min > 0):
            raise ValueError(f"horizon_min must be a positive number of seconds, "
                             f"got {self.horizon_min!r}")
        if not self.alphas or any(not 0 < a <= 1 for a in self.alphas):
            raise ValueError(f"alphas must be step sizes in (0, 1], got {self.alphas!r}")
        if self.multiplier_update not in ("always", "gated", "never"):
            raise ValueError("multiplier_update must be 'always', 'gated' or 'never', got "
                             f"{self.multiplier_update!r}")
        if not 0 < self.observer_gain <= 1:
            raise ValueError(f"observer_gain must be in (0, 1], got {self.observer_gain!r}")
        if not (self.multiplier_bound > 0 and self.multiplier_gate > 0 and self.reg >= 0):
            raise ValueError("multiplier_bound and multiplier_gate must be positive, reg >= 0")
        if not (self.fallback_violation > 0 and self.converged_violation > 0):
            raise ValueError("fallback_violation and converged_violation must be positive")
        if not (np.isfinite(self.sensor_period) and self.sensor_period > 0):
            raise ValueError(f"sensor_period must be a positive number of seconds, "
                             f"got {self.sensor_period!r}")
        if self.kalman is not None:
            self.kalman.validate()
        return self


class MPCState(NamedTuple):
    """The MPC's state between steps (a pytree; leading batch axes under vmap).

    Attributes:
      t_plan: () start time of the current plan [s].
      dt: () its step [s].
      X: (N+1, 6) plan states (reduced ground state ``[x, l, theta, xd, ld, thetad]``).
      U: (N, 2) plan controls ``[tau, f]`` [N m, N].
      K: (N, 2, 6) plan feedback gains.
      multipliers, penalties: the augmented Lagrangian's, per constraint row.
      fallbacks: () int32, fallback steps so far.
      steps: () int32, steps so far.
      violation: () largest constraint violation of the last fresh plan
        (accepted or not; knot 0's stage rows left out, see
        :func:`_path_violation`).
      y_est: (6,) the observer's estimate of the reduced state (what the
        planner starts from).
      t_est: () the time of that estimate [s].
      P_est: (6, 6) its covariance (the Kalman filter's; unused by the
        fixed-gain observer).
      u_prev: (2,) the control applied at the last step [N m, N].
    """

    t_plan: jax.Array
    dt: jax.Array
    X: jax.Array
    U: jax.Array
    K: jax.Array
    multipliers: Multipliers
    penalties: Multipliers
    fallbacks: jax.Array
    steps: jax.Array
    violation: jax.Array
    y_est: jax.Array
    t_est: jax.Array
    P_est: jax.Array
    u_prev: jax.Array


def _shift(state: MPCState, t, dt_new, N: int, u_tail):
    """The previous plan at the new knot times ``t + k dt_new``: controls,
    gains and stage multipliers held (zero-order), states interpolated;
    beyond the old plan's end its final state, its last gain and the control
    ``u_tail`` (the static equilibrium at the goal: holding the last
    interval's control, which still decelerates, would drive off the goal)."""
    dtype = state.X.dtype
    k = jnp.arange(N + 1, dtype=dtype)
    s = (t + k * dt_new - state.t_plan) / state.dt  # new knots in old-knot units
    j_raw = jnp.floor(s[:-1] + 1e-9).astype(jnp.int32)
    j = jnp.clip(j_raw, 0, N - 1)
    old_t = jnp.arange(N + 1, dtype=dtype)
    X = jax.vmap(lambda col: jnp.interp(s, old_t, col), in_axes=1, out_axes=1)(state.X)
    U = jnp.where((j_raw >= N)[:, None], u_tail, state.U[j])
    lam = state.multipliers
    lam = lam._replace(stage_ineq=lam.stage_ineq[j], stage_eq=lam.stage_eq[j])
    mu = state.penalties
    mu = mu._replace(stage_ineq=mu.stage_ineq[j], stage_eq=mu.stage_eq[j])
    return X, U, state.K[j], lam, mu


def _path_violation(problem, X, U, data) -> jax.Array:
    """Largest constraint violation () of a plan ``(X (N+1, n), U (N, m))``
    over its stage rows at knots ``1 .. N-1`` and its terminal rows -- knot
    0's rows (the friction cone at the observed start) are left out: with a
    noisy observation of ``[ld, thetad]`` they measure the noise, not the plan.
    A non-finite plan gives NaN (never ``<=`` a threshold)."""
    vals = constraint_values(problem, X, U, data)
    v = [jnp.maximum(vals.stage_ineq[1:], 0.0), jnp.abs(vals.stage_eq[1:]),
         jnp.maximum(vals.terminal_ineq, 0.0), jnp.abs(vals.terminal_eq)]
    m = jnp.max(jnp.stack([jnp.max(x, initial=0.0) for x in v]))
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in v]))
    return jnp.where(finite, m, jnp.nan)


@dataclasses.dataclass(frozen=True)
class SpeedTracking:
    """The cost of T5's MPC (:func:`speed_problem`), static.

    Stage cost ``dt (du^T W du + e^T Q e)`` with the paper's minimum-energy
    weight ``W`` (``DriveData.W``; ``du = u`` for ``effort="energy"``, the
    paper's term, or ``u - [0, m_b g]`` for ``"deviation"``) and the tracking
    error ``e = [l - l_ref, theta, xd - speed, ld, thetad]``, ``Q = diag(q_l,
    q_theta, q_xd, q_ld, q_thetad)`` (``x`` is free: speed, not position, is
    tracked); terminal cost ``(y_N - y*)^T P (y_N - y*)`` with ``P`` the
    infinite-horizon discrete LQR cost-to-go of the same stage cost on the
    planner's model linearised at the target ``y* = [., l_ref, 0, speed, 0,
    0]``, ``u* = [0, m_b g]`` (``terminal="lqr"``); or ``terminal="equality"``:
    the previous T5 problem (minimum energy alone with the hard terminal
    equality ``[theta, xd - speed, ld, thetad] = 0``), kept for comparison --
    it falls (see :func:`speed_problem`).

    Attributes:
      q_l, q_theta, q_xd, q_ld, q_thetad: the diagonal of ``Q`` [1/(m^2 s),
        1/(rad^2 s), s/m^2, s/m^2, s/rad^2]. With the defaults the LQR of the
        terminal cost (knot step 50 ms) is ``tau = 25 theta + 4.3 thetad + 3.4
        (xd - speed)``, ``f = m_b g - 670 (l - l_ref) - 106 ld``: the order of
        the PD baseline's gains (15, 2, 2; 1000, 100).
      l_ref: the leg length held [m]; ``None``: ``params.l_nominal``.
      terminal: ``"lqr"`` or ``"equality"``.
      effort: ``"energy"`` or ``"deviation"`` (see above).
    """

    q_l: float = 100.0
    q_theta: float = 30.0
    q_xd: float = 3.0
    q_ld: float = 1.0
    q_thetad: float = 0.1
    l_ref: float | None = None
    terminal: str = "lqr"
    effort: str = "energy"

    def validate(self) -> "SpeedTracking":
        w = (self.q_l, self.q_theta, self.q_xd, self.q_ld, self.q_thetad)
        if not all(np.isfinite(v) and v >= 0 for v in w):
            raise ValueError(f"tracking weights must be finite and >= 0, got {w}")
        if self.terminal not in ("lqr", "equality"):
            raise ValueError(f"terminal must be 'lqr' or 'equality', got {self.terminal!r}")
        if self.effort not in ("energy", "deviation"):
            raise ValueError(f"effort must be 'energy' or 'deviation', got {self.effort!r}")
        return self


SPEED_TRACKING = SpeedTracking()
SPEED_PROBLEMS: dict = {}


def _lqr_cost_to_go(params: VLWIPParams, y_ref, u_ref, dt: float, Q, W,
                    iterations: int = 20000, tol: float = 1e-11) -> np.ndarray:
    """``P`` (6, 6) of the discrete algebraic Riccati equation of the planner's
    RK4 step (``dt``) linearised at ``(y_ref, u_ref)`` with stage cost ``dt
    (dy^T Q dy + du^T W du)`` (NumPy, value iteration; ``x`` does not enter
    the dynamics: unweighted (T5) its row and column stay 0, weighted (T4)
    it is the integral of ``xd`` and stabilisable)."""
    A, B = linearize(params, y_ref, u_ref, dt)
    Qd, Rd = dt * np.asarray(Q, float), dt * np.asarray(W, float)
    P = Qd.copy()
    for _ in range(iterations):
        K = np.linalg.solve(Rd + B.T @ P @ B, B.T @ P @ A)
        P_new = Qd + A.T @ P @ (A - B @ K)
        P_new = 0.5 * (P_new + P_new.T)
        done = np.max(np.abs(P_new - P)) <= tol * max(1.0, np.max(np.abs(P_new)))
        P = P_new
        if done:
            break
    if not np.all(np.isfinite(P)):
        raise RuntimeError("the LQR terminal cost did not converge")
    return P


def speed_problem(intervals: int, speed: float, tracking: SpeedTracking = SPEED_TRACKING,
                  params: VLWIPParams | None = None, horizon: float = 1.0) -> Problem:
    """T5's planning problem (cached): T1's closed-form flat-ground model and
    rows (:func:`vlwip_jax.ocp.realtime.fast_drive_problem`: prismatic and
    pitch bounds, friction cone, torque/force box), no position goal
    (``DriveData.x_goal`` is unused), and the cost of ``tracking``
    (:class:`SpeedTracking`): by default the minimum-energy term plus a
    quadratic tracking of "upright at ``speed`` [m/s], ``l = l_ref``, no
    pitch or length rates" and an LQR terminal cost (``params`` and the
    knot step ``horizon / intervals`` [s] enter that cost; the plan's data
    must use the same step); no terminal equality.

    Why (measured in C MuJoCo, noise-free, 10 ms period, N = 20, 1 s
    horizon): the previous problem, minimum energy with the terminal equality
    ``[theta, xd - speed, ld, thetad] = 0`` and ``l`` free, fell on the flat
    run-in in every T5 episode (0.87 s, 0.37 m, 6 fallbacks, at every H).
    Nothing in it asks for ``l`` or for upright *along* the horizon, and a
    lower body is cheaper: every receding plan lowered the body (``ld`` -0.3
    m/s from 0.3 s on a flat plane), ``l`` reached the stop ``l_min`` at 0.7
    s, the leg force dropped to -12 N and the pitch diverged (|theta| > 85 deg
    at 0.9 s). A tracking cost with a terminal cost-to-go instead of a
    terminal equality is the standard stabilising MPC design (Mayne et al.,
    Automatica 2000; the LQR cost-to-go stands for the infinite-horizon tail,
    so the 1 s horizon need not reach the target). ``tracking.terminal =
    "equality"`` (with ``MPCSettings(penalty_min=100)``) gives the previous
    controller back.
    """
    tracking = tracking.validate()
    params = default_params() if params is None else params
    pvals = tuple(float(v) for v in jax.tree_util.tree_leaves(params))
    key = (int(intervals), float(speed), tracking, pvals, float(horizon))
    if key not in SPEED_PROBLEMS:
        v = float(speed)
        base = fast_drive_problem(intervals)
        if tracking.terminal == "equality":
            def terminal_eq(y, d):
                return jnp.stack([y[2], y[3] - v, y[4], y[5]])

            SPEED_PROBLEMS[key] = dataclasses.replace(base, terminal_eq=terminal_eq)
            return SPEED_PROBLEMS[key]
        l_ref = float(params.l_nominal) if tracking.l_ref is None else float(tracking.l_ref)
        y_ref = np.array([0.0, l_ref, 0.0, v, 0.0, 0.0])
        u_ref = np.array([0.0, float(params.m_b) * float(params.g)])
        q = np.array([0.0, tracking.q_l, tracking.q_theta, tracking.q_xd, tracking.q_ld,
                      tracking.q_thetad])
        W = np.asarray(CostWeights().matrix(), float)
        P = _lqr_cost_to_go(params, y_ref, u_ref, float(horizon) / int(intervals),
                            np.diag(q), W)
        u_off = u_ref if tracking.effort == "deviation" else np.zeros(2)
        y_ref_j, q_j, P_j, u_off_j = (jnp.asarray(a) for a in (y_ref, q, P, u_off))

        def stage_cost(y, u, k, d):
            e = (y - y_ref_j.astype(y.dtype)).at[0].set(0.0)
            du = u - u_off_j.astype(u.dtype)
            return d.dt * (du @ d.W @ du + jnp.sum(q_j.astype(y.dtype) * e * e))

        def terminal_cost(y, d):
            e = (y - y_ref_j.astype(y.dtype)).at[0].set(0.0)
            return e @ P_j.astype(y.dtype) @ e

        SPEED_PROBLEMS[key] = dataclasses.replace(base, stage_cost=stage_cost,
                                                  terminal_cost=terminal_cost,
                                                  terminal_eq=None)
    return SPEED_PROBLEMS[key]


@dataclasses.dataclass(frozen=True)
class GoalTracking:
    """The cost of the T4 MPC (:func:`goal_problem`), static: T1 re-posed as a
    stabilising receding-horizon design (the principle of :class:`SpeedTracking`).

    Stage cost ``dt (u^T W u + e^T Q e)`` with T1's minimum-energy weight ``W``
    (``DriveData.W``) and the deviation ``e = [x - x_goal, l - l_ref, theta,
    xd, ld, thetad]`` from the goal at rest, ``Q = diag(q_x, q_l, q_theta,
    q_xd, q_ld, q_thetad)``; terminal cost ``e_N^T P e_N`` with ``P`` the
    infinite-horizon discrete LQR cost-to-go of the same stage cost on the
    planner's model linearised at the goal (``u* = [0, m_b g]``, knot step
    ``horizon / N``, or ``T_min / N`` for the shrinking horizon); no terminal
    equality (T1's goal rows are dropped, its path rows kept).

    Attributes:
      q_x, q_l, q_theta, q_xd, q_ld, q_thetad: the diagonal of ``Q``.
      l_ref: the leg length held [m]; ``None``: ``params.l_nominal``.
      horizon: a fixed receding horizon [s]; ``None``: T1's shrinking
        horizon ``max(T - t, T_min)``.
    """

    q_x: float = 3.0
    q_l: float = 100.0
    q_theta: float = 30.0
    q_xd: float = 3.0
    q_ld: float = 1.0
    q_thetad: float = 3.0
    l_ref: float | None = None
    horizon: float | None = 1.0

    def validate(self) -> "GoalTracking":
        w = (self.q_x, self.q_l, self.q_theta, self.q_xd, self.q_ld, self.q_thetad)
        if not all(np.isfinite(v) and v >= 0 for v in w):
            raise ValueError(f"tracking weights must be finite and >= 0, got {w}")
        if self.horizon is not None and not (np.isfinite(self.horizon) and self.horizon > 0):
            raise ValueError(f"horizon must be a positive number of seconds or None, "
                             f"got {self.horizon!r}")
        return self


GOAL_PROBLEMS: dict = {}


def goal_problem(intervals: int, x_goal: float, tracking: GoalTracking,
                 params: VLWIPParams | None = None, knot_dt: float = 0.05) -> Problem:
    """T4's planning problem (cached): T1's closed-form model and path rows
    (:func:`~vlwip_jax.ocp.realtime.fast_drive_problem`: ``l`` and ``theta``
    bounds, friction cone, box controls) with the cost of ``tracking``
    (:class:`GoalTracking`) toward the goal ``x = x_goal``, ``l = l_ref``,
    upright, at rest; the LQR terminal cost is computed for the knot step
    ``knot_dt`` [s]; no terminal equality."""
    tracking = tracking.validate()
    params = default_params() if params is None else params
    pvals = tuple(float(v) for v in jax.tree_util.tree_leaves(params))
    key = (int(intervals), float(x_goal), tracking, pvals, float(knot_dt))
    if key not in GOAL_PROBLEMS:
        base = fast_drive_problem(intervals)
        l_ref = float(params.l_nominal) if tracking.l_ref is None else float(tracking.l_ref)
        y_ref = np.array([float(x_goal), l_ref, 0.0, 0.0, 0.0, 0.0])
        u_ref = np.array([0.0, float(params.m_b) * float(params.g)])
        q = np.array([tracking.q_x, tracking.q_l, tracking.q_theta, tracking.q_xd,
                      tracking.q_ld, tracking.q_thetad])
        W = np.asarray(CostWeights().matrix(), float)
        P = _lqr_cost_to_go(params, y_ref, u_ref, float(knot_dt), np.diag(q), W)
        y_ref_j, q_j, P_j = (jnp.asarray(a) for a in (y_ref, q, P))

        def stage_cost(y, u, k, d):
            e = y - y_ref_j.astype(y.dtype)
            return d.dt * (u @ d.W @ u + jnp.sum(q_j.astype(y.dtype) * e * e))

        def terminal_cost(y, d):
            e = y - y_ref_j.astype(y.dtype)
            return e @ P_j.astype(y.dtype) @ e

        GOAL_PROBLEMS[key] = dataclasses.replace(base, stage_cost=stage_cost,
                                                 terminal_cost=terminal_cost, terminal_eq=None)
    return GOAL_PROBLEMS[key]


def _drive_mpc(params: VLWIPParams, task: DriveTask, weights: CostWeights,
               settings: MPCSettings, period: float, problem: Problem | None = None,
               fixed_horizon: float | None = None, name: str = "mpc") -> Controller:
    """The MPC on ``problem`` (default T1's, :func:`fast_drive_problem`):
    shrinking horizon ``max(T - t, T_min)`` or, with ``fixed_horizon`` [s], a
    receding horizon of that length (T5)."""
    N = settings.intervals
    problem = fast_drive_problem(N) if problem is None else problem
    T, T_min = float(task.horizon), float(settings.horizon_min)
    base = ocp_tasks.drive_data(params, task, weights)
    dtype = base.dt.dtype
    u_hold = jnp.array([0.0, float(params.m_b) * float(params.g)], dtype)
    y_nominal = jnp.asarray(ocp_tasks.reduce_ground_state(np.asarray(task.start_state(params))),
                            dtype)

    def horizon_dt(t):
        if fixed_horizon is not None:
            return jnp.full_like(t, float(fixed_horizon) / N)
        return jnp.maximum(T - t, T_min) / N

    y_lo = jnp.asarray([-np.inf, float(params.l_min), float(params.theta_min),
                        -np.inf, -np.inf, -np.inf], dtype)
    y_hi = jnp.asarray([np.inf, float(params.l_max), float(params.theta_max),
                        np.inf, np.inf, np.inf], dtype)

    L_obs = float(settings.observer_gain)
    kf = (None if settings.kalman is None else
          KalmanModel(*(jnp.asarray(a, dtype) for a in
                        kalman_model(params, float(settings.sensor_period), settings.kalman))))
    # the projection of clip_obs, for the filter
    y_lo_est, y_hi_est = (y_lo, y_hi) if settings.clip_observation else (-jnp.inf, jnp.inf)

    def measure(obs):
        return reduced_measurement(params, obs, settings.fuse_wheel)

    def clip_obs(y):
        # the true state is inside the bounds (the robot's prismatic stops and
        # its second set of wheels): the projection of a noisy observation on
        # them is never farther from the truth than the observation itself
        return jnp.clip(y, y_lo, y_hi) if settings.clip_observation else y

    def init(obs0) -> MPCState:
        obs0 = jnp.asarray(obs0, dtype)
        if obs0.shape != (10,):
            raise ValueError(f"obs0 must be the state [q, qd] (10,), got shape {obs0.shape}")
        y0, P0 = clip_obs(measure(obs0)), jnp.eye(6, dtype=dtype)
        if kf is not None:
            # the estimator starts from the task's start state, fused with
            # the first reading (the robot is placed at its start)
            y0, P0 = filter_start(kf, y0, y_nominal, settings.kalman.prior_std, y_lo_est,
                                  y_hi_est)
        dt0 = horizon_dt(jnp.zeros((), dtype))
        data0 = base._replace(dt=dt0)
        U0 = jnp.tile(u_hold, (N, 1))
        sol_obs = solve(problem, y0, U0, data0, options=settings.init_options)
        # A noisy first observation (T4: sigma up to 0.4 on every component)
        # can make the full solve fail (the held-control guess falls over);
        # then the plan from the task's nominal start is the warm start, and
        # the real-time steps pull it to the observed state.
        sol_nom = solve(problem, y_nominal, U0, data0, options=settings.init_options)
        use_obs = sol_obs.converged | ~sol_nom.converged
        sol = jax.tree_util.tree_map(lambda a, b: jnp.where(use_obs, a, b), sol_obs, sol_nom)
        penalties = jax.tree_util.tree_map(
            lambda m: jnp.maximum(m, settings.penalty_min), sol.penalties)
        return MPCState(t_plan=jnp.zeros((), dtype), dt=dt0, X=sol.states, U=sol.controls,
                        K=sol.gains, multipliers=sol.multipliers, penalties=penalties,
                        fallbacks=jnp.zeros((), jnp.int32), steps=jnp.zeros((), jnp.int32),
                        violation=sol.max_violation, y_est=y0, t_est=jnp.zeros((), dtype),
                        P_est=P0, u_prev=sol.controls[0])

    def estimate(state: MPCState, obs, t):
        """``(y_est, P_est, t_est, obs_ok)``: the estimate at ``t`` after the
        reading ``obs`` (a non-finite reading only predicts)."""
        y = measure(obs)
        obs_ok = jnp.all(jnp.isfinite(y))
        if kf is not None:
            y_new, P_new, t_new = filter_update(
                params, kf, state.y_est, state.P_est, state.t_est, state.u_prev, clip_obs(y),
                t, float(settings.sensor_period), y_lo_est, y_hi_est)
            return y_new, P_new, t_new, obs_ok
        # fixed-gain observer: predict one period with the applied control,
        # correct by the measurement
        y_pred = predict(params, state.y_est, state.u_prev, jnp.asarray(period, dtype))
        y_pred = jnp.where(jnp.all(jnp.isfinite(y_pred)) & (state.steps > 0), y_pred,
                           state.y_est)
        y_new = y_pred + L_obs * (clip_obs(jnp.where(obs_ok, y, y_pred)) - y_pred)
        ok = obs_ok & jnp.all(jnp.isfinite(y_new))
        return clip_obs(jnp.where(ok, y_new, y_pred)), state.P_est, t, obs_ok

    def sense(state: MPCState, obs, t):
        y_est, P_est, t_est, _ = estimate(state, jnp.asarray(obs, dtype), jnp.asarray(t, dtype))
        return state._replace(y_est=y_est, P_est=P_est, t_est=t_est)

    def step(state: MPCState, obs, t):
        obs = jnp.asarray(obs, dtype)
        t = jnp.asarray(t, dtype)
        dt = horizon_dt(t)
        data = base._replace(dt=dt)
        X_w, U_w, K_w, lam_w, mu_w = _shift(state, t, dt, N, u_hold)
        y_safe, P_est, t_est, obs_ok = estimate(state, obs, t)
        y_safe = jnp.where(jnp.all(jnp.isfinite(y_safe)), y_safe, X_w[0])
        res = rti_solve(problem, y_safe, U_w, lam_w, mu_w, data,
                        iterations=settings.iterations, alphas=settings.alphas,
                        X_warm=X_w, K_warm=K_w, reg=settings.reg,
                        update_multipliers=settings.multiplier_update != "never")
        viol = _path_violation(problem, res.states, res.controls, data)
        u_new = res.controls[0]
        good = (obs_ok & res.finite & jnp.all(jnp.isfinite(u_new))
                & (viol <= settings.fallback_violation))
        u_fb = U_w[0] + jnp.where(obs_ok, K_w[0] @ (y_safe - X_w[0]), 0.0)
        u_fb = jnp.where(jnp.all(jnp.isfinite(u_fb)), u_fb, u_hold)
        u = clip_to_limits(params, jnp.where(good, u_new, u_fb))

        # The fresh plan becomes the next warm start when it is trusted
        # (``good``); otherwise the previous plan is kept (shifted).
        keep = good
        lam_new = res.multipliers
        if settings.multiplier_update == "gated":
            small = viol <= settings.multiplier_gate
            lam_new = jax.tree_util.tree_map(lambda a, b: jnp.where(small, a, b),
                                             res.multipliers, lam_w)
        bound = settings.multiplier_bound
        if np.isfinite(bound):
            lam_new = jax.tree_util.tree_map(lambda a: jnp.clip(a, -bound, bound), lam_new)

        def pick(a, b):
            return jax.tree_util.tree_map(lambda x, y_: jnp.where(keep, x, y_), a, b)

        new = MPCState(
            t_plan=t, dt=dt,
            X=pick(res.states, X_w), U=pick(res.controls, U_w),
            K=pick(res.gains, K_w), multipliers=pick(lam_new, lam_w),
            penalties=mu_w, fallbacks=state.fallbacks + (~good).astype(jnp.int32),
            steps=state.steps + 1,
            violation=jnp.where(jnp.isfinite(viol), viol, jnp.inf),
            y_est=y_safe, t_est=t_est, P_est=P_est, u_prev=u)
        info = StepInfo(converged=good & (viol <= settings.converged_violation),
                        fallback=~good,
                        iterations=jnp.where(good, settings.iterations, 0).astype(jnp.int32))
        return new, u, info

    return Controller(init=init, step=step, period=float(period), name=name,
                      sense=None if kf is None else sense)


def mpc_controller(task: str = "drive", params: VLWIPParams | None = None,
                   period: float = 0.01, settings: MPCSettings = MPCSettings(),
                   drive_task: DriveTask = DriveTask(),
                   weights: CostWeights = CostWeights(),
                   tracking: "GoalTracking | None" = None) -> Controller:
    """The MPC as a :class:`~vlwip_jax.control.base.Controller`.

    Args:
      task: ``"drive"`` (T1). ``"jump"`` raises ``NotImplementedError``
        pointing to its own module (:func:`vlwip_jax.control.jump_mpc.jump_mpc_controller`:
        its plan, schedule and settings differ); ``"swingup"`` too (T2 is
        infeasible with the tasks.md limits).
      params: robot parameters of the *planner* (the template model).
      period: control period [s] (zero-order hold between steps).
      settings: :class:`MPCSettings`.
      drive_task: T1's goal ``x_goal`` [m] and end time ``horizon`` ``T`` [s]
        (its ``intervals`` is not used: ``settings.intervals`` is).
      weights: cost weights.
      tracking: ``None`` (default): the T1 problem itself, minimum energy
        with the hard terminal goal equality, shrinking horizon; a
        :class:`GoalTracking`: the T4 design, tracking cost toward the goal
        plus the minimum-energy term, LQR terminal cost, no terminal
        equality (:func:`goal_problem`; use it with :data:`NOISE_SETTINGS`).

    ``controller.init(obs0 (10,))`` solves the full problem (seconds the first
    time: compilation); ``controller.step(state, obs (10,), t)`` is the
    real-time step (jit it once, e.g. ``jax.jit(controller.step)``).
    """
    if task not in MPC_TASKS:
        raise ValueError(f"task must be one of {MPC_TASKS}, got {task!r}")
    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    settings = settings.validate()
    if task == "jump":
        raise NotImplementedError("the jump MPC is not available here: it is "
                                  "vlwip_jax.control.jump_mpc.jump_mpc_controller")
    if task != "drive":
        raise NotImplementedError(
            f"MPC for {task!r} is not available: its plan is infeasible with the tasks.md "
            f"limits (vlwip_jax.tasks.swingup_liftoff_acceleration)")
    params = default_params() if params is None else params
    if settings.horizon_min > drive_task.horizon:
        raise ValueError(f"horizon_min {settings.horizon_min} s exceeds the task's "
                         f"horizon {drive_task.horizon} s")
    if tracking is None:
        return _drive_mpc(params, drive_task, weights, settings, period)
    if not isinstance(tracking, GoalTracking):
        raise TypeError(f"tracking must be a GoalTracking or None, got {tracking!r}")
    tracking = tracking.validate()
    H = tracking.horizon
    knot_dt = (settings.horizon_min if H is None else float(H)) / settings.intervals
    problem = goal_problem(settings.intervals, drive_task.x_goal, tracking, params, knot_dt)
    return _drive_mpc(params, drive_task, weights, settings, period, problem=problem,
                      fixed_horizon=None if H is None else float(H))


TERRAIN_SETTINGS = MPCSettings(iterations=3, kalman=None)
"""T5's MPC settings: T1's with 3 real-time iterations per step (the cost is
:data:`SPEED_TRACKING`, see :class:`SpeedTracking` and :func:`speed_problem`).

Why 3 iterations: with one iteration per step the shifted warm start (knots
50 ms apart, shifted by the 10 ms period) is not pulled back to the optimum
and the plans drift. With the weights ``q_l = 100, q_theta = 10, q_xd = 3``
the closed loop, even on the planner's own model (RK4, no mismatch), lowered
the body more at every step (``f`` -0.5 .. -10 N over the first 0.1 s,
every plan "catching" it later), hit ``l_min`` and fell at 0.3 s; with 2 or
3 iterations the same loop reaches 0.9 m/s upright in 1 s (C MuJoCo: one
iteration fell at 0.5 s, two reached 0.9 m/s at 1 s). The weak weights
``q_l = 10, q_xd = 1`` survive with one iteration but track slowly (0.8 m/s
at 1 s) and fell in 1 of 4 episodes at H = 0.4 m (penalty floor 100).
``q_theta = 10`` at H = 0.4 m, 6 episodes: 2 iterations fell in 1, 3
iterations in none; ``q_theta = 30`` (the default) lowered mean |thetad|
from 0.82 to 0.78 rad/s. The penalty floor is T1's (1): with 100 (the
previous T5 floor), ``q_theta = 10`` and 2 iterations, 3 of 4 episodes fell
at H = 0.4 m.

Measured (C MuJoCo rollout, ``vlwip sweep terrain``, 4 trials per H, seeds
0-3, noise-free, 5 s; mean |thetad| [rad/s] / fraction fallen / mean
duration [s] / mean distance [m]; MPC step 2.6 ms median on a loaded CPU
core, 1.2 ms with one iteration):

    H [m]  MPC (this)                 PD baseline                previous MPC
    0.0    0.070 / 0.00 / 5.0 / 4.30  0.144 / 0.00 / 5.0  / 5.01  2.17 / 1.0 / 0.87 / 0.37
    0.1    0.267 / 0.00 / 5.0 / 4.38  0.488 / 0.00 / 5.0  / 5.01  2.17 / 1.0 / 0.87 / 0.37
    0.2    0.459 / 0.00 / 5.0 / 4.51  0.794 / 0.00 / 5.0  / 5.29  2.17 / 1.0 / 0.87 / 0.37
    0.3    0.648 / 0.00 / 5.0 / 4.51  1.042 / 0.75 / 3.81 / 3.92  2.17 / 1.0 / 0.87 / 0.37
    0.4    0.780 / 0.00 / 5.0 / 4.49  1.197 / 1.00 / 3.35 / 3.03  2.17 / 1.0 / 0.87 / 0.37

The MPC covers less distance than the PD on flat ground: it tracks the speed
(no position term), from rest it first backs up to lean forward and reaches
0.81 m/s at 1 s, 0.97 at 2 s; the PD tracks the position ``x0 + speed t``.
Flat ground alone (a plane, 3 s): max |theta| 0.18 rad, xd 0.99 m/s at 3 s,
x 2.29 m, no fallback (``tests/control/test_mpc.py``)."""


NOISE_TRACKING = GoalTracking()
"""T4's MPC cost (:class:`GoalTracking`, :func:`goal_problem`): ``q_x = 3,
q_l = 100, q_theta = 30, q_xd = 3, q_ld = 1, q_thetad = 3``, a fixed 1 s
receding horizon (20 knots of 50 ms). See :data:`NOISE_SETTINGS` for the
measurements."""

NOISE_SETTINGS = MPCSettings(iterations=1, kalman=KalmanSettings())
"""T4's MPC settings: T1's, one real-time iteration per step and the Kalman
filter fed every 1 ms sensor reading (used with :data:`NOISE_TRACKING`;
``horizon_min`` unused).

**Measured with the filter** (``vlwip sweep noise --controllers mpc,pd
--trials 20``, C MuJoCo rollout, 5 s, seeds 0-19; final L2 error, mean +-
std, fallen of 20)::

    sigma  MPC, 1 it/step (this)  MPC, 3 it/step      PD baseline
    0.0    0.019 +- 0.000  0      0.019 +- 0.000  0   0.0015 +- 0.000  0
    0.1    0.054 +- 0.020  0      0.054 +- 0.020  0   0.163  +- 0.077  0
    0.2    0.103 +- 0.041  0      0.104 +- 0.041  0   0.312  +- 0.149  0
    0.3    0.154 +- 0.063  0      0.154 +- 0.063  0   0.406  +- 0.243  0
    0.4    0.205 +- 0.084  0      0.206 +- 0.084  0   0.631  +- 0.273  0

With the filter, one iteration per step does as well as three (the
previous design needed three), at about half the cost per step.

The MPC now ends about three times closer to the goal than the PD from
sigma = 0.1 on, with a third of its spread: the paper's finding. What made
it (same sweep, MPC only): the filter with the steady-state gain from the
first reading fell in 1/1/3/4 of 20 at sigma 0.1..0.4 (the first reading's
pitch error, up to 0.4 rad, decayed over a second with position gains of
1e-3 per reading); the time-varying gain from the first reading alone, 1/2/0/2
(the first 10 ms control was planned from one reading); started from the
task's start state (std 0.05) fused with the first reading, no fall. The
PD is the paper's: it acts on raw readings (no filter). The same PD on the
same filter (sweep controller ``"pd-kf"``) ends 0.043 / 0.086 / 0.128 / 0.170
from the goal, about 20 % closer than this MPC: on T4 the advantage over the
paper's PD is the filter's.

The tuning below (4 trials) is of the previous estimator, the fixed-gain
observer (gain 0.4) on one reading per 10 ms step
(``dataclasses.replace(NOISE_SETTINGS, kalman=None, observer_gain=0.4)``).

Why: the previous T4 MPC (``mpc_controller("drive")``: T1's minimum energy
with the hard terminal goal equality, shrinking horizon ``max(3 s - t, 1
s)``, 1 iteration, observer gain 0.3) fell in 2 of 4 trials at sigma = 0.1
and in all trials at sigma >= 0.2. As for T5 (:func:`speed_problem`),
minimum energy + terminal equality is not a stabilising receding-horizon
design: nothing asks to stay upright along the horizon. T4's problem is now
a tracking cost toward the goal at rest plus the minimum-energy term, an
LQR terminal cost-to-go, no terminal equality (:func:`goal_problem`).

The LQR of the terminal cost (50 ms knots) is ``tau = 1.74 (x - 1) + 21.1
theta + 3.15 xd + 4.14 thetad``, ``f = m_b g - 668 (l - l_ref) - 106 ld``
(PD baseline: 1.25, 15, 2, 2; 1000, 100).

Tuning (4 trials, seeds 0-3; ``vlwip sweep noise`` unless said otherwise;
mean final error at sigma = 0.1 / 0.2 / 0.3 / 0.4, fallen at 0.4):

* ``q_x = 10, q_thetad = 0.1``: noise-free error 1e-3 but max |theta| 0.6
  rad and ``l`` on its stop at the start; fell at sigma = 0.2 (seed 0,
  ``run_mujoco``). ``q_x = 3``: no fall in 8 ``run_mujoco`` episodes at 0.2
  and 0.4, errors 0.97 (0.2), 2.05 (0.4).
* ``q_thetad = 3`` (this), observer 0.3: 0.45 / 0.91 / 1.16 / 3.94, 2/4 fell.
* observer 0.2: 0.52 / 1.07 / 1.49 / 3.54, 1/4; 0.4 (this): 0.40 / 0.76 /
  1.13 / 2.02, 1/4; 0.5: 0.39 / 0.74 / 2.47 / 3.46, 3/4 (0.1 and 1.0 were
  worse still in ``run_mujoco``, 0.1 drifts in x, 1.0 falls at 0.2).
* ``q_xd = 10``: noise-free error 0.11 (slow), 1/4 fell at 0.2, 2/4 at 0.3
  and 0.4. ``q_theta = 10``: 1/4 fell at 0.2 and at 0.4.
* shrinking horizon ``max(3 - t, 1)`` (``GoalTracking(horizon=None)``,
  terminal cost at ``T_min / N``; ``run_mujoco``): 0.83 at 0.2 (fixed: 0.81)
  but 4/4 fell at 0.4 (fixed: 1/4): the fixed 1 s horizon is the default.

Measured (``vlwip sweep noise --controllers mpc,pd --trials 4``, C MuJoCo
rollout, 5 s, seeds 0-3; final L2 error over ``[x - 1, theta, xd, ld,
thetad]``, mean +- std, fallen of 4; MPC step 2.1 ms median on a loaded CPU
core)::

    sigma  MPC (this)            PD baseline           previous MPC
    0.0    0.019 +- 0.000  0/4   0.0015 +- 0.000 0/4   0.031 +- 0.000  0/4
    0.1    0.403 +- 0.143  0/4   0.212 +- 0.053  0/4   2.52  +- 2.18   2/4
    0.2    0.758 +- 0.277  0/4   0.446 +- 0.131  0/4   6.06  +- 2.43   4/4
    0.3    1.134 +- 0.304  0/4   0.661 +- 0.189  0/4   5.09  +- 1.65   4/4
    0.4    2.022 +- 0.830  1/4   0.791 +- 0.262  0/4   6.84  +- 1.81   4/4

(previous MPC: ``mpc_controller("drive")`` in the same sweep, 11-93
fallback steps per fallen trial; fallen episodes are scored at the fall.)

With that observer the MPC no longer fell up to sigma = 0.3 (1 of 4 at 0.4,
with 16-23 fallback steps in the worst trials) but its final error was about
1.7-2.5 times the PD's (at 20 trials it fell in 1, 2, 4 and 8 of 20 at sigma
0.1 .. 0.4): the final state is a snapshot of a noise-excited, lightly
damped mode in which the wheel rolls under a nearly still body (``xd`` and
``thetad`` of opposite sign, ``xd + l thetad`` ~ 0; seed 0 at sigma = 0.2:
std over the episode 0.39 m/s in ``xd``, 0.68 rad/s in ``thetad``). The
paper's result (MPC better than PD from sigma = 0.2) was not reproduced
until the filter used every reading. Noise-free the MPC reaches the goal
more slowly than the T1 plan (x = 0.99 at 5 s; the tracking cost, not the 3
s goal time, sets the pace)."""


def sweep_controller(kind: str, params: VLWIPParams | None = None, period: float = 0.01,
                     settings: MPCSettings | None = None,
                     tracking: "SpeedTracking | GoalTracking | None" = None) -> Controller:
    """The MPC of a robustness sweep (:mod:`vlwip_jax.experiments.sweeps`).

    Args:
      kind: ``"noise"`` (T4: T1's goal with a tracking cost and an LQR
        terminal cost on a fixed 1 s receding horizon, :func:`mpc_controller`
        ``("drive", tracking=NOISE_TRACKING, settings=NOISE_SETTINGS)``, see
        :data:`NOISE_SETTINGS`; ``mpc_controller("drive")`` alone is the
        minimum-energy T1 MPC) or ``"terrain"`` (T5: drive upright at ``TerrainSweep.target_speed`` =
        1 m/s with a receding horizon of ``TerrainSweep.mpc_horizon`` = 1 s on
        the flat-ground model, :func:`speed_problem`; it knows nothing of the
        terrain).
      params: the planner's robot parameters.
      period: control period [s].
      settings: :class:`MPCSettings`; default :data:`NOISE_SETTINGS` for T4,
        :data:`TERRAIN_SETTINGS` for T5 (``horizon_min`` is unused for both).
      tracking: the cost: T4 a :class:`GoalTracking` (default
        :data:`NOISE_TRACKING`), T5 a :class:`SpeedTracking` (default
        :data:`SPEED_TRACKING`).
    """
    from vlwip_jax.tasks import TerrainSweep

    if kind == "noise":
        if tracking is not None and not isinstance(tracking, GoalTracking):
            raise TypeError(f"T4's tracking must be a GoalTracking, got {tracking!r}")
        return mpc_controller("drive", params, period=period,
                              settings=NOISE_SETTINGS if settings is None else settings,
                              tracking=NOISE_TRACKING if tracking is None else tracking)
    settings = TERRAIN_SETTINGS if settings is None else settings
    tracking = SPEED_TRACKING if tracking is None else tracking
    if not isinstance(tracking, SpeedTracking):
        raise TypeError(f"T5's tracking must be a SpeedTracking, got {tracking!r}")
    if kind != "terrain":
        raise ValueError(f"kind must be 'noise' or 'terrain', got {kind!r}")
    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    settings = settings.validate()
    params = default_params() if params is None else params
    ts = TerrainSweep()
    problem = speed_problem(settings.intervals, ts.target_speed, tracking, params,
                            float(ts.mpc_horizon))
    return _drive_mpc(params, DriveTask(), CostWeights(), settings, period, problem=problem,
                      fixed_horizon=float(ts.mpc_horizon))


def drive_plan(params: VLWIPParams | None = None, task: DriveTask = DriveTask(),
               weights: CostWeights = CostWeights(), fast: bool = True, hold: bool = True):
    """The converged T1 plan for the PD baseline (NumPy): ``(t (M+1,) [s],
    states (M+1, 10) full [q, qd], controls (M, 2))``; raises
    ``RuntimeError`` if the solve did not converge.

    ``fast``: the closed-form dynamics (same model, same result to rounding).
    ``hold``: append one interval of length ``dt`` after ``T`` with the goal
    state and the static equilibrium control ``[0, m_b g]`` (``M = N + 1``),
    so that :func:`~vlwip_jax.control.base.pd_tracking_controller`, which
    holds the plan's last knot and *last control* after the plan's end, holds
    the equilibrium: holding the plan's last interval's torque instead
    (``tau_{N-1} = 0.53 N m`` for the default T1) is balanced at rest only by
    the position term, ``Kp_x e(x) = tau_{N-1}``, a 0.42 m offset from the goal.
    """
    params = default_params() if params is None else params
    problem = fast_drive_problem(task.intervals) if fast else ocp_tasks.drive_problem(task.intervals)
    y0, U0 = ocp_tasks.drive_initial_guess(params, task)
    data = ocp_tasks.drive_data(params, task, weights)
    sol = solve(problem, y0, U0, data)
    if not bool(sol.converged):
        raise RuntimeError(f"the T1 plan did not converge (status {int(sol.status)})")
    states = np.asarray(ocp_tasks.lift_ground_state(data.params, sol.states))
    controls = np.asarray(sol.controls)
    t = np.linspace(0.0, task.horizon, task.intervals + 1)
    if hold:
        dt = task.horizon / task.intervals
        t = np.append(t, task.horizon + dt)
        states = np.concatenate([states, states[-1:]])
        controls = np.concatenate(
            [controls, [[0.0, float(params.m_b) * float(params.g)]]])
    return t, states, controls
