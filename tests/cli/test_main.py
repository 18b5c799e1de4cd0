"""The `vlwip` console script: help lists the subcommands."""

import subprocess
import sys
from pathlib import Path


def console_script() -> list[str]:
    """The installed `vlwip` next to this interpreter, else `python -m`."""
    exe = Path(sys.executable).with_name("vlwip")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "vlwip_jax.cli"]


def test_help_exits_0_and_lists_simulate_and_plan():
    result = subprocess.run([*console_script(), "--help"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert "simulate" in result.stdout and "plan" in result.stdout
