"""Corrupt sensor readings (issue 14, item 1): the reading gate
(vlwip_jax.control.gating), the Kalman filter's innovation gate, the fault
injection of the C MuJoCo loop and ``vlwip mpc --corrupt-reading``; the
closed loops (slow) check that every controller survives a corrupt reading
and a 50 ms burst of them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vlwip_jax.control import estimation as est
from vlwip_jax.control.gating import GateSettings, gate_reading, gated, reading_gate
from vlwip_jax.control.pd import pd_speed_controller
from vlwip_jax.model.params import default_params
from vlwip_jax.model.state import S, STATE_NAMES, upright_at_rest
from vlwip_jax.sim.closed_loop import ReadingFault, faulty_readings

P = default_params()
DT = 1e-3
GATE = reading_gate(P)
REST = jnp.asarray(upright_at_rest(P, x=0.3))
HOLD = jnp.asarray(GATE.hold)


def _through(s, obs, t=DT, t_trusted=None):
    t_trusted = jnp.zeros(len(S)) if t_trusted is None else t_trusted
    return gate_reading(GATE, s, 0.0, t_trusted, HOLD, jnp.asarray(obs), t)


def test_the_gate_passes_a_reading_the_model_explains_unchanged():
    """At rest upright under the static control the model predicts rest: the
    same state 1 ms later, and one moved by small noise, pass bit for bit."""
    noisy = REST + 1e-3 * jax.random.normal(jax.random.PRNGKey(0), (len(S),))
    for obs in (REST, noisy):
        s, _, accepted = _through(REST, obs)
        assert bool(jnp.all(accepted))
        np.testing.assert_array_equal(s, obs)


@pytest.mark.parametrize("name,value", [("x", 1e3), ("x", 1e6), ("x", -1e6), ("x", 1e12),
                                        ("z", 1e6), ("l", 1e6), ("theta", 1e6),
                                        ("theta", np.inf), ("theta", np.nan),
                                        ("xd", 100.0), ("thetad", 100.0), ("ld", -100.0)])
def test_the_gate_replaces_an_implausible_component_by_its_prediction(name, value):
    """One corrupt component is rejected and replaced by the prediction (here
    rest: the state itself, to the model's rounding); the others pass."""
    i = STATE_NAMES.index(name)
    s, t_trusted, accepted = _through(REST, REST.at[i].set(value))
    assert not bool(accepted[i]) and bool(jnp.all(accepted.at[i].set(True)))
    assert bool(jnp.all(jnp.isfinite(s)))
    np.testing.assert_allclose(s, REST, atol=1e-6)
    assert float(t_trusted[i]) == 0.0 and float(t_trusted[S.x if i != S.x else S.z]) == DT


def test_a_leg_reading_beyond_its_stops_is_rejected_whatever_the_prediction():
    """``l`` beyond the stop by more than the margin is impossible, even after a
    long blind time (the tolerance is wide then, the bounds are not)."""
    beyond = P.l_max + 2 * GateSettings().leg_margin
    _, _, accepted = _through(REST, REST.at[S.l].set(beyond), t=10.0)
    assert not bool(accepted[S.l])


def test_the_tolerance_widens_with_blind_time_so_a_moved_state_is_reacquired():
    """A true state 0.3 m away from the prediction (beyond the 0.05 m tolerance:
    e.g. a slip the model cannot explain) is rejected at first and accepted
    once the component has been blind long enough,
    ``(0.05 + 3 h)(1 + (b / 0.1)^2) >= 0.3``; a reading 1e6 m away stays
    out after a minute of rejections."""
    moved = REST.at[S.x].add(0.3)
    s, t_trusted = REST, jnp.zeros(len(S))
    accepted_at = None
    through = jax.jit(lambda *args: gate_reading(GATE, *args))
    for k in range(1, 400):
        s, t_trusted, accepted = through(s, (k - 1) * DT, t_trusted, HOLD, moved, k * DT)
        if bool(accepted[S.x]):
            accepted_at = k * DT
            break
    assert accepted_at is not None and 0.05 < accepted_at < 0.3, accepted_at
    np.testing.assert_allclose(s[S.x], moved[S.x])
    _, _, accepted = gate_reading(GATE, REST, 60.0 - DT, jnp.zeros(len(S)), HOLD,
                                  REST.at[S.x].set(1e6), 60.0)
    assert not bool(accepted[S.x])


def test_the_noise_allowance_passes_noisy_readings():
    """With ``noise_std`` the gate passes readings at that noise level (8
    sigma of the difference of two readings) and still rejects 1e3."""
    sigma = 0.2
    gate = reading_gate(P, GateSettings(noise_std=sigma))
    draws = sigma * jax.random.normal(jax.random.PRNGKey(1), (200, len(S)))
    accepted = jax.jit(jax.vmap(lambda n: gate_reading(gate, REST, 0.0, jnp.zeros(len(S)), HOLD,
                                                       REST + n, DT)[2]))(draws)
    assert bool(jnp.all(accepted))
    _, _, accepted = gate_reading(gate, REST, 0.0, jnp.zeros(len(S)), HOLD,
                                  REST.at[S.theta].set(1e3), DT)
    assert not bool(accepted[S.theta])


def test_gated_is_the_controller_itself_on_clean_readings_and_counts_rejections():
    """The gated PD gives the same controls bit for bit on clean readings,
    and on a corrupt one the control of the predicted reading, not of the
    corrupt one; ``StepInfo.rejected`` counts the readings."""
    pd = pd_speed_controller(P, 0.0)
    g = gated(pd, GATE)
    cs, gs = pd.init(REST), g.init(REST)
    step, gstep = jax.jit(pd.step), jax.jit(g.step)
    for k in range(5):
        t = jnp.asarray(k * DT)
        cs, u, info = step(cs, REST, t)
        gs, gu, ginfo = gstep(gs, REST, t)
        np.testing.assert_array_equal(u, gu)
        assert int(ginfo.rejected) == 0 and int(info.rejected) == 0
    t = jnp.asarray(5 * DT)
    _, u_bad, _ = step(cs, REST.at[S.theta].set(1e6), t)
    gs, gu, ginfo = gstep(gs, REST.at[S.theta].set(1e6), t)
    assert int(ginfo.rejected) == 1 and not bool(ginfo.fallback)
    np.testing.assert_allclose(gu, step(cs, REST, t)[1], atol=1e-6)
    assert float(jnp.abs(u_bad - gu).max()) > 1.0  # the raw PD would have kicked


def test_gated_sense_counts_the_readings_between_steps():
    """A controller with ``sense`` (the PD on the Kalman estimate): the gate
    screens every sensed reading too and the next step reports them all."""
    kf = est.kalman_filtered(pd_speed_controller(P, 0.0, period=1e-2), P,
                             start_state=np.asarray(REST))
    g = gated(kf, GATE)
    assert g.sense is not None and g.period == kf.period and g.name == kf.name
    s = g.init(REST)
    s = g.sense(s, REST.at[S.x].set(1e6), jnp.asarray(DT))
    s = g.sense(s, REST.at[S.xd].set(jnp.nan), jnp.asarray(2 * DT))
    s = g.sense(s, REST, jnp.asarray(3 * DT))
    s, u, info = g.step(s, REST, jnp.asarray(4 * DT))
    assert int(info.rejected) == 2 and bool(jnp.all(jnp.isfinite(u)))
    assert float(jnp.abs(s.inner.y_est[0] - REST[S.x])) < 1e-3
    _, _, info = g.step(s, REST, jnp.asarray(5 * DT))
    assert int(info.rejected) == 0  # reset after each step


def _model():
    return est.kalman_model(P, DT)


def test_kalman_correct_with_everything_accepted_is_the_plain_update():
    m = _model()
    rng = np.random.default_rng(0)
    y, z = jnp.asarray(rng.normal(size=6)), jnp.asarray(rng.normal(size=6))
    P0 = jnp.asarray(m.R) * 2.0
    y1, P1 = est.kalman_update(m, y, P0, z, 1.0)
    y2, P2, accepted = est.kalman_correct(m, y, P0, z, 1.0, gate_distance=30.0)
    assert bool(jnp.all(accepted))
    np.testing.assert_array_equal(y1, y2)
    np.testing.assert_array_equal(P1, P2)


def test_the_innovation_gate_leaves_out_an_outlier_and_uses_the_rest():
    """x read 1e3 m off: x is only predicted, the other components are
    corrected as by a filter that measures only them (C = rows of I)."""
    m = _model()
    y = jnp.zeros(6)
    P0 = jnp.asarray(m.R)
    z = jnp.asarray([1e3, 0.1, 0.05, 0.2, 0.0, -0.1])
    y_g, P_g, accepted = est.kalman_correct(m, y, P0, z, 1.0, gate_distance=30.0)
    assert not bool(accepted[0]) and bool(jnp.all(accepted[1:]))
    assert abs(float(y_g[0])) < 0.05  # moved only through the correlations
    # the same update by hand: measure rows 1..5 only
    A, Q, R = (jnp.asarray(a) for a in m)
    P_pred = A @ P0 @ A.T + Q
    C = jnp.eye(6)[1:]
    L = P_pred @ C.T @ jnp.linalg.inv(C @ P_pred @ C.T + C @ R @ C.T)
    np.testing.assert_allclose(y_g, L @ (C @ z), atol=1e-12)
    np.testing.assert_allclose(P_g, P_pred - L @ C @ P_pred, atol=1e-12)


def test_the_filter_reacquires_as_its_covariance_grows():
    """A component left out keeps being predicted and its covariance grows,
    so the gate widens: a reading 0.5 m/s off in xd (a real change the
    model missed, about 15 sigma) is rejected at a tight gate at first and
    accepted once the covariance has grown; ``filter_update`` reports the
    rejection."""
    m = _model()
    lo, hi = est.reduced_bounds(P)
    y, Pc, t = jnp.asarray([0.0, P.l_nominal, 0, 0, 0, 0]), jnp.asarray(m.R) * 0.01, 0.0
    z = y.at[3].set(0.5)
    rejections = []
    u = jnp.asarray(GATE.hold)
    for k in range(1, 400):
        y, Pc, t, rejected = est.filter_update(P, m, y, Pc, t, u, z, k * DT, DT, lo, hi,
                                               gate_distance=5.0)
        rejections.append(bool(rejected))
        if not rejected:
            break
    assert rejections[0] and not rejections[-1], rejections


def test_the_kalman_estimator_counts_its_rejections():
    kf = est.kalman_estimator(P, est.KalmanSettings())
    z0 = jnp.asarray([0.0, P.l_nominal, 0, 0, 0, 0])
    e = kf.start(z0, jnp.asarray(GATE.hold))
    e = kf.update(e, z0.at[0].set(1e6), jnp.asarray(DT), False)
    e = kf.update(e, z0.at[2].set(jnp.inf), jnp.asarray(2 * DT), False)
    assert int(e.rejected) == 2 and abs(float(e.y[0])) < 1e-3


def test_settings_refuse_meaningless_tolerances():
    with pytest.raises(ValueError, match="speed"):
        GateSettings(speed=0.0).validate()
    with pytest.raises(ValueError, match="noise_std"):
        GateSettings(noise_std=-1.0).validate()
    with pytest.raises(ValueError, match="gate_distance"):
        est.KalmanSettings(gate_distance=0.0).validate()


def test_faulty_readings_cover_the_window():
    """A fault at t covers the reading at t (duration 0) or every reading for
    its duration; a malformed one is refused naming the value."""
    bad = faulty_readings([ReadingFault(0.5, S.x, 1e6), ReadingFault(1.0, S.theta, np.nan, 0.05)],
                          DT)
    assert bad[500] == [(S.x, 1e6)]
    assert sorted(bad) == [500] + list(range(1000, 1050))
    with pytest.raises(ValueError, match="component"):
        faulty_readings([ReadingFault(0.5, 10, 1.0)], DT)
    with pytest.raises(ValueError, match="duration"):
        faulty_readings([ReadingFault(0.5, 0, 1.0, -1.0)], DT)


def test_cli_corrupt_reading_parses_and_refuses_in_one_line(capsys, tmp_path):
    from vlwip_jax.cli import main
    from vlwip_jax.cli.mpc import reading_fault

    assert reading_fault("1.5:x=1e6") == ReadingFault(1.5, S.x, 1e6, 0.0)
    f = reading_fault("2:theta=nan:0.05")
    assert f.component == S.theta and np.isnan(f.value) and f.duration == 0.05
    assert reading_fault("0:xd=-inf").value == -np.inf
    for bad in ("1.5:q=1", "x=1", "1.5:x", "-1:x=1", "1:x=1:-0.1", "1:x=abc"):
        assert main(["mpc", "drive", f"--corrupt-reading={bad}", "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert "--corrupt-reading" in err[-1] and bad in err[-1], err


def test_cli_mpc_counts_a_corrupt_reading_in_the_summary(tmp_path):
    """``vlwip mpc drive --controller pd --corrupt-reading 0.1:x=1e6``: the
    summary records the fault, the gate and one rejected reading; with
    ``--no-gate`` none is rejected and the PD's control kicks."""
    import json

    from vlwip_jax.cli import main

    runs = {}
    for gate in ("", "--no-gate"):
        out = tmp_path / (gate or "gate")
        argv = ["mpc", "drive", "--controller", "pd", "--duration", "0.3", "--no-gif",
                "--corrupt-reading", "0.1:x=1e6", "--out", str(out)] + ([gate] if gate else [])
        assert main(argv) == 3  # 0.3 s: the goal is not reached yet
        runs[gate] = (json.loads((out / "summary.json").read_text()), np.load(out / "log.npz"))
    summary, log = runs[""]
    assert summary["gate"] and summary["corrupted_readings"] == 1
    assert summary["rejected_readings"] == 1 and list(log["rejected"]).count(1) == 1
    assert summary["faults"] == [{"t": 0.1, "component": "x", "value": 1e6, "duration": 0.0}]
    raw, raw_log = runs["--no-gate"]
    assert not raw["gate"] and raw["rejected_readings"] == 0
    k = 100  # the step of the corrupt reading
    assert log["observations"][k, S.x] == 1e6 == raw_log["observations"][k, S.x]
    assert abs(raw_log["controls"][k, 0]) == P.tau_max  # the raw PD saturates
    assert abs(log["controls"][k, 0] - log["controls"][k - 1, 0]) < 0.1


def test_gated_vmaps_over_a_batch_of_episodes():
    """The gate is a pure pytree function: ``vmap`` over episodes (the batched
    loops) rejects per episode."""
    g = gated(pd_speed_controller(P, 0.0), GATE)
    obs = jnp.stack([REST, REST.at[S.x].set(1e6), REST.at[S.thetad].set(jnp.inf)])
    states = jax.vmap(g.init)(jnp.stack([REST] * 3))
    _, u, info = jax.jit(jax.vmap(g.step, in_axes=(0, 0, None)))(states, obs, jnp.asarray(DT))
    np.testing.assert_array_equal(info.rejected, [0, 1, 1])
    np.testing.assert_allclose(u[1], u[0], atol=1e-6)
    np.testing.assert_allclose(u[2], u[0], atol=1e-6)


def test_fault_arrays_index_the_faults_by_reading():
    """MJX's form of the faults: a mask and values per reading, the same
    readings as :func:`faulty_readings`; beyond the episode dropped."""
    from vlwip_jax.sim.closed_loop import fault_arrays

    faults = [ReadingFault(0.002, S.x, 1e6), ReadingFault(0.004, S.theta, np.nan, 0.003),
              ReadingFault(1.0, S.xd, 5.0)]
    mask, values = fault_arrays(faults, DT, 10)
    assert mask.shape == values.shape == (10, len(S))
    assert set(zip(*np.nonzero(mask))) == {(2, S.x), (4, S.theta), (5, S.theta), (6, S.theta)}
    assert values[2, S.x] == 1e6 and np.isnan(values[5, S.theta])
