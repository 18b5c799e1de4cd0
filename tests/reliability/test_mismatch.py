"""A wrong model: the radius-free touchdown detector on synthetic wheel
heights, the mismatch cases, and (slow) the controllers built for the nominal
robot on a changed one in C MuJoCo (:mod:`vlwip_jax.experiments.robustness`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control.touchdown import contact_start, contact_update
from vlwip_jax.model.params import default_params
from vlwip_jax.model.state import S
from vlwip_jax.tasks.jump_closed_loop import JumpContact
from vlwip_jax.tasks.robustness import MISMATCH_CASES, ModelMismatch, mismatch_changes

P = default_params()
R = float(P.R_w)
PERIOD = 0.01
T_TAKEOFF = 0.9


def _heights(ground: float, t_lift: float = 0.92, v_up: float = 2.5):
    """A wheel standing at ``ground`` [m], lifting off at ``t_lift`` with
    ``v_up`` [m/s] and falling back ballistically onto the same floor."""
    g = float(P.g)
    t = np.arange(0.0, 2.0, PERIOD)
    tau = np.clip(t - t_lift, 0.0, None)
    z = np.maximum(ground + v_up * tau - 0.5 * g * tau ** 2, ground)
    z[t < t_lift] = ground
    return t, z, t_lift + 2 * v_up / g


def _run(t, z, contact=JumpContact(), nan_at=()):
    update = jax.jit(lambda c, obs, t: contact_update(contact, c, obs, t, T_TAKEOFF))
    c = contact_start(R)
    lifts, touches = [], []
    for i, (ti, zi) in enumerate(zip(t, z)):
        obs = jnp.zeros(10).at[S.z].set(zi)
        if i in nan_at:
            obs = obs.at[S.x].set(jnp.nan)
        c, lift, touch = update(c, obs, ti)
        if bool(lift):
            lifts.append(ti)
        if bool(touch):
            touches.append(ti)
    return c, lifts, touches


@pytest.mark.parametrize("factor", [0.9, 1.0, 1.1, 1.2])
def test_touchdown_is_seen_whatever_the_real_wheel_radius(factor):
    """The real wheel stands at ``factor R_w`` (1.7 cm above the nominal at
    x1.1, beyond the 5 mm contact height): exactly one lift, just after the
    real one, and one touchdown within a control period of the real one."""
    t, z, t_land = _heights(factor * R)
    c, lifts, touches = _run(t, z)
    assert len(lifts) == 1 and 0.92 <= lifts[0] <= 0.92 + 3 * PERIOD
    assert len(touches) == 1 and abs(touches[0] - t_land) <= PERIOD + 1e-9
    assert abs(float(c.ground_z) - factor * R) < 1e-3


def test_nominal_radius_detector_would_miss_the_larger_wheel():
    """The old rule (height above the nominal R_w) never fires for a wheel
    10 % larger: the reason for learning the ground height."""
    t, z, _ = _heights(1.1 * R)
    h = z - R
    assert np.all(h[t > 1.2] > JumpContact().contact_height)


def test_no_lift_before_the_takeoff_window_and_nan_changes_nothing():
    """A bump in z long before the take-off is no lift; a non-finite reading
    neither learns the ground nor counts as a contact."""
    t, z, t_land = _heights(R)
    z = z.copy()
    z[(t > 0.3) & (t < 0.35)] += 0.05  # a bump 0.6 s before the take-off window
    k_land = int(np.argmin(np.abs(t - t_land)))
    c, lifts, touches = _run(t, z, nan_at={k_land})
    assert len(lifts) == 1 and lifts[0] >= T_TAKEOFF - JumpContact().takeoff_window
    assert len(touches) == 1 and touches[0] > t[k_land]  # the NaN reading was skipped


def test_mismatch_cases_change_one_field():
    assert len(MISMATCH_CASES) == 8
    for name, factors in MISMATCH_CASES.items():
        changes = mismatch_changes(P, factors)
        assert len(changes) == 1
        sim = P.replace(**changes)
        (field, value), = changes.items()
        assert float(getattr(sim, field)) == pytest.approx(value)
    mu = mismatch_changes(P, MISMATCH_CASES["mu 0.3"])["mu"]
    assert mu == pytest.approx(0.3)
    cases = ModelMismatch().cases(float(P.mu))
    assert cases["nominal"] == {} and "mass x1.3" in cases and "mu 0.3" in cases
    assert len(cases) == 1 + 6 + 4 + 5


def test_mismatch_table_counts_successes():
    from vlwip_jax.experiments.robustness import mismatch_markdown

    rows = [{"case": c, "controller": n, "success": ok, "error": e, "fell": f}
            for c, n, ok, e, f in [("nominal", "a", True, 0.01, False),
                                   ("nominal", "b", True, 0.02, False),
                                   ("mu 0.3", "a", False, 1.2, True),
                                   ("mu 0.3", "b", True, 0.05, False)]]
    text = mismatch_markdown(rows)
    assert "| mu 0.3 | **FAIL** (120.0 cm, fell) | ok (5.0 cm) |" in text
    assert text.splitlines()[-1] == "| succeeded | 1 / 2 | 2 / 2 |"


def test_script_refuses_an_unknown_controller(capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / "robustness.py"
    spec = importlib.util.spec_from_file_location("robustness_script", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with pytest.raises(SystemExit) as exc:
        module.run(["--controllers", "drive-lqr"])
    assert exc.value.code == 2 and "drive-lqr" in capsys.readouterr().err


@pytest.mark.slow
def test_controllers_for_the_nominal_robot_succeed_on_a_changed_one(jump_t3_plan):
    """C MuJoCo, box body: the controllers built for the nominal robot, the
    simulated one changed. Only the cases that failed before issue 14's
    mends (the rest of the eight: docs/reliability.md): the
    jump MPC with a 10 % heavier body (landed in the gap), a 10 % larger
    wheel (the touchdown was never detected) and mu 0.5 / 0.3 (hopped while
    braking, slid back into the pit); the tracker with the larger wheel; the
    drive MPC with the larger wheel (stopped 6 cm past the goal)."""
    from vlwip_jax.experiments.robustness import build_benches, run_case

    benches = build_benches(["drive-mpc", "jump-mpc", "jump-track"], P, plan=jump_t3_plan)
    runs = [("jump-mpc", c) for c in ("mass x1.1", "radius x1.1", "mu 0.5", "mu 0.3")]
    runs += [("jump-track", "radius x1.1"), ("drive-mpc", "radius x1.1")]
    failed = []
    for name, case in runs:
        sim = P.replace(**mismatch_changes(P, MISMATCH_CASES[case]))
        out = run_case(benches[name], sim)
        print(f"\n{name} {case}: {out}")
        if not out["success"] or out["fell"]:
            failed.append((name, case, out))
    assert not failed, failed
