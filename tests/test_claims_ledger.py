"""docs/thesis-claims.md is held to the suite: every test it names exists, every verdict
that needs a test has one, and its summary counts its own rows.

Test existence is checked by importing the named module and finding the function, so a
renamed or removed test fails here (running them all is the suite's job).
"""

from __future__ import annotations

import importlib
import re
import sys
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LEDGER = ROOT / "docs" / "thesis-claims.md"
NODE = re.compile(r"`(tests/(test_\w+)\.py::(test_\w+)(\[[^\]`]*\])?)`")
VERDICTS = (
    "reproduced",
    "contradicted",
    "not reproducible",
    "pending tyre models (issue 15 part 1)",
    "not covered",
)
NEEDS_TEST = ("reproduced", "contradicted")


def rows() -> list[list[str]]:
    """Claim rows of the ledger's tables: | C<n> | line | where | claim | evidence | verdict |."""
    out = []
    for line in LEDGER.read_text(encoding="utf-8").splitlines():
        if re.match(r"^\| C\d+ \|", line):
            cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
            assert len(cells) == 6, line[:60]
            out.append(cells)
    return out


def test_ledger_rows_are_well_formed_and_numbered_in_order():
    table = rows()
    assert len(table) >= 60
    ids = [int(r[0][1:]) for r in table]
    assert ids == list(range(1, len(ids) + 1))
    for ident, lines, where, claim, evidence, verdict in table:
        assert verdict in VERDICTS, (ident, verdict)
        assert re.fullmatch(r"\d+(-\d+)?(, \d+(-\d+)?)*", lines), (ident, lines)
        assert where and claim and evidence, ident
        if verdict in NEEDS_TEST:
            assert NODE.search(evidence), f"{ident} is {verdict} but names no test"


def test_every_named_test_exists_in_the_suite():
    named = {(m.group(2), m.group(3)) for r in rows() for m in NODE.finditer(r[4])}
    assert len(named) >= 60
    sys.path.insert(0, str(ROOT / "tests"))
    try:
        missing = []
        for module, function in sorted(named):
            mod = importlib.import_module(module)
            if not callable(getattr(mod, function, None)):
                missing.append(f"tests/{module}.py::{function}")
    finally:
        sys.path.remove(str(ROOT / "tests"))
    assert not missing, missing


def test_summary_counts_the_rows():
    counts = Counter(r[5] for r in rows())
    text = " ".join(LEDGER.read_text(encoding="utf-8").split("## Summary", 1)[1].split())
    assert f"{len(rows())} rows" in text
    for verdict, label in (
        ("reproduced", "reproduced"),
        ("contradicted", "contradicted"),
        ("not reproducible", "not reproducible"),
        ("pending tyre models (issue 15 part 1)", "pending tyre models"),
        ("not covered", "not covered"),
    ):
        assert f"{counts[verdict]} {label}" in text, (verdict, counts[verdict])
    contradicted = sorted(r[0] for r in rows() if r[5] == "contradicted")
    listed = re.search(r"contradicted \(([^)]*)\)", text).group(1)
    assert sorted(c.strip() for c in listed.split(",")) == contradicted


@pytest.mark.parametrize(
    "pattern",
    [
        "chapter 9 speed regulator",
        "chapter 9's speed regulation",
        "Chapter 9's comparison",
    ],
)
def test_no_attribution_to_a_lost_chapter_as_if_it_survived(pattern):
    """Code and scenario descriptions cite what survives (sections 1.2.3, 2.3, 2.4 announce
    chapter 9's contents; its text and results are lost), not results of the lost chapter."""
    hits = []
    for folder in ("concic", "controllers", "scenarios"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix in (".py", ".toml") and pattern.lower() in path.read_text().lower():
                hits.append(str(path.relative_to(ROOT)))
    assert not hits, hits
