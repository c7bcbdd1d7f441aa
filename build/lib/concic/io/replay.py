"""Replay a run: open the rerun viewer on its recording, describe it, or export its series.

``concic replay RUN_DIR|RRD`` spawns rerun's native viewer when there is a
display; ``--web`` serves rerun's web viewer on localhost instead. Without a
display (a server, CI, an SSH session) a native viewer cannot open, so the
command prints what the recording holds and how to look at it (``--web``, or
copy the file to a machine with a display). ``--table OUT.csv|.parquet``
writes the logged time series, read back from the ``.rrd`` through rerun's
chunk reader, as one wide table on ``sim_time``.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from concic.core.errors import InputError
from concic.io.recording import SERIES_ROOT, TIMELINE, read_series, read_static_text

TABLE_FORMATS = (".csv", ".parquet")


def resolve_rrd(target: str | Path) -> Path:
    """The ``run.rrd`` of a run folder, or the ``.rrd`` file itself."""
    path = Path(target)
    if path.is_dir():
        rrd = path / "run.rrd"
        if not rrd.is_file():
            raise InputError(str(path), "RUN_DIR", "holds no run.rrd; give a run folder or a .rrd")
        return rrd
    if not path.is_file():
        raise InputError(str(path), "RUN_DIR|RRD", "no such run folder or .rrd file")
    if path.suffix != ".rrd":
        raise InputError(str(path), "RUN_DIR|RRD", "must be a run folder or a .rrd file")
    return path


def has_display() -> bool:
    """Whether a native viewer window can open here."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_executable() -> str:
    """The ``rerun`` viewer binary shipped with rerun-sdk, next to this interpreter first."""
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise InputError("replay", "viewer", "the rerun viewer is not installed (rerun-sdk)")
    return found


def viewer_command(
    rrd: Path, *, web: bool, port: int = 9090, grpc_port: int | None = None
) -> list[str]:
    """The command line that opens ``rrd`` in the native viewer or serves the web viewer.

    With ``web``, rerun serves the viewer over HTTP on ``port`` and the recording from its
    gRPC proxy on ``grpc_port`` (rerun's default 9876 when None).
    """
    cmd = [rerun_executable()]
    if web:
        # localhost only: a recording is the user's data, not a public service
        cmd += ["--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(port)]
        if grpc_port is not None:
            cmd += ["--port", str(grpc_port)]
    cmd.append(str(rrd))
    return cmd


@dataclass
class EntitySummary:
    rows: int = 0
    t_min_s: float = float("inf")
    t_max_s: float = float("-inf")
    components: set[str] = field(default_factory=set)


@dataclass
class RecordingSummary:
    path: Path
    size_bytes: int
    temporal: dict[str, EntitySummary]
    static: dict[str, set[str]]
    channels: dict[str, list[str]]
    provenance: dict | None
    run_summary: dict | None

    @property
    def time_range_s(self) -> tuple[float, float] | None:
        if not self.temporal:
            return None
        return (
            min(e.t_min_s for e in self.temporal.values()),
            max(e.t_max_s for e in self.temporal.values()),
        )


def describe(rrd: str | Path) -> RecordingSummary:
    """What a recording holds: entities with their rows and time span, static data."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rrd = Path(rrd)
    temporal: dict[str, EntitySummary] = {}
    static: dict[str, set[str]] = {}
    channels: dict[str, list[str]] = {}
    for chunk in RrdReader(str(rrd)).stream():
        entity = chunk.entity_path
        if entity.startswith("/__"):
            continue  # rerun's own recording properties
        batch = chunk.to_record_batch()
        comps = {n for n in batch.schema.names if ":" in n}
        if chunk.is_static:
            if "SeriesLines:names" in batch.schema.names:
                names = batch.column(batch.schema.names.index("SeriesLines:names"))
                channels[entity] = names[0].as_py()
            else:
                static.setdefault(entity, set()).update(comps)
            continue
        if TIMELINE not in batch.schema.names:
            continue
        t = batch.column(batch.schema.names.index(TIMELINE)).cast(pa.int64())
        t_ns = t.to_numpy(zero_copy_only=False)
        item = temporal.setdefault(entity, EntitySummary())
        item.rows += batch.num_rows
        if len(t_ns):
            item.t_min_s = min(item.t_min_s, float(t_ns.min()) * 1e-9)
            item.t_max_s = max(item.t_max_s, float(t_ns.max()) * 1e-9)
        item.components.update(comps)
    provenance = None
    text = read_static_text(rrd, "meta/provenance")
    if text:
        try:
            provenance = json.loads(text)
        except json.JSONDecodeError:
            provenance = None
    run_summary = None
    summary_file = rrd.with_name("summary.json")
    if summary_file.is_file():
        try:
            run_summary = json.loads(summary_file.read_text())
        except json.JSONDecodeError:
            run_summary = None
    return RecordingSummary(
        path=rrd,
        size_bytes=rrd.stat().st_size,
        temporal=temporal,
        static=static,
        channels=channels,
        provenance=provenance,
        run_summary=run_summary,
    )


def format_summary(desc: RecordingSummary) -> str:
    """A short text account of a recording, grouped by top-level entity."""
    lines = [f"{desc.path} ({desc.size_bytes / 1e6:.2f} MB)"]
    if desc.provenance:
        p = desc.provenance
        lines.append(
            f"  concic {p.get('concic_version')}, git {p.get('git_revision') or 'unknown'}, "
            f"scenario file {p.get('scenario_file')}"
        )
    if desc.run_summary:
        s = desc.run_summary
        lines.append(
            f"  run: {s.get('scenario')} | {s.get('controller')} on {s.get('plant')} | "
            f"status {s.get('status')} ({s.get('reason')})"
        )
    span = desc.time_range_s
    if span is not None:
        lines.append(f"  {TIMELINE}: {span[0]:.3f} .. {span[1]:.3f} s")
    others: dict[str, list[EntitySummary]] = {}
    for entity, item in sorted(desc.temporal.items()):
        name = entity.strip("/")
        if name.startswith(SERIES_ROOT + "/"):
            channels = desc.channels.get(entity)
            what = ", ".join(channels) if channels else ", ".join(sorted(item.components))
            lines.append(f"  {name} ({item.rows} rows): {what}")
        else:
            others.setdefault(name.split("/")[0], []).append(item)
    for group, items in others.items():
        rows = "/".join(str(r) for r in sorted({i.rows for i in items}))
        comps = sorted({c.split(":")[0] for i in items for c in i.components})
        lines.append(f"  {group}: {len(items)} entities ({rows} rows; {', '.join(comps)})")
    if desc.static:
        lines.append(f"  static: {', '.join(sorted(e.strip('/') for e in desc.static))}")
    return "\n".join(lines)


def series_table(rrd: str | Path):
    """The recording's scalar series as one ``pyarrow.Table``: ``sim_time_s`` then one
    column per entity (null where an entity has no sample at that time, e.g. the
    control-rate series between control instants)."""
    import pyarrow as pa

    series = read_series(rrd)
    if not series:
        raise InputError(str(rrd), "series", f"the recording holds no {SERIES_ROOT}/ time series")
    # join on integer nanoseconds: the times were written as nanosecond durations
    keys = {name: np.round(t * 1e9).astype(np.int64) for name, (t, _) in series.items()}
    all_ns = np.unique(np.concatenate(list(keys.values())))
    columns = {"sim_time_s": pa.array(all_ns * 1e-9)}
    for name in sorted(series):
        _, values = series[name]
        idx = np.searchsorted(all_ns, keys[name])
        full = np.full(len(all_ns), np.nan)
        mask = np.ones(len(all_ns), dtype=bool)
        full[idx] = values
        mask[idx] = False
        columns[name] = pa.array(full, mask=mask)
    return pa.table(columns)


def export_table(rrd: str | Path, out: str | Path) -> Path:
    """Write the series table as CSV or Parquet (by the file's extension)."""
    out = Path(out)
    if out.suffix not in TABLE_FORMATS:
        raise InputError(
            str(out), "--table", f"must end in {' or '.join(TABLE_FORMATS)}, got {out.suffix!r}"
        )
    table = series_table(rrd)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".csv":
        import pyarrow.csv as pcsv

        pcsv.write_csv(table, out)
    else:
        import pyarrow.parquet as pq

        pq.write_table(table, out)
    return out
