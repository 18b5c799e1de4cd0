"""``vlwip mpc``: one closed-loop episode from the command line (C MuJoCo),
its outputs and its refusals."""

import json

import numpy as np

from vlwip_jax.cli import main


def test_cli_mpc_drive_goal_design_with_noise(tmp_path):
    """``vlwip mpc drive --design goal --sigma 0.2``: T4's MPC (the sweep's)
    with its Kalman filter fed every reading, 0.3 s (goal not reached: exit
    3); the summary says which design and estimator ran; it stays upright."""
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
    exit 3) writes the log, the summary and the plot; swingup and jump have
    no PD (exit 2). (PD: it shares the T1 plan's
    compilation with tests/sim/test_closed_loop.py; the MPC path of the
    runner is covered above.)"""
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
    assert main(["mpc", "swingup", "--controller", "pd", "--out",
                 str(tmp_path / "swingup")]) == 2
    assert "PD baseline is defined for the drive" in capsys.readouterr().err
    # jump: the MPC or the plan tracker (tests/control/test_jump*.py run them), no PD
    assert main(["mpc", "jump", "--controller", "pd", "--out", str(tmp_path / "jump")]) == 2
    assert "PD baseline is defined for the drive" in capsys.readouterr().err
    assert main(["mpc", "drive", "--controller", "track", "--out", str(tmp_path / "t")]) == 2
    assert "jump and swingup only" in capsys.readouterr().err
    assert main(["mpc", "drive", "--period", "0.0015", "--out", str(tmp_path / "x")]) == 2
