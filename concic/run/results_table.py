"""The results table of a sweep: ``DIR/results.parquet``, a folder of Parquet part files.

Rows are appended as runs finish: every flush writes one new part file (to a
temporary name, then renamed), so the table read at any moment is whole, never
a half-written file; ``read_results`` merges the parts with ``pyarrow.dataset``
and keeps the last row of a hash (a run retried after a crash between writes).
At the end of a sweep ``compact`` rewrites the parts as one, the same way.
"""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa

from concic.run.metrics import TRACKING_METRICS

TABLE_NAME = "results.parquet"
METRICS = (*TRACKING_METRICS, "path_completion", "end_time_s")
# a run's metrics are kept only when it ran to a verdict on the path (implausible included:
# its numbers are what the models gave, flagged by the monitors); otherwise null
METRIC_STATUSES = ("completed", "left_path", "implausible")
BASE_COLUMNS = (
    ("index", pa.int64()),
    ("scenario_hash", pa.string()),
    ("status", pa.string()),
    ("reason", pa.string()),
    ("seed", pa.int64()),
    ("wall_time_s", pa.float64()),
    ("worker", pa.string()),
    ("recording", pa.string()),
)


def value_type(values: Sequence[Any]) -> pa.DataType:
    """The column type of a swept parameter's values."""
    if all(isinstance(v, bool) for v in values):
        return pa.bool_()
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return pa.float64()
    return pa.string()


def schema(parameter_types: Mapping[str, pa.DataType]) -> pa.Schema:
    fields = [pa.field(n, t) for n, t in BASE_COLUMNS]
    fields += [pa.field(k, t) for k, t in parameter_types.items()]
    fields += [pa.field(m, pa.float64()) for m in METRICS]
    return pa.schema(fields)


class ResultsWriter:
    """Buffers rows and writes them as part files, at most every ``flush_every_s``."""

    def __init__(self, out_dir: Path, table_schema: pa.Schema, flush_every_s: float = 1.0):
        self.folder = Path(out_dir) / TABLE_NAME
        self.folder.mkdir(parents=True, exist_ok=True)
        self.schema = table_schema
        self.flush_every_s = flush_every_s
        self._rows: list[dict[str, Any]] = []
        self._last = time.monotonic()

    def add(self, row: Mapping[str, Any]) -> None:
        self._rows.append(dict(row))
        if time.monotonic() - self._last >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        self._last = time.monotonic()
        if not self._rows:
            return
        cols = {f.name: [r.get(f.name) for r in self._rows] for f in self.schema}
        table = pa.Table.from_pydict(cols, schema=self.schema)
        stamp = f"{time.time_ns():020d}"
        write_part(self.folder, table, f"part-{stamp}-{uuid.uuid4().hex[:8]}.parquet")
        self._rows = []


def write_part(folder: Path, table: pa.Table, name: str) -> Path:
    import pyarrow.parquet as pq

    tmp = folder / f".{name}.tmp"
    pq.write_table(table, tmp)
    final = folder / name
    os.replace(tmp, final)  # readers see the whole part or none of it
    return final


def parts(out_dir: Path) -> list[Path]:
    folder = Path(out_dir) / TABLE_NAME
    if not folder.is_dir():
        return []
    return sorted(folder.glob("part-*.parquet"))


def read_results(out_dir: str | Path) -> pa.Table:
    """Every row written so far (one per hash, the latest); an empty table if none."""
    import pyarrow.compute as pc
    import pyarrow.dataset as ds

    files = parts(Path(out_dir))
    if not files:
        return pa.table({})
    table = ds.dataset([str(f) for f in files], format="parquet").to_table()
    hashes = table.column("scenario_hash").to_pylist()
    last = {h: i for i, h in enumerate(hashes)}  # parts are in write order
    if len(last) == len(hashes):
        return table
    keep = sorted(last.values())
    return table.take(pc.cast(pa.array(keep), pa.int64()))


def done_hashes(out_dir: Path) -> set[str]:
    table = read_results(out_dir)
    if table.num_columns == 0:
        return set()
    return set(table.column("scenario_hash").to_pylist())


def compact(out_dir: Path) -> None:
    """Rewrite the parts as one (written first, the old parts removed after)."""
    old = parts(out_dir)
    if len(old) <= 1:
        return
    table = read_results(out_dir).sort_by("index")
    write_part(Path(out_dir) / TABLE_NAME, table, f"part-{time.time_ns():020d}-all.parquet")
    for f in old:
        f.unlink(missing_ok=True)
