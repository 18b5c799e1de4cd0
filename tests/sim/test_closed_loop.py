"""Closed loops in C MuJoCo and MJX (vlwip_jax.sim.closed_loop): T1 with MPC and
PD, MuJoCo's contact forces in the log and the figure, bad input.

The simulated robot has the real box inertia (the template's is a point mass).
"""

import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control.pd import pd_tracking_controller
from vlwip_jax.control.mpc import drive_plan, mpc_controller
from vlwip_jax.controller import Controller, ok_info
from vlwip_jax.model.params import default_params
from vlwip_jax.sim import mujoco_model as mm
from vlwip_jax.sim.closed_loop import (drive_success, goal_error, run_mjx, run_mujoco,
                                       substeps_of, write_outputs)
from vlwip_jax.tasks import DriveTask

P = default_params()
S0 = DriveTask().start_state(P)


@pytest.fixture(scope="module")
def flat():
    return mm.make_scene(P, "flat")


def _report(ep):
    f = ep.states[-1]
    print(f"{ep.sim}: final x {f[0]:.4f} theta {f[4]:.4f} xd {f[5]:.4f} thetad {f[9]:.4f}; "
          f"goal error {goal_error(f, 1.0):.4f}; fallbacks {int(ep.fallback.sum())}; "
          f"unconverged {int((~ep.converged).sum())}")


@pytest.mark.slow
def test_t1_mpc_mujoco_reaches_goal(flat):
    """MPC at 100 Hz, 5 s (T = 3 s, then balancing), noise-free: every step
    applies a plan converged to 1e-3 (no fallback), and the robot ends as
    close to the goal as the paper's PD tracking the T1 plan does (issue 16:
    within 5 mm; measured 2.8 mm, the PD 1.5 mm), upright and still."""
    c = mpc_controller("drive", P, period=0.01)
    ep = run_mujoco(c, flat, S0, 5.0)
    _report(ep)
    assert drive_success(ep.states[-1], 1.0)
    assert goal_error(ep.states[-1], 1.0) < 5e-3
    assert np.all(ep.converged)
    assert np.all(np.isfinite(ep.controls))
    assert np.all(np.abs(ep.controls) <= [P.tau_max, P.f_max])
    assert ep.fallback.sum() == 0
    assert ep.states.shape == (501, 10) and np.all(np.isfinite(ep.step_time))


def test_t1_pd_mujoco_reaches_goal(flat):
    """The paper's PD tracking the T1 plan at 1 kHz, 4 s: the same criteria."""
    t, X, U = drive_plan(P)
    c = pd_tracking_controller(P, t, X, U, period=0.001)
    ep = run_mujoco(c, flat, S0, 4.0)
    _report(ep)
    assert drive_success(ep.states[-1], 1.0)


def _hold(period=0.01):
    """Holds ``[0, m_b g]``: the upright robot at rest stays at rest."""
    u = jnp.asarray([0.0, float(P.m_b * P.g)])
    return Controller(init=lambda obs: (), step=lambda c, obs, t: (c, u, ok_info()),
                      period=period, name="hold")


def test_mujoco_episode_logs_contact_forces_and_plots_them(flat, tmp_path):
    """Standing still for 0.3 s: the wheel carries the total weight m_t g
    (MuJoCo's own contact force), nothing else touches, the wheel sinks a
    fraction of a millimetre; log.npz holds the forces and the figure shows
    its contact panels (an episode without forces, e.g. MJX, has none)."""
    ep = run_mujoco(_hold(), flat, S0, 0.3)
    S = ep.controls.shape[0]
    assert ep.wheel_force.shape == (S, 2) and ep.support_force.shape == (S, 2)
    assert ep.wheel_penetration.shape == (S,)
    weight = float(P.m_t * P.g)
    np.testing.assert_allclose(ep.wheel_force[5:, 1], weight, rtol=0.02)
    assert np.max(np.abs(ep.wheel_force[:, 0])) < 1e-3 * weight
    assert np.max(np.abs(ep.support_force)) == 0.0
    assert 0.0 < ep.wheel_penetration[-1] < 1e-3

    summary = {"controller": "hold"}
    write_outputs(tmp_path / "with", ep, P, summary, gif=False)
    log = np.load(tmp_path / "with" / "log.npz")
    np.testing.assert_array_equal(log["wheel_force"], ep.wheel_force)
    assert "wheel_penetration" in log and "support_force" in log
    no_forces = ep._replace(sim="mjx", wheel_force=None, support_force=None,
                            wheel_penetration=None)
    write_outputs(tmp_path / "without", no_forces, P, summary, gif=False)
    assert "wheel_force" not in np.load(tmp_path / "without" / "log.npz")

    from vlwip_jax import viz

    def contact_panels(episode_dir):
        log = dict(np.load(episode_dir / "log.npz"))
        gap = -log["wheel_penetration"] if "wheel_penetration" in log else None
        fig = viz.trajectory_figure({**log, "wheel_gap": gap}, P)
        return {ax.get_ylabel() for ax in fig.axes} & {
            "wheel force [N]", "support wheels force [N]", "wheel penetration [mm]"}

    assert len(contact_panels(tmp_path / "with")) == 3
    assert not contact_panels(tmp_path / "without")


def test_bad_input(flat):
    c = mpc_controller("drive", P, period=0.0105)
    with pytest.raises(ValueError, match="multiple"):
        substeps_of(flat, c.period)
    with pytest.raises(ValueError, match="state0"):
        run_mujoco(c, flat, np.zeros(6), 1.0)
    with pytest.raises(ValueError, match="duration"):
        run_mujoco(c, flat, S0, -1.0)
    with pytest.raises(TypeError, match="Controller"):
        run_mujoco(lambda s: s, flat, S0, 1.0)


@pytest.mark.slow
def test_t1_mpc_mjx_matches_mujoco(flat):
    """MJX closed loop (one jitted scan), 0.5 s of MPC: close to the C MuJoCo
    episode (same controller, same physics up to solver details).
    XLA compile of mjx.step + the MPC: about a minute on the 2-core CPU."""
    c = mpc_controller("drive", P, period=0.01)
    ep_x = run_mjx(c, flat, S0, 0.5)
    ep_c = run_mujoco(c, flat, S0, 0.5)
    _report(ep_x)
    _report(ep_c)
    assert ep_x.fallback.sum() == 0 and np.all(np.isfinite(ep_x.states))
    np.testing.assert_allclose(ep_x.states[:, [0, 3, 4]], ep_c.states[:, [0, 3, 4]], atol=5e-3)


@pytest.mark.slow
def test_t1_mpc_mjx_full(flat):
    """T1 with MPC in MJX, 4 s: reaches the goal."""
    c = mpc_controller("drive", P, period=0.01)
    ep = run_mjx(c, flat, S0, 4.0)
    _report(ep)
    assert drive_success(ep.states[-1], 1.0)


def test_settled_state_lets_the_robot_settle_into_its_contacts():
    """T2's start: put down at rest on the tube's support wheels with the leg's
    static force, the robot stays at theta0 (to the contact's sink), at rest,
    the leg where it was; a bad start state is refused."""
    import math

    from vlwip_jax.model.state import S
    from vlwip_jax.sim.closed_loop import settled_state
    from vlwip_jax.tasks import SwingUpTask

    task = SwingUpTask()
    model = mm.make_scene(P, "flat", geometry=mm.RobotGeometry(support_pitch=task.theta0))
    rest = task.start_state(P)
    rest[[S.xd, S.phid]] = 0.0
    hold = [0.0, float(P.m_b * P.g * math.cos(task.theta0))]
    s = settled_state(model, rest, hold, 0.3)
    assert abs(s[S.theta] - task.theta0) < 1e-3 and abs(s[S.z] - float(P.R_w)) < 1e-3
    assert abs(s[S.l] - rest[S.l]) < 1e-3 and np.max(np.abs(s[S.xd:])) < 1e-2
    with pytest.raises(ValueError, match="state0"):
        settled_state(model, np.zeros(9), hold, 0.3)
