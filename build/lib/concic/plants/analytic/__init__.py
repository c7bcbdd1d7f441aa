"""Analytical plants: the vehicle models of ``concic.dynamics`` integrated behind ``Plant``."""
