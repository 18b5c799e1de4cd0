"""A sweep's files on disk: chunk files that prove they are whole, the
results table rebuilt from them, and the arguments' record.

A chunk file is the CSV of one chunk's episodes sealed by a last line with its
controller, index, row count, the arguments' digest and the SHA-256 of the
rest (:func:`seal`, :func:`read_chunk`); every write is atomic. ``config`` is
anything with ``to_json()`` (a :class:`~vlwip_jax.experiments.sweeps.SweepConfig`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
from pathlib import Path
from typing import Sequence

from vlwip_jax.experiments.common import RequestError

__all__ = ["SweepError", "CHUNK_SEAL", "write_atomic", "rows_csv", "seal", "read_chunk",
           "read_results", "chunk_expectation", "chunk_is_whole", "check_out", "write_results"]


class SweepError(RequestError):
    """Bad sweep input (unknown controller or kind, negative trials or levels,
    an output folder holding another sweep, a damaged chunk file); the message
    names it."""


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def rows_csv(rows: list[dict], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    return buf.getvalue()


CHUNK_SEAL = "# chunk"  # the last line of a chunk file: what it holds, and its checksum


def _config_digest(config) -> str:
    return hashlib.sha256(json.dumps(config.to_json(), sort_keys=True).encode()).hexdigest()[:16]


def seal(body: str, name: str, index: int, rows: int, config) -> str:
    """``body`` (the CSV text) with its seal: controller, chunk index, row
    count, the sweep's arguments (digest) and the SHA-256 of the body."""
    digest = hashlib.sha256(body.encode()).hexdigest()
    return (f"{body}{CHUNK_SEAL} controller={name} index={index} rows={rows} "
            f"config={_config_digest(config)} sha256={digest}\n")


def _typed(r: dict) -> dict:
    return {k: (v if k == "controller" else (v == "True") if k == "terminated" else
                int(v) if k in ("trial", "seed", "steps", "fallbacks") else float(v))
            for k, v in r.items()}


def read_chunk(path: Path, expect: dict | None = None) -> list[dict]:
    """The typed rows of one chunk file, after proving it whole: its seal
    line is there, the SHA-256 of the rest matches, the row count is the
    sealed one, and (``expect``: ``controller``, ``index``, ``rows``,
    ``config``) it is the chunk that was asked for. Raises
    :class:`SweepError` naming the file and what is wrong."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise SweepError(f"chunk file {path} is corrupt: not UTF-8 text") from None
    body, _, seal = text.rstrip("\n").rpartition("\n")
    if not seal.startswith(CHUNK_SEAL):
        raise SweepError(f"chunk file {path} is incomplete: no seal line (cut short, emptied "
                         "or written by an older version)")
    fields = dict(f.split("=", 1) for f in seal[len(CHUNK_SEAL):].split() if "=" in f)
    body += "\n"
    if fields.get("sha256") != hashlib.sha256(body.encode()).hexdigest():
        raise SweepError(f"chunk file {path} is corrupt: its checksum does not match")
    for key, want in (expect or {}).items():
        if fields.get(key) != str(want):
            raise SweepError(f"chunk file {path} holds {key} {fields.get(key)}, expected {want}")
    try:
        rows = [_typed(r) for r in csv.DictReader(io.StringIO(body))]
    except (ValueError, TypeError) as err:
        raise SweepError(f"chunk file {path} is corrupt: {err}") from None
    if str(len(rows)) != fields.get("rows"):
        raise SweepError(f"chunk file {path} holds {len(rows)} rows, sealed with "
                         f"{fields.get('rows')}")
    return rows


def read_results(out: Path) -> list[dict]:
    """All rows of the chunk files in ``out/chunks`` (typed), in chunk order;
    every file is checked whole (:func:`read_chunk`)."""
    rows = []
    for f in sorted((Path(out) / "chunks").glob("*.csv")):
        name, _, index = f.stem.rpartition("-")  # <controller>-<index>.csv
        rows += read_chunk(f, {"controller": name, "index": int(index) if index.isdigit()
                               else index})
    return rows


def chunk_expectation(name: str, index: int, chunk, config) -> dict:
    return {"controller": name, "index": index, "rows": chunk[0].size,
            "config": _config_digest(config)}


def chunk_is_whole(path: Path, expect: dict, progress) -> bool:
    """Whether a finished chunk can be kept; a bad one is removed (and named)."""
    if not path.exists():
        return False
    try:
        read_chunk(path, expect)
        return True
    except SweepError as err:
        if progress is not None:
            print(f"sweep: {err}; recomputing it", file=progress, flush=True)
        path.unlink()
        return False


def check_out(out: Path, config, fresh: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "chunks").mkdir(exist_ok=True)
    path = out / "config.json"
    want = config.to_json()
    if path.exists() and not fresh:
        have = json.loads(path.read_text())
        if have != json.loads(json.dumps(want)):
            diff = sorted(k for k in set(have) | set(want) if have.get(k) != json.loads(json.dumps(want)).get(k))
            raise SweepError(f"{out} holds a sweep with other arguments (differ: {', '.join(diff)}); "
                             "use another --out or --fresh")
    if fresh:
        for f in (out / "chunks").glob("*.csv"):
            f.unlink()
    write_atomic(path, json.dumps(want, indent=2) + "\n")


def write_results(out: Path, columns) -> None:
    """``out/results.csv`` rebuilt from every chunk file."""
    rows = read_results(out)
    write_atomic(out / "results.csv", rows_csv(
        [{k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()} for r in rows],
        columns))
