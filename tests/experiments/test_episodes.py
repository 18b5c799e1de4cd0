"""experiments.episodes: requests refused before any simulation."""

import pytest

from vlwip_jax import default_params
from vlwip_jax.experiments import episodes
from vlwip_jax.experiments.common import RequestError

P = default_params()


@pytest.mark.parametrize("name, options, named", [
    ("fly", episodes.EpisodeOptions(), "fly"),
    ("swingup", episodes.EpisodeOptions(controller="pd"), "PD baseline"),
    ("swingup", episodes.EpisodeOptions(period=0.0015), "multiple"),
    ("swingup", episodes.EpisodeOptions(intervals=1), "intervals"),
    ("drive", episodes.EpisodeOptions(controller="track"), "jump and swingup only"),
    ("jump", episodes.EpisodeOptions(controller="pd"), "PD baseline"),
    ("drive", episodes.EpisodeOptions(sim="gazebo"), "gazebo"),
    ("drive", episodes.EpisodeOptions(contact_implicit=True), "jump task only"),
    ("jump", episodes.EpisodeOptions(contact_implicit=True, controller="mpc"), "track only"),
    ("jump", episodes.EpisodeOptions(plan_file="plan.npz"), "needs jump --contact-implicit"),
    ("jump", episodes.EpisodeOptions(impact_intervals=2), "needs jump --contact-implicit"),
])
def test_bad_requests_are_refused(name, options, named):
    with pytest.raises(RequestError, match=named):
        episodes.run_episode(name, P, options)


def test_a_step_plan_is_refused_for_the_pit_scene(tmp_path):
    """The tracker's MuJoCo scene is the pit: a plan onto the step is refused
    by name before anything is built."""
    import json
    (tmp_path / "summary.json").write_text(json.dumps(dict(
        contact_implicit=True, x_goal_m=2.5, horizon_s=2.3, intervals=100,
        terrain=dict(pit=None, pit_depth_m=0.0, step_height_m=0.2, step_position_m=1.0,
                     landing_margin_m=0.0, landing_rise_m=0.0))))
    options = episodes.EpisodeOptions(contact_implicit=True, controller="track",
                                      plan_file=str(tmp_path / "plan.npz"))
    with pytest.raises(RequestError, match="0.2 m step"):
        episodes.run_episode("jump", P, options)
