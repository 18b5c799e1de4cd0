"""scripts/reproduce_paper.py: the pipeline runs its parts with the library functions
of the CLI commands, records each part's exit status and headline in results.md, and
goes on after a failure."""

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
    keep = "plan-swingup-paper"  # exits 2 in seconds: T2 from -pi/2 is infeasible
    assert rp.run(["--out", str(tmp_path), "--quick",
                   "--skip", *[p for p in rp.PARTS if p != keep]]) == 0
    text = (tmp_path / "results.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith(f"| {keep} ")]
    assert len(rows) == 1 and "exit 2" in rows[0], text
    for part in rp.PARTS:
        if part != keep:
            assert f"| {part} " not in text


def test_reproduce_paper_keeps_earlier_parts_in_the_same_folder(tmp_path):
    """A part recorded by an earlier run into the same folder stays in results.md."""
    import json

    rp = _load("reproduce_paper")
    earlier = {"plan-drive": {"row": "| plan-drive | exit 0 | 12 | converged True |",
                              "status": 0, "seconds": 12.0, "sweep": None}}
    (tmp_path / "results.json").write_text(json.dumps(earlier))
    assert rp.run(["--out", str(tmp_path), "--quick",
                   "--skip", *[p for p in rp.PARTS if p != "plan-swingup-paper"]]) == 0
    text = (tmp_path / "results.md").read_text()
    lines = text.splitlines()
    # in the order of PARTS, the earlier part first
    assert lines.index(earlier["plan-drive"]["row"]) < next(
        i for i, line in enumerate(lines) if line.startswith("| plan-swingup-paper "))
    assert set(json.loads((tmp_path / "results.json").read_text())) == {
        "plan-drive", "plan-swingup-paper"}
