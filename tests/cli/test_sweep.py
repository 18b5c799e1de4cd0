"""`vlwip sweep`: a tiny T5 sweep writes its outputs; bad input exits 2 naming it."""

import csv
from pathlib import Path

from vlwip_jax import cli


def _rows(out: Path):
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_cli_sweep(tmp_path, capsys):
    out = tmp_path / "cli"
    status = cli.main(["sweep", "terrain", "--controllers", "pd", "--trials", "2", "--levels", "0,0.1",
                       "--episode", "0.05", "--chunk-size", "4", "--physics", "rollout", "--out", str(out)])
    assert status == 0, capsys.readouterr().err
    assert len(_rows(out)) == 4
    assert {"results.csv", "summary.json", "fig9_terrain.png", "fig10_terrains.png"} <= {
        p.name for p in out.iterdir()}
    assert cli.main(["sweep", "terrain", "--trials", "-1", "--out", str(tmp_path / "x")]) == 2
    assert "trials" in capsys.readouterr().err
    assert cli.main(["sweep", "noise", "--levels", "0,-0.1", "--out", str(tmp_path / "x")]) == 2
    assert "sigma" in capsys.readouterr().err
    assert cli.main(["sweep", "terrain", "--controllers", "pd,lqr", "--out", str(tmp_path / "x")]) == 2
    assert "lqr" in capsys.readouterr().err
