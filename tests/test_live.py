"""``concic run --live / --connect``: the run streams to a running rerun viewer while it runs,
the same data it writes to its run.rrd."""

from __future__ import annotations

import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
from test_scenario import edited, write

from concic.cli import main
from concic.cli.commands.replay import free_port
from concic.io.recording import read_series
from concic.io.replay import rerun_executable


def test_a_run_streams_to_a_running_viewer_what_it_records(tmp_path: Path) -> None:
    """A headless rerun server saving what it receives (``rerun --save``) stands in for the
    viewer: its file holds every series of the run, equal to the run's own recording."""
    port = free_port()
    received = tmp_path / "received.rrd"
    server = subprocess.Popen(
        [rerun_executable(), "--bind", "127.0.0.1", "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30.0
        while True:
            with socket.socket() as sock:
                if sock.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert server.poll() is None and time.monotonic() < deadline, "no rerun server"
            time.sleep(0.1)
        path = write(tmp_path, edited(plant="kinematic", simulation__duration_s=2.0))
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        out = tmp_path / "out"
        assert main(["run", str(path), "--out", str(out), "--no-figures", "--connect", url]) == 0
        time.sleep(1.0)  # the server writes what it received
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    (own,) = out.glob("*/*/run.rrd")
    mine, theirs = read_series(own), read_series(received)
    assert sorted(theirs) == sorted(mine) and len(mine) > 20
    for name, (t, values) in mine.items():
        np.testing.assert_array_equal(theirs[name][0], t, err_msg=name)
        np.testing.assert_array_equal(theirs[name][1], values, err_msg=name)


def test_live_without_a_display_refuses_and_names_connect(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = write(tmp_path, edited(plant="kinematic"))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--live"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--connect" in err and "display" in err
    assert not out.exists()
