"""``concic schema scenario|vehicle``: the JSON Schema of a file kind, for editors."""

from __future__ import annotations

import argparse

from concic.cli.commands.common import print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "schema",
        help="print the JSON Schema of scenario or vehicle files",
        description="Print the JSON Schema of a scenario or vehicle file (TOML), e.g. for an "
        "editor's TOML support (taplo, Even Better TOML). The field reference is in docs/.",
    )
    p.add_argument("kind", choices=("scenario", "vehicle"), help="which file kind")
    p.set_defaults(handler=_schema)


def _schema(args: argparse.Namespace) -> int:
    from concic.run.file_schema import json_schema

    print_json(json_schema(args.kind))
    return 0
