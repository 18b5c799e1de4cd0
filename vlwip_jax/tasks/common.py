"""What every task shares: the planning cost, the paper's PD gains, the
constraint rows of the robot's limits and contact, and the paper's reported
numbers."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from vlwip_jax.model.params import VLWIPParams, default_params
from vlwip_jax.model.state import Y

__all__ = ["TrackingWeights", "CostWeights", "PDGains", "PAPER_MPC_RATE_HZ", "PAPER_JUMP_OPTIMAL_T",
           "PHYSICS_STEP", "SENSOR_PERIOD", "CONTROL_PERIOD", "hold_control", "interval_length",
           "hold_control_value", "interval_length", "param_key", "params_of_key",
           "state_limit_rows",
           "friction_cone_rows", "control_box", "as_data_params", "check_weights",
           "weight_vector"]


@dataclasses.dataclass(frozen=True)
class CostWeights:
    """Minimum-energy cost ``J = sum_i dt u_i^T W u_i``, ``W = diag(1/tau_scale^2,
    1/f_scale^2)`` (paper Fig. 3)."""

    tau_scale: float = 10.0  # N m
    f_scale: float = 200.0  # N

    def matrix(self) -> np.ndarray:
        return np.diag([1.0 / self.tau_scale**2, 1.0 / self.f_scale**2])


@dataclasses.dataclass(frozen=True)
class PDGains:
    """The paper's PD baseline gains (Sec. VI)."""

    kp_theta: float = 15.0
    kd_theta: float = 2.0
    kp_f: float = 1000.0
    kd_f: float = 100.0
    kp_x: float = 1.25
    kd_x: float = 2.0


PHYSICS_STEP = 1e-3  # s, the closed loops' simulator step (C MuJoCo and MJX)
# The sensors are read once per physics step (the paper adds noise "to sensor
# readings at each timestep of the simulation"): the Kalman filters' period.
SENSOR_PERIOD = PHYSICS_STEP
# Control periods [s]: the PD acts on every reading, the MPCs re-plan at 100 Hz,
# the T3 plan tracker runs at their rate.
CONTROL_PERIOD = {"pd": 1e-3, "mpc": 1e-2, "track": 1e-2}

# Paper Sec. VII, Intel Core i9-9980HK, CasADi + KNITRO: (mean, std) in Hz.
PAPER_MPC_RATE_HZ = {"drive": (109.0, 64.0), "swingup": (36.0, 13.0), "jump": (18.0, 37.0)}
PAPER_JUMP_OPTIMAL_T = 2.3  # s


def interval_length(dt: jax.Array, k) -> jax.Array:
    """The length [s] of interval ``k`` of a grid whose ``dt`` is one length
    ``()`` (uniform knots) or one per interval ``(N,)``."""
    return dt if jnp.ndim(dt) == 0 else dt[k]


def hold_control(params: VLWIPParams) -> jax.Array:
    """``[tau, f] = [0, m_b g]`` (2,): the leg carries the body, no torque --
    the static equilibrium upright, and every task's naive guess. Traced from
    ``params`` (works on batched parameters)."""
    return jnp.stack([jnp.zeros_like(params.m_b), params.m_b * params.g], axis=-1)


def hold_control_value(params: VLWIPParams) -> np.ndarray:
    """:func:`hold_control` of concrete parameters, float64 NumPy (2,)."""
    return np.array([0.0, float(params.m_b) * float(params.g)])


def param_key(params: VLWIPParams) -> tuple[float, ...]:
    """Concrete parameters as a hashable tuple: the cache key of a problem
    whose numbers are baked into its functions."""
    return tuple(float(v) for v in jax.tree_util.tree_leaves(params))


def params_of_key(key: tuple[float, ...]) -> VLWIPParams:
    """The parameters of :func:`param_key`."""
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(default_params()), key)


def as_data_params(params: VLWIPParams | None) -> VLWIPParams:
    """``params`` (default: the project's) as arrays of the default float type,
    for a problem's ``data``."""
    params = default_params() if params is None else params
    dtype = jnp.result_type(float)
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), params)


def state_limit_rows(p: VLWIPParams, l, theta) -> jax.Array:
    """``l_min <= l <= l_max``, ``theta_min <= theta <= theta_max`` as ``<= 0`` rows (4,)."""
    return jnp.stack([p.l_min - l, l - p.l_max, p.theta_min - theta, theta - p.theta_max])


def friction_cone_rows(p: VLWIPParams, lam) -> jax.Array:
    """``lam_z >= 0`` and ``|lam_x| <= mu lam_z`` as ``<= 0`` rows (3,), scaled
    by the weight so that their tolerance reads as a fraction of ``m_t g``."""
    lam_x, lam_z = lam[0], lam[1]
    scale = 1.0 / (p.m_t * p.g)
    return scale * jnp.stack([-lam_z, lam_x - p.mu * lam_z, -lam_x - p.mu * lam_z])


def control_box(p: VLWIPParams, dtype) -> tuple[jax.Array, jax.Array]:
    """``(lower, upper)`` (2,) of ``|tau| <= tau_max``, ``|f| <= f_max``."""
    hi = jnp.stack([jnp.asarray(p.tau_max, dtype), jnp.asarray(p.f_max, dtype)])
    return -hi, hi


def check_weights(weights: dict, names: tuple[str, ...]) -> dict:
    """``weights`` (a dict pytree of () values, possibly traced) with exactly
    the keys ``names``; a concrete value must be finite and >= 0. Raises
    ``ValueError`` naming the bad key or value."""
    if not isinstance(weights, dict) or set(weights) != set(names):
        got = sorted(weights) if isinstance(weights, dict) else type(weights).__name__
        raise ValueError(f"weights must be a dict with the keys {list(names)}, got {got}")
    for n in names:
        v = weights[n]
        if isinstance(v, jax.core.Tracer):
            continue
        a = np.asarray(v)
        if a.shape != () or not (np.isfinite(a) and a >= 0):
            raise ValueError(f"weight {n} must be a finite number >= 0, got {v!r}")
    return {n: weights[n] for n in names}


def weight_vector(values) -> jax.Array | np.ndarray:
    """The () ``values`` as one (n,) vector: NumPy float64 if all are
    concrete, else a stacked JAX array (weights traced as data)."""
    if any(isinstance(v, jax.core.Tracer) for v in values):
        dtype = jnp.result_type(float)
        return jnp.stack([jnp.asarray(v, dtype) for v in values])
    return np.array([float(v) for v in values])


class TrackingWeights:
    """The weights-as-data face of a frozen tracking-settings dataclass: its
    fields named in ``WEIGHT_NAMES`` (a class attribute) are the cost's
    weights, which the problem reads from its data; the rest is static."""

    WEIGHT_NAMES: tuple[str, ...] = ()

    def weights(self) -> dict:
        """``{name: float}`` of ``WEIGHT_NAMES``: the pytree the cost takes."""
        return {n: float(getattr(self, n)) for n in self.WEIGHT_NAMES}

    def with_weights(self, weights: dict):
        """These settings with the (concrete) ``weights`` of ``WEIGHT_NAMES``."""
        w = check_weights(weights, self.WEIGHT_NAMES)
        return dataclasses.replace(self, **{n: float(v) for n, v in w.items()}).validate()

    def static(self):
        """The part the problem is built from: the weights at their defaults."""
        return dataclasses.replace(self, **type(self)().weights())

    def target(self, params: VLWIPParams, **components: float) -> np.ndarray:
        """The tracked reduced state (``len(Y)``,): the leg at ``self.l_ref``
        (``None``: ``params.l_nominal``), the named ``components`` (e.g.
        ``x=1.0``, ``xd=1.0``) set, the rest 0."""
        y_ref = np.zeros(len(Y))
        y_ref[Y.l] = float(params.l_nominal) if self.l_ref is None else float(self.l_ref)
        for name, value in components.items():
            y_ref[getattr(Y, name)] = float(value)
        return y_ref
