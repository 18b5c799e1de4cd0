"""Tuned controllers read back from a tuning's ``params.json`` (for the sweeps)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from vlwip_jax.tasks import GOAL_WEIGHTS, SPEED_WEIGHTS, PDGains
from vlwip_jax.tuning.gains import GAIN_NAMES
from vlwip_jax.tuning.settings import TuningError

__all__ = ["PARAMS_FILE", "read_tuned_gains", "read_tuned_weights"]

PARAMS_FILE = "params.json"


def _read_tuned(folder, controller: str, kind: str | None, names) -> dict:
    """The ``tuned`` values of ``names`` in ``folder/params.json`` of a
    ``controller`` tuning (of task ``kind``, if given), checked positive."""
    if folder is None:
        raise TuningError(f"controller '{controller}-tuned' needs --tuned DIR (the output of "
                          f"`vlwip tune {controller}`)")
    path = Path(folder) / PARAMS_FILE
    if not path.exists():
        raise TuningError(f"no {PARAMS_FILE} in {folder} (run `vlwip tune {controller} "
                          f"--out {folder}` first)")
    d = json.loads(path.read_text())
    if d.get("controller") != controller:
        raise TuningError(f"{path} holds tuned {d.get('controller')!r} parameters, "
                          f"not {controller!r}")
    if kind is not None and d.get("task") != kind:
        raise TuningError(f"{path} was tuned for the {d.get('task')!r} task, not {kind!r}")
    tuned = d.get("tuned", {})
    values = {}
    for n in names:
        v = tuned.get(n)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            what = "gain" if controller == "pd" else "weight"
            raise TuningError(f"{path}: tuned {what} {n} must be a positive number, got {v!r}")
        values[n] = float(v)
    return values


def read_tuned_gains(folder, kind: str | None = None) -> PDGains:
    """The tuned :class:`PDGains` of ``folder/params.json`` (written by ``vlwip
    tune pd``); with ``kind`` (``"terrain"``/``"noise"``) the tuning's task must
    match. Raises :class:`TuningError` naming what is missing or wrong."""
    return PDGains(**_read_tuned(folder, "pd", kind, GAIN_NAMES))


def read_tuned_weights(folder, kind: str) -> dict:
    """The tuned MPC tracking weights ``{name: float}`` of ``folder/params.json``
    (written by ``vlwip tune mpc --task kind``; the names of
    :data:`~vlwip_jax.tasks.SPEED_WEIGHTS` (``"terrain"``) or
    :data:`~vlwip_jax.tasks.GOAL_WEIGHTS` (``"noise"``)), for
    ``sweep_controller(kind, tracking_weights=...)``. Raises :class:`TuningError`."""
    if kind not in ("terrain", "noise"):
        raise TuningError(f"kind must be 'terrain' or 'noise', got {kind!r}")
    return _read_tuned(folder, "mpc", kind, SPEED_WEIGHTS if kind == "terrain" else GOAL_WEIGHTS)
