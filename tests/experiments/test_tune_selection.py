"""Choosing a tuning's step in C MuJoCo: the rule, the refusals, and a tiny
validation in which a step that falls loses to the untuned gains."""

import json
import math

import pytest

from vlwip_jax.experiments import tune_selection as sel
from vlwip_jax.experiments.sweep_store import SweepError
from vlwip_jax.tuning.gains import GAIN_NAMES, gains_dict
from vlwip_jax.tasks import PDGains
from vlwip_jax.tuning.settings import TuneSettings


def _cand(step, falls, mean):
    return sel.Candidate(step, {}, falls, 10, mean, {})


def test_choose_prefers_fewer_falls_then_lower_mean_then_earlier_step():
    assert sel.choose([_cand(0, 1, 0.1), _cand(1, 0, 0.5)]).step == 1
    assert sel.choose([_cand(0, 0, 0.3), _cand(1, 0, 0.2), _cand(2, 0, 0.25)]).step == 1
    assert sel.choose([_cand(0, 0, math.nan), _cand(1, 0, 9.0)]).step == 1
    assert sel.choose([_cand(3, 0, 0.2), _cand(5, 0, 0.2)]).step == 3
    with pytest.raises(SweepError, match="no accepted step"):
        sel.choose([])


def test_accepted_steps_skip_refused_rows():
    rows = [dict(step=0, refused=0.0, a=1.0, b=2.0), dict(step=1, refused=1.0, a=5.0, b=5.0),
            dict(step=2, refused=0.0, a=1.5, b=2.5)]
    assert sel.accepted_steps(rows, ("a", "b")) == [(0, {"a": 1.0, "b": 2.0}),
                                                   (2, {"a": 1.5, "b": 2.5})]


def test_score_weights_levels_by_their_episodes():
    summary = {"results": {"pd-tuned": {
        "0.1": {"m": {"mean": 1.0, "n": 3}, "terminated": 0},
        "0.3": {"m": {"mean": 2.0, "n": 1}, "terminated": 1}}}}
    falls, n, mean, per_level = sel.score(summary, "pd-tuned", "m")
    assert (falls, n) == (1, 4) and mean == pytest.approx(1.25)
    assert per_level == {"0.1": (1.0, 0), "0.3": (2.0, 1)}


@pytest.mark.parametrize("first, seeds, needle", [
    (1010, 5, "overlap the training seeds 1000..1031"),
    (990, 20, "overlap the training"),
    (15, 10, "overlap the sweeps' test seeds 0..19"),
    (2000, 0, "positive integer, got 0"),
    (-1, 3, "got -1"),
])
def test_check_request_refuses_seeds_that_are_not_held_out(first, seeds, needle):
    with pytest.raises(SweepError, match=needle):
        sel.check_request(TuneSettings(), first, seeds)


def test_a_step_that_falls_in_mujoco_is_not_chosen(tmp_path):
    """Step 3 (the pitch loop cut 100-fold) has the lowest training loss but
    falls in C MuJoCo; the untuned gains (step 0) are chosen, and
    ``params.json`` takes them."""
    settings = TuneSettings(task="terrain", train_seeds=4)
    paper = gains_dict(PDGains())
    limp = dict(paper, kp_theta=paper["kp_theta"] / 100, kd_theta=paper["kd_theta"] / 100)
    history = [dict(step=0, loss=1.0, falls=0, refused=0, **paper),
               dict(step=1, loss=9.0, falls=3, refused=1, **dict(paper, kp_f=1.0)),
               dict(step=3, loss=0.5, falls=0, refused=0, **limp)]
    (tmp_path / "params.json").write_text(json.dumps(
        {"controller": "pd", "task": "terrain", "tuned": limp, "best_step": 3}))
    v = sel.validate_tuning(tmp_path, settings, history, seeds=2, levels=(0.1,), progress=None)
    by_step = {c["step"]: c for c in v["candidates"]}
    assert sorted(by_step) == [0, 3]  # the refused row is no candidate
    assert by_step[3]["falls"] == 2 and by_step[0]["falls"] == 0
    assert by_step[0]["episodes"] == 2 and v["seeds"] == [2000, 2001]
    assert v["chosen_step"] == 0 and v["best_train_step"] == 3
    written = json.loads((tmp_path / "params.json").read_text())
    assert written["tuned"] == paper and written["selected_step"] == 0
    assert all(written["log_ratio"][n] == pytest.approx(0.0) for n in GAIN_NAMES)
    assert json.loads((tmp_path / sel.VALIDATION_FILE).read_text()) == json.loads(json.dumps(v))
    # another tuning in the same folder (--fresh): step 3 now holds other gains,
    # and its sweep is run again, not resumed from the limp gains' chunks
    history[2] = dict(history[2], **dict(paper, kp_x=1.0))
    again = sel.validate_tuning(tmp_path, settings, history, seeds=2, levels=(0.1,), progress=None)
    assert {c["step"]: c["falls"] for c in again["candidates"]} == {0: 0, 3: 0}
