"""Core layer: the typed commands and states every plant and controller share, errors, units.

Nothing here imports another concic layer.
"""
