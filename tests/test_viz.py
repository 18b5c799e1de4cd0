"""Figures and animations: files appear, with the content they promise."""

import numpy as np
import pytest
from PIL import Image, ImageChops

from vlwip_jax import default_params, terrain
from vlwip_jax.sim import Trajectory
from vlwip_jax.viz import animate_trajectory, contact_phases, plot_trajectory, trajectory_figure

P = default_params()


def rolling_trajectory(n=20, dt=0.01, speed=1.0) -> Trajectory:
    """A hand-made trajectory (no simulation): rolling at ``speed`` on flat
    ground while the body sways, then a short hop."""
    t = np.arange(n + 1) * dt
    states = np.zeros((n + 1, 10))
    states[:, 0] = speed * t
    states[:, 1] = P.R_w + np.where(t > 0.6 * t[-1], 0.02, 0.0)
    states[:, 2] = speed * t / P.R_w
    states[:, 3] = P.l_nominal
    states[:, 4] = 0.2 * np.sin(2 * np.pi * t / t[-1])
    states[:, 5] = speed
    states[:, 7] = speed / P.R_w
    gap = states[1:, 1] - P.R_w
    weight = np.where(gap > 0, 0.0, P.m_t * P.g)
    return Trajectory(
        t=t, states=states, controls=np.tile([1.0, P.m_b * P.g], (n, 1)),
        wheel_force=np.stack([np.zeros(n), weight], 1), support_force=np.zeros((n, 2)),
        wheel_gap=gap,
    )


def test_contact_phases_follow_the_paper_labels():
    np.testing.assert_array_equal(
        contact_phases(np.array([0.0, -1e-5, 0.01, 0.02, 0.0, 0.05, -1e-4])),
        [0, 0, 1, 1, 2, 1, 2])
    np.testing.assert_array_equal(contact_phases(np.array([0.3, 0.1, 0.0])), [1, 1, 2])  # a drop


def test_plot_trajectory_writes_a_png_and_checks_phases(tmp_path):
    traj = rolling_trajectory()
    path = plot_trajectory(traj, P, tmp_path / "sub" / "traj.png", title="test",
                           phases=contact_phases(traj.wheel_gap))
    with Image.open(path) as png:
        assert png.format == "PNG" and png.width > png.height > 500
    with pytest.raises(ValueError, match="one label per interval"):
        plot_trajectory(traj, P, tmp_path / "bad.png", phases=np.zeros(3, int))


@pytest.mark.parametrize("camera", ["fixed", "follow"])
def test_animation_is_a_real_time_gif_of_a_moving_robot(tmp_path, camera):
    traj = rolling_trajectory()
    path = animate_trajectory(traj, P, terrain.pit(start=0.3, end=0.6, depth=1.0), tmp_path / "a.gif",
                              fps=20, camera=camera, dpi=40)
    with Image.open(path) as gif:
        frames, delay_s = gif.n_frames, gif.info["duration"] / 1e3
        first = gif.convert("RGB")
        gif.seek(frames - 1)
        last = gif.convert("RGB")
    assert frames > 1
    assert delay_s == pytest.approx(0.05)
    duration = traj.t[-1]
    assert abs((frames - 1) * delay_s - duration) <= delay_s  # plays at real time
    assert ImageChops.difference(first, last).getbbox() is not None  # the robot moved


def test_animation_rejects_a_frame_rate_a_gif_cannot_store(tmp_path):
    with pytest.raises(ValueError, match="fps"):
        animate_trajectory(rolling_trajectory(), P, terrain.flat(), tmp_path / "a.gif", fps=100)


def _panel_labels(fig):
    return {ax.get_ylabel() for ax in fig.axes}


CONTACT_PANELS = {"wheel force [N]", "support wheels force [N]", "wheel penetration [mm]"}


def test_figure_has_contact_panels_only_when_forces_exist():
    traj = rolling_trajectory()
    assert CONTACT_PANELS <= _panel_labels(trajectory_figure(traj, P))
    no_forces = traj._replace(wheel_force=None, support_force=None, wheel_gap=None)
    fig = trajectory_figure(no_forces, P, phases=contact_phases(traj.wheel_gap))
    assert not CONTACT_PANELS & _panel_labels(fig)
    assert len(fig.axes) == 12  # 5 coordinates, 5 rates, tau, f
    no_support = trajectory_figure(traj._replace(support_force=None), P)
    assert _panel_labels(no_support) & CONTACT_PANELS == CONTACT_PANELS - {"support wheels force [N]"}


def test_animation_without_recorded_forces(tmp_path):
    traj = rolling_trajectory()._replace(wheel_force=None, support_force=None, wheel_gap=None)
    path = animate_trajectory(traj, P, terrain.flat(), tmp_path / "a.gif", fps=20, dpi=40)
    with Image.open(path) as gif:
        assert gif.n_frames > 1


def test_animation_draws_tube_support_wheels_and_their_force(tmp_path):
    """T2's support wheels on the leg's outer tube: the first frame (lying,
    the support carrying load: its force arrow drawn) differs from the same
    frame without the support's force, and from the default drawing."""
    from vlwip_jax.sim.mujoco_model import SUPPORT_RADIUS, tube_support_position

    theta0 = -np.pi / 2 + 0.4
    traj = rolling_trajectory()
    states = traj.states.copy()
    states[:, 4] = theta0
    loaded = np.tile([0.0, 30.0], (len(traj.t) - 1, 1))
    support = (*tube_support_position(P, SUPPORT_RADIUS, theta0), SUPPORT_RADIUS)

    def first_frame(name, force, tube):
        t = traj._replace(states=states, wheel_gap=np.zeros(len(traj.t) - 1),
                          support_force=force)
        with Image.open(animate_trajectory(t, P, terrain.flat(), tmp_path / name, fps=20,
                                           dpi=40, camera="fixed", support=tube)) as gif:
            return gif.convert("RGB")

    with_force = first_frame("a.gif", loaded, support)
    without = first_frame("b.gif", np.zeros_like(loaded), support)
    default = first_frame("c.gif", loaded, None)
    assert ImageChops.difference(with_force, without).getbbox() is not None
    assert ImageChops.difference(with_force, default).getbbox() is not None
