"""Recordings read back through rerun's own chunk reader equal the run's arrays."""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from concic.io.recording import SERIES_ROOT, RunRecorder, read_series, read_static_text
from concic.run.runner import FLUSH_EVERY_S, run_scenario
from concic.run.scenario import scenario_from_mapping
from concic.vehicles import PRESETS

DURATION_S = 17.3  # not a whole number of flush periods: the last block is partial


def scenario(**extra):
    data = {
        "name": "recording_case",
        "plant": "nonlinear3",
        "vehicle": {"preset": "concic3"},
        "path": {"shape": "circle", "radius_m": 3.0},
        "speed": {"speed_mps": 1.0},
        "initial": {"offset_m": 0.15, "heading_error_deg": 5.0},
        "controller": {"name": "nonlinear"},
        "disturbances": {"offset_noise_std_m": 0.002},
        "simulation": {"duration_s": DURATION_S, "control_dt_s": 0.02, "record_3d_hz": 50.0},
        "seed": 3,
    }
    data.update(extra)
    return scenario_from_mapping(data, "test_recording")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    return run_scenario(scenario(), out_dir=out, figures=False)


def test_series_read_back_equal_the_runs_arrays(run) -> None:
    assert DURATION_S > FLUSH_EVERY_S
    written = run.series()
    read = read_series(run.run_dir / "run.rrd")
    assert sorted(read) == sorted(written)
    for name, (t, values) in written.items():
        t_read, v_read = read[name]
        assert len(t_read) == len(t), name
        np.testing.assert_allclose(t_read, t, rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_array_equal(v_read, values, err_msg=name)


def test_series_cover_what_the_issue_lists(run) -> None:
    read = read_series(run.run_dir / "run.rrd")
    n_physics = round(DURATION_S / 0.001) + 1
    n_control = round(DURATION_S / 0.02)
    for name in (
        "errors/offset_m",
        "errors/heading_error_rad",
        "steering/front_rad",
        "steering/rear_rad",
        "speed/forward_mps",
        "body/roll/roll_rad",
        "tyres/wheel_load_n/front",
        "tyres/slip_angle_rad/rear",
        "tyres/lateral_force_n/front",
    ):
        assert len(read[name][0]) == n_physics, name
    for name in ("errors/measured/offset_m", "steering/command/front_rad", "path/s_m"):
        assert len(read[name][0]) == n_control, name
    # a command recorded at its control instant is the one the plant then held
    t_cmd, front_cmd = read["steering/command/front_rad"]
    rows = np.round(t_cmd / 0.001).astype(int) + 1
    np.testing.assert_array_equal(front_cmd, run.front_steer_cmd_rad[rows])
    # independent physics in the stored numbers: the axle loads carry the weight
    loads = read["tyres/wheel_load_n/front"][1] + read["tyres/wheel_load_n/rear"][1]
    np.testing.assert_allclose(loads, PRESETS["concic3"].weight_n, rtol=1e-6)


def _column(rrd: Path, entity: str, component: str) -> tuple[np.ndarray, np.ndarray]:
    times, rows = [], []
    for chunk in RrdReader(str(rrd)).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if component not in names:
            continue
        times.append(batch.column(names.index("sim_time")).cast(pa.int64()).to_numpy())
        rows.extend(batch.column(names.index(component)).to_pylist())
    return np.concatenate(times) * 1e-9, np.array(rows, dtype=float).reshape(len(rows), -1)


def test_3d_frames_are_decimated_and_match_the_pose(run) -> None:
    rrd = run.run_dir / "run.rrd"
    t, translation = _column(rrd, "/world/vehicle", "Transform3D:translation")
    hz = 50.0
    assert len(t) == math.floor(DURATION_S * hz + 1e-9) + 1
    np.testing.assert_allclose(np.diff(t), 1.0 / hz, atol=1e-9)
    idx = np.round(t / 0.001).astype(int)
    np.testing.assert_allclose(translation[:, 0], run.signal("x_m")[idx], atol=1e-9)
    np.testing.assert_allclose(translation[:, 1], run.signal("y_m")[idx], atol=1e-9)
    _, quat = _column(rrd, "/world/vehicle", "Transform3D:quaternion")
    yaw = 2.0 * np.arctan2(quat[:, 2], quat[:, 3])
    diff = np.remainder(yaw - run.signal("yaw_rad")[idx] + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(diff, 0.0, atol=1e-6)


def test_static_data_names_version_revision_and_resolved_scenario(run) -> None:
    rrd = run.run_dir / "run.rrd"
    text = read_static_text(rrd, "meta/scenario")
    toml_text = re.search(r"```toml\n(.*)```", text, re.S).group(1)
    again = scenario_from_mapping(tomllib.loads(toml_text), "from the recording")
    assert again.to_dict() == run.scenario.to_dict()
    provenance = json.loads(read_static_text(rrd, "meta/provenance"))
    assert provenance["concic_version"] == run.summary["concic_version"]
    assert provenance["git_revision"] == run.summary["git_revision"]
    vehicle = json.loads(read_static_text(rrd, "meta/vehicle"))
    assert vehicle["mass_kg"] == PRESETS["concic3"].mass_kg
    assert RrdReader(str(rrd)).blueprints(), "the recording carries its default layout"


def test_channels_of_one_entity_must_share_their_times(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "r.rrd", recording_name="x")
    t = np.arange(5) * 0.1
    with pytest.raises(ValueError, match="one time base"):
        rec.send_series({"a/x": (t, t), "a/y": (t[:3], t[:3])})
    rec.close()


def test_mujoco_geometry_agrees_with_the_vehicle() -> None:
    from concic.io.recording import geometry_from_mujoco
    from concic.plants import make_plant

    vehicle = PRESETS["concic3"]
    plant = make_plant("mujoco", vehicle, 0.001)
    geo = geometry_from_mujoco(plant.model, vehicle)
    assert geo is not None
    assert geo.roll_axis_height_m == pytest.approx(vehicle.cg_height_m - vehicle.roll_arm_m)
    for part, spec in zip(geo.wheels, vehicle.wheels(), strict=True):
        assert part.name == spec.name
        assert part.radius_m == pytest.approx(spec.radius_m)
        # x, y are the steering or swivel axis; a caster's wheel trails it
        assert (part.x_m, part.y_m) == pytest.approx((spec.x_m, spec.y_m), abs=1e-9)
        assert part.trail_m == pytest.approx(vehicle.caster_trail_m if spec.caster else 0.0)


def test_diffdrive_recording_holds_the_wheel_speed_commands(tmp_path: Path) -> None:
    diff = scenario(
        plant="kinematic",
        vehicle={"preset": "diffdrive"},
        controller={"name": "diffdrive"},
        simulation={"duration_s": 2.0},
    )
    run = run_scenario(diff, out_dir=tmp_path, figures=False)
    read = read_series(run.run_dir / "run.rrd")
    assert sorted(read) == sorted(run.series())
    t, left = read["steering/wheel_command/left_radps"]
    _, right = read["steering/wheel_command/right_radps"]
    np.testing.assert_array_equal(left, run.wheel_speed_cmd_radps[:, 0])
    # the kinematic plant holds the commanded wheel speeds: V = r (w_l + w_r) / 2
    rows = np.round(t / 0.001).astype(int) + 1
    v = diff.vehicle
    np.testing.assert_allclose(
        run.signal("forward_speed_mps")[rows], 0.5 * v.wheel_radius_m * (left + right), rtol=1e-6
    )


def test_fast_columns_are_the_arrays_reruns_own_builders_make() -> None:
    """The recorder builds its arrow columns directly; they must be what rerun's
    ``Scalars.columns().partition()`` / ``Transform3D.columns`` / ``Points3D.columns`` make
    (same type, nullability and values), so the viewer reads them as its own."""
    import rerun as rr

    from concic.io.recording import scalar_rows, vector_rows

    rng = np.random.default_rng(7)
    block = rng.standard_normal((40, 4))
    mine = scalar_rows(rr.Scalars.descriptor_scalars(), block, {}).as_arrow_array()
    (theirs,) = rr.Scalars.columns(scalars=block.ravel()).partition(np.full(40, 4))
    assert mine.equals(theirs.as_arrow_array())
    xyz, quat = rng.standard_normal((9, 3)), rng.standard_normal((9, 4))
    translation, rotation = rr.Transform3D.columns(translation=xyz, quaternion=quat)
    assert (
        vector_rows(translation.component_descriptor(), xyz)
        .as_arrow_array()
        .equals(translation.as_arrow_array())
    )
    assert (
        vector_rows(rotation.component_descriptor(), quat)
        .as_arrow_array()
        .equals(rotation.as_arrow_array())
    )
    (positions,) = rr.Points3D.columns(positions=xyz)
    assert (
        vector_rows(rr.Points3D.descriptor_positions(), xyz)
        .as_arrow_array()
        .equals(positions.as_arrow_array())
    )


def test_arrays_changed_after_sending_do_not_change_the_recording(tmp_path: Path) -> None:
    """rerun encodes and writes in its own threads, after send_columns returns; the runner
    reuses its buffers, so what the recorder hands over must not alias them."""
    rec = RunRecorder(tmp_path / "r.rrd", recording_name="x")
    t = np.arange(2000) * 0.001
    values = np.sin(7.0 * t)
    expected = values.copy()
    rec.send_series({"a/x": (t, values), "a/y": (t, 2.0 * values)})
    values[:] = np.nan  # before rerun's writer has run, on a busy machine
    t[:] = 0.0
    rec.close()
    read = read_series(tmp_path / "r.rrd")
    np.testing.assert_array_equal(read["a/x"][1], expected)
    np.testing.assert_array_equal(read["a/y"][1], 2.0 * expected)
    np.testing.assert_allclose(read["a/x"][0], np.arange(2000) * 0.001, rtol=0, atol=1e-9)


def _blueprint_views(rrd: Path) -> list[tuple[str, str, str]]:
    """(kind, name, origin) of every view in the recording's default blueprint."""
    reader = RrdReader(str(rrd))
    views = []
    for chunk in reader.stream(store=reader.blueprints()[0]):
        names = chunk.to_record_batch().schema.names
        if "ViewBlueprint:space_origin" not in names:
            continue
        batch = chunk.to_record_batch()
        views.append(
            tuple(
                batch.column(f"ViewBlueprint:{c}").to_pylist()[0][0]
                for c in ("class_identifier", "display_name", "space_origin")
            )
        )
    return views


def test_every_blueprint_view_opens_on_data_the_recording_holds(run) -> None:
    """A view whose origin names no logged entity opens empty: the layout must match the data.

    The issue asks for a layout that opens on the 3D view, the errors, the steering and the
    tyres; each time-series view must sit over at least one recorded scalar series, the 3D
    view over the vehicle's transforms, the text view over the resolved scenario.
    """
    rrd = run.run_dir / "run.rrd"
    views = _blueprint_views(rrd)
    # read_series names channels relative to the series root, "<group>/<entity>/<channel>"
    series_entities = {f"/{SERIES_ROOT}/{name.rsplit('/', 1)[0]}" for name in read_series(rrd)}
    entities = {chunk.entity_path for chunk in RrdReader(str(rrd)).stream()}
    kinds = {kind for kind, _, _ in views}
    assert {"3D", "TimeSeries", "TextDocument"} <= kinds
    names = " ".join(name for _, name, _ in views)
    for wanted in ("errors", "steering", "load", "slip", "lateral force"):
        assert wanted in names, f"no view for {wanted}"
    for kind, name, origin in views:
        under = [e for e in entities if e == origin or e.startswith(origin + "/")]
        assert under, f"view {name!r} opens on {origin}, which the recording does not hold"
        if kind == "TimeSeries":
            assert any(e == origin or e.startswith(origin + "/") for e in series_entities), (
                f"time-series view {name!r} at {origin} holds no scalar series"
            )
