"""``vlwip tune``: bad input is one line and exit 2; a tiny run writes its
files; ``pd-tuned`` in the sweeps reads them back."""

import json

import pytest

from vlwip_jax.cli import main
# imported before any capsys test: run_sweep binds its progress stream (sys.stderr) at import
from vlwip_jax.experiments import sweeps  # noqa: F401


@pytest.mark.parametrize("argv, needle", [
    (["tune", "pd", "--steps", "-3"], "steps"),
    (["tune", "pd", "--task", "swamp"], "swamp"),
    (["tune", "pd", "--train-seeds", "0"], "train_seeds"),
    (["tune", "lqr"], "lqr"),
    (["tune", "mpc", "--task", "swamp"], "swamp"),
    (["tune", "mpc", "--steps", "0"], "steps"),
    (["tune", "pd", "--episode", "-1"], "episode"),
    (["tune", "mpc", "--fall-threshold", "-0.2"], "fall_threshold"),
    (["tune", "pd", "--fall-weight", "nan"], "fall_weight"),
    (["tune", "pd", "--validate-seeds", "0"], "--validate-seeds"),
    (["tune", "mpc", "--task", "noise", "--check-seeds", "100", "--check-first-seed", "1000"],
     "check seeds 1000..1099 overlap the training"),
    (["tune", "pd", "--check-seeds", "-2"], "check_seeds"),
    (["tune", "pd", "--check-seeds", "50", "--validate-seeds", "5",
      "--validate-first-seed", "5010"], "overlap the check seeds 5000..5049"),
    (["tune", "pd", "--validate-seeds", "5", "--validate-first-seed", "1010"],
     "overlap the training seeds 1000..1031"),
    (["tune", "pd", "--validate-seeds", "30", "--validate-first-seed", "0"],
     "overlap the sweeps' test seeds 0..19"),
    (["tune", "pd", "--validate-seeds", "5", "--validate-levels", "0.1,-0.2"], "-0.2"),
])
def test_bad_input_is_refused_with_one_line(tmp_path, capsys, argv, needle):
    assert main(argv + ["--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and err[0].startswith("vlwip tune: error:")


def test_sweep_pd_tuned_needs_a_tuned_folder(tmp_path, capsys):
    assert main(["sweep", "terrain", "--controllers", "pd-tuned", "--trials", "1",
                 "--levels", "0.1", "--out", str(tmp_path / "s")]) == 2
    assert "--tuned" in capsys.readouterr().err
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "params.json").write_text(json.dumps(
        {"controller": "pd", "task": "noise", "tuned": {}}))
    assert main(["sweep", "terrain", "--controllers", "pd-tuned", "--trials", "1", "--levels",
                 "0.1", "--tuned", str(tmp_path / "t"), "--out", str(tmp_path / "s")]) == 2
    assert "'noise' task" in capsys.readouterr().err


def test_read_tuned_gains_checks_every_gain(tmp_path):
    from vlwip_jax.tuning.controllers import read_tuned_gains
    from vlwip_jax.tuning.settings import TuningError

    good = {"kp_theta": 20.0, "kd_theta": 3.0, "kp_f": 900.0, "kd_f": 90.0, "kp_x": 1.0, "kd_x": 1.5}
    (tmp_path / "params.json").write_text(json.dumps(
        {"controller": "pd", "task": "terrain", "tuned": good}))
    assert read_tuned_gains(tmp_path, "terrain").kp_theta == 20.0
    (tmp_path / "params.json").write_text(json.dumps(
        {"controller": "pd", "task": "terrain", "tuned": dict(good, kd_x=-1.0)}))
    with pytest.raises(TuningError, match="kd_x"):
        read_tuned_gains(tmp_path, "terrain")


def test_read_tuned_weights_checks_every_weight(tmp_path, capsys):
    from vlwip_jax.tasks import SpeedTracking
    from vlwip_jax.tuning.controllers import read_tuned_weights
    from vlwip_jax.tuning.settings import TuningError

    good = dict(SpeedTracking().weights(), q_thetad=2.0)
    (tmp_path / "params.json").write_text(json.dumps(
        {"controller": "mpc", "task": "terrain", "tuned": good}))
    assert read_tuned_weights(tmp_path, "terrain") == good
    with pytest.raises(TuningError, match="'terrain' task, not 'noise'"):
        read_tuned_weights(tmp_path, "noise")
    with pytest.raises(TuningError, match="not 'pd'"):
        from vlwip_jax.tuning.controllers import read_tuned_gains
        read_tuned_gains(tmp_path, "terrain")
    (tmp_path / "params.json").write_text(json.dumps(
        {"controller": "mpc", "task": "terrain", "tuned": dict(good, q_theta=0.0)}))
    with pytest.raises(TuningError, match="weight q_theta"):
        read_tuned_weights(tmp_path, "terrain")
    assert main(["sweep", "terrain", "--controllers", "mpc-tuned", "--trials", "1",
                 "--levels", "0.1", "--out", str(tmp_path / "s")]) == 2
    assert "--tuned" in capsys.readouterr().err


def test_sweep_runs_pd_tuned_beside_pd(tmp_path):
    """``params.json`` with the paper's gains: ``pd-tuned`` is ``pd`` exactly."""
    from vlwip_jax.tasks import PDGains
    from vlwip_jax.tuning.gains import gains_dict

    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "params.json").write_text(json.dumps(
        {"controller": "pd", "task": "terrain", "tuned": gains_dict(PDGains())}))
    assert main(["sweep", "terrain", "--controllers", "pd,pd-tuned", "--trials", "1", "--levels",
                 "0.1", "--episode", "0.2", "--no-figures", "--threads", "1",
                 "--tuned", str(tmp_path / "t"), "--out", str(tmp_path / "s")]) == 0
    res = json.loads((tmp_path / "s" / "summary.json").read_text())["results"]
    assert res["pd"]["0.1"]["mean_abs_thetad"]["mean"] > 0
    assert res["pd-tuned"]["0.1"] == res["pd"]["0.1"]


@pytest.mark.slow
def test_tune_writes_params_history_plot_summary_and_resumes(tmp_path, capsys):
    out = tmp_path / "t"
    argv = ["tune", "pd", "--task", "terrain", "--train-seeds", "2", "--steps", "2",
            "--episode", "0.1", "--out", str(out)]
    assert main(argv) == 0
    for name in ("params.json", "history.csv", "loss.png", "summary.json", "checkpoint.npz"):
        assert (out / name).exists(), name
    params = json.loads((out / "params.json").read_text())
    assert params["paper"]["kp_theta"] == 15.0 and set(params["tuned"]) == set(params["paper"])
    assert all(v > 0 for v in params["tuned"].values())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 2 and summary["best_loss"] <= summary["initial_loss"]
    err = capsys.readouterr().err
    assert err.count("tune terrain step") == 2  # one progress line per step
    assert main(argv[:7] + ["3", "--episode", "0.1", "--out", str(out)]) == 0
    assert "resuming at step 2" in capsys.readouterr().err
    third = json.loads((out / "summary.json").read_text())
    assert third["steps"] == 3 and third["steps_run_here"] == 1
    # a rerun with nothing left to do keeps the timing of the run that did the step
    assert main(argv[:7] + ["3", "--episode", "0.1", "--out", str(out)]) == 0
    again = json.loads((out / "summary.json").read_text())
    assert again["steps_run_here"] == 1 and again["wall_time_s"] == third["wall_time_s"]
