"""``concic replay --web``: the served viewer opens the recording in a real browser, and the
rerun server lives exactly as long as concic does, whatever stops concic."""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from test_scenario import edited, write

from concic.cli import main

ARTEFACTS = Path(__file__).resolve().parent / "output"  # ignored by git; CI keeps it
NAME = "webcheck"  # no underscore or digits: read back off the screen by OCR
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("web")
    path = write(tmp, edited(name=NAME, plant="kinematic", simulation__duration_s=2.0))
    assert main(["run", str(path), "--out", str(tmp / "out"), "--no-figures"]) == 0
    (rrd,) = (tmp / "out").glob("*/*/run.rrd")
    return rrd


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper is not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found += [int(c) for c in text]
    return found


def _port_open(port: int) -> bool:
    with socket.socket() as sock:
        sock.settimeout(0.2)
        return sock.connect_ex(("127.0.0.1", port)) == 0


class Served:
    """``concic replay RRD --web`` in its own process, with its rerun server's pid."""

    def __init__(self, rrd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "concic.cli", "replay", str(rrd), "--web"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            # as from an interactive shell: SIGINT not ignored (see test_cli_run)
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        line = self.proc.stdout.readline()
        match = re.search(r"open (http://127\.0\.0\.1:(\d+)/\S*)", line)
        assert match, f"no URL in {line!r}"
        self.url, self.port = match.group(1), int(match.group(2))
        deadline = time.monotonic() + 30.0
        while not _port_open(self.port):
            assert self.proc.poll() is None and time.monotonic() < deadline, "no server"
            time.sleep(0.1)
        (self.server,) = _children(self.proc.pid)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=30)
        if _alive(self.server):
            os.kill(self.server, signal.SIGKILL)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT, signal.SIGKILL])
def test_the_rerun_server_stops_with_concic(recording: Path, signum: int) -> None:
    """Today's bug: after SIGTERM the server kept running at 70-95 % of a core. SIGKILL runs
    no handler at all: the kernel's parent-death signal stops the server then."""
    served = Served(recording)
    try:
        cmdline = Path(f"/proc/{served.server}/cmdline").read_text()
        assert _alive(served.server) and "rerun" in cmdline
        served.proc.send_signal(signum)
        served.proc.wait(timeout=30)
        deadline = time.monotonic() + 15.0
        # a leader shows "Z" while its other threads still exit: wait for the port too
        while (_alive(served.server) or _port_open(served.port)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(served.server), f"rerun server left running after {signum!r}"
        assert not _port_open(served.port), f"the viewer port still served after {signum!r}"
    finally:
        served.close()


def test_the_web_viewer_shows_the_recording_in_chromium(recording: Path) -> None:
    """Headless Chromium (the system's, software-rendered) on the served page: wait until the
    viewer shows the recording's name (read off the screenshot by tesseract: the viewer
    draws on a canvas, there is no DOM text), then check that nothing failed: no page
    error, no failed request to the local server, no error notification on screen."""
    missing = [t for t in (CHROMIUM, shutil.which("tesseract")) if not t or not Path(t).exists()]
    assert not missing, "run .ci/browser-deps (Debian: chromium, tesseract-ocr) first"
    from playwright.sync_api import sync_playwright

    ARTEFACTS.mkdir(exist_ok=True)
    shot = ARTEFACTS / "web_viewer.png"
    served = Served(recording)
    page_errors: list[str] = []
    local_failures: list[str] = []
    console_errors: list[str] = []
    try:
        with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
            browser = pw.chromium.launch_persistent_context(
                profile,
                executable_path=CHROMIUM,
                headless=True,
                args=CHROMIUM_ARGS,
                viewport={"width": 1024, "height": 640},
            )
            page = browser.new_page()
            page.on("pageerror", lambda err: page_errors.append(str(err)))
            page.on(
                "requestfailed",
                lambda req: local_failures.append(req.url) if "127.0.0.1" in req.url else None,
            )
            page.on(
                "console",
                lambda msg: console_errors.append(msg.text) if msg.type == "error" else None,
            )
            page.goto(served.url)
            # loaded: the name on screen and the selection panel's data (rows, size) shown
            # and settled: two screenshots in a row read alike. The panel's layout decides
            # whether OCR puts the row count beside its label, so the whole text is compared
            texts = ["", "-"]
            deadline = time.monotonic() + 150.0
            while not (
                NAME in texts[-1].lower() and "Rows" in texts[-1] and texts[-1] == texts[-2]
            ):
                assert time.monotonic() < deadline, f"the recording never loaded:\n{texts[-1]}"
                time.sleep(1.0)
                page.screenshot(path=shot, timeout=120_000)
                texts.append(
                    subprocess.run(
                        ["tesseract", str(shot), "-"], capture_output=True, text=True, check=True
                    ).stdout
                )
            browser.close()
    finally:
        served.close()
    assert not page_errors, page_errors
    assert not local_failures, local_failures
    # the only error the viewer may log here: its welcome page fetching rerun.io's example
    # list, which this offline machine cannot resolve (no request to 127.0.0.1 failed)
    offline = ("failed to fetch", "err_name_not_resolved", "err_internet_disconnected")
    unexpected = [e for e in console_errors if not any(o in e.lower() for o in offline)]
    assert not unexpected, unexpected
    text = texts[-1]
    for bad in ("failed to", "panic", "error loading", "couldn't"):
        assert bad not in text.lower(), f"{bad!r} on screen:\n{text}"
