"""Write or check the generated reference in docs/: ``python -m concic.cli.docs --write|--check``.

``--check`` exits 1 and names the stale files when the committed docs differ from a fresh
rendering (CI and tests/test_docs.py run it); ``--write`` renders them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DOCS_DIR = Path(__file__).resolve().parents[2] / "docs"


def stale(docs_dir: Path = DOCS_DIR) -> list[str]:
    """The docs/ files that differ from a fresh rendering (or are missing)."""
    from concic.run.reference import DOCS

    out = []
    for name, render in DOCS.items():
        path = docs_dir / name
        if not path.is_file() or path.read_text(encoding="utf-8") != render():
            out.append(name)
    return out


def write(docs_dir: Path = DOCS_DIR) -> None:
    from concic.run.reference import DOCS

    docs_dir.mkdir(exist_ok=True)
    for name, render in DOCS.items():
        (docs_dir / name).write_text(render(), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m concic.cli.docs", description=__doc__)
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="render docs/*.md")
    mode.add_argument("--check", action="store_true", help="fail when docs/*.md are stale")
    args = p.parse_args(argv)
    if args.write:
        write()
        return 0
    names = stale()
    if names:
        print(
            f"stale: {', '.join('docs/' + n for n in names)}; run python -m concic.cli.docs "
            "--write",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
