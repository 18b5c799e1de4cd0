"""The drive MPCs (T1, T4, T5) as shells of the real-time engine
(:mod:`vlwip_jax.control.mpc_engine`; paper Sec. III-B, Fig. 2).

All three plan on T1's model (the reduced, rigid, no-slip ground model in
closed form, :func:`vlwip_jax.tasks.drive.fast_drive_problem`) from the
reduced ground state ``[x, l, theta, xd, ld, thetad]``: the shell projects an
observation onto it (``xd`` fused with ``R_w phid``) and the estimator is a
Kalman filter fed every sensor reading (default) or a fixed-gain observer on
one reading per step. They differ in the schedule and the cost:

* **T1** (:func:`mpc_controller`): T1's problem itself, minimum energy with
  the hard terminal goal, on ``N`` knots over the shrinking horizon
  ``max(T - t, T_min)``: until ``T - T_min`` the T1 problem re-solved over the
  remaining time, then a receding ``T_min`` that holds the goal (balancing).
  The first plan is a full solve from the first estimate.
* **T4** (``tracking=GoalTracking()``, :func:`sweep_controller` ``"noise"``):
  a tracking cost toward the goal with an LQR terminal cost
  (:func:`vlwip_jax.tasks.noise.goal_problem`) on a fixed 1 s receding horizon.
* **T5** (:func:`sweep_controller` ``"terrain"``): upright at 1 m/s
  (:func:`vlwip_jax.tasks.rough_terrain.speed_problem`) on a fixed 1 s
  receding horizon, flat-ground model, 3 iterations per step.

T4's and T5's tracking weights are data (``tracking_weights``: a dict pytree,
in ``DriveData.cost`` with their LQR terminal matrix): one compiled step
serves any weights, and with a fixed number of iterations
(``tolerance=None``) the step is reverse-differentiable in them through those
iterations (``vlwip tune mpc``; the first plan, a converged solve, is not).

Design notes and measurements: ``docs/control.md``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.control.estimation import (KalmanSettings, kalman_estimator, observer_estimator,
                                          reduced_bounds, reduced_measurement)
from vlwip_jax.control.mpc_engine import (MPCState, Plan, RTISettings, Schedule, Shell,
                                          graded_knots, realtime_mpc)
from vlwip_jax.controller import Controller
from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import lift_ground_state, reduce_ground_state
from vlwip_jax.ocp.augmented_lagrangian import solve
from vlwip_jax.ocp.problem import Problem, SolverOptions
from vlwip_jax.tasks.common import CONTROL_PERIOD, SENSOR_PERIOD, CostWeights, hold_control_value
from vlwip_jax.tasks.drive import (DriveMPC, DriveTask, drive_data, drive_initial_guess,
                                   drive_problem, fast_drive_problem)
from vlwip_jax.tasks.noise import GoalTracking, NoiseSweep, goal_cost, goal_problem
from vlwip_jax.tasks.rough_terrain import SpeedTracking, TerrainSweep, speed_cost, speed_problem

__all__ = ["MPCSettings", "MPCState", "mpc_controller", "sweep_controller", "speed_problem",
           "SpeedTracking", "SPEED_TRACKING", "TERRAIN_SETTINGS", "GoalTracking",
           "goal_problem", "NOISE_TRACKING", "NOISE_SETTINGS", "drive_plan", "MPC_TASKS"]

MPC_TASKS = ("drive", "swingup", "jump")
_NOT_HERE = {
    "jump": "the jump MPC is not available here: it is "
            "vlwip_jax.control.jump_mpc.jump_mpc_controller (its plan, schedule and settings "
            "differ)",
    "swingup": "the swing-up MPC is not available here: it is "
               "vlwip_jax.control.swingup.swingup_mpc_controller (its plan, schedule and "
               "settings differ)",
}


@dataclasses.dataclass(frozen=True)
class MPCSettings:
    """Settings of the drive MPCs (static: changing them recompiles).

    Attributes:
      intervals: knots ``N`` of every plan.
      horizon_min: ``T_min`` [s], the shortest horizon (balancing after
        ``T - T_min``; unused on a fixed horizon).
      grading: knot grading ``c`` of :func:`~vlwip_jax.control.mpc_engine.graded_knots`
        (0: uniform knots).
      init_options: :class:`SolverOptions` of the full solve in ``init``.
      rti: the real-time iterations (:class:`~vlwip_jax.ocp.realtime.RTISettings`;
        T1 iterates to a tolerance within a budget, from the warm plan's
        feedback rollout, the full step tried first; knot 0's rows are left
        out of the violation: at the observed start they measure the
        reading's noise).
      clip_observation: project the observed ``l`` and ``theta`` onto their
        bounds before planning.
      observer_gain: ``L`` in (0, 1] of the fixed-gain observer (``kalman=None``).
      fuse_wheel: fuse ``xd`` with ``R_w phid`` (inverse-variance weights).
        Off for T1: ``R_w`` is the model's radius, and a real wheel 10 %
        larger makes the fused speed 5 % slow and the robot stop 7.7 cm past
        the goal (issue 14); on for T4 and T5 (their sweeps' design).
      kalman: :class:`~vlwip_jax.control.estimation.KalmanSettings`: a Kalman
        filter on the planner's model, started from the task's start state and
        fed every sensor reading (``Controller.sense``); ``None``: the
        fixed-gain observer on one reading per control step.
      sensor_period: the sensor period [s] the Kalman filter is designed for.
    """

    intervals: int = DriveMPC.intervals
    horizon_min: float = DriveMPC.horizon_min
    grading: float = DriveMPC.grading
    init_options: SolverOptions = SolverOptions()
    rti: RTISettings = RTISettings(iterations=DriveMPC.iterations, tolerance=DriveMPC.tolerance,
                                   multiplier_update=DriveMPC.multiplier_update,
                                   start="feedback", full_step_first=True, violation_from_knot=1)
    clip_observation: bool = True
    observer_gain: float = 0.3
    fuse_wheel: bool = False
    kalman: KalmanSettings | None = KalmanSettings()
    sensor_period: float = SENSOR_PERIOD

    def validate(self) -> "MPCSettings":
        if not (isinstance(self.intervals, int) and self.intervals >= 2):
            raise ValueError(f"intervals must be an int >= 2, got {self.intervals!r}")
        if not (np.isfinite(self.horizon_min) and self.horizon_min > 0):
            raise ValueError(f"horizon_min must be a positive number of seconds, "
                             f"got {self.horizon_min!r}")
        if not 0 < self.observer_gain <= 1:
            raise ValueError(f"observer_gain must be in (0, 1], got {self.observer_gain!r}")
        if not (np.isfinite(self.sensor_period) and self.sensor_period > 0):
            raise ValueError(f"sensor_period must be a positive number of seconds, "
                             f"got {self.sensor_period!r}")
        if self.kalman is not None:
            self.kalman.validate()
        self.rti.validate()
        return self


NOISE_TRACKING = GoalTracking()
"""T4's MPC cost (:class:`~vlwip_jax.tasks.noise.GoalTracking`): fixed 1 s horizon."""

NOISE_SETTINGS = MPCSettings(intervals=DriveMPC.receding_intervals, grading=0.0,
                             rti=RTISettings(iterations=NoiseSweep.mpc_iterations,
                                             multiplier_update="never"),
                             kalman=KalmanSettings(), fuse_wheel=True)
"""T4's MPC settings: one real-time iteration per step and the Kalman filter
fed every 1 ms sensor reading (with :data:`NOISE_TRACKING`); the parallel line
search and best start its sweeps were measured with, and the initial solve's
multipliers shifted in time (updates from its unconverged fixed iterations
drift)."""

SPEED_TRACKING = SpeedTracking()
"""T5's MPC cost (:class:`~vlwip_jax.tasks.rough_terrain.SpeedTracking`)."""

TERRAIN_SETTINGS = MPCSettings(intervals=DriveMPC.receding_intervals, grading=0.0,
                               rti=RTISettings(iterations=TerrainSweep.mpc_iterations,
                                               multiplier_update="never"),
                               kalman=None, fuse_wheel=True)
"""T5's MPC settings: three real-time iterations per step (with one the
shifted warm start drifts and the robot falls), the fixed-gain observer (T5
is noise-free), the parallel line search and best start of its sweeps."""


def _drive_estimator(params: VLWIPParams, task: DriveTask, settings: MPCSettings,
                     period: float):
    lo, hi = reduced_bounds(params) if settings.clip_observation else (-np.inf, np.inf)
    if settings.kalman is None:
        return observer_estimator(params, settings.observer_gain, period, lo, hi)
    start = reduce_ground_state(np.asarray(task.start_state(params)))
    return kalman_estimator(params, settings.kalman, settings.sensor_period, lo, hi, start)


def _drive_shell(params: VLWIPParams, task: DriveTask, weights: CostWeights,
                 settings: MPCSettings, problem: Problem,
                 fixed_horizon: float | None, cost=None) -> Shell:
    """Reduced ground state, ``N`` uniform knots over ``max(T - t, T_min)`` or,
    with ``fixed_horizon`` [s], a receding horizon of that length; the first
    plan solved from the first estimate (or, if that fails, from the task's
    nominal start: a noisy first reading can make the held-control guess
    fall over; the real-time steps then pull the plan to the estimate).
    ``cost``: the problem's cost data (``DriveData.cost``: a tracking
    problem's weights, may be traced). The first plan is not differentiated
    (a full solve's while loops are not reverse-differentiable): gradients
    w.r.t. the cost data flow through the real-time steps only."""
    N = settings.intervals
    T, T_min = float(task.horizon), float(settings.horizon_min)
    base = drive_data(params, task, weights)._replace(cost=cost)
    dtype = base.dt.dtype
    hold = jnp.asarray(hold_control_value(params), dtype)
    y_nominal = jnp.asarray(reduce_ground_state(np.asarray(task.start_state(params))), dtype)
    knots = jnp.arange(N + 1, dtype=dtype)
    grading = float(settings.grading)

    def schedule(events, t) -> Schedule:
        if fixed_horizon is None:
            H = jnp.maximum(T - t, T_min)
        else:
            H = jnp.full_like(t, float(fixed_horizon))
        if grading == 0.0:  # one scalar dt: the T4/T5 sweeps' data and plans, bit for bit
            return Schedule(t=t + knots * (H / N), data=base._replace(dt=H / N), mode=None)
        t_knots = graded_knots(t, H, N, grading)
        return Schedule(t=t_knots, data=base._replace(dt=jnp.diff(t_knots)), mode=None)

    def first_plan(y0, sched: Schedule):
        U0 = jnp.tile(hold, (N, 1))
        y0, data = jax.lax.stop_gradient((y0, sched.data))
        sol_obs = solve(problem, y0, U0, data, options=settings.init_options)
        sol_nom = solve(problem, y_nominal, U0, data, options=settings.init_options)
        use_obs = sol_obs.converged | ~sol_nom.converged
        sol = jax.tree_util.tree_map(lambda a, b: jnp.where(use_obs, a, b), sol_obs, sol_nom)
        plan = Plan(sched.t, sol.states, sol.controls, sol.gains, sol.multipliers,
                    sol.penalties)
        return plan, sol.max_violation

    return Shell(problem=problem, dtype=dtype, events0=(), observe=lambda e, obs, t: e,
                 schedule=schedule,
                 project=lambda obs, mode: reduced_measurement(params, obs, settings.fuse_wheel),
                 first_plan=first_plan, hold=hold, tail_gain=lambda plan: plan.K[-1])


def _drive_mpc(params: VLWIPParams, task: DriveTask, weights: CostWeights,
               settings: MPCSettings, period: float, problem: Problem | None = None,
               fixed_horizon: float | None = None, cost=None) -> Controller:
    problem = fast_drive_problem(settings.intervals) if problem is None else problem
    shell = _drive_shell(params, task, weights, settings, problem, fixed_horizon, cost)
    return realtime_mpc(shell, _drive_estimator(params, task, settings, period),
                        settings.rti, params, period)


def _check_period(period) -> None:
    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")


def mpc_controller(task: str = "drive", params: VLWIPParams | None = None,
                   period: float = CONTROL_PERIOD["mpc"], settings: MPCSettings = MPCSettings(),
                   drive_task: DriveTask = DriveTask(),
                   weights: CostWeights = CostWeights(),
                   tracking: GoalTracking | None = None,
                   tracking_weights: dict | None = None) -> Controller:
    """The MPC of ``task`` as a :class:`~vlwip_jax.controller.Controller`.

    Args:
      task: ``"drive"`` (T1). ``"jump"`` and ``"swingup"`` raise
        ``NotImplementedError`` with the reason (the jump's MPC is
        :func:`vlwip_jax.control.jump_mpc.jump_mpc_controller`, the swing-up's
        :func:`vlwip_jax.control.swingup.swingup_mpc_controller`).
      params: the *planner's* robot parameters (the template model).
      period: control period [s] (zero-order hold between steps).
      settings: :class:`MPCSettings`.
      drive_task: T1's goal ``x_goal`` [m] and end time ``T`` [s] (its
        ``intervals`` is unused: ``settings.intervals`` is).
      weights: the minimum-energy cost weights.
      tracking: ``None``: T1's problem (minimum energy, terminal goal,
        shrinking horizon); a :class:`GoalTracking`: T4's design
        (:func:`goal_problem`; use it with :data:`NOISE_SETTINGS`).
      tracking_weights: with ``tracking``, its weights as data (a dict of
        :data:`~vlwip_jax.tasks.noise.GOAL_WEIGHTS`, may be traced: the
        step is differentiable in them); ``None``: ``tracking``'s.

    ``init(obs0 (10,))`` solves the full problem (seconds the first time:
    compilation); ``step(state, obs (10,), t)`` is the real-time step (jit it).
    """
    if task not in MPC_TASKS:
        raise ValueError(f"task must be one of {MPC_TASKS}, got {task!r}")
    _check_period(period)
    settings = settings.validate()
    if task in _NOT_HERE:
        raise NotImplementedError(_NOT_HERE[task])
    params = default_params() if params is None else params
    if settings.horizon_min > drive_task.horizon:
        raise ValueError(f"horizon_min {settings.horizon_min} s exceeds the task's "
                         f"horizon {drive_task.horizon} s")
    if tracking is None:
        if tracking_weights is not None:
            raise ValueError("tracking_weights need a tracking cost (tracking=GoalTracking())")
        return _drive_mpc(params, drive_task, weights, settings, period)
    if not isinstance(tracking, GoalTracking):
        raise TypeError(f"tracking must be a GoalTracking or None, got {tracking!r}")
    tracking = tracking.validate()
    H = tracking.horizon
    knot_dt = (settings.horizon_min if H is None else float(H)) / settings.intervals
    problem = goal_problem(settings.intervals, drive_task.x_goal, tracking, params)
    cost = goal_cost(tracking, params, drive_task.x_goal, knot_dt, tracking_weights)
    return _drive_mpc(params, drive_task, weights, settings, period, problem=problem,
                      fixed_horizon=None if H is None else float(H), cost=cost)


def _noise_mpc(params, period, settings, tracking, tracking_weights=None) -> Controller:
    """T4: T1's goal with a tracking cost and an LQR terminal cost."""
    if not isinstance(tracking, GoalTracking):
        raise TypeError(f"T4's tracking must be a GoalTracking, got {tracking!r}")
    return mpc_controller("drive", params, period=period, settings=settings, tracking=tracking,
                          tracking_weights=tracking_weights)


def _terrain_mpc(params, period, settings, tracking, tracking_weights=None) -> Controller:
    """T5: upright at the target speed on a receding horizon, flat-ground model."""
    if not isinstance(tracking, SpeedTracking):
        raise TypeError(f"T5's tracking must be a SpeedTracking, got {tracking!r}")
    _check_period(period)
    settings = settings.validate()
    params = default_params() if params is None else params
    sweep = TerrainSweep()
    H = float(sweep.mpc_horizon)
    problem = speed_problem(settings.intervals, sweep.target_speed, tracking, params)
    cost = speed_cost(tracking, params, sweep.target_speed, H / settings.intervals,
                      tracking_weights)
    return _drive_mpc(params, DriveTask(), CostWeights(), settings, period, problem=problem,
                      fixed_horizon=H, cost=cost)


# kind -> (builder, default settings, default tracking)
SWEEP_MPCS = {"noise": (_noise_mpc, NOISE_SETTINGS, NOISE_TRACKING),
              "terrain": (_terrain_mpc, TERRAIN_SETTINGS, SPEED_TRACKING)}


def sweep_controller(kind: str, params: VLWIPParams | None = None,
                     period: float = CONTROL_PERIOD["mpc"], settings: MPCSettings | None = None,
                     tracking: SpeedTracking | GoalTracking | None = None,
                     tracking_weights: dict | None = None) -> Controller:
    """The MPC of a robustness sweep (:mod:`vlwip_jax.experiments.sweeps`).

    Args:
      kind: ``"noise"`` (T4: T1's goal, :data:`NOISE_TRACKING`,
        :data:`NOISE_SETTINGS`) or ``"terrain"`` (T5: upright at
        ``TerrainSweep.target_speed`` on a receding ``TerrainSweep.mpc_horizon``,
        the flat-ground model; it knows nothing of the terrain).
      params: the planner's robot parameters.
      period: control period [s].
      settings: :class:`MPCSettings` (default: the kind's).
      tracking: the cost, a :class:`GoalTracking` (T4) or :class:`SpeedTracking`
        (T5) (default: the kind's).
      tracking_weights: its weights as data, a dict of
        :data:`~vlwip_jax.tasks.noise.GOAL_WEIGHTS` (T4) or
        :data:`~vlwip_jax.tasks.rough_terrain.SPEED_WEIGHTS` (T5); may be
        traced (the MPC step is then differentiable in them: the gradients
        of ``vlwip tune mpc``); ``None``: ``tracking``'s.
    """
    if kind not in SWEEP_MPCS:
        raise ValueError(f"kind must be one of {tuple(SWEEP_MPCS)}, got {kind!r}")
    build, default_settings, default_tracking = SWEEP_MPCS[kind]
    return build(params, period, default_settings if settings is None else settings,
                 default_tracking if tracking is None else tracking, tracking_weights)


def drive_plan(params: VLWIPParams | None = None, task: DriveTask = DriveTask(),
               weights: CostWeights = CostWeights(), fast: bool = True, hold: bool = True):
    """The converged T1 plan for the PD baseline (NumPy): ``(t (M+1,) [s],
    states (M+1, 10) [q, qd], controls (M, 2))``; ``RuntimeError`` if the
    solve did not converge.

    ``fast``: the closed-form dynamics (same model, same result to rounding).
    ``hold``: append one interval of ``dt`` after ``T`` holding the goal
    state with the static equilibrium control ``[0, m_b g]`` (``M = N + 1``):
    the PD holds the plan's last control after its end, and holding the last
    interval's braking torque instead would balance only against a position
    offset (0.42 m for the default T1).
    """
    params = default_params() if params is None else params
    problem = fast_drive_problem(task.intervals) if fast else drive_problem(task.intervals)
    y0, U0 = drive_initial_guess(params, task)
    data = drive_data(params, task, weights)
    sol = solve(problem, y0, U0, data)
    if not bool(sol.converged):
        raise RuntimeError(f"the T1 plan did not converge (status {int(sol.status)})")
    states = np.asarray(lift_ground_state(data.params, sol.states))
    controls = np.asarray(sol.controls)
    t = np.linspace(0.0, task.horizon, task.intervals + 1)
    if hold:
        dt = task.horizon / task.intervals
        t = np.append(t, task.horizon + dt)
        states = np.concatenate([states, states[-1:]])
        controls = np.concatenate([controls, hold_control_value(params)[None]])
    return t, states, controls
