"""`vlwip simulate`: the outputs of a short drop, and bad input."""

import json

import numpy as np
import pytest
from PIL import Image

from vlwip_jax import default_params
from vlwip_jax.cli import main
from vlwip_jax.experiments.scenarios import DROP_HEIGHT

P = default_params()
DROP_DURATION = 0.3  # s: free fall from DROP_HEIGHT takes ~0.25 s, then ~50 ms on the ground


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
