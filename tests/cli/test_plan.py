"""`vlwip plan`: the outputs of a converged plan, and infeasible requests."""

import json

import numpy as np
import pytest
from PIL import Image

from vlwip_jax import default_params
from vlwip_jax.cli import main

P = default_params()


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
    assert summary["continuation"] == {"solver": "shooting", "solves": 1, "failures": 0}
    assert abs(summary["final_state"]["x"] - 2.5) < 1e-4
    with Image.open(out / "plan.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames > 10


@pytest.mark.slow
def test_plan_jump_by_the_continuation_walk(tmp_path):
    """``--solver continuation``: the walk alone (several solves); the plan
    passes the same checks as the one shooting solve's."""
    out = tmp_path / "jump_walk"
    assert main(["plan", "jump", "--solver", "continuation", "--no-gif", "--out",
                 str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True and summary["max_violation"] < 1e-4
    assert summary["continuation"]["solver"] == "continuation"
    assert summary["continuation"]["solves"] >= 2
    assert summary["defect_max"] < 2e-3 and summary["com_flight_error"] < 1e-4
    assert abs(summary["final_state"]["x"] - 2.5) < 1e-4


@pytest.mark.slow
def test_plan_jump_optimize_time_converges_and_plans_at_the_best_timing(tmp_path):
    """``--optimize-time``: the descent on T stops on its gradient test, the
    final plan is solved at the best visit's timing (warm, one solve) and
    passes the checks; the history is in summary.json, the plot written."""
    out = tmp_path / "timing"
    assert main(["plan", "jump", "--optimize-time", "--no-gif", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    timing = summary["timing"]
    assert timing["mode"] == "total" and timing["converged"] is True
    assert timing["stop"] in ("gradient", "step") and timing["projected_gradient"] < 1e-3
    best = timing["history"][timing["best_index"]]
    assert best["converged"] and best["accepted"]
    assert abs(summary["horizon_s"] - best["horizon"]) < 1e-9
    assert summary["converged"] is True and abs(summary["cost"] - best["cost"]) < 1e-6
    assert summary["cost"] < timing["history"][0]["cost"]  # below the 2.3 s plan's
    assert summary["continuation"]["solves"] == 1
    assert summary["defect_max"] < 2e-3 and summary["com_flight_error"] < 1e-4
    assert (out / "timing.png").stat().st_size > 0


PLAN_INTERVALS = 50


@pytest.fixture(scope="module")
def drive_plan(tmp_path_factory):
    """One `plan drive --intervals 50 --no-gif` shared by the tests below."""
    out = tmp_path_factory.mktemp("plan_drive")
    status = main(["plan", "drive", "--intervals", str(PLAN_INTERVALS), "--no-gif",
                   "--out", str(out)])
    return status, out


@pytest.mark.slow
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
    (["swingup", "--theta0", "-1.5707963"], "tau_max = 10"),  # the paper's start: infeasible
    (["swingup", "--liftoff-time", "0.6"], "outside the window"),
    (["drive", "--liftoff-time", "0.2"], "swingup task only"),
    (["jump", "--optimize-time", "--x-goal", "1.2"], "1.2"),
    (["drive", "--optimize-time"], "optimize-time"),
    (["fly"], "fly"),
    (["jump", "--step-height", "0.2"], "--contact-implicit"),
    (["jump", "--contact-implicit", "--step-height", "0.2", "--gap-end", "2"], "replaces"),
    (["drive", "--contact-implicit"], "jump task only"),
    (["jump", "--landing-margin", "0.1"], "--contact-implicit"),
    (["jump", "--gentle-first"], "--contact-implicit"),
    (["jump", "--contact-sweeps", "4"], "--contact-implicit"),
    (["jump", "--contact-implicit", "--contact-sweeps", "0"], "0"),
    (["jump", "--contact-implicit", "--step-height", "0.2", "--landing-rise", "0.02"],
     "--landing-rise"),
    (["jump", "--contact-implicit", "--landing-margin", "1.2"], "--landing-margin"),
])
def test_plan_infeasible_request_exits_2_naming_the_value(args, named, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["plan", *args, "--no-gif", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    assert named in err and "error" in err
    assert "Traceback" not in err
    assert not out.exists()  # failed before writing anything


def test_plan_refuses_an_unwritable_out_before_solving(tmp_path, capsys):
    """--out below a file: exit 2 at once (no solve), nothing created."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    status = main(["plan", "drive", "--no-gif", "--out", str(blocker / "plan")])
    err = capsys.readouterr().err
    assert status == 2 and "error" in err and "not a folder" in err
    assert "Traceback" not in err and blocker.is_file()
