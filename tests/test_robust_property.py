"""Property test over the vehicle range (issue 10): any preset, any controller that can steer
it, any path shape and any speed within the vehicle's grip runs without an exception, ends
completed or honestly off the path, and the converging designs meet the shipped tolerance."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from concic.core.units import GRAVITY_MPS2
from concic.run.runner import run_scenario
from concic.run.scenario import scenario_from_mapping
from concic.vehicles import PRESETS, Layout

STEERED = ("proportional", "nonlinear", "pure_pursuit", "stanley", "lqr_slow", "lqr", "preview")
CONVERGING = ("lqr", "lqr_slow", "lqr_lag", "lqr_double", "preview")
SHAPES = ("line", "circle", "lane_change", "sine")
A_LAT_FRACTION = 0.4  # of mu g: inside the linear tyre range every model shares


def controllers_for(layout: Layout) -> tuple[str, ...]:
    if layout is Layout.DIFFDRIVE:
        return ("diffdrive",)
    extra = ("lqr_double",) if layout is Layout.DOUBLE_STEER else ()
    return (*STEERED, "lqr_lag", *extra)


@st.composite
def cases(draw):
    name = draw(st.sampled_from(sorted(PRESETS)))
    v = PRESETS[name]
    controller = draw(st.sampled_from(controllers_for(v.layout)))
    speed = draw(st.floats(0.2, 1.0)) * v.nominal_speed_mps
    shape = draw(st.sampled_from(SHAPES))
    a_lat = A_LAT_FRACTION * v.tyre_friction_coefficient * GRAVITY_MPS2
    # within grip, and no tighter than twice what the steering can turn
    radius = max(speed**2 / a_lat, 2.0 * v.min_turning_radius_m)
    radius *= draw(st.floats(1.0, 3.0))
    width = draw(st.floats(0.25, 1.0)) * v.wheelbase_m
    length = max(8.0, 4.0 * speed)  # about 4 s of driving per feature
    paths = {
        "line": {"shape": "line", "length_m": 3.0 * length},
        "circle": {"shape": "circle", "radius_m": radius},
        "lane_change": {
            "shape": "lane_change",
            "width_m": width,
            # a change no sharper than the circle: curvature ~ 4 w / l^2 <= 1 / R
            "change_length_m": max(length, math.sqrt(4.0 * width * radius)),
            "lead_out_m": 2.0 * length,
        },
        "sine": {
            "shape": "sine",
            "amplitude_m": width,
            # peak curvature A (2 pi / lambda)^2 <= 1 / R
            "wavelength_m": max(length, 2.0 * math.pi * math.sqrt(width * radius)),
        },
    }
    offset = draw(st.floats(-0.1, 0.1)) * v.wheelbase_m  # 8 cm for CONCIC III, 27 for a car
    return name, controller, shape, paths[shape], speed, offset


@settings(
    max_examples=40,
    derandomize=True,  # the same cases every run: a failure is reproducible
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(cases())
def test_every_controller_on_every_vehicle(case):
    name, controller, shape, path, speed, offset = case
    scenario = scenario_from_mapping(
        {
            "name": "property",
            # the bicycle models steer; a differential drive needs the kinematic plant
            "plant": "kinematic" if controller == "diffdrive" else "nonlinear2",
            "vehicle": {"preset": name},
            "path": path,
            "speed": {"speed_mps": speed},
            "initial": {"offset_m": offset},
            "controller": {"name": controller},
            "simulation": {"duration_s": 8.0, "physics_dt_s": 0.002, "control_dt_s": 0.02},
        },
        "property",
    )
    result = run_scenario(scenario, record=False, figures=False)
    assert result.status in ("completed", "left_path"), (case, result.status, result.reason)
    assert np.all(np.isfinite(result.offset_m))
    if controller in CONVERGING and shape in ("line", "circle"):
        # the LQR family with curvature feedforward: within 2 cm once settled (circle.toml's
        # tolerance), scaled to the vehicle (2.5 % of its wheelbase for a car)
        tail = np.abs(result.offset_m[result.time_s > 6.0])
        assert result.status == "completed", (case, result.reason)
        assert np.max(tail) < max(0.02, 0.025 * PRESETS[name].wheelbase_m), case
