"""The `vlwip` command line: help, the simulate outputs, and bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vlwip_jax import default_params
from vlwip_jax.cli import DROP_HEIGHT, main

P = default_params()
DROP_DURATION = 0.3  # s: free fall from DROP_HEIGHT takes ~0.25 s, then ~50 ms on the ground


def console_script() -> list[str]:
    """The installed `vlwip` next to this interpreter, else `python -m`."""
    exe = Path(sys.executable).with_name("vlwip")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "vlwip_jax.cli"]


def test_help_exits_0_and_lists_simulate_and_plan():
    result = subprocess.run([*console_script(), "--help"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert "simulate" in result.stdout and "plan" in result.stdout


@pytest.fixture(scope="module")
def drop_run(tmp_path_factory):
    """One short `simulate --scenario drop` shared by the tests below."""
    out = tmp_path_factory.mktemp("drop")
    status = main(["simulate", "--scenario", "drop", "--duration", str(DROP_DURATION),
                   "--no-gif", "--out", str(out)])
    assert status == 0
    return out


def test_simulate_writes_npz_json_png_with_the_right_shapes(drop_run):
    n = round(DROP_DURATION / 1e-3)
    with np.load(drop_run / "trajectory.npz") as data:
        shapes = {k: data[k].shape for k in data.files}
    assert shapes["t"] == (n + 1,)
    assert shapes["states"] == (n + 1, 10)
    assert shapes["controls"] == (n, 2)
    assert shapes["wheel_force"] == (n, 2)
    assert shapes["wheel_gap"] == (n,)

    summary = json.loads((drop_run / "summary.json").read_text())
    assert summary["scenario"] == "drop"
    assert summary["params"] == P.as_dict()
    assert set(summary["final_state"]) == {"x", "z", "phi", "l", "theta",
                                           "xd", "zd", "phid", "ld", "thetad"}
    assert summary["max_penetration_m"] >= 0 and summary["sim_wall_time_s"] > 0

    with Image.open(drop_run / "trajectory.png") as png:
        assert png.format == "PNG" and png.width > 1000
    assert not (drop_run / "animation.gif").exists()  # --no-gif


def test_drop_ends_with_the_wheel_resting_on_the_ground(drop_run):
    with np.load(drop_run / "trajectory.npz") as data:
        states, gap, force = data["states"], data["wheel_gap"], data["wheel_force"]
    x, z, _, _, theta, _, zd = states[-1, :7]
    assert states[0, 1] == pytest.approx(P.R_w + DROP_HEIGHT)  # released in the air
    assert z == pytest.approx(P.R_w, abs=2e-3)  # landed: neither bouncing nor sunk
    assert abs(zd) < 0.05  # [m/s], at rest vertically
    assert abs(gap[-1]) < 1e-3
    assert -gap.min() < 5e-3  # the impact at ~2.3 m/s does not sink the wheel
    assert force[-1, 1] > P.m_w * P.g  # the ground carries the wheel and more
    assert abs(theta) < 0.01 and abs(x) < 1e-3  # dropped upright, stays upright
    summary = json.loads((drop_run / "summary.json").read_text())
    assert summary["final_state"]["z"] == pytest.approx(z)


@pytest.mark.slow
def test_plan_jump_converges_from_the_naive_guess_and_writes_gif(tmp_path):
    out = tmp_path / "jump"
    assert main(["plan", "jump", "--out", str(out)]) == 0
    with np.load(out / "plan.npz") as data:
        arrays = {k: data[k] for k in data.files}
    assert arrays["states"].shape == (101, 10) and arrays["controls"].shape == (100, 2)
    assert arrays["phase"].tolist() == [0] * 40 + [1] * 20 + [2] * 40
    assert np.all(arrays["forces"][40:60] == 0.0)  # lambda = 0 in flight
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True and summary["max_violation"] < 1e-4
    assert summary["horizon_s"] == pytest.approx(2.3)
    assert summary["defect_max"] < 2e-3 and summary["com_flight_error"] < 1e-4
    assert summary["continuation"]["solves"] >= 2
    assert abs(summary["final_state"]["x"] - 2.5) < 1e-4
    with Image.open(out / "plan.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames > 10


@pytest.mark.parametrize("args, named", [
    (["--duration", "-1"], "-1"),
    (["--scenario", "moon"], "moon"),
    (["--dt", "fast"], "fast"),
    (["--param", "mu=-0.5"], "mu"),
    (["--param", "wings=2"], "wings"),
])
def test_bad_input_exits_2_with_a_message_naming_it(args, named, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["simulate", *args, "--no-gif", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    assert named in err and "error" in err
    assert "Traceback" not in err
    assert not out.exists()  # failed before writing anything


# -- plan ------------------------------------------------------------------------

PLAN_INTERVALS = 50


@pytest.fixture(scope="module")
def drive_plan(tmp_path_factory):
    """One `plan drive --intervals 50 --no-gif` shared by the tests below."""
    out = tmp_path_factory.mktemp("plan_drive")
    status = main(["plan", "drive", "--intervals", str(PLAN_INTERVALS), "--no-gif",
                   "--out", str(out)])
    return status, out


def test_plan_drive_converges_and_writes_npz_json_png(drive_plan):
    status, out = drive_plan
    assert status == 0
    n = PLAN_INTERVALS
    with np.load(out / "plan.npz") as data:
        arrays = {k: data[k] for k in data.files}
    assert arrays["t"].shape == (n + 1,)
    assert arrays["states"].shape == (n + 1, 10)
    assert arrays["controls"].shape == (n, 2)
    assert arrays["forces"].shape == (n, 2)
    assert arrays["phase"].shape == (n,) and np.all(arrays["phase"] == 0)
    assert arrays["t"][-1] == pytest.approx(3.0)  # DriveTask().horizon
    x_end = arrays["states"][-1, 0]
    assert abs(x_end - 1.0) < 1e-3  # DriveTask().x_goal
    assert np.allclose(arrays["states"][:, 1], P.R_w)  # lifted: the wheel on the ground
    assert np.all(arrays["forces"][:, 1] > 0)  # the ground pushes

    summary = json.loads((out / "summary.json").read_text())
    assert summary["task"] == "drive"
    assert summary["converged"] is True and summary["status"] == "CONVERGED"
    assert summary["max_violation"] < 1e-4
    assert summary["iterations"]["outer"] >= 1 and summary["iterations"]["inner"] >= 1
    assert summary["solve_time_s"] > 0 and summary["compile_time_s"] >= 0
    assert summary["horizon_s"] == pytest.approx(3.0)
    assert summary["time_optimized"] is False
    assert summary["defect_max"] < 1e-2 and summary["com_flight_error"] == 0.0
    assert summary["params"] == P.as_dict()

    with Image.open(out / "plan.png") as png:
        assert png.format == "PNG" and png.width > 1000
    assert not (out / "plan.gif").exists()  # --no-gif


@pytest.mark.parametrize("args, named", [
    (["jump", "--gap-start", "1.5", "--gap-end", "1.0"], "1.5"),
    (["drive", "--horizon", "0"], "0"),
    (["drive", "--x-goal", "1000"], "1000"),
    (["swingup", "--x-goal", "1"], "x-goal"),
    (["swingup"], "tau_max = 10"),  # T2 is infeasible with the task's numbers
    (["jump", "--optimize-time", "--x-goal", "1.2"], "1.2"),
    (["drive", "--optimize-time"], "optimize-time"),
    (["fly"], "fly"),
])
def test_plan_infeasible_request_exits_2_naming_the_value(args, named, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["plan", *args, "--no-gif", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    assert named in err and "error" in err
    assert "Traceback" not in err
    assert not out.exists()  # failed before writing anything
