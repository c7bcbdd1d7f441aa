"""Recordings under faults: a killed writer or a full disk leaves a file cut mid-message;
what was written before reads back, and a slow run flushes on wall time, not only on
simulated time."""

from __future__ import annotations

import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from concic.cli import main
from concic.io.recording import RunRecorder, read_series
from concic.io.replay import describe, format_summary
from concic.io.rrd_file import rrd_extent
from concic.run import runner

BLOCK = 500


def _recording(path: Path, blocks: int = 6) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """A recording of ``blocks`` synced blocks of two channels; returns what was sent."""
    rec = RunRecorder(path, recording_name="faults")
    t_all, v_all = [], []
    for b in range(blocks):
        t = (np.arange(BLOCK) + b * BLOCK) * 0.001
        v = np.cos(3.0 * t)
        rec.send_series({"a/x": (t, v), "a/y": (t, -v)})
        rec.sync()  # one block, one message on disk
        t_all.append(t)
        v_all.append(v)
    rec.close()
    return {"a/x": (np.concatenate(t_all), np.concatenate(v_all))}


def _message_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of each data message after the 12-byte file header (u64 kind, u64 length)."""
    spans, pos = [], 12
    while pos + 16 <= len(data):
        kind, length = struct.unpack_from("<QQ", data, pos)
        if kind != 0:  # not the end message (rerun's manifest of the file)
            spans.append((pos, pos + 16 + length))
        pos += 16 + length
        if kind == 0:
            break
    return spans


@pytest.mark.parametrize("where", ["header of a message", "early payload", "last payload"])
def test_a_recording_cut_mid_message_reads_back_up_to_its_last_whole_message(
    tmp_path: Path, where: str
) -> None:
    full = tmp_path / "full.rrd"
    sent = _recording(full)
    data = full.read_bytes()
    big = [span for span in _message_spans(data) if span[1] - span[0] > 4000]  # the blocks
    start, end = {"header of a message": big[2], "early payload": big[1], "last payload": big[-1]}[
        where
    ]
    at = start + 7 if where.startswith("header") else (start + end) // 2
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[:at])  # as a SIGKILL or a full disk leaves it
    extent = rrd_extent(cut)
    assert extent.truncated and extent.whole_bytes < extent.size_bytes

    read = read_series(cut)
    t, x = read["a/x"]
    _, y = read["a/y"]
    t_sent, x_sent = sent["a/x"]
    n = len(t)
    # whole blocks only, the first of them, equal to what was sent
    assert n % BLOCK == 0 and 0 < n < len(t_sent)
    np.testing.assert_allclose(t, t_sent[:n], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(x, x_sent[:n])
    np.testing.assert_array_equal(y, -x_sent[:n])
    # and `concic replay` describes it, saying it is cut short
    text = format_summary(describe(cut))
    assert "truncated" in text and "series/a" in text
    assert main(["replay", str(cut), "--summary"]) == 0


def test_a_whole_recording_reads_back_whole(tmp_path: Path) -> None:
    full = tmp_path / "full.rrd"
    sent = _recording(full, blocks=3)
    extent = rrd_extent(full)
    assert extent.complete and not extent.truncated
    _, x = read_series(full)["a/x"]
    np.testing.assert_array_equal(x, sent["a/x"][1])
    assert "truncated" not in format_summary(describe(full))


CHILD = textwrap.dedent(
    """
    import sys, time
    from concic.run.runner import run_scenario
    from concic.run.scenario import scenario_from_mapping

    scenario = scenario_from_mapping(
        {
            "name": "slow",
            "plant": "nonlinear3",
            "vehicle": {"preset": "concic3"},
            "path": {"shape": "line", "length_m": 200.0},
            "speed": {"speed_mps": 1.0},
            "initial": {"offset_m": 0.1},
            "controller": {"name": "nonlinear"},
            "simulation": {"duration_s": 120.0, "control_dt_s": 0.02},
        },
        "slow",
    )
    # a slow run: about 2x real time, so 15 s of simulated time take 7.5 s of wall time
    run_scenario(
        scenario, out_dir=sys.argv[1], figures=False, on_control_step=lambda t: time.sleep(0.01)
    )
    """
)


def test_a_slow_run_killed_keeps_what_it_computed_until_a_few_seconds_before(
    tmp_path: Path,
) -> None:
    """SIGKILL (no handler runs) after a few wall seconds, before 15 s of simulated time: the
    recording holds the series up to at most FLUSH_WALL_S (plus a flush) before the kill."""
    assert runner.FLUSH_WALL_S <= 5.0
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 60.0
        while not list(out.glob("*/*/run.rrd")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run never started"
            time.sleep(0.05)
        started = time.monotonic()
        time.sleep(runner.FLUSH_WALL_S + 3.0)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        ran_s = time.monotonic() - started
    finally:
        if proc.poll() is None:
            proc.kill()
    (rrd,) = out.glob("*/*/run.rrd")
    t, offset = read_series(rrd)["errors/offset_m"]
    # at most 2x real time: less than FLUSH_EVERY_S was simulated, so only the wall-time
    # flush can have saved anything
    assert 2.0 * ran_s < runner.FLUSH_EVERY_S
    assert t[-1] >= 1.0, f"only {t[-1]:.2f} s of the run were saved"
    assert offset[0] == pytest.approx(0.1)
    np.testing.assert_allclose(np.diff(t), 0.001, atol=1e-9)  # no gap in what was kept
