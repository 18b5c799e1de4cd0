"""The robustness sweeps (vlwip_jax.experiments.sweeps):
bad input, outputs, resume after an interruption, sharded == unsharded.

Small sweeps on the C MuJoCo path (short episodes, two levels, two or three
trials). T4 uses a synthetic plan written to the plan cache (the real T1
solve takes about a minute).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from vlwip_jax import default_params
from vlwip_jax.experiments import sweep_store as store
from vlwip_jax.experiments import sweeps as sw

P = default_params()
REPO = Path(__file__).resolve().parents[2]


def _tiny(kind="terrain", **kw):
    args = dict(levels=(0.0, 0.3), trials=3, episode=0.15, chunk_size=2, physics="rollout")
    args.update(kw)
    return sw.make_config(kind, **args)


def _fake_plan(out: Path, config) -> None:
    """A hold-still plan (the start state, u = [0, m_b g]) in the T1 plan cache."""
    from vlwip_jax.tasks import DriveTask

    task = DriveTask()
    key = json.dumps({"params": config.params.as_dict(), "task": __import__("dataclasses").asdict(task)},
                     sort_keys=True)
    t = np.arange(task.intervals + 1) * task.horizon / task.intervals
    states = np.tile(task.start_state(config.params), (task.intervals + 1, 1))
    controls = np.tile([0.0, float(P.m_b * P.g)], (task.intervals, 1))
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / "plan_t1.npz", t=t, states=states, controls=controls, key=key)


def _rows(out: Path):
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="wind"), "kind"),
    (dict(trials=-1), "trials"),
    (dict(trials=0), "trials"),
    (dict(trials=2.5), "trials"),
    (dict(kind="noise", levels=(0.1, -0.2)), "sigma"),
    (dict(levels=(-0.1,)), "height"),
    (dict(levels=()), "level"),
    (dict(chunk_size=0), "chunk_size"),
    (dict(physics="gpu"), "physics"),
    (dict(episode=0.0), "episode"),
])
def test_bad_input_is_refused(kwargs, match):
    kind = kwargs.pop("kind", "terrain")
    with pytest.raises(sw.SweepError, match=match):
        sw.make_config(kind, **kwargs)


def test_unknown_and_missing_controllers_are_refused(tmp_path):
    config = _tiny()
    with pytest.raises(sw.SweepError, match="unknown controller"):
        sw.run_sweep(config, ["lqr"], tmp_path)
    try:
        from vlwip_jax.control import mpc  # noqa: F401
        has_factory = hasattr(mpc, "sweep_controller")
    except ImportError:
        has_factory = False
    if not has_factory:
        with pytest.raises(sw.SweepError, match="mpc"):
            sw.run_sweep(config, ["pd", "mpc"], tmp_path / "m")
        assert not list((tmp_path / "m" / "chunks").glob("*.csv"))  # refused before any work


def test_terrain_sweep_resumes_after_interruption(tmp_path):
    """Interrupted after its first chunk, a rerun with the same arguments
    finishes; every episode is in results.csv exactly once, with the numbers of
    an uninterrupted run."""
    config = _tiny()

    class Stop(Exception):
        pass

    def stop(name, index):
        raise Stop

    with pytest.raises(Stop):
        sw.run_sweep(config, ["pd"], tmp_path / "a", progress=None, on_chunk=stop, figures=False)
    assert len(_rows(tmp_path / "a")) == 2  # the first chunk is on disk
    first = (tmp_path / "a" / "chunks" / "pd-00000.csv").read_text()
    summary = sw.run_sweep(config, ["pd"], tmp_path / "a", progress=None)
    assert (tmp_path / "a" / "chunks" / "pd-00000.csv").read_text() == first  # not rerun
    assert summary["episodes_run"] == 4
    rows = _rows(tmp_path / "a")
    keys = [(r["controller"], float(r["level"]), int(r["seed"])) for r in rows]
    assert sorted(keys) == sorted({("pd", lv, s) for lv in config.levels for s in (0, 1, 2)})
    assert len(keys) == len(set(keys)) == 6
    sw.run_sweep(config, ["pd"], tmp_path / "b", progress=None, figures=False)
    assert _rows(tmp_path / "b") == rows
    # outputs
    for name in ("summary.json", "fig9_terrain.png", "fig10_terrains.png", "config.json"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    entry = s["results"]["pd"]["0.3"]
    assert set(entry) == {"mean_abs_thetad", "duration", "distance", "terminated"}
    assert entry["duration"] == {"mean": pytest.approx(0.15), "std": pytest.approx(0.0), "n": 3}
    assert s["physics"] == "rollout" and s["backend"] == jax.default_backend()
    # other arguments in the same folder are refused
    with pytest.raises(sw.SweepError, match="other arguments"):
        sw.run_sweep(_tiny(trials=4), ["pd"], tmp_path / "a", progress=None)


@pytest.mark.parametrize("damage", ["cut at a row", "cut mid-row", "emptied", "garbage",
                                    "another chunk"])
def test_a_damaged_chunk_is_named_and_recomputed(tmp_path, damage, capsys):
    """Resume trusts no chunk file that cannot prove it is whole: a file cut at
    a row boundary or mid-row, emptied, holding garbage, or another chunk's
    is named and recomputed, and the results are those of an undamaged run."""
    config = _tiny()
    out = tmp_path / "a"
    sw.run_sweep(config, ["pd"], out, progress=None, figures=False)
    good = _rows(out)
    chunk = out / "chunks" / "pd-00000.csv"
    text = chunk.read_text()
    lines = text.splitlines(keepends=True)
    chunk.write_bytes({
        "cut at a row": "".join(lines[:2]).encode(),
        "cut mid-row": text[: len(text) // 2].encode(),
        "emptied": b"",
        "garbage": b"\xff\xfe\x00 not a csv \x81",
        "another chunk": (out / "chunks" / "pd-00001.csv").read_bytes(),
    }[damage])
    with pytest.raises(sw.SweepError, match="pd-00000.csv"):
        store.read_results(out)
    import io
    log = io.StringIO()
    summary = sw.run_sweep(config, ["pd"], out, progress=log, figures=False)
    assert "pd-00000.csv" in log.getvalue() and "recomputing" in log.getvalue()
    assert summary["episodes_run"] == 2  # the damaged chunk alone
    assert _rows(out) == good
    assert store.read_chunk(chunk)  # whole again


def test_noise_sweep_metric_and_figure(tmp_path):
    """T4 with a hold-still plan: at sigma 0 the robot stays at x = 0, so the
    final error is the distance to the goal x = 1 (plus small motions);
    noise makes it move and the trials differ."""
    config = _tiny("noise", levels=(0.0, 0.4), trials=2)
    _fake_plan(tmp_path, config)
    summary = sw.run_sweep(config, ["pd"], tmp_path, progress=None)
    rows = _rows(tmp_path)
    assert len(rows) == 4
    e0 = [float(r["final_error"]) for r in rows if float(r["level"]) == 0.0]
    e4 = [float(r["final_error"]) for r in rows if float(r["level"]) == 0.4]
    np.testing.assert_allclose(e0, 1.0, atol=0.05)
    assert e0[0] == e0[1] and e4[0] != e4[1]
    assert summary["results"]["pd"]["0.4"]["final_error"]["n"] == 2
    assert (tmp_path / "fig8_noise.png").stat().st_size > 0
    # the PD on the Kalman estimate (same readings) is shaken less by the noise
    sw.run_sweep(config, ["pd", "pd-kf"], tmp_path, progress=None)
    rows = _rows(tmp_path)
    assert len(rows) == 8

    def shake(name):
        return np.mean([abs(float(r["final_error"]) - 1.0) for r in rows
                        if r["controller"] == name and float(r["level"]) == 0.4])

    assert shake("pd-kf") < 0.5 * shake("pd")


SHARD_SCRIPT = textwrap.dedent("""
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    assert len(jax.devices()) == 2, jax.devices()
    from vlwip_jax.experiments import sweeps as sw
    config = sw.make_config("terrain", levels=(0.0, 0.3), trials=3, episode=0.1, chunk_size=3,
                            physics="rollout")
    out = sys.argv[1]
    sw.run_sweep(config, ["pd"], out + "/sharded", progress=None, figures=False)
    sw.run_sweep(config, ["pd"], out + "/single", devices=jax.devices()[:1], progress=None,
                 figures=False)
""")


def test_sharded_equals_unsharded(tmp_path):
    """With two (forced) host devices, the batch sharded across them (chunks of
    3 padded to 4) gives the results of one device."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    done = subprocess.run([sys.executable, "-c", SHARD_SCRIPT, str(tmp_path)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    a, b = _rows(tmp_path / "sharded"), _rows(tmp_path / "single")
    assert len(a) == len(b) == 6
    for ra, rb in zip(a, b):
        assert {k: ra[k] for k in ("level", "seed", "terminated")} == {k: rb[k] for k in ("level", "seed", "terminated")}
        for k in sw.METRICS["terrain"]:
            np.testing.assert_allclose(float(ra[k]), float(rb[k]), atol=1e-9)
    s = json.loads((tmp_path / "sharded" / "summary.json").read_text())
    assert s["devices"] == 2


@pytest.mark.slow
def test_physics_paths_agree_statistically(tmp_path):
    """The same small T5 sweep (H = 0.2 m, 4 trials, 2 s) on C MuJoCo and on
    MJX: per-level means agree within the spread of the trials. MJX compiles
    for about a minute on the 2-core CPU."""
    summaries = {}
    for physics in ("rollout", "mjx"):
        config = sw.make_config("terrain", levels=(0.2,), trials=4, episode=2.0, chunk_size=4,
                                physics=physics)
        summaries[physics] = sw.run_sweep(config, ["pd"], tmp_path / physics, progress=None,
                                          figures=False)["results"]["pd"]["0.2"]
    for metric in sw.METRICS["terrain"]:
        a, b = summaries["rollout"][metric], summaries["mjx"][metric]
        spread = max(a["std"], b["std"], 0.02 * abs(a["mean"]), 1e-3)
        assert abs(a["mean"] - b["mean"]) < 2 * spread, (metric, a, b)


SHARD_MJX_SCRIPT = textwrap.dedent("""
    import sys
    from pathlib import Path
    import jax
    jax.config.update("jax_enable_x64", True)
    assert len(jax.devices()) == 2, jax.devices()
    sys.path.insert(0, sys.argv[2])
    from test_sweeps import _fake_plan
    from vlwip_jax.experiments import sweeps as sw
    config = sw.make_config("noise", levels=(0.0, 0.3), trials=2, episode=0.05, chunk_size=4,
                            physics="mjx")
    out = Path(sys.argv[1])
    for name, devices in (("sharded", jax.devices()), ("single", jax.devices()[:1])):
        _fake_plan(out / name, config)
        sw.run_sweep(config, ["pd"], out / name, devices=devices, progress=None, figures=False)
""")


@pytest.mark.slow
def test_mjx_sharded_equals_unsharded(tmp_path):
    """The MJX closed loop with its batch sharded over two (forced) host
    devices equals the single-device run. Two MJX compiles: minutes."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    done = subprocess.run([sys.executable, "-c", SHARD_MJX_SCRIPT, str(tmp_path),
                           str(Path(__file__).parent)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    a, b = _rows(tmp_path / "sharded"), _rows(tmp_path / "single")
    assert len(a) == len(b) == 4
    for ra, rb in zip(a, b):
        assert (ra["level"], ra["seed"]) == (rb["level"], rb["seed"])
        np.testing.assert_allclose(float(ra["final_error"]), float(rb["final_error"]), atol=1e-9)
