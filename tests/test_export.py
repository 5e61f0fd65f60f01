"""Flight-plan export: round trips in all four hemispheres, file formats, merging, statistics."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pyproj
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from jaxswarm.analysis.render import swarm_png
from jaxswarm.geo.drone import DroneSpec, default_drones, swarm_cell_size_m
from jaxswarm.geo.export import (
    ExportError,
    export_plans,
    plan_stats,
    straight_merge_indices,
)
from jaxswarm.geo.field import default_field, parse_field, rasterise, square_grid, utm_crs

KML = "{http://www.opengis.net/kml/2.2}"


def dedupe_path(path: np.ndarray) -> np.ndarray:
    """(T + 1, 2) cells -> (n, 2) with consecutive repeated cells dropped (n >= 1)."""
    path = np.asarray(path)
    if len(path) == 0:
        return path.reshape(0, 2)
    keep = np.ones(len(path), bool)
    keep[1:] = np.any(path[1:] != path[:-1], axis=1)
    return path[keep]


# Required keys of the QGroundControl Plan File Format (QGC dev guide, plan.md): top level,
# mission object, SimpleItem, geoFence, polygon fence, rallyPoints.
PLAN_KEYS = {"fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints"}
MISSION_KEYS = {
    "version",
    "firmwareType",
    "globalPlanAltitudeMode",
    "vehicleType",
    "cruiseSpeed",
    "hoverSpeed",
    "items",
    "plannedHomePosition",
}
SIMPLE_ITEM_KEYS = {"type", "autoContinue", "command", "doJumpId", "frame", "params"}
GEOFENCE_KEYS = {"version", "circles", "polygons"}
POLYGON_FENCE_KEYS = {"version", "inclusion", "polygon"}
RALLY_KEYS = {"version", "points"}

DRONE = DroneSpec("test", 20, 5.0, 4000, 3000, 90.0, 25.0)

# (lat, lon) of fields north-west, south-east, north-east, south-west of (0, 0).
HEMISPHERES = {
    "coruna_NW": (43.33, -8.41),
    "cape_town_SE": (-33.9, 18.4),
    "enschede_NE": (51.9, 6.54),
    "buenos_aires_SW": (-34.6, -58.4),
}


def rect_field(lat: float, lon: float, width_m: float = 130.0, height_m: float = 75.0, turn=0.0):
    """A width x height metre rectangle (rotated by ``turn`` degrees) around (lat, lon).

    Built in the UTM zone that ``rasterise`` will use, so its sides are exact in metres.
    """
    to_lonlat = pyproj.Transformer.from_crs(utm_crs(lon, lat), "EPSG:4326", always_xy=True)
    e0, n0 = pyproj.Transformer.from_crs("EPSG:4326", utm_crs(lon, lat), always_xy=True).transform(
        lon, lat
    )
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [width_m / 2, height_m / 2]
    a = math.radians(turn)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    xy = corners @ rot.T + [e0, n0]
    ring = [list(to_lonlat.transform(x, y)) for x, y in xy]
    geojson = {"type": "Polygon", "coordinates": [[*ring, ring[0]]]}
    return parse_field(json.dumps(geojson), source=f"rect {lat},{lon}")


def random_walks(grid, num_uavs: int, steps: int, seed: int) -> np.ndarray:
    """(num_uavs, steps + 1, 2) 4-neighbour walks over visitable cells; some steps stay."""
    rng = np.random.default_rng(seed)
    moves = np.array([[0, -1], [-1, 0], [0, 1], [1, 0]])
    paths = np.zeros((num_uavs, steps + 1, 2), np.int64)
    for k in range(num_uavs):
        cell = np.array(grid.start)
        paths[k, 0] = cell
        for t in range(1, steps + 1):
            nxt = cell + moves[rng.integers(4)]
            if (
                0 <= nxt[0] < grid.rows
                and 0 <= nxt[1] < grid.cols
                and grid.visitable[nxt[0], nxt[1]]
                and t < steps - 2  # the last steps repeat the final cell (finished UAV)
            ):
                cell = nxt
            paths[k, t] = cell
    return paths


def plan_waypoint_lonlat(plan: dict) -> np.ndarray:
    items = [i for i in plan["mission"]["items"] if i["command"] == 16]
    return np.array([[i["params"][5], i["params"][4]] for i in items])


def read_wpl(text: str) -> list[list[str]]:
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    rows = [line.split("\t") for line in lines[1:]]
    assert all(len(r) == 12 for r in rows)
    assert [int(r[0]) for r in rows] == list(range(len(rows)))
    assert [int(r[1]) for r in rows] == [1] + [0] * (len(rows) - 1)  # home is current
    return rows


@pytest.mark.parametrize("name", sorted(HEMISPHERES))
@pytest.mark.parametrize("merge", [True, False])
def test_round_trip_every_hemisphere(tmp_path, name, merge):
    lat, lon = HEMISPHERES[name]
    grid = rasterise(rect_field(lat, lon), cell_size_m=(10.0, 12.0))
    assert grid.rows != grid.cols  # non-square grid
    paths = random_walks(grid, num_uavs=2, steps=25, seed=len(name))
    result = export_plans(grid, paths, DRONE, tmp_path, merge_straight=merge)
    for k in range(2):
        cells = dedupe_path(paths[k])
        keep = straight_merge_indices(cells) if merge else np.arange(len(cells))
        gj = json.loads((tmp_path / f"uav{k}.geojson").read_text())
        assert gj["type"] == "FeatureCollection"
        points = [f for f in gj["features"] if f["geometry"]["type"] == "Point"]
        lonlat = np.array([f["geometry"]["coordinates"] for f in points])
        # Lon/lat order (RFC 7946): the field's hemisphere signs.
        assert np.all(np.sign(lonlat[:, 0]) == np.sign(lon))
        assert np.all(np.sign(lonlat[:, 1]) == np.sign(lat))
        np.testing.assert_array_equal(grid.lonlat_to_cells(lonlat), cells)
        assert [(f["properties"]["row"], f["properties"]["col"]) for f in points] == [
            tuple(c) for c in cells
        ]
        assert [p["properties"]["index"] for p in points] == list(range(len(cells)))
        waypoint_flags = [p["properties"]["waypoint"] for p in points]
        assert np.flatnonzero(waypoint_flags).tolist() == keep.tolist()
        line = [f for f in gj["features"] if f["geometry"]["type"] == "LineString"][0]
        assert line["properties"]["merge_straight"] is merge
        np.testing.assert_array_equal(
            grid.lonlat_to_cells(np.array(line["geometry"]["coordinates"])), cells
        )

        plan = json.loads((tmp_path / f"uav{k}.plan").read_text())
        np.testing.assert_array_equal(grid.lonlat_to_cells(plan_waypoint_lonlat(plan)), cells[keep])
        rows = read_wpl((tmp_path / f"uav{k}.waypoints").read_text())
        wpl = np.array([[float(r[9]), float(r[8])] for r in rows[1:] if r[3] == "16"])
        np.testing.assert_array_equal(grid.lonlat_to_cells(wpl), cells[keep])
    assert result["swarm"]["num_uavs"] == 2


def test_rotated_grid_round_trip_and_yaw(tmp_path):
    field = rect_field(-34.6, -58.4, width_m=140, height_m=60, turn=30.0)
    grid = rasterise(field, cell_size_m=(10.0, 10.0), rotated=True)
    assert abs(grid.angle_deg - 30.0) < 1.0
    paths = random_walks(grid, 1, 30, seed=3)
    export_plans(grid, paths, DRONE, tmp_path)
    plan = json.loads((tmp_path / "uav0.plan").read_text())
    cells = dedupe_path(paths[0])
    keep = straight_merge_indices(cells)
    np.testing.assert_array_equal(grid.lonlat_to_cells(plan_waypoint_lonlat(plan)), cells[keep])
    yaws = [i["params"][3] for i in plan["mission"]["items"] if i["command"] in (16, 22)]
    assert yaws == pytest.approx([(-grid.angle_deg) % 360.0] * len(yaws), abs=1e-5)
    assert 325.0 < yaws[0] < 335.0  # columns 30 deg north of east: "up" heads 330 deg


def test_plan_has_every_required_key(tmp_path):
    grid = rasterise(rect_field(51.9, 6.54), cell_size_m=10.0)
    paths = random_walks(grid, 1, 20, seed=1)
    export_plans(grid, paths, DRONE, tmp_path)
    plan = json.loads((tmp_path / "uav0.plan").read_text())  # strict JSON: no NaN
    assert set(plan) >= PLAN_KEYS
    assert plan["fileType"] == "Plan" and plan["version"] == 1
    assert plan["groundStation"] == "jaxswarm"
    mission = plan["mission"]
    assert set(mission) >= MISSION_KEYS
    assert mission["version"] == 2 and len(mission["plannedHomePosition"]) == 3
    assert mission["hoverSpeed"] == DRONE.speed_m_s
    items = mission["items"]
    for n, item in enumerate(items, start=1):
        assert set(item) >= SIMPLE_ITEM_KEYS
        assert item["type"] == "SimpleItem" and item["autoContinue"] is True
        assert item["doJumpId"] == n
        assert len(item["params"]) == 7
    assert items[0]["command"] == 22 and items[-1]["command"] == 20
    for item in items:
        if item["command"] in (16, 22):
            assert item["frame"] == 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT
            assert item["params"][6] == DRONE.height_m == item["Altitude"]
            assert item["AltitudeMode"] == 1
    home = mission["plannedHomePosition"]
    assert grid.lonlat_to_cells(np.array([[home[1], home[0]]])).tolist() == [list(grid.start)]
    fence = plan["geoFence"]
    assert set(fence) >= GEOFENCE_KEYS and fence["version"] == 2
    assert len(fence["polygons"]) == 1
    poly = fence["polygons"][0]
    assert set(poly) >= POLYGON_FENCE_KEYS and poly["inclusion"] is True
    ring = shapely.LinearRing([(lon, lat) for lat, lon in poly["polygon"]])
    assert not ring.is_ccw  # QGC: clockwise winding
    assert set(plan["rallyPoints"]) >= RALLY_KEYS and plan["rallyPoints"]["version"] == 2


def test_geofence_holes_are_exclusions(tmp_path):
    lat, lon = 43.33, -8.41
    outer = rect_field(lat, lon, 200, 120).polygon
    hole = rect_field(lat, lon, 40, 30).polygon
    field = parse_field(shapely.Polygon(outer.exterior, [hole.exterior]).wkt)
    grid = rasterise(field, cell_size_m=10.0, min_fraction=0.5)
    export_plans(grid, random_walks(grid, 1, 10, seed=0), DRONE, tmp_path)
    fence = json.loads((tmp_path / "uav0.plan").read_text())["geoFence"]["polygons"]
    assert [p["inclusion"] for p in fence] == [True, False]
    for p in fence:
        assert not shapely.LinearRing([(b, a) for a, b in p["polygon"]]).is_ccw


def test_camera_items_merged_and_unmerged(tmp_path):
    grid = rasterise(rect_field(43.33, -8.41), cell_size_m=(10.0, 12.0))
    paths = random_walks(grid, 1, 30, seed=5)
    cells = dedupe_path(paths[0])
    stats = export_plans(grid, paths, DRONE, tmp_path / "m", photo_stop_s=3.0)
    items = json.loads((tmp_path / "m" / "uav0.plan").read_text())["mission"]["items"]
    trig = [i for i in items if i["command"] == 206]
    assert len(trig) == len(straight_merge_indices(cells)) == stats["uavs"][0]["waypoints"]
    assert all(i["params"][2] == 1 for i in trig)  # one photo at once at each waypoint
    assert trig[-1]["params"][0] == 0.0  # trigger off at the end
    assert {round(i["params"][0], 3) for i in trig[:-1]} <= {10.0, 12.0}
    assert all(i["params"][0] == 0 for i in items if i["command"] == 16)  # no hold: fly through

    stats = export_plans(grid, paths, DRONE, tmp_path / "u", merge_straight=False, photo_stop_s=3)
    items = json.loads((tmp_path / "u" / "uav0.plan").read_text())["mission"]["items"]
    shots = [i for i in items if i["command"] == 2000]
    assert len(shots) == stats["uavs"][0]["cells_photographed"]
    holds = [i["params"][0] for i in items if i["command"] == 16]
    assert len(holds) == len(cells) and holds.count(3.0) == len(shots)
    assert not [i for i in items if i["command"] == 206]


def test_kml_parses_with_right_coordinates(tmp_path):
    grid = rasterise(rect_field(-33.9, 18.4), cell_size_m=10.0)
    paths = random_walks(grid, 2, 25, seed=2)
    export_plans(grid, paths, DRONE, tmp_path)
    for k in range(2):
        root = ET.parse(tmp_path / f"uav{k}.kml").getroot()
        assert root.tag == f"{KML}kml"
        keep = straight_merge_indices(dedupe_path(paths[k]))
        line = root.find(f".//{KML}LineString")
        assert line.find(f"{KML}altitudeMode").text == "relativeToGround"
        coords = [c.split(",") for c in line.find(f"{KML}coordinates").text.split()]
        assert len(coords) == len(keep)
        assert all(float(c[2]) == DRONE.height_m for c in coords)
        lonlat = np.array([[float(c[0]), float(c[1])] for c in coords])
        np.testing.assert_array_equal(grid.lonlat_to_cells(lonlat), dedupe_path(paths[k])[keep])
        assert len(root.findall(f".//{KML}Point")) == len(keep)
        assert "merge_straight" in root.find(f"{KML}Document/{KML}description").text


def test_swarm_files(tmp_path):
    grid = rasterise(rect_field(51.9, 6.54), cell_size_m=(10.0, 15.0))
    paths = random_walks(grid, 3, 15, seed=4)
    result = export_plans(grid, paths, DRONE, tmp_path, render=swarm_png)
    for name in result["files"]:
        assert Path(name).is_file() and Path(name).parent == tmp_path
    assert len(result["files"]) == 3 * 4 + 3
    swarm = json.loads((tmp_path / "swarm.geojson").read_text())
    kinds = [f["properties"]["kind"] for f in swarm["features"]]
    assert kinds.count("field") == 1
    assert kinds.count("cell") == grid.rows * grid.cols
    assert kinds.count("path") == 3
    cells = [f for f in swarm["features"] if f["properties"]["kind"] == "cell"]
    mask = np.zeros(grid.shape, bool)
    for f in cells:
        mask[f["properties"]["row"], f["properties"]["col"]] = f["properties"]["visitable"]
        # The cell polygon's centre maps back to its own cell.
        centre = shapely.geometry.shape(f["geometry"]).centroid
        assert grid.lonlat_to_cells(np.array([[centre.x, centre.y]])).tolist() == [
            [f["properties"]["row"], f["properties"]["col"]]
        ]
    np.testing.assert_array_equal(mask, grid.visitable)
    for f in swarm["features"]:  # RFC 7946 right-hand rule: exterior rings counter-clockwise
        if f["geometry"]["type"] == "Polygon":
            assert shapely.LinearRing(f["geometry"]["coordinates"][0]).is_ccw
    assert sum(f["properties"]["start"] for f in cells) == 1
    png = (tmp_path / "swarm.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    readme = (tmp_path / "README.txt").read_text()
    assert "merge_straight=True" in readme and "photo=true" in readme
    assert "swarm.png" in readme
    json.dumps(result, allow_nan=False)


def test_without_a_renderer_the_folder_has_no_picture(tmp_path):
    grid = rasterise(rect_field(51.9, 6.54), cell_size_m=(10.0, 15.0))
    paths = random_walks(grid, 2, 10, seed=4)
    result = export_plans(grid, paths, DRONE, tmp_path)
    assert len(result["files"]) == 2 * 4 + 2
    assert not (tmp_path / "swarm.png").exists()
    assert "swarm.png" not in (tmp_path / "README.txt").read_text()
    calls = []
    export_plans(grid, paths, DRONE, tmp_path / "r", render=lambda *a: calls.append(a))
    ((path, drawn_grid, plans, stats),) = calls
    assert path == tmp_path / "r" / "swarm.png" and drawn_grid is grid
    assert [p.k for p in plans] == [0, 1] and stats["swarm"]["num_uavs"] == 2


def test_default_field_drones_set_heights(tmp_path):
    field = default_field()
    drones = default_drones()
    grid = rasterise(field, cell_size_m=swarm_cell_size_m(drones))
    assert grid.cell_size_m == pytest.approx(drones[2].footprint_m)  # the 6 m drone
    paths = random_walks(grid, 3, 12, seed=0)
    result = export_plans(grid, paths, drones, tmp_path)
    heights = []
    for k in range(3):
        items = json.loads((tmp_path / f"uav{k}.plan").read_text())["mission"]["items"]
        heights.append({i["params"][6] for i in items if i["command"] == 16})
    assert heights == [{12.0}, {12.0}, {6.0}]
    assert [u["height_m"] for u in result["uavs"]] == [12.0, 12.0, 6.0]


def test_merge_keeps_turns_and_endpoints_by_hand():
    # An L then a U: (0,0) -> (0,2) straight, turn at (0,2), down to (2,2), turn, left to (2,0).
    cells = np.array([[0, 0], [0, 1], [0, 2], [1, 2], [2, 2], [2, 1], [2, 0]])
    assert straight_merge_indices(cells).tolist() == [0, 2, 4, 6]
    # Going back over the previous cell is a turn (kept).
    assert straight_merge_indices(np.array([[0, 0], [0, 1], [0, 0]])).tolist() == [0, 1, 2]
    assert straight_merge_indices(np.array([[3, 3]])).tolist() == [0]
    assert straight_merge_indices(np.array([[3, 3], [3, 4]])).tolist() == [0, 1]
    straight = np.array([[0, c] for c in range(6)])
    assert straight_merge_indices(straight).tolist() == [0, 5]


def test_dedupe_drops_only_consecutive_repeats():
    path = np.array([[0, 0], [0, 0], [0, 1], [0, 1], [0, 0], [0, 0]])
    assert dedupe_path(path).tolist() == [[0, 0], [0, 1], [0, 0]]


@given(st.lists(st.sampled_from([(0, 1), (0, -1), (1, 0), (-1, 0), (0, 0)]), max_size=40))
def test_merged_waypoints_rebuild_the_path(moves):
    path = np.cumsum(np.array([(0, 0), *moves]).reshape(-1, 2), axis=0)
    cells = dedupe_path(path)
    keep = straight_merge_indices(cells)
    assert keep[0] == 0 and keep[-1] == len(cells) - 1
    rebuilt = [cells[keep[0]]]
    for a, b in zip(keep[:-1], keep[1:], strict=True):
        step = np.sign(cells[b] - cells[a])
        assert np.count_nonzero(step) == 1  # legs are straight lines along an axis
        n = int(np.abs(cells[b] - cells[a]).sum())
        rebuilt += [cells[a] + step * i for i in range(1, n + 1)]
    np.testing.assert_array_equal(np.array(rebuilt), cells)


def test_path_length_and_stats_by_hand():
    grid = rasterise(rect_field(43.33, -8.41, 58, 38), cell_size_m=10.0)
    assert grid.shape == (4, 6) and grid.visitable.all()
    # UAV 0: right, right, stay = 20 m; UAV 1: down, right, up = 30 m.
    paths = np.array(
        [
            [[0, 0], [0, 1], [0, 2], [0, 2]],
            [[0, 0], [1, 0], [1, 1], [0, 1]],
        ]
    )
    stats = plan_stats(grid, paths, DRONE, photo_stop_s=2.0)
    u0, u1 = stats["uavs"]
    assert u0["path_length_m"] == pytest.approx(20.0, abs=1e-6)
    assert u1["path_length_m"] == pytest.approx(30.0, abs=1e-6)
    # Photos: t0 (0,0) by UAV 0; t1 (0,1) by 0, (1,0) by 1; t2 (0,2) by 0, (1,1) by 1;
    # t3 UAV 1 enters (0,1), already photographed.
    assert u0["cells_photographed"] == 3 and u1["cells_photographed"] == 2
    assert u0["moves"] == 2 and u1["moves"] == 3
    assert u0["flight_time_s"] == pytest.approx(20.0 / 5.0 + 3 * 2.0)
    assert u1["flight_time_s"] == pytest.approx(30.0 / 5.0 + 2 * 2.0)
    assert u1["fly_through_time_s"] == pytest.approx(6.0)
    swarm = stats["swarm"]
    assert swarm["cells_photographed"] == 5
    assert swarm["coverage_share"] == pytest.approx(5 / grid.num_visitable)
    assert swarm["path_length_m"] == pytest.approx(50.0, abs=1e-6)
    assert swarm["flight_time_s"] == pytest.approx(max(10.0, 10.0))
    assert swarm["total_flight_time_s"] == pytest.approx(20.0)
    assert u0["waypoints"] == 2 and u1["waypoints"] == 4
    assert plan_stats(grid, paths, DRONE, merge_straight=False)["uavs"][0]["waypoints"] == 3
    json.dumps(stats, allow_nan=False)


def test_path_length_non_square_cells_and_same_step_tie():
    grid = rasterise(rect_field(-34.6, -58.4, 58, 38), cell_size_m=(10.0, 15.0))
    assert grid.shape == (4, 4)
    # Both UAVs enter (0, 1) at step 1: UAV 0 photographs it (lower index).
    paths = np.array([[[0, 0], [0, 1], [1, 1]], [[0, 0], [0, 1], [0, 2]]])
    stats = plan_stats(grid, paths, [DRONE, DRONE], photo_stop_s=0.0)
    assert stats["uavs"][0]["path_length_m"] == pytest.approx(25.0, abs=1e-6)
    assert stats["uavs"][1]["path_length_m"] == pytest.approx(30.0, abs=1e-6)
    assert [u["cells_photographed"] for u in stats["uavs"]] == [3, 1]


def test_square_grid_stats_and_export_refused(tmp_path):
    grid = square_grid(3, 4)
    paths = np.array([[[0, 0], [0, 1], [1, 1], [1, 2]]])
    stats = plan_stats(grid, paths, DRONE)
    assert stats["uavs"][0]["path_length_m"] == pytest.approx(3.0)  # nominal 1 m cells
    assert stats["swarm"]["coverage_share"] == pytest.approx(4 / 12)
    with pytest.raises(ExportError, match="no geo-reference"):
        export_plans(grid, paths, DRONE, tmp_path)


def test_single_cell_path_exports(tmp_path):
    grid = rasterise(rect_field(43.33, -8.41), cell_size_m=10.0)
    paths = np.array([[grid.start] * 4])
    result = export_plans(grid, paths, DRONE, tmp_path)
    gj = json.loads((tmp_path / "uav0.geojson").read_text())
    assert [f["geometry"]["type"] for f in gj["features"]] == ["Point"]
    assert result["uavs"][0]["path_length_m"] == 0.0
    assert result["uavs"][0]["cells_photographed"] == 1
    rows = read_wpl((tmp_path / "uav0.waypoints").read_text())
    assert [r[3] for r in rows] == ["16", "22", "178", "16", "206", "20"]


@pytest.fixture(scope="module")
def small_grid():
    return rasterise(rect_field(43.33, -8.41, 58, 38), cell_size_m=10.0)  # 4 x 6 cells


@pytest.mark.parametrize(
    "paths, match",
    [
        (np.zeros((3, 2), int), r"shape \(num_uavs, T \+ 1, 2\)"),
        (np.zeros((1, 2, 3), int), "shape"),
        (np.zeros((0, 2, 2), int), "shape"),
        (np.array([[[0, 0], [0, 99]]]), r"UAV 0 step 1 cell \(0, 99\) is outside the 4x6 grid"),
        (np.array([[[0, 0], [-1, 0]]]), "outside"),
        (np.array([[[0, 0], [0, 0.5]]]), "integer"),
        (np.array([[["a", "b"]]]), "integer"),
    ],
)
def test_bad_paths(small_grid, paths, match):
    with pytest.raises(ExportError, match=match):
        plan_stats(small_grid, paths, DRONE)


def test_bad_inputs(tmp_path, small_grid):
    paths = np.array([[[0, 0], [0, 1]], [[0, 0], [1, 0]]])
    assert small_grid.shape == (4, 6)
    with pytest.raises(ExportError, match=r"one per UAV \(2\), got 3"):
        plan_stats(small_grid, paths, [DRONE] * 3)
    with pytest.raises(ExportError, match="photo_stop_s"):
        plan_stats(small_grid, paths, DRONE, photo_stop_s=-1.0)
    with pytest.raises(ExportError, match="merge_straight"):
        export_plans(small_grid, paths, DRONE, tmp_path, merge_straight="yes")
    with pytest.raises(ExportError, match="field.Grid"):
        export_plans("grid", paths, DRONE, tmp_path)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ExportError, match="cannot create output folder"):
        export_plans(small_grid, paths, DRONE, blocker / "sub")
    assert issubclass(ExportError, ValueError)


def test_non_visitable_cell_refused():
    field = rect_field(43.33, -8.41, 100, 60)
    lon, lat = np.asarray(field.polygon.centroid.coords[0])
    no_fly = rect_field(lat, lon, 30, 30).polygon
    grid = rasterise(field, cell_size_m=10.0, no_fly=[no_fly], min_fraction=0.5)
    blocked = np.argwhere(~grid.visitable)[0]
    paths = np.array([[grid.start, blocked]])
    with pytest.raises(ExportError, match="is not visitable"):
        plan_stats(grid, paths, DRONE)
