"""What the ``vlwip`` subcommands share: argument types, the ``--param``
overrides, the output options, the progress line, and the exit statuses.

Bad input ends with one line on stderr, ``vlwip <command>: error: ...``, and
exit status :data:`EXIT_USAGE`; a plan that did not converge or an episode
that missed its goal ends with :data:`EXIT_FAILED`.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

from vlwip_jax.experiments.common import RequestError
from vlwip_jax.model.params import ParameterError, VLWIPParams
from vlwip_jax.model.terrain import TerrainError

__all__ = ["EXIT_OK", "EXIT_USAGE", "EXIT_FAILED", "BAD_INPUT", "UsageError", "positive",
           "non_negative", "finite", "gif_rate", "positive_int", "name_list", "float_list",
           "add_params_option", "params_from", "add_output_options", "progress"]

EXIT_OK = 0
EXIT_USAGE = 2  # bad input (argparse's status too)
EXIT_FAILED = 3  # the plan did not converge, or the episode missed its goal


class UsageError(ValueError):
    """Bad command-line input; reported as ``vlwip <cmd>: error: ...``, exit 2."""


# The errors that mean bad input: reported in one line, exit status 2.
BAD_INPUT = (UsageError, RequestError, ParameterError, TerrainError, OSError)


# -- argument types --------------------------------------------------------------

def _number(kind: str, test: Callable[[float], bool]) -> Callable[[str], float]:
    """An argparse ``type`` for a float that must be ``kind`` (``test`` holds)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (np.isfinite(value) and test(value)):
            raise argparse.ArgumentTypeError(f"must be {kind}, got {text}")
        return value
    parse.__name__ = f"{kind} number"
    return parse


positive = _number("positive", lambda v: v > 0)
non_negative = _number("non-negative", lambda v: v >= 0)
finite = _number("finite", lambda v: True)
gif_rate = _number("in (0, 50] (GIF frame delays)", lambda v: 0 < v <= 50)


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def name_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of names, got {text!r}")
    return names


def float_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
    return values


# -- shared options --------------------------------------------------------------

def _param_override(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` for a :class:`VLWIPParams` field."""
    fields = [f.name for f in dataclasses.fields(VLWIPParams)]
    name, sep, value = text.partition("=")
    if not sep or name not in fields:
        raise argparse.ArgumentTypeError(
            f"expected NAME=VALUE with NAME one of {', '.join(fields)}; got {text!r}"
        )
    return name, finite(value)


def add_params_option(parser: argparse.ArgumentParser) -> None:
    """``--param NAME=VALUE`` (repeatable): robot parameter overrides."""
    defaults = VLWIPParams().as_dict()
    parser.add_argument(
        "--param", metavar="NAME=VALUE", type=_param_override, action="append", default=[],
        help="override a robot parameter (repeatable), e.g. --param mu=0.5; defaults: "
        + ", ".join(f"{k}={v:g}" for k, v in defaults.items()),
    )


def params_from(args: argparse.Namespace) -> VLWIPParams:
    """The robot parameters with ``--param``'s overrides (``ParameterError`` if invalid)."""
    return VLWIPParams().replace(**dict(args.param))


def add_output_options(parser: argparse.ArgumentParser, default_out: Path) -> None:
    """``--out``, ``--no-gif`` and ``--fps``."""
    parser.add_argument("--out", type=Path, default=default_out,
                        help="output folder (default: %(default)s)")
    parser.add_argument("--no-gif", action="store_true", help="skip the animation")
    parser.add_argument("--fps", type=gif_rate, default=30.0,
                        help="animation frame rate, at most 50 (default: %(default)g)")


def progress(message: str) -> None:
    """A progress line on stdout."""
    print(f"[vlwip] {message}", flush=True)
