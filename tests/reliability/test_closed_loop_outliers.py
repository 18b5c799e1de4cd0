"""Every controller of ``vlwip mpc`` survives corrupt readings in C MuJoCo
(issue 14, item 1): a single reading off by 1e6 and a 50 ms burst of
them, behind the reading gate (the episodes' default). Survives: the task's
own success criterion holds and the final position is within a few mm of
the clean run's; the corrupt readings are counted as rejected."""

import numpy as np
import pytest

from vlwip_jax.experiments.episodes import EpisodeOptions, gate_readings
from vlwip_jax.model.params import default_params
from vlwip_jax.model.state import S
from vlwip_jax.sim import closed_loop, mujoco_model
from vlwip_jax.sim.closed_loop import ReadingFault
from vlwip_jax.tasks import CONTROL_PERIOD, DriveTask, JumpTask, NoiseSweep

P = default_params()
BURST = 0.05  # s
BOX = mujoco_model.RobotGeometry(body_inertia="box")


def _pair(controller, model, task, faults, duration):
    """(clean, faulty) episodes of ``controller`` behind the gate that ``vlwip
    mpc`` puts it behind (one compilation for both)."""
    c = gate_readings(controller, P, EpisodeOptions())
    start = task.start_state(P)
    return (closed_loop.run_mujoco(c, model, start, duration),
            closed_loop.run_mujoco(c, model, start, duration, faults=faults))


def _check(clean, faulty, corrupt_readings, x_tol):
    assert int(clean.rejected.sum()) == 0
    assert int(faulty.corrupted.sum()) == corrupt_readings
    assert int(faulty.rejected.sum()) >= corrupt_readings
    assert np.all(np.isfinite(faulty.controls))
    assert abs(faulty.states[-1, S.x] - clean.states[-1, S.x]) <= x_tol


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pd", "mpc"])
def test_the_drive_survives_an_outlier_and_a_burst(name):
    """T1: x read as 1e6 once at 1 s, xd as 100 once at 1.5 s and theta as NaN
    for 50 ms from 2 s: the goal is still reached (within 5 cm, upright,
    still) and within 5 mm of the clean run."""
    from vlwip_jax.control import pd_tracking_controller
    from vlwip_jax.control.mpc import drive_plan, mpc_controller

    task = DriveTask()
    if name == "pd":
        controller = pd_tracking_controller(P, *drive_plan(P, task), period=CONTROL_PERIOD["pd"])
    else:
        controller = mpc_controller("drive", P, period=CONTROL_PERIOD["mpc"], drive_task=task)
    faults = (ReadingFault(1.0, S.x, 1e6), ReadingFault(1.5, S.xd, 100.0),
              ReadingFault(2.0, S.theta, np.nan, BURST))
    model = mujoco_model.make_scene(P, "flat", geometry=BOX)
    clean, faulty = _pair(controller, model, task, faults, NoiseSweep().episode)
    for ep in (clean, faulty):
        assert closed_loop.drive_success(ep.states[-1], task.x_goal)
    _check(clean, faulty, 2 + int(BURST * 1e3), x_tol=5e-3)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["track", "mpc"])
def test_the_jump_survives_an_outlier_in_flight_and_a_burst_on_the_run_up(name, jump_t3_plan):
    """T3 in the pit: x read as 1e6 once in flight (1.15 s) and theta as 1e3 for
    50 ms on the run-up (0.5 s; the 100 Hz controllers see 5 of those
    readings): the pit is still cleared and the robot stops upright within 10
    cm of the goal, within 2 cm of the clean run."""
    from vlwip_jax.control.jump import jump_controller, jump_metrics
    from vlwip_jax.control.jump_mpc import jump_mpc_controller

    task = JumpTask()
    build = jump_controller if name == "track" else jump_mpc_controller
    controller = build(P, jump_t3_plan, period=CONTROL_PERIOD["mpc"], task=task)
    faults = (ReadingFault(1.15, S.x, 1e6), ReadingFault(0.5, S.theta, 1e3, BURST))
    model = mujoco_model.make_scene(P, "pit", terrain=task.terrain(), geometry=BOX)
    clean, faulty = _pair(controller, model, task, faults, 3.0)
    for ep in (clean, faulty):
        assert jump_metrics(ep.states, P, task)["success"]
    _check(clean, faulty, 1 + 5, x_tol=2e-2)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["track", "mpc"])
def test_the_swingup_survives_outliers_lying_in_the_swing_and_a_burst(name, swingup_t2_plan):
    """T2 behind the gate: theta read as 1e6 once while lying (0.3 s), x as 1e6
    once in the swing (0.7 s) and thetad as NaN for 50 ms while balancing
    (3 s): still lifts off, never falls back on the support, upright and still
    from T + 1 s on; every corrupt reading counted as rejected."""
    from vlwip_jax.control import swingup as su
    from vlwip_jax.experiments.episodes import swingup_start
    from vlwip_jax.tasks import SwingUpTask

    task, plan = SwingUpTask(), swingup_t2_plan
    build = su.swingup_controller if name == "track" else su.swingup_mpc_controller
    controller = gate_readings(build(P, plan, period=CONTROL_PERIOD["mpc"], task=task), P,
                               EpisodeOptions())
    geometry = mujoco_model.RobotGeometry(body_inertia="box", support_pitch=task.theta0)
    model = mujoco_model.make_scene(P, "flat", geometry=geometry)
    faults = (ReadingFault(0.3, S.theta, 1e6), ReadingFault(0.7, S.x, 1e6),
              ReadingFault(3.0, S.thetad, np.nan, BURST))
    ep = closed_loop.run_mujoco(controller, model, swingup_start(model, P, task), 7.0,
                                faults=faults)
    m = su.swingup_metrics(ep.t, ep.states, P, task, ep.support_force, plan.liftoff_time)
    assert m["success"] and not m["fell_back"], m
    seen = 2 + 5  # 100 Hz, no readings in between: 5 of the burst's 50
    assert int(ep.corrupted.sum()) == seen and int(ep.rejected.sum()) >= seen
    assert np.all(np.isfinite(ep.controls))


@pytest.mark.slow
def test_mjx_rejects_and_counts_a_corrupt_reading_as_c_mujoco_does():
    """The same faults in MJX (arrays indexed by the reading, inside the
    compiled loop) and in C MuJoCo, for the PD on the Kalman estimate at
    100 Hz behind the gate (it senses the readings in between): x read as
    1e6 at a control step (0.1 s), xd as 100 at a sensed reading (0.105 s),
    theta as NaN for 20 ms (0.2 s). Both count 22 corrupt readings, reject
    as many, and the robot stays at rest within 1 mm (one faulty episode
    each: the raw PD kicks by a saturated torque on the first)."""
    from vlwip_jax.control import estimation as est
    from vlwip_jax.control.gating import reading_gate, gated
    from vlwip_jax.control.pd import pd_speed_controller
    from vlwip_jax.model.state import upright_at_rest

    rest = upright_at_rest(P, x=0.3)
    controller = gated(est.kalman_filtered(pd_speed_controller(P, 0.0, period=1e-2), P,
                                           start_state=rest), reading_gate(P))
    faults = (ReadingFault(0.1, S.x, 1e6), ReadingFault(0.105, S.xd, 100.0),
              ReadingFault(0.2, S.theta, np.nan, 0.02))
    model = mujoco_model.make_scene(P, "flat", geometry=BOX)
    runs = {sim: run(controller, model, rest, 0.3, faults=faults)
            for sim, run in (("mjx", closed_loop.run_mjx), ("mujoco", closed_loop.run_mujoco))}
    for sim, ep in runs.items():
        assert int(ep.corrupted.sum()) == 22, sim
        assert int(ep.rejected.sum()) == 22, sim
        assert np.all(np.isfinite(ep.controls)), sim
        assert np.max(np.abs(ep.states[:, S.x] - rest[S.x])) < 1e-3, sim
    np.testing.assert_array_equal(runs["mjx"].corrupted, runs["mujoco"].corrupted)
    np.testing.assert_array_equal(runs["mjx"].rejected, runs["mujoco"].rejected)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["track", "mpc"])
def test_the_jump_survives_a_speed_outlier_inside_its_tolerance_in_flight(name, jump_t3_plan):
    """T3, one reading of ``xd = 4`` m/s in flight (1.15 s; the truth about
    2.1-2.2 m/s, inside the 3 m/s per-component tolerance): the centre of
    mass it implies leaves the ballistic line, so it is rejected (the one
    reading), and the pit is cleared, the goal reached. Before the
    centre-of-mass check it passed and both controllers failed (the MPC
    fell): docs/reliability.md."""
    from vlwip_jax.control.jump import jump_controller, jump_metrics
    from vlwip_jax.control.jump_mpc import jump_mpc_controller

    task = JumpTask()
    build = jump_controller if name == "track" else jump_mpc_controller
    controller = gate_readings(build(P, jump_t3_plan, period=CONTROL_PERIOD["mpc"], task=task),
                               P, EpisodeOptions())
    model = mujoco_model.make_scene(P, "pit", terrain=task.terrain(), geometry=BOX)
    ep = closed_loop.run_mujoco(controller, model, task.start_state(P), 3.0,
                                faults=(ReadingFault(1.15, S.xd, 4.0),))
    assert int(ep.corrupted.sum()) == 1 and int(ep.rejected.sum()) == 1
    assert int(ep.rejected[115]) == 1  # the corrupt reading's step
    assert jump_metrics(ep.states, P, task)["success"]
