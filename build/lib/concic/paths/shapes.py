"""Path shapes: curvature-defined (lines, arcs, clothoids) and parametric curves.

Curvature-defined shapes are chains of pieces whose curvature is linear in s
(line: 0, arc: constant, clothoid: linear), so the heading is exact and the
position comes from Gauss-Legendre quadrature of (cos, sin) of the heading.
Parametric shapes (lane changes, sine, spiral, splines) give
r(t), r'(t), r''(t) analytically; arc length is integrated by Gauss-Legendre
and curvature is (x' y'' - y' x'') / |r'|^3.

Every shape starts at its own s = 0; all but the figure-eight (45 degrees)
start at the origin heading along +X.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from concic.paths.base import Path, from_nodes

NODE_SPACING_M = 0.02
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)


@dataclass(frozen=True)
class Piece:
    """A stretch of length_m whose curvature runs linearly from k_start to k_end."""

    length_m: float
    k_start_per_m: float
    k_end_per_m: float


def line_piece(length_m: float) -> Piece:
    return Piece(length_m, 0.0, 0.0)


def arc_piece(radius_m: float, turn_rad: float) -> Piece:
    """Circular arc; turn_rad > 0 turns left."""
    k = math.copysign(1.0 / radius_m, turn_rad)
    return Piece(abs(turn_rad) * radius_m, k, k)


def clothoid_piece(length_m: float, k_start_per_m: float, k_end_per_m: float) -> Piece:
    return Piece(length_m, k_start_per_m, k_end_per_m)


def from_pieces(
    pieces: Sequence[Piece],
    closed: bool = False,
    name: str = "composite",
    spacing_m: float = NODE_SPACING_M,
    start_heading_rad: float = 0.0,
) -> Path:
    """Chain pieces from the origin (heading +X unless told otherwise) into one path."""
    th0 = start_heading_rad
    s_all, x_all, y_all, th_all, k_all = [0.0], [0.0], [0.0], [th0], [pieces[0].k_start_per_m]
    s0 = x0 = y0 = 0.0
    for piece in pieces:
        n = max(math.ceil(piece.length_m / spacing_m), 1)
        h = piece.length_m / n
        dk = (piece.k_end_per_m - piece.k_start_per_m) / piece.length_m

        def heading(sigma, th0=th0, piece=piece, dk=dk):
            return th0 + piece.k_start_per_m * sigma + 0.5 * dk * sigma * sigma

        starts = np.arange(n) * h
        nodes = starts[:, None] + 0.5 * h * (_GL_X[None, :] + 1.0)
        th_q = heading(nodes)
        dx = 0.5 * h * (np.cos(th_q) @ _GL_W)
        dy = 0.5 * h * (np.sin(th_q) @ _GL_W)
        ends = starts + h
        s_all.extend(s0 + ends)
        x_all.extend(x0 + np.cumsum(dx))
        y_all.extend(y0 + np.cumsum(dy))
        th_all.extend(heading(ends))
        k_all.extend(piece.k_start_per_m + dk * ends)
        s0, x0, y0, th0 = s_all[-1], x_all[-1], y_all[-1], th_all[-1]
    if closed:
        # the quadrature closes the loop to ~1e-12 m; snap it so the table is exactly periodic
        x_all[-1], y_all[-1] = x_all[0], y_all[0]
    return from_nodes(*(np.asarray(a) for a in (s_all, x_all, y_all, th_all, k_all)), closed, name)


ParametricCurve = Callable[[np.ndarray], tuple[np.ndarray, ...]]
"""t -> (x, y, x', y', x'', y'') as arrays."""


def from_parametric(
    curve: ParametricCurve,
    t_start: float,
    t_end: float,
    closed: bool = False,
    name: str = "curve",
    spacing_m: float = NODE_SPACING_M,
) -> Path:
    """Tabulate a parametric curve by arc length; r'(t) must not vanish."""

    def arc_lengths(t_nodes: np.ndarray) -> np.ndarray:
        h = np.diff(t_nodes)
        q = t_nodes[:-1, None] + 0.5 * h[:, None] * (_GL_X[None, :] + 1.0)
        _, _, dx, dy, _, _ = curve(q)
        return np.concatenate([[0.0], np.cumsum(0.5 * h * (np.hypot(dx, dy) @ _GL_W))])

    coarse = np.linspace(t_start, t_end, 201)
    length = arc_lengths(coarse)[-1]
    n = max(math.ceil(length / spacing_m), 2)
    t = np.linspace(t_start, t_end, n + 1)
    s = arc_lengths(t)
    x, y, dx, dy, ddx, ddy = curve(t)
    speed = np.hypot(dx, dy)
    if np.min(speed) <= 1e-12 * max(1.0, float(np.max(speed))):
        raise ValueError(f"{name}: the curve has a cusp (r'(t) = 0)")
    heading = np.arctan2(dy, dx)
    kappa = (dx * ddy - dy * ddx) / speed**3
    if closed:
        x[-1], y[-1] = x[0], y[0]
    return from_nodes(s, x, y, heading, kappa, closed, name)


# --- shapes --------------------------------------------------------------------


def straight(length_m: float) -> Path:
    return from_pieces([line_piece(length_m)], name="line")


def circle(radius_m: float, left: bool = True) -> Path:
    """Closed circle through the origin, heading +X, centre at (0, +/-radius)."""
    k = (1.0 if left else -1.0) / radius_m
    return from_pieces([Piece(2.0 * math.pi * radius_m, k, k)], closed=True, name="circle")


def arc(radius_m: float, turn_rad: float) -> Path:
    return from_pieces([arc_piece(radius_m, turn_rad)], name="arc")


def _smoothstep5(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic 0 -> 1 with zero slope and zero second derivative at both ends."""
    u = np.clip(u, 0.0, 1.0)
    f = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
    df = 30.0 * u * u * (1.0 - u) ** 2
    ddf = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return f, df, ddf


def _graph(
    offset: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> ParametricCurve:
    """The curve (x, y(x)) of a lateral-offset profile."""

    def curve(t: np.ndarray):
        y, dy, ddy = offset(t)
        return t, y, np.ones_like(t), dy, np.zeros_like(t), ddy

    return curve


def lane_change(
    width_m: float, change_length_m: float, lead_in_m: float, lead_out_m: float
) -> Path:
    """Straight, a quintic lateral shift of width_m (> 0 to the left) over change_length_m,
    straight again. Curvature is continuous (zero at both ends of the shift)."""

    def profile(x):
        f, df, ddf = _smoothstep5((x - lead_in_m) / change_length_m)
        return width_m * f, width_m * df / change_length_m, width_m * ddf / change_length_m**2

    total = lead_in_m + change_length_m + lead_out_m
    return from_parametric(_graph(profile), 0.0, total, name="lane_change")


def double_lane_change(
    width_m: float, change_length_m: float, hold_m: float, lead_in_m: float, lead_out_m: float
) -> Path:
    """Shift by width_m, hold for hold_m, shift back (an ISO 3888-style manoeuvre)."""
    back_start = lead_in_m + change_length_m + hold_m

    def profile(x):
        f1, d1, dd1 = _smoothstep5((x - lead_in_m) / change_length_m)
        f2, d2, dd2 = _smoothstep5((x - back_start) / change_length_m)
        c = change_length_m
        return width_m * (f1 - f2), width_m * (d1 - d2) / c, width_m * (dd1 - dd2) / c**2

    total = back_start + change_length_m + lead_out_m
    return from_parametric(_graph(profile), 0.0, total, name="double_lane_change")


def sine(amplitude_m: float, wavelength_m: float, cycles: float) -> Path:
    """y = A sin(2 pi x / lambda) for the given number of cycles (an S path for 0.5-1)."""
    w = 2.0 * math.pi / wavelength_m

    def profile(x):
        return (
            amplitude_m * np.sin(w * x),
            amplitude_m * w * np.cos(w * x),
            -amplitude_m * w * w * np.sin(w * x),
        )

    return from_parametric(_graph(profile), 0.0, cycles * wavelength_m, name="sine")


def figure_eight(radius_m: float, transition_m: float | None = None) -> Path:
    """Closed figure-eight crossing itself at the origin at right angles.

    Two lobes (right, then left), each a clothoid into an arc of radius_m, the
    arc, and a clothoid out (transition_m long, default radius_m), joined by
    straights along the diagonals through the crossing; 270 degrees of turn
    per lobe. Curvature is continuous and never exceeds 1/radius_m. The
    straights' length follows from the lobe's symmetry: a lobe whose curvature
    profile is symmetric is mirror-symmetric about the normal at its middle,
    which must be the X axis for the lobe to return through the origin.
    """
    lc = radius_m if transition_m is None else transition_m
    k = 1.0 / radius_m
    arc_turn = 1.5 * math.pi - k * lc
    if arc_turn <= 0.0:
        raise ValueError("figure_eight: transition_m must be < 1.5 pi radius_m")
    start = math.pi / 4.0

    def lobe(sign: float) -> list[Piece]:
        ks = sign * k
        return [Piece(lc, 0.0, ks), Piece(arc_turn * radius_m, ks, ks), Piece(lc, ks, 0.0)]

    half = from_pieces(
        [Piece(lc, 0.0, -k), Piece(0.5 * arc_turn * radius_m, -k, -k)], start_heading_rad=start
    )
    straight_m = -half.y_m[-1] / math.sin(start)
    pieces = [line_piece(straight_m), *lobe(-1.0), line_piece(2.0 * straight_m), *lobe(1.0)]
    pieces.append(line_piece(straight_m))
    return from_pieces(pieces, closed=True, name="figure_eight", start_heading_rad=start)


def spiral(start_radius_m: float, end_radius_m: float, turns: float) -> Path:
    """Archimedean spiral r = r0 + (r1 - r0) theta / (2 pi turns), counter-clockwise,
    starting at the origin; tightening when end_radius_m < start_radius_m."""
    r0 = start_radius_m
    rate = (end_radius_m - start_radius_m) / (2.0 * math.pi * turns)

    def curve(t):
        r = r0 + rate * t
        st, ct = np.sin(t), np.cos(t)
        x, y = r * st, r0 - r * ct
        dx = rate * st + r * ct
        dy = -rate * ct + r * st
        ddx = 2.0 * rate * ct - r * st
        ddy = 2.0 * rate * st + r * ct
        return x, y, dx, dy, ddx, ddy

    return from_parametric(curve, 0.0, 2.0 * math.pi * turns, name="spiral")
