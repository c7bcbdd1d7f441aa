"""What every plant checks of ``step``'s own arguments before its compiled loop sees them."""

from __future__ import annotations

from typing import Any

import numpy as np

from concic.core.errors import InputError


def check_n_steps(n_steps: Any) -> None:
    """``n_steps`` is an integer >= 1 (a float would be truncated by the compiled loop)."""
    if not (isinstance(n_steps, int | np.integer) and n_steps >= 1):
        raise InputError("plant", "n_steps", f"must be an integer >= 1, got {n_steps!r}")


def check_signal_rows(out: Any) -> None:
    """``out`` is a writeable 2-D float64 numpy array: the compiled loop writes signal rows
    into it unchecked (``concic.core.jit.trusted``); its shape is the plant's to check."""
    if not (
        type(out) is np.ndarray
        and out.dtype == np.float64
        and out.ndim == 2
        and out.flags.writeable
    ):
        raise InputError("plant", "out", f"must be a writeable 2-D float64 array, got {out!r:.60}")
