"""The results of a sweep: a Parquet dataset, one folder of part files, one row per point.

Each part is written under a hidden temporary name (``.part-*.tmp``, which readers skip) and
renamed once its footer is on disk, so a run killed at any moment leaves only complete parts.
Every part has the same explicit schema (the spec's parameters by path, then the task's
result columns), so the dataset reads as one table.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from stribeck.core.errors import DataError, ParameterError
from stribeck.core.sweep.params import PARAMS
from stribeck.core.sweep.spec import SweepSpec

_TRACK = [
    ("mean_rms_rps", pa.float64()),
    ("last_rms_rps", pa.float64()),
    ("cycle_rms_rps", pa.list_(pa.float64())),
    ("max_abs_error_rps", pa.float64()),
    ("trip", pa.string()),
]
RESULT_COLUMNS: dict[str, list[tuple[str, pa.DataType]]] = {
    "track": _TRACK,
    "diagnose": [
        ("truth", pa.string()),
        ("top_effect", pa.string()),
        ("found", pa.string()),
        ("correct", pa.bool_()),
        ("heldout_shrink", pa.float64()),
        ("unexplained", pa.float64()),
    ],
    "identify-train-track": [*_TRACK, ("train_sse_A2", pa.float64()), ("train_epochs", pa.int64())],
}
META_COLUMNS = [
    ("error", pa.string()),
    ("elapsed_s", pa.float64()),
    ("seed", pa.int64()),
    ("spec_hash", pa.string()),
    ("task", pa.string()),
    ("worker", pa.string()),
    ("versions", pa.string()),
    ("finished_unix_s", pa.float64()),
]
_ARROW = {float: pa.float64(), int: pa.int64(), str: pa.string(), bool: pa.bool_()}


def schema(spec: SweepSpec) -> pa.Schema:
    cols = [("point", pa.int64())]
    cols += [(p, _ARROW[PARAMS[p].kind]) for p in spec.paths]
    cols += RESULT_COLUMNS[spec.task] + META_COLUMNS
    return pa.schema(cols, metadata={"spec_hash": spec.hash, "task": spec.task})


class ResultStore:
    """The dataset folder ``path`` for the rows of ``spec``."""

    def __init__(self, path: str | Path, spec: SweepSpec) -> None:
        self.path = Path(path)
        self.spec = spec
        self.schema = schema(spec)
        if self.path.exists() and not self.path.is_dir():
            raise ParameterError(f"--out {self.path}: exists and is not a folder (a Parquet dataset is a folder)")

    def parts(self) -> list[Path]:
        return sorted(self.path.glob("part-*.parquet")) if self.path.is_dir() else []

    def done(self) -> set[int]:
        """The points already in the dataset (a different spec's dataset is an error)."""
        if not self.parts():
            return set()
        t = read_dataset(self.path, columns=["point", "spec_hash"])
        hashes = set(t.column("spec_hash").to_pylist())
        if hashes - {self.spec.hash}:
            raise ParameterError(
                f"--out {self.path}: holds rows of another spec (hash {sorted(hashes)[0]}, this spec is "
                f"{self.spec.hash}); choose another --out"
            )
        return set(t.column("point").to_pylist())

    def remove_stale(self) -> int:
        """Remove the temporary files a killed run left behind; how many there were."""
        stale = list(self.path.glob(".part-*.tmp")) if self.path.is_dir() else []
        for p in stale:
            p.unlink(missing_ok=True)
        return len(stale)

    def write(self, rows: list[dict]) -> Path:
        """One part file with ``rows``, complete or not at all."""
        self.path.mkdir(parents=True, exist_ok=True)
        table = pa.Table.from_pylist(rows, schema=self.schema)
        first = min(r["point"] for r in rows)
        name = f"part-{first:08d}-{uuid.uuid4().hex[:8]}.parquet"
        tmp = self.path / f".{name}.tmp"
        pq.write_table(table, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, self.path / name)
        return self.path / name


def read_dataset(path: str | Path, columns: list[str] | None = None) -> pa.Table:
    """The whole dataset as one table, sorted by point."""
    p = Path(path)
    if not p.is_dir() or not any(p.glob("part-*.parquet")):
        raise DataError(f"{p}: no sweep results here (a folder of part-*.parquet files)")
    try:
        t = ds.dataset(p, format="parquet").to_table(columns=columns)
    except (pa.ArrowInvalid, OSError) as exc:
        raise DataError(f"{p}: cannot read the dataset: {exc}") from None
    return t.sort_by("point") if "point" in t.column_names else t
