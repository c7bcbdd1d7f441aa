"""The recorder hands rerun its blocks from a worker thread: in order, from copies, with its
failures raised in the caller, and the preview points drawn per block where the path puts
them."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from concic.io.background import BackgroundCalls
from concic.io.recording import RunRecorder, read_series
from concic.run.closed_loop import DEFAULT_PREVIEW_M
from concic.run.runner import run_scenario
from concic.run.scenario import build_path, scenario_from_mapping


def test_calls_run_in_order_on_another_thread_and_drain_waits_for_them() -> None:
    calls = BackgroundCalls("test-worker")
    seen: list[tuple[int, int]] = []

    def slow(i: int) -> None:
        time.sleep(0.002 * (5 - i))  # the first calls are the slowest: order is not timing
        seen.append((i, threading.get_ident()))

    for i in range(5):
        calls.submit(slow, i)
    calls.drain()
    assert [i for i, _ in seen] == list(range(5))
    assert {ident for _, ident in seen} != {threading.get_ident()}
    calls.submit(slow, 4)  # a drained queue takes calls again
    calls.drain()
    assert len(seen) == 6


def test_a_failed_call_is_raised_in_the_caller_and_the_calls_after_it_are_dropped() -> None:
    calls = BackgroundCalls("test-worker")
    ran: list[int] = []

    def fail() -> None:
        raise OSError("disk full")

    calls.submit(ran.append, 1)
    calls.submit(fail)
    calls.submit(ran.append, 2)
    with pytest.raises(OSError, match="disk full"):
        calls.drain()
    assert ran == [1]
    with pytest.raises(OSError, match="disk full"):  # and on the next use
        calls.submit(ran.append, 3)
    assert ran == [1]


def _held_sends(rec: RunRecorder) -> threading.Event:
    """Make rerun's send_columns wait until the returned event is set (a busy worker)."""
    release = threading.Event()
    send = rec.rec.send_columns

    def held(*args, **kwargs):
        assert release.wait(10.0)
        return send(*args, **kwargs)

    rec.rec.send_columns = held
    return release


def test_blocks_are_copied_before_send_blocks_returns(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "r.rrd", recording_name="x")
    release = _held_sends(rec)
    t = np.arange(3000) * 0.001
    block = np.column_stack([np.sin(5.0 * t), np.cos(5.0 * t), t**2])
    expected = block.copy()
    whole = block.copy()  # C-contiguous already: nothing to gather
    # strided column slices, as the runner hands over its row-major run arrays, and a
    # contiguous block
    rec.send_blocks(
        {
            "a": (t, block[:, :2], ("x", "y")),
            "b": (t, block[:, 2:], ("z",)),
            "c": (t, whole, ("x", "y", "z")),
        }
    )
    block[:] = np.nan  # the caller reuses its arrays while the worker still waits
    whole[:] = np.nan
    t[:] = 0.0
    release.set()
    rec.close()
    read = read_series(tmp_path / "r.rrd")
    np.testing.assert_array_equal(read["a/x"][1], expected[:, 0])
    np.testing.assert_array_equal(read["a/y"][1], expected[:, 1])
    np.testing.assert_array_equal(read["b/z"][1], expected[:, 2])
    for j, name in enumerate("xyz"):
        np.testing.assert_array_equal(read[f"c/{name}"][1], expected[:, j])
    np.testing.assert_allclose(read["a/x"][0], np.arange(3000) * 0.001, rtol=0, atol=1e-9)


def test_a_block_of_the_wrong_shape_is_refused_where_it_is_sent(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "r.rrd", recording_name="x")
    t = np.arange(4) * 0.1
    with pytest.raises(ValueError, match="3 channels"):
        rec.send_blocks({"a": (t, np.zeros((4, 2)), ("x", "y", "z"))})
    rec.send_blocks({"a": (t, np.zeros((4, 2)), ("x", "y"))})
    with pytest.raises(ValueError, match="channels changed"):
        rec.send_blocks({"a": (t + 1.0, np.zeros((4, 2)), ("x", "w"))})
    rec.close()


def test_a_send_failing_in_the_worker_is_raised_by_close_after_the_file_is_closed(
    tmp_path: Path,
) -> None:
    rec = RunRecorder(tmp_path / "r.rrd", recording_name="x")
    t = np.arange(100) * 0.001
    rec.send_series({"a/x": (t, t)})
    rec.sync()
    sent_from: list[int] = []
    send = rec.rec.send_columns

    def failing(*args, **kwargs):
        sent_from.append(threading.get_ident())
        raise RuntimeError("rerun's file writer died")

    rec.rec.send_columns = failing
    rec.send_series({"a/x": (t + 0.1, t)})  # returns: the failure happens in the worker
    with pytest.raises(RuntimeError, match="file writer died"):
        rec.close()
    assert sent_from and threading.get_ident() not in sent_from
    rec.rec.send_columns = send
    rec.close()  # closed already: nothing more to do, nothing raised
    t_read, _ = read_series(tmp_path / "r.rrd")["a/x"]
    np.testing.assert_allclose(t_read, t, rtol=0, atol=1e-9)  # what reached the file


def _preview_rows(rrd: Path) -> tuple[np.ndarray, list[np.ndarray]]:
    times, rows = [], []
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.entity_path != "/world/preview" or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        times.append(batch.column(names.index("sim_time")).cast(pa.int64()).to_numpy())
        for row in batch.column(names.index("Points3D:positions")).to_pylist():
            rows.append(np.array(row, dtype=float).reshape(-1, 3))
    return np.concatenate(times) * 1e-9, rows


def test_preview_points_lie_on_the_path_at_the_preview_distances_ahead(tmp_path: Path) -> None:
    """The magenta points of the 3D view: at each recorded control instant, the path at the
    vehicle's arc length (the projection of its recorded pose) plus each preview distance."""
    data = {
        "name": "preview_case",
        "plant": "nonlinear3",
        "vehicle": {"preset": "concic3"},
        "path": {"shape": "circle", "radius_m": 3.0},
        "speed": {"speed_mps": 1.0},
        "initial": {"offset_m": 0.1},
        "controller": {"name": "nonlinear"},
        "simulation": {"duration_s": 16.0, "control_dt_s": 0.02, "record_3d_hz": 25.0},
    }
    scenario = scenario_from_mapping(data, "test_recording_worker")
    run = run_scenario(scenario, out_dir=tmp_path, figures=False)
    t, rows = _preview_rows(run.run_dir / "run.rrd")
    # 25 Hz out of 50 Hz control instants, over both flushed blocks (15 s and the rest)
    np.testing.assert_allclose(np.diff(t), 0.04, atol=1e-9)
    assert t[0] == pytest.approx(0.0) and t[-1] > 15.0
    path = build_path(scenario.path, scenario.source)
    radius = 3.0

    def xy(s_m: float) -> np.ndarray:
        pose = path.pose(s_m)
        return np.array([pose.x_m, pose.y_m])

    centre = path.sample(0.01)[:-1, 1:3].mean(axis=0)  # evenly spaced round the circle
    row = np.round(t / 0.001).astype(int)  # the physics row of each control instant
    s = run.s_m[row]
    for k in range(0, len(t), 17):
        assert rows[k].shape == (len(DEFAULT_PREVIEW_M), 3)
        ahead = s[k] + np.asarray(DEFAULT_PREVIEW_M)
        expected = np.array([xy(a) for a in ahead])
        np.testing.assert_allclose(rows[k][:, :2], expected, atol=2e-6)
        # on the circle, and the chord to each point matches its arc distance ahead
        np.testing.assert_allclose(np.hypot(*(rows[k][:, :2] - centre).T), radius, atol=2e-6)
        first = xy(s[k])
        chord = np.hypot(*(rows[k][:, :2] - first).T)
        arc = np.asarray(DEFAULT_PREVIEW_M)
        np.testing.assert_allclose(chord, 2.0 * radius * np.sin(arc / (2.0 * radius)), atol=2e-6)
