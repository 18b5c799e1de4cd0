"""What the experiments share: the two ways a request ends without a result,
the progress callback, and the check that an output folder can be written
before minutes of work go into it."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

__all__ = ["RequestError", "PlanFailed", "Progress", "quiet", "check_writable"]

Progress = Callable[[str], None]
"""Called with one line of text per step of an experiment (no newline)."""


class RequestError(ValueError):
    """A request that cannot run: contradictory or infeasible numbers, or an
    option that does not apply to the task. The message names the value, as
    the ``vlwip`` option that sets it (``--x-goal 1000``)."""


class PlanFailed(RuntimeError):
    """A plan that an experiment needs (the T1 plan of the PD, the T3 plan of
    the jump controllers) did not converge."""


def quiet(message: str) -> None:
    """A :data:`Progress` that says nothing."""


def check_writable(folder: Path | str) -> None:
    """Raise :class:`RequestError` unless ``folder`` is a writable folder or
    can be made one; creates nothing (a refused request leaves no trace)."""
    folder = Path(folder)
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise RequestError(f"--out {folder}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise RequestError(f"--out {folder}: {probe} is not writable")
