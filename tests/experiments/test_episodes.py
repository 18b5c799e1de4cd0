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
    ("jump", episodes.EpisodeOptions(impact_intervals=0), "needs jump --contact-implicit"),
    ("jump", episodes.EpisodeOptions(retime_window=0.3), "needs jump --contact-implicit"),
])
def test_bad_requests_are_refused(name, options, named):
    with pytest.raises(RequestError, match=named):
        episodes.run_episode(name, P, options)

