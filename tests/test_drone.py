"""Drone specs: footprint and cell size by hand, step budget, overlaps, TOML, bad input."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxswarm.geo.drone import (
    DEFAULT_PHOTO_STOP_S,
    DroneError,
    DroneSpec,
    default_drones,
    drones_from_dicts,
    load_drones,
    smallest_footprint_index,
    step_budget,
    swarm_cell_size_m,
)

DATA = Path(__file__).parent / "data" / "original_data.json"


def drones_to_toml(drones: Sequence[DroneSpec]) -> str:
    """TOML text (``[[drone]]`` tables) that ``load_drones`` reads back to the same drones."""
    lines: list[str] = []
    for drone in drones:
        lines.append("[[drone]]")
        for key, value in drone.to_dict().items():
            lines.append(f"{key} = {json.dumps(value, ensure_ascii=False)}")  # valid TOML too
        lines.append("")
    return "\n".join(lines)


# By hand: h = 12 m, angle 104 deg: width = 2 * 12 * tan(52 deg) = 24 * 1.279941... = 30.7186 m.
TAN_52 = 1.2799416321930788
W12 = 2 * 12 * TAN_52
H12 = W12 * 2160 / 3840
W6 = 2 * 6 * TAN_52  # 15.359 m
H6 = W6 * 2160 / 3840  # 8.640 m


def spec(**over) -> DroneSpec:
    values = dict(
        name="d",
        battery_min=10,
        speed_m_s=5.0,
        image_width_px=4000,
        image_height_px=3000,
        view_angle_deg=90.0,
        height_m=10.0,
    )
    values.update(over)
    return DroneSpec(**values)


def legacy(**over) -> dict:
    raw = {
        "name": "x",
        "battery_time": 27,
        "image_size": {"w": 3840, "h": 2160},
        "image_angle": 104,
        "speed": 18,
        "height": 12,
    }
    raw.update(over)
    return raw


def test_hand_constants():
    assert math.tan(math.radians(52)) == pytest.approx(TAN_52, rel=1e-15)
    assert pytest.approx(30.7186, abs=1e-4) == W12


def test_data_json_drones_parse_and_footprints_by_hand():
    drones = load_drones(DATA)
    assert len(drones) == 3
    assert drones[0] == DroneSpec("Xiaomi Mi Drone", 27, 18, 3840, 2160, 104, 12)
    assert drones[2].height_m == 6
    assert drones[0].footprint_m == pytest.approx((H12, W12), rel=1e-12)
    assert drones[2].footprint_m == pytest.approx((H6, W6), rel=1e-12)
    assert drones[0].battery_s == 1620.0


def test_packaged_default_drones_equal_test_copy():
    assert default_drones() == load_drones(DATA)


def test_six_metre_drone_sets_the_cell():
    drones = default_drones()
    assert smallest_footprint_index(drones) == 2
    assert swarm_cell_size_m(drones) == pytest.approx((H6, W6), rel=1e-12)
    assert swarm_cell_size_m(drones) == pytest.approx((8.6396, 15.3593), abs=1e-4)


def test_smallest_footprint_is_by_area_not_by_side():
    # Same area-ordering question the original answers by area: a is wide but short.
    a = spec(name="a", image_width_px=4000, image_height_px=1000, height_m=10.0)  # 20 x 5 m
    b = spec(name="b", image_width_px=1000, image_height_px=1000, height_m=6.0)  # 12 x 12 m
    assert a.footprint_m == pytest.approx((5.0, 20.0))
    assert b.footprint_m == pytest.approx((12.0, 12.0))
    assert smallest_footprint_index([b, a]) == 1  # 100 m2 < 144 m2 although b is narrower
    assert swarm_cell_size_m([b, a]) == pytest.approx((5.0, 20.0))


def test_overlaps_shrink_height_forward_and_width_side():
    drones = [spec()]  # angle 90: width = 2 * 10 * tan(45) = 20 m, height = 15 m
    assert swarm_cell_size_m(drones) == pytest.approx((15.0, 20.0))
    assert swarm_cell_size_m(drones, forward_overlap=0.2) == pytest.approx((12.0, 20.0))
    assert swarm_cell_size_m(drones, side_overlap=0.25) == pytest.approx((15.0, 15.0))
    assert swarm_cell_size_m(drones, 0.5, 0.5) == pytest.approx((7.5, 10.0))


@pytest.mark.parametrize("bad", [-0.1, 1.0, 1.5, float("nan"), "0.2", True])
def test_bad_overlap(bad):
    with pytest.raises(DroneError, match="forward_overlap"):
        swarm_cell_size_m([spec()], forward_overlap=bad)
    with pytest.raises(DroneError, match="side_overlap"):
        swarm_cell_size_m([spec()], side_overlap=bad)


def test_step_budget_by_hand_for_data_json():
    drones = default_drones()
    cell = swarm_cell_size_m(drones)
    budget = step_budget(drones, cell)
    assert DEFAULT_PHOTO_STOP_S == 2.0
    per_step = W6 / 18 + 2.0  # larger side is the width, 15.359 m: 0.8533 s + 2 s
    assert budget.cell_length_m == pytest.approx(W6)
    assert budget.per_drone[0].seconds_per_step == pytest.approx(per_step)
    assert budget.max_steps == math.floor(1620 / per_step) == 567
    assert budget.limiting_index == 0  # all equal: the first
    text = budget.explain()
    assert "1620 s" in text and "567" in text and "15.359" in text and "limiting drone: 0" in text
    assert len(text.splitlines()) == 2 + 3 + 1


def test_step_budget_limiting_drone_and_exact_division():
    # cell 10 x 30 m: length 30 m. Drone a: 30/10 + 0 = 3 s/step, 600 s -> 200 steps.
    # Drone b: 30/15 = 2 s/step, 300 s -> 150 steps: b limits.
    a = spec(name="a", battery_min=10, speed_m_s=10)
    b = spec(name="b", battery_min=5, speed_m_s=15)
    budget = step_budget([a, b], (10.0, 30.0), photo_stop_s=0.0)
    assert [d.max_steps for d in budget.per_drone] == [200, 150]
    assert budget.max_steps == 150
    assert budget.limiting_index == 1
    assert "limiting drone: 1 ('b')" in budget.explain() or "limiting drone: 1 (b)" in (
        budget.explain()
    )
    # 1620 s / 2.7 s is 600 exactly (floating point gives 599.99...): must not lose a step.
    c = spec(battery_min=27, speed_m_s=1.0)
    assert step_budget([c], (0.7, 0.7), photo_stop_s=2.0).max_steps == 600


def test_step_budget_uses_larger_side_for_tall_cells():
    budget = step_budget([spec(speed_m_s=10)], (40.0, 10.0), photo_stop_s=1.0)
    assert budget.cell_length_m == 40.0
    assert budget.per_drone[0].seconds_per_step == pytest.approx(5.0)
    assert budget.max_steps == 120


@pytest.mark.parametrize(
    "cell, stop, match",
    [
        ((0.0, 1.0), 2.0, "cell_size_m"),
        ((1.0,), 2.0, "cell_size_m"),
        ((1.0, float("inf")), 2.0, "cell_size_m"),
        ((1.0, 1.0), -1.0, "photo_stop_s"),
        ((1.0, 1.0), float("nan"), "photo_stop_s"),
    ],
)
def test_step_budget_bad_input(cell, stop, match):
    with pytest.raises(DroneError, match=match):
        step_budget([spec()], cell, photo_stop_s=stop)


def test_no_drones():
    for call in (
        lambda: drones_from_dicts([]),
        lambda: swarm_cell_size_m([]),
        lambda: step_budget([], (1.0, 1.0)),
    ):
        with pytest.raises(DroneError, match="at least one drone"):
            call()


def test_toml_round_trip(tmp_path):
    drones = default_drones() + (spec(name='quote " and ünïcode', battery_min=12.5),)
    path = tmp_path / "drones.toml"
    path.write_text(drones_to_toml(drones), encoding="utf-8")
    assert load_drones(path) == drones


def test_toml_without_suffix_and_json_list_sniffed(tmp_path):
    toml_path = tmp_path / "drones.cfg"
    toml_path.write_text(drones_to_toml([spec()]), encoding="utf-8")
    assert load_drones(toml_path) == (spec(),)
    json_path = tmp_path / "drones.txt"
    json_path.write_text(json.dumps([legacy(), spec(name="s").to_dict()]), encoding="utf-8")
    got = load_drones(json_path)
    assert got[0].height_m == 12 and got[1] == spec(name="s")


def test_toml_unknown_key_named(tmp_path):
    path = tmp_path / "d.toml"
    path.write_text(drones_to_toml([spec(name="cam")]) + "\n", encoding="utf-8")
    text = path.read_text().replace("height_m = 10.0", "height_m = 10.0\nheigth_m = 3")
    path.write_text(text)
    with pytest.raises(DroneError, match=r"drone 0 \('cam'\): unknown key 'heigth_m'"):
        load_drones(path)


def test_toml_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[drone]\nname=", encoding="utf-8")
    with pytest.raises(DroneError, match="not valid TOML"):
        load_drones(bad)
    empty = tmp_path / "empty.toml"
    empty.write_text("title = 'x'\n", encoding="utf-8")
    with pytest.raises(DroneError, match="unknown top-level key 'title'"):
        load_drones(empty)
    empty.write_text("", encoding="utf-8")
    with pytest.raises(DroneError, match=r"no \[\[drone\]\]"):
        load_drones(empty)


def test_json_file_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{", encoding="utf-8")
    with pytest.raises(DroneError, match="not valid JSON"):
        load_drones(bad)
    bad.write_text('{"points": []}', encoding="utf-8")
    with pytest.raises(DroneError, match="no 'drones' list"):
        load_drones(bad)
    bad.write_text('{"drones": {"name": "x"}}', encoding="utf-8")
    with pytest.raises(DroneError, match="list of tables"):
        load_drones(bad)


@pytest.mark.parametrize(
    "over, match",
    [
        ({"battery_time": 0}, "'battery_min' must be a positive number"),
        ({"battery_time": -3}, "'battery_min'"),
        ({"speed": 0.0}, "'speed_m_s'"),
        ({"speed": "fast"}, "'speed_m_s'"),
        ({"speed": float("inf")}, "'speed_m_s'"),
        ({"height": -1}, "'height_m'"),
        ({"height": True}, "'height_m'"),
        ({"image_angle": 180}, r"'view_angle_deg' must be in \(0, 180\)"),
        ({"image_angle": 0}, "'view_angle_deg'"),
        ({"image_angle": 200}, "'view_angle_deg'"),
        ({"image_size": {"w": 3840.5, "h": 2160}}, "'image_width_px' must be a positive integer"),
        ({"image_size": {"w": 3840, "h": 0}}, "'image_height_px'"),
        ({"image_size": {"w": 3840}}, "'image_size' must be a table"),
        ({"image_size": [3840, 2160]}, "'image_size'"),
        ({"name": ""}, "'name' must be a non-empty string"),
        ({"name": 7}, "'name'"),
        ({"colour": "red"}, "unknown key 'colour'"),
    ],
)
def test_bad_legacy_drone_names_index_and_field(over, match):
    raw = [legacy(name="ok"), legacy(**over)]
    with pytest.raises(DroneError, match=match) as info:
        drones_from_dicts(raw)
    message = str(info.value)
    assert message.startswith("drone 1")
    assert "\n" not in message


def test_missing_keys_named():
    raw = legacy()
    del raw["speed"]
    with pytest.raises(DroneError, match=r"drone 0 \('x'\): missing key 'speed'"):
        drones_from_dicts([raw])
    snake = spec().to_dict()
    del snake["height_m"]
    with pytest.raises(DroneError, match="missing key 'height_m'"):
        drones_from_dicts([snake])
    with pytest.raises(DroneError, match="drone 0: must be a table"):
        drones_from_dicts([3])


def test_direct_construction_is_validated():
    with pytest.raises(DroneError, match="drone 'd': 'height_m'"):
        spec(height_m=0)
    with pytest.raises(DroneError, match="'image_width_px'"):
        spec(image_width_px=10.0)
    assert isinstance(DroneError("x"), ValueError)


def test_drone_error_names_file(tmp_path):
    path = tmp_path / "d.json"
    path.write_text(json.dumps({"drones": [legacy(speed=-1)]}), encoding="utf-8")
    with pytest.raises(DroneError, match=r"d\.json: drone 0 \('x'\): 'speed_m_s'"):
        load_drones(path)


@given(
    height=st.floats(1.0, 200.0),
    angle=st.floats(5.0, 170.0),
    w=st.integers(1, 8000),
    h=st.integers(1, 8000),
)
def test_footprint_properties(height, angle, w, h):
    d = spec(height_m=height, view_angle_deg=angle, image_width_px=w, image_height_px=h)
    fh, fw = d.footprint_m
    assert fw > 0 and fh > 0
    assert fh / fw == pytest.approx(h / w, rel=1e-9)
    # Doubling the height doubles both sides (similar triangles).
    fh2, fw2 = spec(
        height_m=2 * height, view_angle_deg=angle, image_width_px=w, image_height_px=h
    ).footprint_m
    assert fw2 == pytest.approx(2 * fw, rel=1e-9) and fh2 == pytest.approx(2 * fh, rel=1e-9)


@given(speed=st.floats(0.5, 40.0), stop=st.floats(0.0, 10.0), side=st.floats(0.5, 100.0))
def test_budget_never_overruns_battery(speed, stop, side):
    d = spec(speed_m_s=speed, battery_min=20)
    b = step_budget([d], (side, side / 2), photo_stop_s=stop)
    per_step = side / speed + stop
    assert b.max_steps * per_step <= d.battery_s + 1e-6
    assert (b.max_steps + 1) * per_step > d.battery_s - 1e-6
