"""Pushes on the body: the external-force hook of the C MuJoCo closed loop,
the limit search and the result store of :mod:`vlwip_jax.experiments.robustness`,
and (slow) the drive MPC surviving 150 N both ways."""

import json

import numpy as np
import pytest

from vlwip_jax.controller import Controller, ok_info
from vlwip_jax.experiments.robustness import ResultStore, bisect_limit
from vlwip_jax.model.params import default_params
from vlwip_jax.sim import closed_loop, mujoco_model
from vlwip_jax.tasks import DriveTask

P = default_params()


def test_push_wrench_acts_only_in_its_window():
    push = closed_loop.Push(1.0, 0.05, (150.0, -20.0))
    assert np.all(push.wrench(0.999) == 0) and np.all(push.wrench(1.05) == 0)
    for t in (1.0, 1.02, 1.049):
        np.testing.assert_array_equal(push.wrench(t), [150.0, 0, -20.0, 0, 0, 0])


def test_a_push_changes_the_body_momentum_by_its_impulse():
    """Zero torque, the leg held: 50 ms of 100 N in x on the body of the
    robot standing on frictionless ground change the total horizontal
    momentum by the impulse, 5 N s (nothing else pushes horizontally)."""
    robot = P.replace(mu=1e-9)
    hold = np.array([0.0, float(P.m_b * P.g)])
    c = Controller(init=lambda obs0: (), step=lambda s, obs, t: (s, hold, ok_info()),
                   period=0.01, name="hold")
    scene = mujoco_model.make_scene(robot, "flat")
    ep = closed_loop.run_mujoco(c, scene, DriveTask().start_state(robot), 0.2,
                                push=closed_loop.Push(0.05, 0.05, (100.0, 0.0)))
    s = ep.states[-1]
    x_b_dot = s[5] + s[8] * np.sin(s[4]) + s[3] * np.cos(s[4]) * s[9]
    momentum = float(P.m_w) * s[5] + float(P.m_b) * x_b_dot
    assert momentum == pytest.approx(5.0, rel=0.02)


def test_a_bad_push_is_refused_in_one_line():
    c = Controller(init=lambda obs0: (), step=lambda s, obs, t: (s, np.zeros(2), ok_info()),
                   period=0.01, name="zero")
    scene = mujoco_model.make_scene(P, "flat")
    x0 = DriveTask().start_state(P)
    with pytest.raises(ValueError, match="push force"):
        closed_loop.run_mujoco(c, scene, x0, 0.02, push=closed_loop.Push(0.0, 0.05, (np.nan, 0)))
    with pytest.raises(ValueError, match="duration"):
        closed_loop.run_mujoco(c, scene, x0, 0.02, push=closed_loop.Push(0.0, 0.0, (1.0, 0)))
    with pytest.raises(ValueError, match="body 'nose'"):
        closed_loop.run_mujoco(c, scene, x0, 0.02,
                               push=closed_loop.Push(0.0, 0.05, (1.0, 0), body="nose"))


@pytest.mark.parametrize("threshold", [0.0, 37.0, 123.4, 399.0])
def test_bisect_limit_brackets_the_threshold(threshold):
    calls = []

    def survives(F):
        calls.append(F)
        return F < threshold

    ok, bad = bisect_limit(survives, 400.0, 5.0)
    assert ok <= threshold <= bad and bad - ok <= 5.0
    assert len(calls) <= 8
    assert bisect_limit(lambda F: True, 400.0, 5.0) == (400.0, float("inf"))


def test_result_store_reads_back_and_drops_a_cut_line(tmp_path):
    path = tmp_path / "results.jsonl"
    store = ResultStore(path)
    store.add({"key": "a", "success": True})
    store.add({"key": "b", "success": False})
    with path.open("a") as f:
        f.write('{"key": "c", "succ')  # killed mid-row
    again = ResultStore(path)
    assert set(again.rows) == {"a", "b"} and again.get("b")["success"] is False
    again.add({"key": "c", "success": True})
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert [r["key"] for r in rows] == ["a", "b", "c"]


@pytest.mark.slow
def test_drive_mpc_survives_150_newton_both_ways():
    """C MuJoCo, box body, the default T1 MPC (100 Hz): a 50 ms push of
    +-150 N on the body while it accelerates (t = 0.5 and 1.0 s), and it
    still stops at the goal, upright and still, by the end of the 5 s
    episode (issue 14's target; before: +84 N at 0.5 s and +100 N at 1.0 s
    made it fall). Where it is still short of 150 N (1.5-2 s):
    docs/reliability.md."""
    from vlwip_jax.experiments.robustness import build_benches, run_case

    bench = build_benches(["drive-mpc"], P)["drive-mpc"]
    for t in (0.5, 1.0):
        for F in (150.0, -150.0):
            out = run_case(bench, P, closed_loop.Push(t, 0.05, (F, 0.0)))
            print(f"\npush {F:+.0f} N at {t} s: {out}")
            assert out["success"] and not out["fell"], (t, F, out)


def test_push_table_shows_both_directions():
    from vlwip_jax.experiments.robustness import push_markdown

    limits = [{"controller": "drive-mpc", "t": 1.0, "sign": 1.0, "survived": 150.0,
               "failed": 156.25},
              {"controller": "drive-mpc", "t": 1.0, "sign": -1.0, "survived": 400.0,
               "failed": float("inf")}]
    assert "| drive-mpc | 1 | 150 / 156 | 400 / > 400 |" in push_markdown(limits)
