"""What the MPC benchmarks share: one pinned core, the load average, a doc section.

Imports nothing from JAX: :func:`pin_one_core` must run before JAX is imported.
"""

from __future__ import annotations

import os
import pathlib
import platform

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def pin_one_core(core: int = 0) -> None:
    """One XLA CPU thread and this process on ``core`` (call before importing JAX)."""
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_cpu_multi_thread_eigen=false").strip()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; the platform's processor string elsewhere):
    the machines these benchmarks ran on changed between sessions."""
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def load_average() -> str:
    """The 1-minute load average, formatted ("n/a" where the OS has none)."""
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "n/a"


def write_section(begin: str, end: str, section: str, doc: pathlib.Path = DOC) -> None:
    """Replace the text between the markers ``begin`` and ``end`` of ``doc``
    by ``section`` (which carries the markers), or append it."""
    text = doc.read_text() if doc.exists() else "# Benchmarks\n"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = head + section + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    doc.write_text(text)
    print(f"wrote {doc}")
