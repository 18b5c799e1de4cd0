"""The tuning loop: a step lowers the loss on a fixed batch; a rerun resumes
from the checkpoint exactly; what is read back is checked; the box holds."""

import json

import numpy as np
import pytest

from vlwip_jax.model.params import VLWIPParams
from vlwip_jax.tuning import gains as gains_lib
from vlwip_jax.tuning.loop import load_checkpoint, optimizer, tune
from vlwip_jax.tuning.settings import TuneSettings, TuningError

# T4-like: flat ground, noisy readings, the hand-made plan (fast to compile)
SETTINGS = TuneSettings(task="noise", train_seeds=2, steps=2, episode=0.3, segment_steps=30,
                        levels=(0.05,), learning_rate=0.05)


def test_one_step_lowers_the_loss_on_a_fixed_batch(tmp_path, robot, plan):
    r = tune(SETTINGS, tmp_path, robot, plan, progress=None)
    assert len(r.history) == 2
    assert r.history[1]["loss"] < r.history[0]["loss"]
    assert r.history[0]["grad_norm"] > 0
    paper = gains_lib.gains_dict(gains_lib.gains_from(gains_lib.zero_theta()))
    assert {k: r.history[0][k] for k in paper} == pytest.approx(paper)  # starts at the paper's


def test_a_rerun_resumes_where_it_stopped(tmp_path, robot, plan):
    import dataclasses

    whole = tune(SETTINGS, tmp_path / "whole", robot, plan, progress=None)
    one = dataclasses.replace(SETTINGS, steps=1)
    tune(one, tmp_path / "split", robot, plan, progress=None)
    (tmp_path / "split" / "marker").write_text("")
    resumed = tune(SETTINGS, tmp_path / "split", robot, plan, progress=None)
    assert len(resumed.step_times) == 1  # only the missing step ran
    for k in whole.theta:
        np.testing.assert_allclose(resumed.theta[k], whole.theta[k], rtol=1e-12)
    assert [h["loss"] for h in resumed.history] == pytest.approx([h["loss"] for h in whole.history])
    # what is read back is what was written
    opt = optimizer(SETTINGS)
    template = (gains_lib.zero_theta(), opt.init(gains_lib.zero_theta()), gains_lib.zero_theta(),
                gains_lib.zero_theta())
    step, theta, _, best, best_loss, best_step = load_checkpoint(tmp_path / "split", template)
    assert step == 2 and best_step in (0, 1)
    for k in theta:
        np.testing.assert_allclose(theta[k], whole.theta[k], rtol=1e-12)


def test_a_corrupt_checkpoint_or_other_settings_are_refused(tmp_path, robot, plan):
    import dataclasses

    one = dataclasses.replace(SETTINGS, steps=1)
    tune(one, tmp_path, robot, plan, progress=None)
    with pytest.raises(TuningError, match="learning_rate"):
        tune(dataclasses.replace(one, learning_rate=0.2), tmp_path, robot, plan, progress=None)
    path = tmp_path / "checkpoint.npz"
    z = dict(np.load(path))
    z["leaf000"] = z["leaf000"] + 1.0
    np.savez(path, **z)
    with pytest.raises(TuningError, match="checksum"):
        tune(SETTINGS, tmp_path, robot, plan, progress=None)


def test_gains_stay_positive_and_inside_the_box():
    theta = {n: np.asarray(v) for n, v in zip(gains_lib.GAIN_NAMES, [-50, 50, 0, 1, -1, 3])}
    g = gains_lib.gains_dict(gains_lib.gains_from(gains_lib.project(theta, np.log(10.0))))
    paper = gains_lib.gains_dict(gains_lib.gains_from(gains_lib.zero_theta()))
    for n in g:
        assert paper[n] / 10 * (1 - 1e-12) <= g[n] <= paper[n] * 10 * (1 + 1e-12)
    assert g["kp_theta"] == pytest.approx(paper["kp_theta"] / 10)


@pytest.mark.parametrize("change, match", [
    (dict(steps=-1), "steps"), (dict(task="swamp"), "task"), (dict(train_seeds=0), "train_seeds"),
    (dict(learning_rate=float("nan")), "learning_rate"), (dict(controller="lqr"), "controller"),
    (dict(levels=(-0.1,)), "levels"), (dict(plant_inertia="rod"), "plant_inertia"),
    (dict(check_seeds=-1), "check_seeds"),
    (dict(check_seeds=10, check_first_seed=995), "check seeds 995..1004 overlap the training"),
    (dict(check_seeds=5, check_first_seed=18), "overlap the sweeps' test seeds 0..19"),
])
def test_bad_settings_are_named(change, match):
    import dataclasses

    with pytest.raises(TuningError, match=match):
        dataclasses.replace(SETTINGS, **change).validate()


def test_the_box_plant_is_the_mujoco_scenes_body_and_reaches_the_episode():
    from vlwip_jax.sim.mujoco_model import body_pitch_inertia
    from vlwip_jax.tuning.objective import episode_config

    robot = VLWIPParams()
    assert episode_config(SETTINGS, robot=robot).body_inertia == 0.0  # the default: the template
    box = TuneSettings(plant_inertia="box").validate()
    assert episode_config(box, robot=robot).body_inertia == body_pitch_inertia(robot) > 0


def test_task_defaults_and_overrides():
    from vlwip_jax.tuning.settings import TASK_DEFAULTS

    t5 = TuneSettings.for_task("terrain", steps=7, episode=None)
    assert t5.steps == 7 and t5.episode == TASK_DEFAULTS["terrain"]["episode"]
    assert t5.truncate_segments == TASK_DEFAULTS["terrain"]["truncate_segments"]
    t4 = TuneSettings.for_task("noise")
    assert t4.episode_clip == TASK_DEFAULTS["noise"]["episode_clip"] and t4.truncate_segments is None
    assert all(v > 0 for v in t4.resolved_levels())  # sigma 0 is not trained on
    m5 = TuneSettings.for_task("terrain", controller="mpc", steps=None).validate()
    assert m5.segment_steps * m5.mpc_period == pytest.approx(0.1)  # 0.1 s segments, as the PD's
    assert m5.truncate_segments == 3 and m5.episode_clip == 10.0 and m5.steps == 20
    m4 = TuneSettings.for_task("noise", controller="mpc").validate()
    assert m4.episode_clip == TASK_DEFAULTS["noise"]["episode_clip"] and m4.truncate_segments is None
    assert m4.episode == TASK_DEFAULTS["noise"]["episode"] and m5.episode == 2.0


def test_speed_term_prices_the_speed_error():
    import jax.numpy as jnp

    from vlwip_jax.tuning.episode import Record
    from vlwip_jax.tuning.losses import episode_loss

    z = jnp.zeros(())
    # 10 steps at xd = 1.5 m/s against the 1 m/s target: mean squared error 0.25
    rec = Record(jnp.zeros(10), z, jnp.asarray(15.0), jnp.asarray(22.5), z, z,
                 jnp.asarray(0), jnp.asarray(False), jnp.zeros(10), jnp.asarray(10), jnp.asarray(0))
    assert float(episode_loss("terrain", rec, 20.0)) == pytest.approx(0.0)
    assert float(episode_loss("terrain", rec, 20.0, speed_weight=2.0)) == pytest.approx(0.5)


@pytest.mark.slow
def test_one_mpc_step_lowers_the_loss_on_a_fixed_batch(tmp_path, robot):
    """``vlwip tune mpc``'s loop on T5 (two 0.3 s episodes, the MPC's tracking
    weights): the second step's loss is lower; what it writes is read back by
    the sweeps' ``mpc-tuned``."""
    from vlwip_jax.control.mpc import SPEED_TRACKING
    from vlwip_jax.tuning.controllers import read_tuned_weights
    from vlwip_jax.tuning.outputs import write_outputs

    settings = TuneSettings.for_task("terrain", controller="mpc", train_seeds=2, steps=2,
                                     episode=0.3, levels=(0.2,))
    r = tune(settings, tmp_path, robot, progress=None)
    assert r.history[0]["grad_norm"] > 0
    assert r.history[1]["loss"] < r.history[0]["loss"]
    assert {k: r.history[0][k] for k in SPEED_TRACKING.weights()} == pytest.approx(
        SPEED_TRACKING.weights())  # starts at the current MPC's
    write_outputs(tmp_path, settings, r, 1.0)
    params = json.loads((tmp_path / "params.json").read_text())
    assert params["default"] == SPEED_TRACKING.weights()
    assert read_tuned_weights(tmp_path, "terrain") == pytest.approx(params["tuned"])
    assert params["tuned"] != params["default"]


def _cliff(monkeypatch):
    """A stand-in objective with a cliff: the loss falls towards kp_theta's
    log-ratio 1, but past 0.3 every training episode falls (and the loss,
    like a task loss whose fall cost is still small, does not show it)."""
    import jax.numpy as jnp

    from vlwip_jax.tuning import loop
    from vlwip_jax.tuning.episode import Record

    def grad_fn(theta, batch):
        t = theta["kp_theta"]
        b = 4  # all four falling is beyond a fall count's noise (more than 0 + 2)
        fell = jnp.full((b,), t > 0.3)
        z = jnp.zeros(b)
        recs = Record(jnp.zeros((b, 10)), z, z, z, z, z, jnp.zeros(b, int), fell,
                      jnp.zeros((b, 10)), jnp.zeros(b, int), jnp.zeros(b, int))
        grads = {k: (2.0 * (v - 1.0) if k == "kp_theta" else jnp.zeros(())) for k, v in theta.items()}
        return ((t - 1.0) ** 2, recs), grads, jnp.zeros((), jnp.int32)

    monkeypatch.setattr(loop, "_grad_fn", lambda settings, robot, plan: grad_fn)
    import dataclasses
    return dataclasses.replace(SETTINGS, controller="pd", steps=8, learning_rate=0.2)


def test_a_step_that_adds_falls_is_refused_and_shrunk(tmp_path, robot, plan, monkeypatch):
    import io

    settings = _cliff(monkeypatch)
    lines = io.StringIO()
    r = tune(settings, tmp_path, robot, plan, progress=lines)
    refused = [h for h in r.history if h["refused"]]
    assert refused, "the cliff at 0.3 is reached with steps of 0.2"
    assert all(h["falls"] > 0 for h in refused)
    assert all(h["falls"] == 0 for h in r.history if not h["refused"])  # no accepted step falls
    kp = [np.log(h["kp_theta"] / r.history[0]["kp_theta"]) for h in r.history]
    for i, h in enumerate(r.history[:-1]):
        if h["refused"]:  # the next evaluation is halfway back to the last accepted one
            last = max(j for j in range(i) if not r.history[j]["refused"])
            assert kp[i + 1] == pytest.approx(0.5 * (kp[i] + kp[last]), abs=1e-9)
    assert 0.2 < float(r.best_theta["kp_theta"]) <= 0.3  # the best never falls
    assert "refused: falls 0 -> 4" in lines.getvalue()
    import csv  # history.csv says so too

    with open(tmp_path / "history.csv") as f:
        assert [int(float(row["refused"])) for row in csv.DictReader(f)] == [
            h["refused"] for h in r.history]


def test_a_resume_keeps_the_refusal_state(tmp_path, robot, plan, monkeypatch):
    import dataclasses

    settings = _cliff(monkeypatch)
    whole = tune(settings, tmp_path / "whole", robot, plan, progress=None)
    first = next(i for i, h in enumerate(whole.history) if h["refused"])
    tune(dataclasses.replace(settings, steps=first + 1), tmp_path / "split", robot, plan,
         progress=None)
    resumed = tune(settings, tmp_path / "split", robot, plan, progress=None)
    assert [h["kp_theta"] for h in resumed.history] == pytest.approx(
        [h["kp_theta"] for h in whole.history], rel=1e-12)
    assert [h["refused"] for h in resumed.history] == [h["refused"] for h in whole.history]


def test_refusal_rule():
    from vlwip_jax.tuning.loop import Accepted, refusal

    base = Accepted(falls=1, dropped=0)
    assert refusal(0.5, 0.1, 1, 0, base) is None
    assert refusal(0.5, 0.1, 0, 0, base) is None  # fewer falls: fine
    assert refusal(0.5, 0.1, 3, 0, base) is None  # 1 -> 3: within a count's noise (1 + 2)
    assert "falls 1 -> 4" in refusal(0.4, 0.1, 4, 0, base)  # a lower loss does not excuse it
    assert "non-finite" in refusal(0.5, 0.1, 1, 3, base)  # non-finite gradients: strict
    assert "not finite" in refusal(float("nan"), 0.1, 0, 0, base)
    assert "not finite" in refusal(0.5, float("inf"), 0, 0, base)
    assert refusal(0.5, 0.1, 5, 2, None) is None  # the start is the reference
    held = Accepted(falls=1, dropped=0, check_falls=9)
    assert refusal(0.4, 0.1, 1, 0, held, check_falls=15) is None  # 9 + 2 * 3
    assert "check falls 9 -> 16" in refusal(0.4, 0.1, 0, 0, held, check_falls=16)


def test_the_fall_margin_is_poisson_noise_and_does_not_ratchet():
    from vlwip_jax.tuning.loop import Accepted, more_falls

    assert [more_falls(k, 0) for k in range(4)] == [False, False, False, True]
    assert not more_falls(8, 4) and more_falls(9, 4)  # 4 + 2 * 2
    assert not more_falls(120, 100) and more_falls(121, 100)
    # accepted steps within the noise of each other keep the fewest as the bar
    acc = Accepted(falls=0, dropped=0, check_falls=1).after(2, 0, check_falls=3)
    assert acc == Accepted(falls=0, dropped=0, check_falls=1)
    assert Accepted(3, 1, 5).after(1, 0, 7) == Accepted(1, 0, 5)


def test_a_step_that_adds_falls_on_the_held_out_batch_is_refused(tmp_path, robot, plan,
                                                                   monkeypatch):
    """The training batch never falls; the held-out batch (run forward) falls
    past kp_theta's log-ratio 0.3: the check alone refuses those steps, and
    history.csv has its column."""
    import csv
    import dataclasses
    import io

    import jax.numpy as jnp

    from vlwip_jax.tuning import loop
    from vlwip_jax.tuning.episode import Record

    def records(t, b, fell):
        z = jnp.zeros(b)
        return Record(jnp.zeros((b, 10)), z, z, z, z, z, jnp.zeros(b, int),
                      jnp.full((b,), fell), jnp.zeros((b, 10)), jnp.zeros(b, int),
                      jnp.zeros(b, int))

    def grad_fn(theta, batch):
        t = theta["kp_theta"]
        grads = {k: (2.0 * (v - 1.0) if k == "kp_theta" else jnp.zeros(()))
                 for k, v in theta.items()}
        return ((t - 1.0) ** 2, records(t, 2, False)), grads, jnp.zeros((), jnp.int32)

    def objective(settings, robot, plan=None, config=None):
        def f(theta, batch):
            t = theta["kp_theta"]
            return (t - 1.0) ** 2, records(t, settings.check_seeds, t > 0.3)
        return f

    monkeypatch.setattr(loop, "_grad_fn", lambda settings, robot, plan: grad_fn)
    monkeypatch.setattr(loop, "objective", objective)
    settings = dataclasses.replace(SETTINGS, controller="pd", steps=8, learning_rate=0.2,
                                   check_seeds=3)
    lines = io.StringIO()
    r = tune(settings, tmp_path, robot, plan, progress=lines)
    refused = [h for h in r.history if h["refused"]]
    assert refused and all(h["check_falls"] == 3 and h["falls"] == 0 for h in refused)
    assert all(h["check_falls"] == 0 for h in r.history if not h["refused"])
    assert 0.2 < float(r.best_theta["kp_theta"]) <= 0.3
    assert "refused: check falls 0 -> 3" in lines.getvalue()
    assert "check falls 0/3" in lines.getvalue()
    with open(tmp_path / "history.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(float(row["check_falls"])) for row in rows] == [h["check_falls"]
                                                                 for h in r.history]
    # a resume keeps the held-out batch's reference
    whole = r.history
    first = next(i for i, h in enumerate(whole) if h["refused"])
    tune(dataclasses.replace(settings, steps=first + 1), tmp_path / "split", robot, plan,
         progress=None)
    resumed = tune(settings, tmp_path / "split", robot, plan, progress=None)
    assert [h["refused"] for h in resumed.history] == [h["refused"] for h in whole]
