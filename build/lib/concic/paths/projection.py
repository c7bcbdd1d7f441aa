"""Path errors of many poses at once: the physics-rate rows of a run projected on the path."""

from __future__ import annotations

from typing import Any

import numpy as np


def _path_state_many(path: Any, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """x, y, heading, curvature at many arc lengths, the same Hermite scheme as ``Path``."""
    s_nodes = path.s_m
    length = path.length_m
    s = np.mod(s, length) if path.closed else np.asarray(s, dtype=float)
    sc = np.clip(s, 0.0, length)
    i = np.clip(np.searchsorted(s_nodes, sc, side="right") - 1, 0, len(s_nodes) - 2)
    h = s_nodes[i + 1] - s_nodes[i]
    u = (sc - s_nodes[i]) / h
    th0, th1 = path.heading_rad[i], path.heading_rad[i + 1]
    k0, k1 = path.curvature_per_m[i], path.curvature_per_m[i + 1]
    u2, u3 = u * u, u * u * u
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
    x = h00 * path.x_m[i] + h10 * h * np.cos(th0) + h01 * path.x_m[i + 1] + h11 * h * np.cos(th1)
    y = h00 * path.y_m[i] + h10 * h * np.sin(th0) + h01 * path.y_m[i + 1] + h11 * h * np.sin(th1)
    th = h00 * th0 + h10 * h * k0 + h01 * th1 + h11 * h * k1
    k = (1.0 - u) * k0 + u * k1
    if not path.closed:
        # straight extensions beyond the ends, as Path does
        ds = s - sc
        beyond = ds != 0.0
        if np.any(beyond):
            x = np.where(beyond, x + ds * np.cos(th), x)
            y = np.where(beyond, y + ds * np.sin(th), y)
            k = np.where(beyond, 0.0, k)
    return x, y, th, k


def project_rows(
    path: Any, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, s_hint: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s, e_d, e_theta, kappa) of many poses, Newton from nearby hints (the last control s).

    The hints come from the warm-started ``PathTracker`` so each row stays on
    its own branch; the Newton step is the one ``Path.project`` takes.
    """
    s = np.asarray(s_hint, dtype=float).copy()
    for _ in range(5):
        px, py, th, k = _path_state_many(path, s)
        c, sn = np.cos(th), np.sin(th)
        dx, dy = x - px, y - py
        along = dx * c + dy * sn
        offset = -dx * sn + dy * c
        denom = 1.0 - k * offset
        step = np.where(denom > 0.2, along / np.where(denom > 0.2, denom, 1.0), along)
        s = s + np.clip(step, -0.5, 0.5)
        if not path.closed:
            s = np.clip(s, 0.0, path.length_m)
    px, py, th, k = _path_state_many(path, s)
    offset = -(x - px) * np.sin(th) + (y - py) * np.cos(th)
    heading_err = np.remainder(yaw - th + np.pi, 2.0 * np.pi) - np.pi
    if path.closed:
        s = np.mod(s, path.length_m)
    return s, offset, heading_err, k
