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


def test_the_cache_directory_follows_the_environment(tmp_path):
    from vlwip_jax.cli import compilation_cache_dir
    assert compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/x"}) is None  # JAX's own
    for off in ("0", "off", "", "False"):
        assert compilation_cache_dir({"VLWIP_COMPILATION_CACHE": off}) is None
    assert compilation_cache_dir({"VLWIP_COMPILATION_CACHE": str(tmp_path)}) == tmp_path
    assert compilation_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "vlwip_jax" / "jax"
    assert compilation_cache_dir({}).parts[-3:] == (".cache", "vlwip_jax", "jax")


def test_the_console_script_caches_its_compilation_and_reads_it_back(tmp_path):
    """A second run of the same command finds its compiled solver in the
    cache (the directory the first run filled) and plans the same T1."""
    import json
    import os
    cache = tmp_path / "cache"
    # every program cached, however fast it compiled: the second run then
    # adds nothing, whatever the machine's load
    env = {**os.environ, "VLWIP_COMPILATION_CACHE": str(cache),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    costs = []
    for run in ("first", "second"):
        result = subprocess.run([*console_script(), "plan", "drive", "--no-gif", "--out",
                                 str(tmp_path / run)], capture_output=True, text=True,
                                timeout=600, env=env)
        assert result.returncode == 0, result.stderr
        entries = sorted(p.name for p in cache.iterdir())
        assert entries, "the first run wrote nothing to the cache"
        if run == "first":
            first_entries = entries
        costs.append(json.loads((tmp_path / run / "summary.json").read_text())["cost"])
    assert entries == first_entries  # nothing compiled anew: every program was read back
    assert costs[0] == costs[1]
