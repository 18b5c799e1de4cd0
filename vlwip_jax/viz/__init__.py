"""Figures and animations of VL-WIP trajectories.

* :func:`plot_trajectory` -- a 3 x 5 panel PNG (:func:`trajectory_figure`):
  the five coordinates, their rates, the two controls with their limits and
  the contact forces against time, optionally shaded by phase like the
  paper's Fig. 7; a contact panel without data is left out
  (:mod:`~vlwip_jax.viz.figures`);
* :func:`animate_trajectory` -- a GIF of the planar robot on its terrain
  (:mod:`~vlwip_jax.viz.animation`);
* :func:`contact_phases` -- ground / flight / post-touchdown labels from the
  wheel gap, for the shading.

Both take a :class:`vlwip_jax.sim.Trajectory` (or anything with its fields)
and build :class:`matplotlib.figure.Figure` objects directly, not through
``pyplot``: they neither change nor depend on the global backend.
"""

from vlwip_jax.viz.animation import animate_trajectory
from vlwip_jax.viz.figures import (PHASE_COLORS, PHASE_NAMES, contact_phases, plot_trajectory,
                                   trajectory_figure)

__all__ = ["PHASE_NAMES", "PHASE_COLORS", "contact_phases", "trajectory_figure",
           "plot_trajectory", "animate_trajectory"]
