"""Compiled path evaluation and projection: the arithmetic of ``concic.paths.base.Path``.

The closed loop evaluates the path a dozen times per control step (the
projection's Newton steps, the preview, a controller's curvature look-ups);
done in Python that is most of a step's cost. These kernels take the path's
node table ``(7, n)``: s, x, y, unwrapped heading, curvature, and the cosine and
sine of the heading (the Hermite end tangents, computed once per path rather
than at every evaluation). They repeat the interpolation (cubic Hermite in
position and heading, linear curvature, straight extensions beyond an open
path's ends) and the warm-started projection operation for operation, so they
give the same numbers as the Python definitions they replace. Cached on disk
(``concic.core.jit.kernel``): compiled once per machine, loaded in milliseconds
afterwards.
"""

from __future__ import annotations

import math

import numpy as np

from concic.core.jit import kernel


@kernel
def _normalise(closed, length, s):
    if closed:
        return s % length  # Python's (and numpy's) sign convention: that of the divisor
    return s


@kernel(aot="const f8[:, ::1], b1, f8")
def state_at(table, closed, s):
    """(x, y, unwrapped heading, curvature) at arc length s."""
    n = table.shape[1]
    length = table[0, n - 1]
    s = _normalise(closed, length, s)
    if not closed and (s < 0.0 or s > length):
        end = 0 if s < 0.0 else n - 1
        ds = s - table[0, end]
        th = table[3, end]
        return table[1, end] + ds * math.cos(th), table[2, end] + ds * math.sin(th), th, 0.0
    i = np.searchsorted(table[0], s, side="right") - 1
    i = min(max(i, 0), n - 2)
    h = table[0, i + 1] - table[0, i]
    u = (s - table[0, i]) / h
    th0, th1 = table[3, i], table[3, i + 1]
    k0, k1 = table[4, i], table[4, i + 1]
    u2, u3 = u * u, u * u * u
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
    x = (
        h00 * table[1, i]
        + h10 * h * table[5, i]
        + h01 * table[1, i + 1]
        + h11 * h * table[5, i + 1]
    )
    y = (
        h00 * table[2, i]
        + h10 * h * table[6, i]
        + h01 * table[2, i + 1]
        + h11 * h * table[6, i + 1]
    )
    th = h00 * th0 + h10 * h * k0 + h01 * th1 + h11 * h * k1
    return x, y, th, (1.0 - u) * k0 + u * k1


@kernel(aot="const f8[:, ::1], b1, f8[::1], f8[:, ::1]")
def states_at(table, closed, s, out):
    """``state_at`` for each s into out (len(s), 4)."""
    for j in range(s.shape[0]):
        x, y, th, k = state_at(table, closed, s[j])
        out[j, 0] = x
        out[j, 1] = y
        out[j, 2] = th
        out[j, 3] = k


@kernel(aot="const f8[:, ::1], b1, f8, f8, f8[::1], f8[::1]")
def weighted_curvature(table, closed, s0, step, nodes, weights):
    """sum_j w_j kappa(s0 - step x_j), summed in order (a Gauss-Laguerre trim)."""
    total = 0.0
    for j in range(nodes.shape[0]):
        total += weights[j] * state_at(table, closed, s0 - step * nodes[j])[3]
    return total


@kernel
def _nearest_in(table, lo, hi, x_m, y_m, best, best_d2):
    for j in range(lo, hi):
        dx = table[1, j] - x_m
        dy = table[2, j] - y_m
        d2 = dx * dx + dy * dy
        if d2 < best_d2:
            best_d2 = d2
            best = j
    return best, best_d2


@kernel
def _nearest_node(table, closed, max_spacing, x_m, y_m, has_hint, hint, window_m):
    """Index of the node nearest (x, y) within the window around the hint (-1: none).

    The window is found by bisection (one or, wrapping on a closed path, two
    index ranges, visited in index order so ties go to the lower index as in
    numpy's argmin), not by testing every node.
    """
    n = table.shape[1]
    s_tab = table[0]
    length = s_tab[n - 1]
    reach = max(window_m, 2.0 * max_spacing)
    if not has_hint or (closed and reach >= 0.5 * length):
        return _nearest_in(table, 0, n, x_m, y_m, -1, math.inf)[0]
    a, b = hint - reach, hint + reach
    if not closed or (a >= 0.0 and b <= length):
        lo = np.searchsorted(s_tab, a, side="left")
        hi = np.searchsorted(s_tab, b, side="right")
        return _nearest_in(table, lo, hi, x_m, y_m, -1, math.inf)[0]
    if a < 0.0:  # the window wraps below s = 0: [0, b] and [a + L, L]
        head_end = np.searchsorted(s_tab, b, side="right")
        tail_start = np.searchsorted(s_tab, a + length, side="left")
    else:  # it wraps past s = L: [0, b - L] and [a, L]
        head_end = np.searchsorted(s_tab, b - length, side="right")
        tail_start = np.searchsorted(s_tab, a, side="left")
    best, d2 = _nearest_in(table, 0, head_end, x_m, y_m, -1, math.inf)
    return _nearest_in(table, max(tail_start, head_end), n, x_m, y_m, best, d2)[0]


@kernel(aot="const f8[:, ::1], b1, f8, f8, f8, b1, f8, f8")
def project(table, closed, max_spacing, x_m, y_m, has_hint, hint_s, window_m):
    """Arc length of the path point nearest (x, y); ``Path.project``'s search and Newton."""
    n = table.shape[1]
    length = table[0, n - 1]
    hint = _normalise(closed, length, hint_s) if has_hint else 0.0
    best = _nearest_node(table, closed, max_spacing, x_m, y_m, has_hint, hint, window_m)
    if best < 0:
        # a hint beyond an open path's ends leaves the window empty: search the whole path
        has_hint = False
        best = _nearest_node(table, closed, max_spacing, x_m, y_m, False, 0.0, window_m)
    s = table[0, best]
    if has_hint and closed:
        s = hint + _remainder(s - hint, length)
    for _ in range(4):
        s, step = _newton_step(table, closed, length, x_m, y_m, s)
        if abs(step) < 1e-10:
            break
    return _normalise(closed, length, s)


@kernel
def _newton_step(table, closed, length, x_m, y_m, s):
    """(s after, step) of one Newton step of the projection of (x, y), from s: the along-track
    distance over the curvature's correction, at most 0.5 m, clamped to an open path."""
    px, py, th, kappa = state_at(table, closed, s)
    c, sn = math.cos(th), math.sin(th)
    dx, dy = x_m - px, y_m - py
    along = dx * c + dy * sn
    offset = -dx * sn + dy * c
    denom = 1.0 - kappa * offset
    step = along / denom if denom > 0.2 else along
    step = max(-0.5, min(0.5, step))
    s += step
    if not closed:
        s = min(max(s, 0.0), length)
    return s, step


@kernel
def _remainder(x, y):
    """IEEE remainder (Python's math.remainder): x - n y with n the nearest integer, ties even."""
    n = np.round(x / y)
    r = x - n * y
    if abs(r) > 0.5 * abs(y):  # x / y rounded the wrong way
        r -= math.copysign(y, r)
    return r


@kernel(aot="const f8[:, ::1], b1, f8, f8, f8, b1, f8, f8")
def errors_at(table, closed, max_spacing, x_m, y_m, has_hint, hint_s, window_m):
    """(s, offset, unwrapped path heading, curvature) of the point (x, y): ``Path.errors``."""
    s = project(table, closed, max_spacing, x_m, y_m, has_hint, hint_s, window_m)
    px, py, th, kappa = state_at(table, closed, s)
    offset = -(x_m - px) * math.sin(th) + (y_m - py) * math.cos(th)
    return s, offset, th, kappa


@kernel(aot="f8")
def _wrap(angle):
    """``concic.paths.base.wrap_angle`` (into (-pi, pi]), bit for bit: math.remainder is exact,
    and so is this, since fmod is exact and r -/+ 2 pi is exact for |r| in [pi, 2 pi]."""
    two_pi = 2.0 * math.pi
    r = np.fmod(angle, two_pi)
    if abs(r) > math.pi or (abs(r) == math.pi and round((angle - r) / two_pi) % 2 != 0):
        r -= math.copysign(two_pi, r)  # the tie goes to the even multiple, as in remainder
    return math.pi if r == -math.pi else r


@kernel(aot="const f8[:, ::1], b1, f8, f8, f8, f8, b1, f8, f8")
def tracking_errors(table, closed, max_spacing, x_m, y_m, yaw_rad, has_hint, hint_s, window_m):
    """(s, offset, wrapped heading error, curvature, wrapped path heading) of a pose: the
    whole of ``Path.errors`` in one call (the closed loop asks once per control step)."""
    s, offset, th, kappa = errors_at(
        table, closed, max_spacing, x_m, y_m, has_hint, hint_s, window_m
    )
    return s, offset, _wrap(yaw_rad - th), kappa, _wrap(th)


@kernel(aot="const f8[:, ::1], b1, f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1]")
def project_rows(table, closed, x, y, yaw, s_hint, out):
    """(s, e_d, e_theta, kappa) of many poses into out (4, n): up to five Newton steps from
    each row's hint (the last control instant's arc length), so every row stays on its
    branch."""
    n = table.shape[1]
    length = table[0, n - 1]
    two_pi = 2.0 * math.pi
    for r in range(x.shape[0]):
        s = s_hint[r]
        for _ in range(5):
            s, step = _newton_step(table, closed, length, x[r], y[r], s)
            # Newton converges quadratically: after a step of 1e-9 m the error is ~kappa 1e-18
            if abs(step) < 1e-9:
                break
        px, py, th, kappa = state_at(table, closed, s)
        out[0, r] = _normalise(closed, length, s)
        out[1, r] = -(x[r] - px) * math.sin(th) + (y[r] - py) * math.cos(th)
        # into [-pi, pi), numpy's floor remainder as the vectorised definition had it
        out[2, r] = (yaw[r] - th + math.pi) % two_pi - math.pi
        out[3, r] = kappa
