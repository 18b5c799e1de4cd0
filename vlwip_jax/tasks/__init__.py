"""The paper's tasks T1-T5 as objects: the one place their numbers live.

Each task module holds its dataclass of numbers (goal, horizon, intervals,
limits; every field overridable with ``dataclasses.replace``), its start
state, the :class:`~vlwip_jax.ocp.problem.Problem` builders, data and
initial guesses of its planning problem, and its MPC's numbers and problem
(the mechanisms are in :mod:`vlwip_jax.control`):

* :mod:`~vlwip_jax.tasks.drive` -- T1, drive 1 m upright and stop;
* :mod:`~vlwip_jax.tasks.swingup` -- T2, swing up from lying on the support;
* :mod:`~vlwip_jax.tasks.jump` -- T3, jump over a gap (timing in
  :mod:`~vlwip_jax.tasks.jump_timing`);
* :mod:`~vlwip_jax.tasks.noise` -- T4, T1 under sensor noise;
* :mod:`~vlwip_jax.tasks.rough_terrain` -- T5, driving over Perlin terrain.

:data:`TASKS` maps each task's name to its dataclass.
"""

from vlwip_jax.tasks.common import (CONTROL_PERIOD, PAPER_JUMP_OPTIMAL_T, PAPER_MPC_RATE_HZ,
                                    PHYSICS_STEP, SENSOR_PERIOD, CostWeights, PDGains,
                                    control_box, friction_cone_rows, hold_control,
                                    state_limit_rows)
from vlwip_jax.tasks.drive import (DriveData, DriveTask, drive_data, drive_initial_guess,
                                   drive_problem, fast_drive_problem, state_limits,
                                   zero_terminal_cost)
from vlwip_jax.tasks.jump_closed_loop import JumpContact, JumpMPCSettings
from vlwip_jax.tasks.jump import (JUMP_CONTINUATION, JUMP_SOLVER_OPTIONS,
                                  JumpData, JumpScheduleData, JumpTask,
                                  fast_jump_schedule_problem, jump_data, jump_homotopy_start,
                                  jump_initial_guess, jump_interval_dts, jump_phase_labels,
                                  jump_problem,
                                  jump_schedule_data, jump_schedule_problem, solve_jump,
                                  JUMP_SHOOTING_OPTIONS, JumpSolve, solve_jump_default,
                                  solve_jump_shooting, solve_jump_shooting_shape)
from vlwip_jax.tasks.drive import DriveMPC, linearize, lqr_cost_to_go, reduced_step
from vlwip_jax.tasks.drive import TrackingCost, tracking_cost
from vlwip_jax.tasks.noise import GOAL_WEIGHTS, GoalTracking, NoiseSweep, goal_cost, goal_problem
from vlwip_jax.tasks.rough_terrain import (SPEED_WEIGHTS, SpeedTracking, TerrainSweep, speed_cost,
                                           speed_problem)
from vlwip_jax.tasks.swingup import (SUPPORT_PHASE, SwingUpData, SwingUpTask,
                                     liftoff_gradient, optimize_liftoff,
                                     solve_swingup, solve_swingup_shooting,
                                     SWINGUP_SHOOTING_OPTIONS, support_forces, swingup_data,
                                     swingup_initial_guess, swingup_interval_dts,
                                     swingup_phase_labels, swingup_problem,
                                     SwingUpMPCSettings, SwingUpScheduleData,
                                     swingup_schedule, swingup_schedule_data,
                                     swingup_schedule_problem)
from vlwip_jax.tasks.swingup_capability import liftoff_capability
from vlwip_jax.model.reduced import ground_force, ground_ode
from vlwip_jax.model.state import lift_ground_state, reduce_ground_state

TASKS = {"drive": DriveTask, "swingup": SwingUpTask, "jump": JumpTask,
         "noise": NoiseSweep, "terrain": TerrainSweep}

__all__ = [
    "TASKS", "CostWeights", "PDGains", "PAPER_MPC_RATE_HZ", "PAPER_JUMP_OPTIMAL_T",
    "PHYSICS_STEP", "SENSOR_PERIOD", "CONTROL_PERIOD",
    "hold_control", "state_limit_rows", "friction_cone_rows", "control_box",
    "DriveTask", "DriveData", "drive_problem", "fast_drive_problem", "drive_data",
    "drive_initial_guess", "state_limits", "zero_terminal_cost",
    "SwingUpTask", "SwingUpData", "swingup_problem", "swingup_data", "swingup_initial_guess",
    "solve_swingup", "solve_swingup_shooting", "SWINGUP_SHOOTING_OPTIONS", "liftoff_gradient", "optimize_liftoff", "liftoff_capability",
    "support_forces", "swingup_phase_labels", "swingup_interval_dts", "SUPPORT_PHASE",
    "SwingUpMPCSettings", "SwingUpScheduleData", "swingup_schedule", "swingup_schedule_data",
    "swingup_schedule_problem",
    "JumpTask", "JumpData", "JumpScheduleData", "jump_problem", "jump_schedule_problem",
    "fast_jump_schedule_problem", "jump_schedule_data", "jump_data", "jump_initial_guess",
    "jump_phase_labels", "jump_interval_dts", "jump_homotopy_start", "solve_jump",
    "solve_jump_shooting", "solve_jump_shooting_shape", "JUMP_SHOOTING_OPTIONS",
    "solve_jump_default", "JumpSolve",
    "JUMP_SOLVER_OPTIONS", "JUMP_CONTINUATION", "JumpContact", "JumpMPCSettings",
    "DriveMPC", "reduced_step", "linearize", "lqr_cost_to_go",
    "TrackingCost", "tracking_cost",
    "NoiseSweep", "GoalTracking", "GOAL_WEIGHTS", "goal_problem", "goal_cost",
    "TerrainSweep", "SpeedTracking", "SPEED_WEIGHTS", "speed_problem", "speed_cost",
    "ground_ode", "ground_force", "lift_ground_state", "reduce_ground_state",
]
