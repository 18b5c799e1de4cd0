"""Terrain profiles ``h(x)`` [m] along the direction of travel.

Each terrain is a pytree (its numbers are data, so terrains can be ``vmap``-ped
and differentiated) with an elementwise ``height(x)``; :func:`slope` gives
``h'(x)`` by autodiff. Edges are C^2-smooth (a quintic smoothstep over a short
width) so that the contact normal, taken from the slope, is defined everywhere
and gradients through contact stay finite.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Flat", "Pit", "Step", "Perlin", "Sum", "flat", "pit", "step", "perlin", "combine",
    "height", "slope", "smoothstep", "TerrainError",
]


class TerrainError(ValueError):
    """A terrain was asked for with meaningless numbers; the message names them."""


def smoothstep(t):
    """Quintic ``6t^5 - 15t^4 + 10t^3`` on [0, 1], clamped outside (C^2)."""
    t = jnp.clip(t, 0.0, 1.0)
    return t**3 * (t * (6.0 * t - 15.0) + 10.0)


class Flat(NamedTuple):
    """Level ground at ``level`` [m]."""

    level: Any = 0.0

    def height(self, x):
        return jnp.zeros_like(x) + self.level


class Pit(NamedTuple):
    """A hole between ``start`` and ``end`` [m] in level ground at 0.

    The ground is exactly 0 for ``x <= start`` and ``x >= end``; the walls drop
    to ``-depth`` within ``edge_width`` inside the hole, so a wheel centre at
    ``x <= start`` still stands on solid ground (the T3 gap ``[g-, g+]``).
    """

    start: Any = 1.0
    end: Any = 1.5
    depth: Any = 1.0
    edge_width: Any = 0.02

    def height(self, x):
        down = smoothstep((x - self.start) / self.edge_width)
        up = smoothstep((self.end - x) / self.edge_width)
        return -self.depth * down * up


class Step(NamedTuple):
    """A step of ``rise`` [m] (negative: a drop) at ``position`` [m], rising
    over ``edge_width`` after it."""

    position: Any = 1.0
    rise: Any = 0.1
    edge_width: Any = 0.02

    def height(self, x):
        return self.rise * smoothstep((x - self.position) / self.edge_width)


class Perlin(NamedTuple):
    """Seeded 1-D Perlin (gradient) noise, normalised to heights in [0, amplitude].

    Attributes:
      gradients: lattice gradients in [-1, 1], (octaves, n0 * 2**(octaves-1)).
        Octave ``o`` uses its first ``n0 * 2**o`` entries, periodically, so the
        profile repeats after ``n0 * wavelength``.
      amplitude: the height range H [m].
      wavelength: base lattice spacing [m].
      persistence: amplitude ratio between successive octaves.
      flat_until: the ground is flat (0) for ``x < flat_until`` [m] and ramps
        into the noise over one base wavelength after it.
      offset, scale: min-max normalisation of the raw noise over one period.
    """

    gradients: jax.Array
    amplitude: Any
    wavelength: Any
    persistence: Any
    flat_until: Any
    offset: Any
    scale: Any

    def raw(self, x):
        octaves, n_max = self.gradients.shape
        n0 = n_max // 2 ** (octaves - 1)
        total = jnp.zeros_like(x)
        for o in range(octaves):  # static, small: unrolled at trace time
            n = n0 * 2**o
            u = x / self.wavelength * 2**o
            i = jnp.floor(u)
            t = u - i
            i = i.astype(jnp.int32)
            g0 = self.gradients[o, jnp.mod(i, n)]
            g1 = self.gradients[o, jnp.mod(i + 1, n)]
            total = total + self.persistence**o * (
                g0 * t + smoothstep(t) * (g1 * (t - 1.0) - g0 * t)
            )
        return total

    def height(self, x):
        ramp = smoothstep((x - self.flat_until) / self.wavelength)
        # The clip only trims what the normalisation grid missed (~1e-4 of H).
        unit = jnp.clip((self.raw(x) - self.offset) / self.scale, 0.0, 1.0)
        return self.amplitude * ramp * unit


class Sum(NamedTuple):
    """The sum of several profiles' heights (e.g. a pit followed by a step):
    ``parts`` is a tuple of terrains, its length static."""

    parts: tuple

    def height(self, x):
        return sum(part.height(x) for part in self.parts)


def flat(level=0.0) -> Flat:
    return Flat(level=level)


def pit(start, end, depth, edge_width=0.02) -> Pit:
    """A pit ``depth`` [m] deep between ``start`` and ``end`` [m], edges smoothed over ``edge_width``."""
    _check_concrete(start=start, end=end, depth=depth, edge_width=edge_width)
    if _concrete(start) and _concrete(end) and np.any(np.asarray(end) <= np.asarray(start)):
        raise TerrainError(f"pit end must exceed start, got start={start!r}, end={end!r}")
    if _concrete(depth) and np.any(np.asarray(depth) <= 0):
        raise TerrainError(f"pit depth must be positive, got {depth!r}")
    if _concrete(edge_width) and _concrete(start) and _concrete(end) and np.any(
        2 * np.asarray(edge_width) > np.asarray(end) - np.asarray(start)
    ):
        raise TerrainError(
            f"pit edge_width={edge_width!r} must be at most half the pit width "
            f"{np.asarray(end) - np.asarray(start)!r}"
        )
    return Pit(start=start, end=end, depth=depth, edge_width=edge_width)


def step(position, rise, edge_width=0.02) -> Step:
    _check_concrete(position=position, rise=rise, edge_width=edge_width)
    return Step(position=position, rise=rise, edge_width=edge_width)


def perlin(
    key: jax.Array,
    amplitude=0.1,
    *,
    wavelength=1.0,
    octaves: int = 3,
    persistence=0.5,
    flat_until=0.5,
    period_wavelengths: int = 32,
) -> Perlin:
    """The T5 terrain: Perlin noise with heights in ``[0, amplitude]`` [m].

    Args:
      key: ``jax.random`` key (the terrain's seed); may be traced, so
        ``jax.vmap(lambda k: perlin(k, H))(keys)`` builds a batch of terrains.
      amplitude: H [m], ``>= 0``.
      wavelength: base wavelength [m]. octaves: number of octaves (static).
      persistence: amplitude ratio between octaves.
      flat_until: flat ground before this x [m].
      period_wavelengths: base lattice points per period (static).
    """
    if not isinstance(octaves, int) or octaves < 1:
        raise TerrainError(f"octaves must be a positive int, got {octaves!r}")
    if not isinstance(period_wavelengths, int) or period_wavelengths < 2:
        raise TerrainError(f"period_wavelengths must be an int >= 2, got {period_wavelengths!r}")
    _check_concrete(amplitude=amplitude, wavelength=wavelength, persistence=persistence)
    if _concrete(amplitude) and np.any(np.asarray(amplitude) < 0):
        raise TerrainError(f"amplitude must be non-negative, got {amplitude!r}")
    if _concrete(wavelength) and np.any(np.asarray(wavelength) <= 0):
        raise TerrainError(f"wavelength must be positive, got {wavelength!r}")
    n_max = period_wavelengths * 2 ** (octaves - 1)
    gradients = jax.random.uniform(key, (octaves, n_max), minval=-1.0, maxval=1.0)
    unnormalised = Perlin(gradients, amplitude, wavelength, persistence, flat_until, 0.0, 1.0)
    samples_per_wavelength = 32 * 2 ** (octaves - 1)
    grid = jnp.arange(period_wavelengths * samples_per_wavelength) / samples_per_wavelength
    values = unnormalised.raw(grid * wavelength)
    lo, hi = jnp.min(values), jnp.max(values)
    return unnormalised._replace(offset=lo, scale=jnp.maximum(hi - lo, 1e-9))


def combine(*parts) -> Sum:
    """:class:`Sum` of ``parts`` (at least one terrain)."""
    if not parts:
        raise TerrainError("combine needs at least one terrain")
    return Sum(parts=tuple(parts))


def height(terrain, x):
    """``h(x)`` [m], elementwise over ``x``."""
    return terrain.height(jnp.asarray(x))


def slope(terrain, x):
    """``h'(x)`` [-], elementwise over ``x``."""
    return jnp.vectorize(jax.grad(terrain.height))(jnp.asarray(x, dtype=jnp.result_type(float)))


def _concrete(v) -> bool:
    return not isinstance(v, jax.core.Tracer)


def _check_concrete(**values):
    for name, v in values.items():
        if _concrete(v) and not np.all(np.isfinite(np.asarray(v, dtype=float))):
            raise TerrainError(f"{name} must be finite, got {v!r}")
