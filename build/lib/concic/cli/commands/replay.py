"""``concic replay RUN_DIR|RRD``: look at a recorded run again."""

from __future__ import annotations

import argparse
import subprocess
from typing import Any


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay",
        help="open a run's recording in the rerun viewer (or describe it without a display)",
        description="Open the rerun viewer on a run's recording. Without a display, print "
        "what the recording holds. --web serves rerun's web viewer on localhost; --table "
        "exports the logged time series read back from the .rrd.",
    )
    p.add_argument("target", metavar="RUN_DIR|RRD", help="a run folder or its run.rrd")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1")
    p.add_argument("--port", type=int, default=None, help="web viewer port (default: a free port)")
    p.add_argument("--table", metavar="OUT.csv|OUT.parquet", help="export the time series and exit")
    p.add_argument("--summary", action="store_true", help="print what the recording holds and exit")
    p.set_defaults(handler=_run)


def web_viewer_url(web_port: int, grpc_port: int) -> str:
    """The page that opens the recording: rerun's web viewer pointed at its gRPC proxy.

    The bare viewer address opens an empty viewer; the recording is served by the proxy,
    named in the ``url`` query as rerun's own log line spells it.
    """
    from urllib.parse import quote

    proxy = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    return f"http://127.0.0.1:{web_port}/?url={quote(proxy, safe='')}"


def free_port(avoid: int | None = None) -> int:
    """A TCP port free on 127.0.0.1 now (the OS's pick), so two web replays do not clash."""
    import socket

    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        if port != avoid:
            return port


def checked_port(port: int) -> int:
    """The user's --port, refused in one line when out of range or taken."""
    import socket

    from concic.core.errors import InputError

    if not 1 <= port <= 65535:
        raise InputError("--port", "PORT", f"must be 1..65535, got {port}")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            raise InputError(
                "--port", "PORT", f"127.0.0.1:{port} is in use; leave --port out for a free port"
            ) from None
    return port


def _run(args: argparse.Namespace) -> int:
    from concic.io import replay

    rrd = replay.resolve_rrd(args.target)
    try:
        return _replay(args, rrd)
    except RuntimeError as err:
        # rerun's reader: "Failed to read RRD file at PATH: WHY" for an empty, foreign or
        # truncated file; one line naming the file, not a traceback
        text = str(err)
        if not text.startswith("Failed to read RRD file"):
            raise
        from concic.core.errors import InputError

        why = text.split(f"{rrd}: ", 1)[-1]
        raise InputError(
            str(rrd), "RUN_DIR|RRD", f"not a readable rerun recording ({why})"
        ) from None


def _replay(args: argparse.Namespace, rrd: Any) -> int:
    from concic.io import replay

    if args.table:
        out = replay.export_table(rrd, args.table)
        table = replay.series_table(rrd)
        print(f"wrote {out} ({table.num_rows} rows x {table.num_columns} columns)")
        return 0
    if args.summary or (not args.web and not replay.has_display()):
        print(replay.format_summary(replay.describe(rrd)))
        if not args.summary:
            print(
                "no display here, so no viewer window: use --web to serve the web viewer on "
                "localhost, --table OUT.csv to export the series, or copy the .rrd to a "
                "machine with a display and run `rerun run.rrd`"
            )
        return 0
    if not args.web:
        cmd = replay.viewer_command(rrd, web=False)
    else:
        web_port = free_port() if args.port is None else checked_port(args.port)
        grpc_port = free_port(avoid=web_port)
        cmd = replay.viewer_command(rrd, web=True, port=web_port, grpc_port=grpc_port)
        print(
            f"serving the web viewer: open {web_viewer_url(web_port, grpc_port)} (Ctrl-C to stop)",
            flush=True,
        )
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 0
