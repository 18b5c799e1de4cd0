"""Every controller of ``vlwip mpc`` survives corrupt readings in C MuJoCo
(issue 14, item 1): a single reading off by 1e6 and a 50 ms burst of
them, behind the reading gate (the episodes' default). Survives: the task's
own success criterion holds and the final position is within a few mm of
the clean run's; the corrupt readings are counted as rejected."""

import numpy as np
import pytest

from vlwip_jax.experiments.episodes import EpisodeOptions, run_episode
from vlwip_jax.model.params import default_params
from vlwip_jax.model.state import S
from vlwip_jax.sim.closed_loop import ReadingFault

P = default_params()
BURST = 0.05  # s


def _pair(task, controller, faults, duration=None):
    """(clean, faulty) episode results of one controller."""
    extra = {} if duration is None else {"duration": duration}
    clean = run_episode(task, P, EpisodeOptions(controller=controller, **extra))
    faulty = run_episode(task, P, EpisodeOptions(controller=controller, faults=faults, **extra))
    return clean, faulty


def _check(clean, faulty, corrupt_readings, x_tol):
    assert clean.success and clean.summary["rejected_readings"] == 0
    assert faulty.success, faulty.failure
    s = faulty.summary
    assert s["gate"] and s["corrupted_readings"] == corrupt_readings
    assert s["rejected_readings"] >= corrupt_readings
    x_clean = clean.episode.states[-1, S.x]
    assert abs(faulty.episode.states[-1, S.x] - x_clean) <= x_tol
    assert np.all(np.isfinite(faulty.episode.controls))


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pd", "mpc"])
def test_the_drive_survives_an_outlier_and_a_burst(controller):
    """T1: x read as 1e6 once at 1 s, theta read as NaN for 50 ms from 2 s and
    xd as 100 once at 1.5 s: the goal is still reached within 5 cm, upright and
    still, and within 5 mm of the clean run."""
    faults = (ReadingFault(1.0, S.x, 1e6), ReadingFault(1.5, S.xd, 100.0),
              ReadingFault(2.0, S.theta, np.nan, BURST))
    clean, faulty = _pair("drive", controller, faults)
    _check(clean, faulty, 2 + int(BURST * 1e3), x_tol=5e-3)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["track", "mpc"])
def test_the_jump_survives_an_outlier_in_flight_and_a_burst_on_the_run_up(controller,
                                                                         jump_t3_plan):
    """T3 in the pit: x read as 1e6 once in flight (1.15 s) and theta as 1e3 for
    50 ms on the run-up (0.5 s; the 100 Hz controllers see 5 of those
    readings): the pit is still cleared and the robot stops upright within 10
    cm of the goal, within 2 cm of the clean run."""
    faults = (ReadingFault(1.15, S.x, 1e6), ReadingFault(0.5, S.theta, 1e3, BURST))
    clean, faulty = _pair("jump", controller, faults, duration=3.0)
    _check(clean, faulty, 1 + 5, x_tol=2e-2)
