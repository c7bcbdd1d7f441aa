"""Paths against closed forms: length, pose and curvature at s, projection signs, preview,
warm-started projection at a figure-eight's crossing, and refused waypoint files."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import fresnel

from concic.core.errors import InputError
from concic.core.types import Pose2D
from concic.paths import PathTracker, make_path, read_waypoints, spline_path, wrap_angle
from concic.paths.base import wrap_angles
from concic.paths.shapes import circle, figure_eight, spiral

SRC = "test.toml"


def _pose_close(pose: Pose2D, x: float, y: float, th: float, tol: float = 1e-6) -> None:
    assert pose.x_m == pytest.approx(x, abs=tol)
    assert pose.y_m == pytest.approx(y, abs=tol)
    assert math.remainder(pose.yaw_rad - th, 2 * math.pi) == pytest.approx(0.0, abs=tol)


# --- shapes against closed forms ------------------------------------------------------


def test_line_length_pose_curvature():
    path = make_path({"shape": "line", "length_m": 12.5}, SRC)
    assert path.length_m == pytest.approx(12.5, abs=1e-12)
    for s in (0.0, 0.013, 3.7, 12.5):
        _pose_close(path.pose(s), s, 0.0, 0.0, 1e-12)
        assert path.curvature(s) == 0.0
    # beyond an open path's end it runs on straight with zero curvature
    _pose_close(path.pose(14.0), 14.0, 0.0, 0.0, 1e-12)


@pytest.mark.parametrize("radius, turn_deg", [(2.0, 90.0), (3.0, -135.0), (0.7, 300.0)])
def test_arc_against_circle_geometry(radius, turn_deg):
    path = make_path({"shape": "arc", "radius_m": radius, "turn_deg": turn_deg}, SRC)
    turn = math.radians(turn_deg)
    assert path.length_m == pytest.approx(radius * abs(turn), rel=1e-12)
    sign = math.copysign(1.0, turn)
    for s in np.linspace(0.0, path.length_m, 37):
        th = sign * s / radius
        # centre at (0, sign R): x = R sin(s/R), y = sign R (1 - cos(s/R))
        x = radius * math.sin(s / radius)
        y = sign * radius * (1.0 - math.cos(s / radius))
        _pose_close(path.pose(float(s)), x, y, th, 1e-7)
        assert path.curvature(float(s)) == pytest.approx(sign / radius, rel=1e-12)


@pytest.mark.parametrize("direction", ["left", "right"])
def test_circle_is_closed_and_wraps(direction):
    r = 3.0
    path = make_path({"shape": "circle", "radius_m": r, "direction": direction}, SRC)
    sign = 1.0 if direction == "left" else -1.0
    assert path.closed
    assert path.length_m == pytest.approx(2 * math.pi * r, rel=1e-12)
    for s in (0.0, 1.0, 9.0, 18.0):
        x, y = r * math.sin(s / r), sign * r * (1 - math.cos(s / r))
        _pose_close(path.pose(s), x, y, sign * s / r, 1e-7)
        _pose_close(path.pose(s + path.length_m), x, y, sign * s / r, 1e-7)
        _pose_close(path.pose(s - 2 * path.length_m), x, y, sign * s / r, 1e-7)
        assert path.curvature(s) == pytest.approx(sign / r, rel=1e-12)


def test_clothoid_curvature_linear_and_position_is_fresnel():
    lc, k1 = 4.0, 0.5  # from straight (kappa 0) to radius 2 over 4 m
    spec = {
        "shape": "composite",
        "segments": [
            {"type": "line", "length_m": 1.0},
            {"type": "clothoid", "length_m": lc, "end_curvature_per_m": k1},
        ],
    }
    path = make_path(spec, SRC)
    assert path.length_m == pytest.approx(1.0 + lc, rel=1e-12)
    c = k1 / lc  # curvature rate, 1/m^2
    scale = math.sqrt(math.pi / c)
    for sig in np.linspace(0.0, lc, 41):
        s = 1.0 + float(sig)
        assert path.curvature(s) == pytest.approx(c * sig, abs=1e-9)
        # heading c sigma^2 / 2; position = Fresnel integrals (scipy: S, C of pi t^2 / 2)
        f_s, f_c = fresnel(sig / scale)
        _pose_close(path.pose(s), 1.0 + scale * f_c, scale * f_s, 0.5 * c * sig**2, 1e-7)


def test_composite_line_arc_clothoid_is_continuous():
    spec = {
        "shape": "composite",
        "segments": [
            {"type": "line", "length_m": 2.0},
            {"type": "clothoid", "length_m": 1.0, "end_curvature_per_m": 0.5},
            {"type": "arc", "radius_m": 2.0, "turn_deg": 90.0},
            {"type": "clothoid", "length_m": 1.0, "end_curvature_per_m": 0.0},
        ],
    }
    path = make_path(spec, SRC)
    total_turn = 0.5 * 0.5 * 1.0 + math.pi / 2 + 0.5 * 0.5 * 1.0
    assert path.pose(path.length_m).yaw_rad == pytest.approx(total_turn, abs=1e-9)
    s = np.linspace(0.0, path.length_m, 2001)
    kappa = np.array([path.curvature(float(v)) for v in s])
    assert np.max(np.abs(np.diff(kappa))) < 0.5 / 1.0 * (s[1] - s[0]) * 1.01  # no jumps
    assert np.max(kappa) == pytest.approx(0.5, abs=1e-12)


def test_lane_change_reaches_width_with_continuous_curvature():
    path = make_path(
        {"shape": "lane_change", "width_m": 1.5, "change_length_m": 10.0, "lead_in_m": 2.0}, SRC
    )
    end = path.pose(path.length_m)
    assert end.y_m == pytest.approx(1.5, abs=1e-9)
    assert end.yaw_rad == pytest.approx(0.0, abs=1e-9)
    # closed form of the graph y = w f((x - x0)/c), f = quintic smoothstep:
    # kappa = y'' / (1 + y'^2)^1.5 against the table, sampled at the same x
    w, c, x0 = 1.5, 10.0, 2.0
    s = np.linspace(0, path.length_m, 3001)
    kappa = np.array([path.curvature(float(v)) for v in s])
    xs = np.array([path.pose(float(v)).x_m for v in s])
    u = np.clip((xs - x0) / c, 0.0, 1.0)
    yp = w / c * 30 * u**2 * (1 - u) ** 2
    ypp = w / c**2 * 60 * u * (1 - u) * (1 - 2 * u)
    # linear interpolation between 2 cm nodes rounds the kinks at the ends (~3e-4 1/m)
    assert np.allclose(kappa, ypp / (1 + yp**2) ** 1.5, atol=5e-4)
    assert kappa[0] == 0.0 and kappa[-1] == pytest.approx(0.0, abs=1e-9)


# --- projection signs (equations.md: left of the path positive) -----------------------------


def test_projection_signs_on_a_line():
    path = make_path({"shape": "line", "length_m": 10.0}, SRC)
    err = path.errors(Pose2D(4.0, 0.3, 0.2))
    assert err.s_m == pytest.approx(4.0, abs=1e-9)
    assert err.offset_m == pytest.approx(0.3, abs=1e-12)  # left of the path: positive
    assert err.heading_error_rad == pytest.approx(0.2)  # turned counter-clockwise: positive
    right = path.errors(Pose2D(4.0, -0.3, -0.2))
    assert right.offset_m == pytest.approx(-0.3) and right.heading_error_rad == pytest.approx(-0.2)


@pytest.mark.parametrize("direction", ["left", "right"])
def test_projection_signs_on_a_circle(direction):
    r = 3.0
    path = make_path({"shape": "circle", "radius_m": r, "direction": direction}, SRC)
    sign = 1.0 if direction == "left" else -1.0
    centre = (0.0, sign * r)
    # a point a quarter-turn along, 0.25 m toward the centre
    phi = math.pi / 2
    on = path.pose(r * phi)
    towards = (centre[0] - on.x_m, centre[1] - on.y_m)
    n = math.hypot(*towards)
    p = (on.x_m + 0.25 * towards[0] / n, on.y_m + 0.25 * towards[1] / n)
    err = path.errors(Pose2D(p[0], p[1], on.yaw_rad + 0.1), s_hint=r * phi)
    # inside a left turn is the path's left side, inside a right turn its right side
    assert err.offset_m == pytest.approx(sign * 0.25, abs=1e-9)
    assert err.curvature_per_m == pytest.approx(sign / r, rel=1e-9)
    assert err.heading_error_rad == pytest.approx(0.1, abs=1e-9)
    assert err.s_m == pytest.approx(r * phi, abs=1e-7)


def test_heading_error_wraps_into_minus_pi_pi():
    path = make_path({"shape": "line", "length_m": 10.0}, SRC)
    err = path.errors(Pose2D(1.0, 0.0, 2 * math.pi - 0.1))
    assert err.heading_error_rad == pytest.approx(-0.1)
    assert path.errors(Pose2D(1.0, 0.0, math.pi)).heading_error_rad == pytest.approx(math.pi)


def test_offset_pose_inverts_projection():
    path = make_path({"shape": "sine", "amplitude_m": 1.0, "wavelength_m": 8.0}, SRC)
    for s in (0.5, 3.3, 7.1):
        pose = path.offset_pose(s, 0.15, -0.2)
        err = path.errors(pose, s_hint=s)
        assert err.s_m == pytest.approx(s, abs=1e-7)
        assert err.offset_m == pytest.approx(0.15, abs=1e-9)
        assert err.heading_error_rad == pytest.approx(-0.2, abs=1e-9)


# --- warm start at a figure-eight's crossing ------------------------------------------------


def test_warm_started_projection_never_jumps_at_the_figure_eight_crossing():
    path = figure_eight(2.0)
    half = 0.5 * path.length_m
    # both passes go through the origin, crossing at right angles
    p0, p1 = path.pose(0.0), path.pose(half)
    assert math.hypot(p0.x_m, p0.y_m) < 1e-9 and math.hypot(p1.x_m, p1.y_m) < 1e-6
    assert abs(math.cos(p0.yaw_rad - p1.yaw_rad)) < 1e-6
    # drive 5 cm left of the second pass through the crossing, 1 cm per step
    s_values = np.arange(half - 1.0, half + 1.0, 0.01)
    tracker = PathTracker(path, s_start_m=float(s_values[0]))
    jumped_cold = False
    for s in s_values:
        pose = path.offset_pose(float(s), 0.05, 0.0)
        err = tracker.errors(pose)
        assert err.s_m == pytest.approx(float(s), abs=1e-6)
        assert err.offset_m == pytest.approx(0.05, abs=1e-6)
        cold = path.project(pose.x_m, pose.y_m)  # no hint: nearest point anywhere
        jumped_cold |= abs(math.remainder(cold - s, path.length_m)) > 1.0
    # the test can fail: near the crossing the other branch is nearer than 5 cm
    assert jumped_cold
    assert tracker.travelled_m == pytest.approx(s_values[-1] - s_values[0], abs=1e-6)


def test_tracker_counts_laps_on_a_closed_path():
    path = circle(1.0)
    tracker = PathTracker(path, s_start_m=0.0)
    for s in np.arange(0.0, 2.5 * path.length_m, 0.05):
        tracker.errors(path.pose(float(s)))
    assert tracker.laps == 2
    assert tracker.travelled_m == pytest.approx(
        np.arange(0.0, 2.5 * path.length_m, 0.05)[-1], abs=1e-6
    )


# --- preview ---------------------------------------------------------------------------------


def test_preview_on_circle_and_beyond_an_open_end():
    r = 2.0
    path = circle(r)
    s = path.length_m - 0.5  # preview wraps past the closing point
    pts = path.preview(s, (0.0, 0.5, 1.0, 2.0))
    for p in pts:
        phi = (s + p.distance_m) / r
        assert p.x_m == pytest.approx(r * math.sin(phi), abs=1e-7)
        assert p.y_m == pytest.approx(r * (1 - math.cos(phi)), abs=1e-7)
        assert math.remainder(p.heading_rad - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-7)
        assert p.curvature_per_m == pytest.approx(1 / r)
    line = make_path({"shape": "arc", "radius_m": 1.0, "turn_deg": 90.0}, SRC)
    (beyond,) = line.preview(line.length_m - 0.2, (1.0,))
    # 0.8 m past the end of a left quarter arc ending at (1, 1) heading +Y
    assert (beyond.x_m, beyond.y_m) == pytest.approx((1.0, 1.8), abs=1e-7)
    assert beyond.curvature_per_m == 0.0


# --- waypoint files ----------------------------------------------------------------------------


def _csv(tmp_path, text: str):
    f = tmp_path / "wp.csv"
    f.write_text(text)
    return f


def test_waypoints_through_circle_points(tmp_path):
    """24 equally spaced points on a circle, through a periodic cubic spline.

    Tolerances from the cubic-spline interpolation bounds (Hall and Meyer 1976):
    |e'| <= h^3 |f''''| / 24 and |e''| <= 3 h^2 |f''''| / 8, with |f''''| = 1/R^3 on a
    circle and node spacing h = 2 R sin(pi/24): the length is within (h/R)^3 / 24 = 7.4e-4
    and the curvature within 3 (h/R)^2 / 8 = 2.6 % of the circle's (measured 6.6e-6, 0.6 %)."""
    r = 4.0
    h_over_r = 2 * math.sin(math.pi / 24)
    phi = np.linspace(0.0, 2 * math.pi, 25)
    rows = "\n".join(f"{r * math.sin(p):.12f},{r * (1 - math.cos(p)):.12f}" for p in phi[:-1])
    f = _csv(tmp_path, "x_m,y_m\n" + rows + f"\n{0.0:.12f},{0.0:.12f}\n")
    path = make_path({"shape": "waypoints", "file": str(f)}, SRC)
    assert path.closed
    assert path.length_m == pytest.approx(2 * math.pi * r, rel=h_over_r**3 / 24)
    kappa = [path.curvature(float(s)) for s in np.linspace(0.0, path.length_m, 50)]
    assert np.allclose(kappa, 1 / r, rtol=3 * h_over_r**2 / 8, atol=0.0)


@pytest.mark.parametrize(
    "text, field, words",
    [
        ("x_m,y_m\n1.0,2.0\n", "waypoints", "at least two distinct points"),
        ("x_m,y_m\n", "waypoints", "at least two distinct points"),
        ("0,0\nnan,1\n2,2\n", "row 2", "finite"),
        ("0,0\n1,inf\n", "row 2", "finite"),
        ("0,0\n1,1\n1,1\n2,0\n", "row 3", "duplicates"),
        ("0,0\n1,abc\n", "row 2", "not a number"),
        ("0,0,0\n1,1,1\n", "row 1", "two columns"),
        ("x,y\n0,0\n1,1\n", "header", "x_m,y_m"),
    ],
)
def test_bad_waypoint_files_are_refused_in_one_line(tmp_path, text, field, words):
    f = _csv(tmp_path, text)
    with pytest.raises(InputError) as info:
        read_waypoints(f)
    err = info.value
    assert err.field == field
    assert words in err.message
    assert "\n" not in str(err) and str(f) in str(err)


def test_missing_waypoint_file_names_the_scenario(tmp_path):
    with pytest.raises(InputError) as info:
        make_path({"shape": "waypoints", "file": "nope.csv"}, SRC, base_dir=tmp_path)
    assert SRC in str(info.value) and "nope.csv" in str(info.value)
    assert "\n" not in str(info.value)


def test_open_spline_passes_through_its_points():
    pts = np.array([[0.0, 0.0], [2.0, 0.5], [4.0, 0.0], [6.0, -0.5], [8.0, 0.0]])
    path = spline_path(pts)
    assert not path.closed
    for x, y in pts:
        err = path.errors(Pose2D(x, y, 0.0))
        assert abs(err.offset_m) < 1e-6


@pytest.mark.parametrize(
    "spec, field",
    [
        ({"shape": "hexagon"}, "shape"),
        ({"shape": "circle"}, "radius_m"),
        ({"shape": "circle", "radius_m": -1.0}, "radius_m"),
        ({"shape": "line", "length_m": 1.0, "width_m": 2.0}, "width_m"),
        ({"shape": "arc", "radius_m": 1.0, "turn_deg": 0.0}, "turn_deg"),
        ({"shape": "composite", "segments": [{"type": "spline"}]}, "segments[0].type"),
    ],
)
def test_bad_path_tables_are_refused(spec, field):
    with pytest.raises(InputError) as info:
        make_path(spec, SRC)
    assert info.value.field == field and info.value.source == SRC
    assert "\n" not in str(info.value)


def test_warm_started_projection_stays_between_near_spiral_branches():
    # Archimedean spiral tightening 2/3 m per turn: 0.4 m off a branch is nearer the next one
    path = spiral(3.0, 1.0, 3.0)
    s_values = np.arange(0.4 * path.length_m, 0.6 * path.length_m, 0.02)
    for off in (-0.4, 0.4):
        tracker = PathTracker(path, s_start_m=float(s_values[0]))
        cold_jumps = 0
        for s in s_values:
            pose = path.offset_pose(float(s), off, 0.0)
            err = tracker.errors(pose)
            assert err.s_m == pytest.approx(float(s), abs=1e-6)
            assert err.offset_m == pytest.approx(off, abs=1e-6)
            cold_jumps += abs(path.project(pose.x_m, pose.y_m) - s) > 1.0
        assert cold_jumps > 0  # a cold projection does land on the neighbouring branch


# --- sampling: the vectorised table against the per-point loop it replaced -------------------


def _sample_point_by_point(path, spacing_m: float) -> np.ndarray:
    """The reference: one evaluation per point (``Path.pose``: the scalar kernel and the
    ``math.remainder`` wrap), as ``sample`` computed its table before it was vectorised."""
    n = max(math.ceil(path.length_m / spacing_m), 1)
    rows = []
    for s in np.linspace(0.0, path.length_m, n + 1):
        pose = path.pose(float(s))
        rows.append((float(s), pose.x_m, pose.y_m, pose.yaw_rad))
    return np.asarray(rows)


@pytest.mark.parametrize(
    "build",
    [
        lambda: make_path({"shape": "line", "length_m": 7.3}, SRC),
        lambda: make_path(
            {"shape": "double_lane_change", "width_m": 1.5, "change_length_m": 6.0}, SRC
        ),
        lambda: circle(3.0, left=False),
        lambda: figure_eight(2.0),
        lambda: spiral(3.0, 1.0, 3.0),
        lambda: spline_path(np.array([[0.0, 0.0], [2.0, 0.5], [4.0, 0.0], [6.0, -0.5]])),
        lambda: spline_path(
            np.array([[0.0, 0.0], [3.0, 1.0], [1.0, 4.0], [-2.0, 1.0], [0.0, 0.0]])
        ),
    ],
    ids=[
        "line",
        "double_lane_change",
        "circle",
        "figure_eight",
        "spiral",
        "spline",
        "closed_spline",
    ],
)
@pytest.mark.parametrize("spacing_m", [0.05, 0.37])
def test_sample_equals_the_point_by_point_loop_bit_for_bit(build, spacing_m):
    path = build()
    got, want = path.sample(spacing_m), _sample_point_by_point(path, spacing_m)
    assert got.shape == want.shape
    assert np.array_equal(got, want)


def test_wrap_angles_equals_wrap_angle_bit_for_bit_including_ties():
    rng = np.random.default_rng(7)
    angles = np.concatenate(
        [
            rng.uniform(-50.0, 50.0, 5000),
            rng.uniform(-1e6, 1e6, 2000),
            # odd multiples of pi and their neighbours: where remainder's tie rule decides
            np.array([k * math.pi for k in range(-41, 42)]),
            np.nextafter(np.array([k * math.pi for k in range(-41, 42)]), np.inf),
            np.array([math.pi, -math.pi, 0.0, -0.0, 2.0 * math.pi, -2.0 * math.pi]),
        ]
    )
    got = wrap_angles(angles)
    want = np.array([wrap_angle(float(a)) for a in angles])
    assert np.array_equal(got, want)
    assert np.all((got > -math.pi) & (got <= math.pi))
