"""Tuned controllers read back from a tuning's ``params.json`` (for the sweeps)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from vlwip_jax.tasks import PDGains
from vlwip_jax.tuning.gains import GAIN_NAMES
from vlwip_jax.tuning.settings import TuningError

__all__ = ["PARAMS_FILE", "read_tuned_gains"]

PARAMS_FILE = "params.json"


def read_tuned_gains(folder, kind: str | None = None) -> PDGains:
    """The tuned :class:`PDGains` of ``folder/params.json`` (written by ``vlwip
    tune pd``); with ``kind`` (``"terrain"``/``"noise"``) the tuning's task must
    match. Raises :class:`TuningError` naming what is missing or wrong."""
    if folder is None:
        raise TuningError("controller 'pd-tuned' needs --tuned DIR (the output of `vlwip tune pd`)")
    path = Path(folder) / PARAMS_FILE
    if not path.exists():
        raise TuningError(f"no {PARAMS_FILE} in {folder} (run `vlwip tune pd --out {folder}` first)")
    d = json.loads(path.read_text())
    if d.get("controller") != "pd":
        raise TuningError(f"{path} holds tuned {d.get('controller')!r} parameters, not 'pd'")
    if kind is not None and d.get("task") != kind:
        raise TuningError(f"{path} was tuned for the {d.get('task')!r} task, not {kind!r}")
    tuned = d.get("tuned", {})
    values = {}
    for n in GAIN_NAMES:
        v = tuned.get(n)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise TuningError(f"{path}: tuned gain {n} must be a positive number, got {v!r}")
        values[n] = float(v)
    return PDGains(**values)
