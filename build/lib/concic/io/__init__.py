"""Input/output layer: rerun recordings and their read-back, figures, replay, provenance.

It works on arrays and plain mappings, never on scenarios or loops, so the run layer above
can use it.
"""
