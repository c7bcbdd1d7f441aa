"""Path errors of many poses at once: the physics-rate rows of a run projected on the path."""

from __future__ import annotations

from typing import Any

import numpy as np


def project_rows(
    path: Any, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, s_hint: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s, e_d, e_theta, kappa) of many poses, Newton from nearby hints (the last control s).

    The hints come from the warm-started ``PathTracker`` so each row stays on
    its own branch; the Newton step is the one ``Path.project`` takes. Compiled
    (``concic.paths.kernels.project_rows``): a 40 s run has 40 000 rows.
    """
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (x, y, yaw, s_hint)]
    return path.project_rows(*arrays)
