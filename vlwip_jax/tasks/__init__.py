"""The paper's tasks T1-T5 as objects: the one place their numbers live.

Each task module holds its dataclass of numbers (goal, horizon, intervals,
limits; every field overridable with ``dataclasses.replace``), its start
state, and the :class:`~vlwip_jax.ocp.problem.Problem` builders, data and
initial guesses of its planning problem:

* :mod:`~vlwip_jax.tasks.drive` -- T1, drive 1 m upright and stop;
* :mod:`~vlwip_jax.tasks.swingup` -- T2, swing up from lying on the support;
* :mod:`~vlwip_jax.tasks.jump` -- T3, jump over a gap (timing in
  :mod:`~vlwip_jax.tasks.jump_timing`);
* :mod:`~vlwip_jax.tasks.noise` -- T4, T1 under sensor noise;
* :mod:`~vlwip_jax.tasks.rough_terrain` -- T5, driving over Perlin terrain.

:data:`TASKS` maps each task's name to its dataclass.
"""

from vlwip_jax.tasks.common import (PAPER_JUMP_OPTIMAL_T, PAPER_MPC_RATE_HZ, CostWeights,
                                    PDGains, control_box, friction_cone_rows, hold_control,
                                    state_limit_rows)
from vlwip_jax.tasks.drive import (DriveData, DriveTask, drive_data, drive_initial_guess,
                                   drive_problem, fast_drive_problem, state_limits,
                                   zero_terminal_cost)
from vlwip_jax.tasks.jump import (JUMP_CONTINUATION, JUMP_SOLVER_OPTIONS, JumpData,
                                  JumpScheduleData, JumpTask, fast_jump_schedule_problem,
                                  jump_data, jump_homotopy_start, jump_initial_guess,
                                  jump_interval_dts, jump_phase_labels, jump_problem,
                                  jump_schedule_data, jump_schedule_problem, solve_jump)
from vlwip_jax.tasks.noise import NoiseSweep
from vlwip_jax.tasks.rough_terrain import TerrainSweep
from vlwip_jax.tasks.swingup import (SwingUpData, SwingUpTask, swingup_data,
                                     swingup_ground_force, swingup_initial_guess,
                                     swingup_liftoff_acceleration, swingup_ode, swingup_problem)
from vlwip_jax.model.reduced import ground_force, ground_ode
from vlwip_jax.model.state import lift_ground_state, reduce_ground_state

TASKS = {"drive": DriveTask, "swingup": SwingUpTask, "jump": JumpTask,
         "noise": NoiseSweep, "terrain": TerrainSweep}

__all__ = [
    "TASKS", "CostWeights", "PDGains", "PAPER_MPC_RATE_HZ", "PAPER_JUMP_OPTIMAL_T",
    "hold_control", "state_limit_rows", "friction_cone_rows", "control_box",
    "DriveTask", "DriveData", "drive_problem", "fast_drive_problem", "drive_data",
    "drive_initial_guess", "state_limits", "zero_terminal_cost",
    "SwingUpTask", "SwingUpData", "swingup_problem", "swingup_data", "swingup_initial_guess",
    "swingup_liftoff_acceleration", "swingup_ode", "swingup_ground_force",
    "JumpTask", "JumpData", "JumpScheduleData", "jump_problem", "jump_schedule_problem",
    "fast_jump_schedule_problem", "jump_schedule_data", "jump_data", "jump_initial_guess",
    "jump_phase_labels", "jump_interval_dts", "jump_homotopy_start", "solve_jump",
    "JUMP_SOLVER_OPTIONS", "JUMP_CONTINUATION", "NoiseSweep", "TerrainSweep",
    "ground_ode", "ground_force", "lift_ground_state", "reduce_ground_state",
]
