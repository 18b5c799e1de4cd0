"""scripts/reproduce_paper.py: the pipeline runs its parts as CLI commands, records
each part's exit status and headline in results.md, and goes on after a failure."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reproduce_paper_records_an_infeasible_part_and_writes_results(tmp_path):
    rp = _load("reproduce_paper")
    keep = "plan-swingup"  # exits 2 in seconds: T2 is infeasible with the tasks.md limits
    assert rp.run(["--out", str(tmp_path), "--quick",
                   "--skip", *[p for p in rp.PARTS if p != keep]]) == 0
    text = (tmp_path / "results.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith(f"| {keep} ")]
    assert len(rows) == 1 and "exit 2" in rows[0], text
    for part in rp.PARTS:
        if part != keep:
            assert f"| {part} " not in text
