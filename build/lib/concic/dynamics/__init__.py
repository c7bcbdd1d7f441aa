"""Analytical vehicle models (thesis chapter 4) as pure functions f(t, x, u, params)."""
