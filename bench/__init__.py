"""Benchmarks: each ``bench_*.py`` module has ``main() -> dict`` and reports ratios
against a baseline measured in the same run (never absolute timings in unit tests)."""
