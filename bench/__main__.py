"""``python -m bench [NAME ...]``: run every ``bench_*`` module (or the named ones)."""

from __future__ import annotations

import importlib
import json
import pkgutil
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    here = Path(__file__).parent
    names = sorted(m.name for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))
    wanted = [n if n.startswith("bench_") else f"bench_{n}" for n in argv] or names
    unknown = sorted(set(wanted) - set(names))
    if unknown:
        print(f"bench: unknown benchmark {unknown[0]!r}; have: {', '.join(names)}", file=sys.stderr)
        return 2
    results = {}
    for name in wanted:
        print(f"== {name}", flush=True)
        results[name] = importlib.import_module(f"bench.{name}").main()
    out = here / "results" / "latest.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"results written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
