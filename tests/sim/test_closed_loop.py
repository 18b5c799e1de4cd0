"""Closed loops in C MuJoCo and MJX (vlwip_jax.sim.closed_loop): T1 with MPC and PD.

The simulated robot has the real box inertia (the template's is a point mass).
"""

import numpy as np
import pytest

from vlwip_jax.control.pd import pd_tracking_controller
from vlwip_jax.control.mpc import drive_plan, mpc_controller
from vlwip_jax.model.params import default_params
from vlwip_jax.sim import mujoco_model as mm
from vlwip_jax.sim.closed_loop import (drive_success, goal_error, run_mjx, run_mujoco,
                                       substeps_of)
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


def test_t1_mpc_mujoco_reaches_goal(flat):
    """MPC at 100 Hz, 4 s (T = 3 s, then balancing): within 5 cm, upright, still."""
    c = mpc_controller("drive", P, period=0.01)
    ep = run_mujoco(c, flat, S0, 4.0)
    _report(ep)
    assert drive_success(ep.states[-1], 1.0)
    assert np.all(np.isfinite(ep.controls))
    assert np.all(np.abs(ep.controls) <= [P.tau_max, P.f_max])
    assert ep.fallback.sum() == 0
    assert ep.states.shape == (401, 10) and np.all(np.isfinite(ep.step_time))


def test_t1_pd_mujoco_reaches_goal(flat):
    """The paper's PD tracking the T1 plan at 1 kHz, 4 s: the same criteria."""
    t, X, U = drive_plan(P)
    c = pd_tracking_controller(P, t, X, U, period=0.001)
    ep = run_mujoco(c, flat, S0, 4.0)
    _report(ep)
    assert drive_success(ep.states[-1], 1.0)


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


def test_cli_mpc_drive_goal_design_with_noise(tmp_path):
    """``vlwip mpc drive --design goal --sigma 0.2``: T4's MPC (the sweep's)
    with its Kalman filter fed every reading, 0.3 s (goal not reached: exit
    3); the summary says which design and estimator ran; it stays upright."""
    import json

    from vlwip_jax.cli import main

    out = tmp_path / "goal"
    assert main(["mpc", "drive", "--design", "goal", "--sigma", "0.2", "--duration", "0.3",
                 "--no-gif", "--out", str(out)]) == 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["design"] == "goal" and summary["estimator"] == "kalman"
    assert summary["fallbacks"] == 0
    log = np.load(out / "log.npz")
    assert np.max(np.abs(log["states"][:, 4])) < 0.3
    # the readings are noisy (sigma 0.2 on every component)
    assert 0.1 < np.std(log["observations"][:, 4] - log["states"][:-1, 4]) < 0.3


def test_cli_mpc_writes_outputs(tmp_path, capsys):
    """``vlwip mpc drive --controller pd``: a 0.3 s episode (goal not reached:
    exit 3) writes the log, the summary and the plot; swingup is not
    available and jump has no PD (exit 2). (PD: it shares the T1 plan's compilation with the PD
    test; the MPC path of the runner is covered above.)"""
    import json

    from vlwip_jax.cli import main

    out = tmp_path / "mpc"
    assert main(["mpc", "drive", "--controller", "pd", "--duration", "0.3", "--no-gif",
                 "--out", str(out)]) == 3
    log = np.load(out / "log.npz")
    assert log["states"].shape == (301, 10) and log["controls"].shape == (300, 2)
    assert log["observations"].shape == (300, 10) and log["t"].shape == (301,)
    summary = json.loads((out / "summary.json").read_text())
    for key in ("success", "final_state", "goal_error", "rate_hz_mean", "rate_hz_std",
                "rate_hz_p05", "fallbacks", "sim", "controller"):
        assert key in summary
    assert summary["success"] is False and summary["controller"] == "pd"
    assert summary["sim"] == "mujoco" and summary["rate_hz_mean"] > 0
    assert (out / "closed_loop.png").stat().st_size > 0
    assert main(["mpc", "swingup", "--out", str(tmp_path / "swingup")]) == 2
    assert "not available" in capsys.readouterr().err
    # jump: the MPC or the plan tracker (tests/control/test_jump_*.py run them), no PD
    assert main(["mpc", "jump", "--controller", "pd", "--out", str(tmp_path / "jump")]) == 2
    assert "PD baseline is defined for the drive" in capsys.readouterr().err
    assert main(["mpc", "drive", "--controller", "track", "--out", str(tmp_path / "t")]) == 2
    assert "jump only" in capsys.readouterr().err
    assert main(["mpc", "drive", "--period", "0.0015", "--out", str(tmp_path / "x")]) == 2
