"""The results folder of a sweep: one Parquet part per finished batch, and a summary.

Layout of ``RESULTS/``:

* ``sweep.toml``: the sweep file the results came from (its last run);
* ``parts/part-*.parquet``: the rows (:mod:`groundstation.sweep.runs`), one file per
  finished batch, each written to a temporary name in the same folder, flushed to disk
  and renamed, so a part is either whole or absent: an interrupted sweep (Ctrl-C, a
  killed process, a power cut) loses at most the batches in flight;
* ``parts/runs-*.parquet``: many small parts compacted into one (:func:`compact`), at the
  end of a sweep with more than :data:`COMPACT_OVER` parts; the small ones are deleted
  only after the big one is in place, and a run found twice is read once;
* ``summary.md``, ``summary.json``: the report of the last sweep or ``gs sweep report``.

Every part has the same schema (:data:`SCHEMA`): a column per setting, per metric (null
where the run failed or the metric was not kept) and per row field. Why Parquet: typed
columns, compressed, one file per batch appends without rewriting, and pyarrow, pandas,
polars and DuckDB read the folder as one table.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, get_args, get_type_hints

import pyarrow as pa
import pyarrow.parquet as pq

from groundstation.sweep.runs import METRICS, VERSION_MISMATCH, RunSettings

COMPACT_OVER = 64
"""A sweep that leaves more parts than this compacts them into one file."""

_INT_METRICS = ("outside_u", "fallbacks", "steps", "horizon_flown")


def _setting_type(annotation: Any) -> pa.DataType:
    kinds = set(get_args(annotation)) or {annotation}
    kinds.discard(type(None))
    kind = kinds.pop()
    return {str: pa.string(), int: pa.int64(), float: pa.float64(), bool: pa.bool_()}[kind]


def _schema() -> pa.Schema:
    hints = get_type_hints(RunSettings)
    columns = [
        pa.field("key", pa.string()),
        pa.field("status", pa.string()),
        pa.field("error", pa.string()),
    ]
    columns += [
        pa.field(f.name, _setting_type(hints[f.name])) for f in dataclasses.fields(RunSettings)
    ]
    columns += [pa.field(m, pa.int64() if m in _INT_METRICS else pa.float64()) for m in METRICS]
    columns += [
        pa.field("wall_time_s", pa.float64()),
        pa.field("code_version", pa.string()),
        pa.field("worker", pa.string()),
        pa.field("finished_at", pa.float64()),
    ]
    return pa.schema(columns)


SCHEMA = _schema()
"""The columns of every part."""


class ResultsStore:
    """The results folder ``root`` (module docstring); created when first written."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.parts = self.root / "parts"
        self._written = 0

    def write_spec(self, text: str) -> None:
        """Keep the sweep file's text beside the results."""
        self.root.mkdir(parents=True, exist_ok=True)
        _write_atomically(self.root / "sweep.toml", text.encode())

    def write_rows(self, rows: Sequence[Mapping[str, Any]], kept: Sequence[str] = METRICS) -> Path:
        """Write ``rows`` as one new part, atomically; metrics not in ``kept`` are null."""
        self.parts.mkdir(parents=True, exist_ok=True)
        self._written += 1
        name = f"part-{time.time_ns()}-{os.getpid()}-{self._written:06d}.parquet"
        table = rows_to_table(rows, kept)
        return _write_table_atomically(self.parts / name, table)

    def part_files(self) -> list[Path]:
        """The part files, oldest first (temporary files are never listed)."""
        if not self.parts.is_dir():
            return []
        return sorted(p for p in self.parts.glob("*.parquet") if not p.name.startswith("."))

    def read_table(self) -> pa.Table:
        """Every row, once per key (the last finished when a run was written twice)."""
        files = self.part_files()
        if not files:
            return SCHEMA.empty_table()
        table = pa.concat_tables(
            [pq.read_table(f).cast(SCHEMA) for f in files], promote_options="default"
        )
        return _last_per_key(table)

    def read_rows(self) -> list[dict[str, Any]]:
        """Every row as a dict (:meth:`read_table`)."""
        return self.read_table().to_pylist()

    def done_keys(self, retry_errors: bool = False) -> set[str]:
        """Keys of the runs written so far, but those refused by a worker of other code
        (and, with ``retry_errors``, every ``"error"`` run): those are to fly again."""
        table = self.read_table().select(["key", "status", "error"])
        done = set()
        for key, status, error in zip(
            *(table[c].to_pylist() for c in table.column_names), strict=True
        ):
            if status == "error" and (retry_errors or VERSION_MISMATCH in (error or "")):
                continue
            done.add(key)
        return done

    def compact(self) -> Path | None:
        """Fold every part into one ``runs-*`` file when there are more than
        :data:`COMPACT_OVER` (module docstring); the new file, or ``None``."""
        files = self.part_files()
        if len(files) <= COMPACT_OVER:
            return None
        table = self.read_table()
        path = _write_table_atomically(self.parts / f"runs-{time.time_ns()}.parquet", table)
        for old in files:
            old.unlink(missing_ok=True)
        return path

    def write_text(self, name: str, text: str) -> Path:
        """Write ``RESULTS/name`` atomically (the summaries)."""
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / name
        _write_atomically(path, text.encode())
        return path


def rows_to_table(rows: Iterable[Mapping[str, Any]], kept: Sequence[str] = METRICS) -> pa.Table:
    """``rows`` as a table of :data:`SCHEMA` (missing columns null)."""
    dropped = [m for m in METRICS if m not in kept]
    clean = [{**row, **dict.fromkeys(dropped)} for row in rows]
    return pa.Table.from_pylist(clean, schema=SCHEMA)


def _last_per_key(table: pa.Table) -> pa.Table:
    keys = table["key"].to_pylist()
    finished = table["finished_at"].to_pylist()
    best: dict[str, int] = {}
    for i, (key, at) in enumerate(zip(keys, finished, strict=True)):
        j = best.get(key)
        if j is None or (at or 0.0) >= (finished[j] or 0.0):
            best[key] = i
    if len(best) == len(keys):
        return table
    return table.take(sorted(best.values()))


def _write_table_atomically(path: Path, table: pa.Table) -> Path:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".parquet")
    try:
        with os.fdopen(fd, "wb") as handle:
            pq.write_table(table, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _write_atomically(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


__all__ = ["COMPACT_OVER", "SCHEMA", "ResultsStore", "rows_to_table"]
