"""Tests of jaxswarm.geo.field: reading, projection, rasterising, start cell, inverse mapping."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pyproj
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st
from pyproj.aoi import AreaOfInterest
from pyproj.database import query_utm_crs_info

from jaxswarm.geo import field as fld
from jaxswarm.geo.field import (
    FieldError,
    FieldSpec,
    FieldWarning,
    Grid,
    default_field,
    load_field,
    parse_field,
    parse_map,
    rasterise,
    square_grid,
)

DATA = Path(__file__).parent / "data"
GEOD = pyproj.Geod(ellps="WGS84")


def reference_utm(lon: float, lat: float) -> str:
    """UTM CRS from PROJ's database (independent of field.utm_crs)."""
    infos = query_utm_crs_info(
        datum_name="WGS 84", area_of_interest=AreaOfInterest(lon, lat, lon, lat)
    )
    return f"{infos[0].auth_name}:{infos[0].code}"


def metric_field(lon: float, lat: float, rings_m, holes_m=()) -> FieldSpec:
    """A lon/lat field from polygon(s) given in metres relative to (lon, lat) in its UTM zone."""
    crs = reference_utm(lon, lat)
    fwd = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    x0, y0 = fwd.transform(lon, lat)

    def to_ll(ring):
        ring = np.asarray(ring, float)
        return np.column_stack(inv.transform(ring[:, 0] + x0, ring[:, 1] + y0))

    polys = [shapely.Polygon(to_ll(r), [to_ll(h) for h in holes_m]) for r in rings_m]
    geom = polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)
    return FieldSpec(polygon=geom, operator_lonlat=None, drones=(), source="<test>")


def rect(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def rotated_rect(width, height, angle_deg):
    a = math.radians(angle_deg)
    u, v = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    return [tuple(p) for p in (0 * u, width * u, width * u + height * v, height * v)]


def all_cells(grid: Grid) -> np.ndarray:
    return np.argwhere(np.ones(grid.shape, bool))


# ---------------------------------------------------------------------------------- reading


CORUNA_LATLONG = [
    (43.334799, -8.412510),
    (43.333987, -8.411464),
    (43.333507, -8.412168),
    (43.333337, -8.413867),
    (43.334284, -8.413229),
]
OPERATOR_LATLONG = (43.334799, -8.412505)


def coruna_geojson(operator: bool = True) -> str:
    ring = [[lon, lat] for lat, lon in CORUNA_LATLONG]
    features = [
        {
            "type": "Feature",
            "properties": {},
            "geometry": {"type": "Polygon", "coordinates": [ring + [ring[0]]]},
        }
    ]
    if operator:
        lat, lon = OPERATOR_LATLONG
        features.append(
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "Point", "coordinates": [lon, lat]},
            }
        )
    return json.dumps({"type": "FeatureCollection", "features": features})


def test_data_json_is_lat_long():
    spec = load_field(DATA / "original_data.json")
    lon, lat = spec.operator_lonlat
    assert (lon, lat) == (-8.412505, 43.334799)
    west, south, east, north = spec.polygon.bounds
    assert -8.414 < west < east < -8.411 and 43.333 < south < north < 43.335
    assert len(spec.drones) == 3 and spec.drones[2]["height"] == 6
    assert spec.source.endswith("original_data.json")


def test_default_field_is_packaged_coruna():
    spec = default_field()
    ref = load_field(DATA / "original_data.json")
    assert spec.polygon.equals(ref.polygon)
    assert spec.operator_lonlat == ref.operator_lonlat
    assert len(spec.drones) == 3


def test_axis_order_geojson_wkt_and_data_json_give_same_grid():
    from_json = load_field(DATA / "original_data.json")
    from_geojson = parse_field(coruna_geojson())
    ring = ", ".join(f"{lon} {lat}" for lat, lon in CORUNA_LATLONG + CORUNA_LATLONG[:1])
    lat, lon = OPERATOR_LATLONG
    from_wkt = parse_field(f"GEOMETRYCOLLECTION (POLYGON (({ring})), POINT ({lon} {lat}))")
    assert from_geojson.operator_lonlat == from_json.operator_lonlat == from_wkt.operator_lonlat
    grids = [rasterise(s, shape=(9, 7)) for s in (from_json, from_geojson, from_wkt)]
    for g in grids[1:]:
        np.testing.assert_array_equal(g.visitable, grids[0].visitable)
        assert g.start == grids[0].start
        assert g.crs == grids[0].crs == "EPSG:32629"


def test_geojson_variants():
    ring = [[0.0, 0.0], [0.001, 0.0], [0.001, 0.001], [0.0, 0.001], [0.0, 0.0]]
    poly = {"type": "Polygon", "coordinates": [ring]}
    multi = {"type": "MultiPolygon", "coordinates": [[ring]]}
    feature = {"type": "Feature", "properties": {"name": "x"}, "geometry": poly}
    for obj in (poly, multi, feature):
        spec = parse_field(json.dumps(obj))
        assert spec.operator_lonlat is None and spec.drones == ()
        assert spec.polygon.bounds == pytest.approx((0.0, 0.0, 0.001, 0.001))
    # 3-D positions are flattened.
    poly3 = {"type": "Polygon", "coordinates": [[[*p, 12.0] for p in ring]]}
    assert not parse_field(json.dumps(poly3)).polygon.has_z
    # A FeatureCollection of two touching squares is merged into one polygon.
    ring2 = [[x + 0.001, y] for x, y in ring]
    fc = {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": {}, "geometry": poly},
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "Polygon", "coordinates": [ring2]},
            },
        ],
    }
    merged = parse_field(json.dumps(fc)).polygon
    assert merged.geom_type == "Polygon"
    assert merged.bounds == pytest.approx((0.0, 0.0, 0.002, 0.001))


def test_wkt_files_and_sniffing(tmp_path):
    nl = load_field(DATA / "nl_field_188.wkt")
    assert nl.polygon.geom_type == "Polygon" and nl.operator_lonlat is None
    assert 6.5 < nl.polygon.centroid.x < 6.6 and 51.8 < nl.polygon.centroid.y < 51.9
    ee = load_field(DATA / "ee_field_130.wkt")
    assert len(ee.polygon.interiors) == 3
    # Content, not the extension, decides the format.
    odd = tmp_path / "field.txt"
    odd.write_text(coruna_geojson(), encoding="utf-8")
    assert load_field(odd).operator_lonlat == (-8.412505, 43.334799)
    bom = tmp_path / "bom.wkt"
    bom.write_text("\ufeff" + (DATA / "nl_field_188.wkt").read_text(), encoding="utf-8")
    assert load_field(bom).polygon.equals(nl.polygon)


# ---------------------------------------------------------------------------------- projection


@pytest.mark.parametrize(
    "lon, lat",
    [(14.0, 80.0), (-75.0, 0.0), (33.0, -0.3), (-47.0, -15.8), (175.0, -79.0)],
)
def test_metric_square_gives_10x10_and_100m_cells(lon, lat):
    spec = metric_field(lon, lat, [rect(-50, -50, 50, 50)])
    grid = rasterise(spec, cell_size_m=10)
    assert grid.shape == (10, 10)
    assert grid.num_visitable == 100 and grid.dropped_cells == 0
    assert grid.crs == reference_utm(lon, lat)
    assert grid.cell_size_m == pytest.approx((10.0, 10.0))

    big = rasterise(spec, cell_size_m=100.0)
    assert big.shape == (1, 1)
    (cell,) = big.cell_polygons_lonlat()
    (lon0, lat0), (lon1, lat1), (lon2, lat2) = list(cell.exterior.coords)[:3]
    _, _, top = GEOD.inv(lon0, lat0, lon1, lat1)
    _, _, side = GEOD.inv(lon1, lat1, lon2, lat2)
    assert top == pytest.approx(100.0, rel=5e-3)
    assert side == pytest.approx(100.0, rel=5e-3)
    # Same with shape= instead of a cell size.
    same = rasterise(spec, shape=(10, 10))
    # Straight lon/lat edges bow by a fraction of a millimetre in UTM near the pole.
    assert same.cell_size_m == pytest.approx((10.0, 10.0), rel=1e-4)
    np.testing.assert_array_equal(same.visitable, grid.visitable)


def test_utm_zone_matches_proj_database():
    for lon, lat in [(-8.41, 43.33), (23.8, 58.8), (6.54, 51.9), (-47.0, -15.8), (151.2, -33.9)]:
        assert fld.utm_crs(lon, lat) == reference_utm(lon, lat)
    assert "tmerc" in fld.utm_crs(10.0, 87.0)


def test_polar_field_beyond_utm_uses_local_projection():
    lon, lat = 20.0, 86.0
    tm = pyproj.CRS.from_proj4(f"+proj=tmerc +lat_0={lat} +lon_0={lon} +datum=WGS84 +units=m")
    inv = pyproj.Transformer.from_crs(tm, "EPSG:4326", always_xy=True)
    ring = np.column_stack(inv.transform([-50, 50, 50, -50], [-50, -50, 50, 50]))
    spec = FieldSpec(shapely.Polygon(ring), None, (), "<pole>")
    grid = rasterise(spec, cell_size_m=10)
    assert grid.shape == (10, 10) and grid.num_visitable == 100
    centres = grid.cell_centres_lonlat(all_cells(grid))
    np.testing.assert_array_equal(grid.lonlat_to_cells(centres), all_cells(grid))


def test_row_zero_is_north_and_col_zero_is_west():
    # An L-shaped field: a 100 m x 40 m strip in the south plus a 40 m x 60 m block at its west.
    spec = metric_field(-3.7, 40.4, [[(0, 0), (100, 0), (100, 40), (40, 40), (40, 100), (0, 100)]])
    grid = rasterise(spec, cell_size_m=(20.0, 10.0))  # (height, width): non-square cells
    assert grid.shape == (5, 10)
    assert grid.visitable[0, 0] and not grid.visitable[0, -1]
    assert grid.visitable[-1].all()
    centres = grid.cell_centres_lonlat(np.array([[0, 0], [1, 0], [0, 1]]))
    # Action "up" is row - 1: the cell above is north; col + 1 is east.
    assert centres[0, 1] > centres[1, 1] and centres[0, 0] == pytest.approx(centres[1, 0])
    assert centres[2, 0] > centres[0, 0]
    (x0, y0) = grid.origin_m
    assert grid.cell_centres_m(np.array([[0, 0]]))[0] == pytest.approx([x0 + 5.0, y0 - 10.0])


# ---------------------------------------------------------------------------------- rasterising


def test_coruna_9x9_start_is_operator_cell():
    spec = load_field(DATA / "original_data.json")
    grid = rasterise(spec, shape=(9, 9))
    assert grid.shape == (9, 9)
    # The polygon is an irregular pentagon: well over half the rectangle but not all of it.
    assert 45 <= grid.num_visitable <= 75
    # The operator stands 0.4 m east of the northernmost vertex, right of the middle. The grid's
    # top edge passes through that vertex, and UTM's grid convergence puts the operator ~3 mm
    # north of it: just outside, so the start is the nearest cell, the one under the vertex.
    tr = pyproj.Transformer.from_crs("EPSG:4326", grid.crs, always_xy=True)
    op_m = shapely.Point(tr.transform(*spec.operator_lonlat))
    start_poly = grid.cell_polygons_m()[grid.start[0] * grid.cols + grid.start[1]]
    assert shapely.distance(start_poly, op_m) < 0.01
    assert grid.start == (0, 5)
    south = np.array([spec.operator_lonlat]) - [0.0, 1e-5]  # 1 m south: inside the grid
    assert tuple(grid.lonlat_to_cells(south)[0]) == grid.start
    # The data.json field is about 200 m x 160 m.
    assert grid.cell_size_m[0] == pytest.approx(162.5 / 9, rel=0.02)
    assert grid.cell_size_m[1] == pytest.approx(194.5 / 9, rel=0.02)


def test_operator_outside_takes_nearest_visitable_cell():
    spec = metric_field(10.0, 45.0, [rect(0, 0, 100, 100)])
    fwd = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    inv = pyproj.Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)
    x0, y0 = fwd.transform(10.0, 45.0)
    operator = inv.transform(x0 + 175.0, y0 + 55.0)  # 75 m east of the field, mid-height
    spec = FieldSpec(spec.polygon, operator, (), "<op>")
    grid = rasterise(spec, cell_size_m=10)
    assert grid.start == (4, 9)
    # No operator: the visitable cell nearest the top-left corner.
    spec = FieldSpec(spec.polygon, None, (), "<op>")
    assert rasterise(spec, cell_size_m=10).start == (0, 0)


def test_explicit_start_and_errors():
    # A 100 m square without its north-west 50 m x 25 m corner.
    spec = metric_field(10.0, 45.0, [[(0, 0), (100, 0), (100, 100), (50, 100), (50, 75), (0, 75)]])
    grid = rasterise(spec, cell_size_m=10, start=(9, 0))
    assert grid.start == (9, 0)
    assert rasterise(spec, cell_size_m=10).start == (2, 0)  # nearest visitable to top-left
    with pytest.raises(FieldError, match="not a visitable cell"):
        rasterise(spec, cell_size_m=10, start=(0, 0))
    with pytest.raises(FieldError, match="outside"):
        rasterise(spec, cell_size_m=10, start=(10, 0))


def test_min_fraction_thresholds_exact():
    # A 100 m square under 30 m cells: 4x4 cells over 120 m, 10 m overhang each side.
    spec = metric_field(10.0, 45.0, [rect(0, 0, 100, 100)])
    counts = {}
    for frac in (0.0, 0.4, 0.5, 0.66, 0.7, 1.0):
        grid = rasterise(spec, cell_size_m=30.0, min_fraction=frac)
        assert grid.shape == (4, 4)
        counts[frac] = grid.num_visitable
    # Corners cover 4/9, edges 2/3, the inner four 1.
    assert counts == {0.0: 16, 0.4: 16, 0.5: 12, 0.66: 12, 0.7: 4, 1.0: 4}
    grid = rasterise(spec, cell_size_m=30.0, min_fraction=0.7)
    assert grid.start == (1, 1)
    np.testing.assert_allclose(grid.fraction[0, 0], 4 / 9, rtol=1e-4)
    np.testing.assert_allclose(grid.fraction[0, 1], 2 / 3, rtol=1e-4)
    np.testing.assert_allclose(grid.fraction[1, 1], 1.0)


@pytest.mark.parametrize("name", ["nl_field_188.wkt", "ee_field_130.wkt"])
def test_visitable_area_brackets_field_area(name):
    spec = load_field(DATA / name)
    loose = rasterise(spec, cell_size_m=(4.0, 5.0))
    tight = rasterise(spec, cell_size_m=(4.0, 5.0), min_fraction=1.0)
    area = loose.field_m.area
    cell = 20.0
    assert tight.num_visitable * cell <= area <= loose.num_visitable * cell
    assert (tight.visitable <= loose.visitable).all()
    # Visitable counts fall monotonically with the threshold.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FieldWarning)  # high thresholds can isolate a cell
        counts = [
            rasterise(spec, cell_size_m=5.0, min_fraction=f).num_visitable for f in (0, 0.5, 1)
        ]
    assert counts[0] > counts[1] > counts[2] > 0


def test_concave_nl_field_has_empty_notch():
    spec = load_field(DATA / "nl_field_188.wkt")
    grid = rasterise(spec, cell_size_m=5.0)
    cells = all_cells(grid)
    centres = shapely.points(grid.cell_centres_m(cells))
    hull = shapely.convex_hull(grid.field_m)
    in_notch = shapely.contains(hull, centres) & (shapely.distance(grid.field_m, centres) > 8.0)
    assert in_notch.sum() > 10  # the concavity holds cells well away from the field
    assert not grid.visitable.reshape(-1)[in_notch].any()


def test_holes_make_interior_cells_non_visitable():
    spec = load_field(DATA / "ee_field_130.wkt")
    grid = rasterise(spec, cell_size_m=2.0)
    filled = FieldSpec(shapely.Polygon(spec.polygon.exterior), None, (), "<filled>")
    solid = rasterise(filled, cell_size_m=2.0)
    assert solid.shape == grid.shape and solid.origin_m == pytest.approx(grid.origin_m)
    cells = grid.cell_polygons_m()
    for ring in shapely.get_interior_ring(grid.field_m, range(3)):
        hole = shapely.Polygon(ring)
        inside = shapely.contains(hole, cells).reshape(grid.shape)
        assert inside.sum() >= 3  # each hole swallows whole 2 m cells
        assert not grid.visitable[inside].any()
        assert solid.visitable[inside].all()
    assert grid.num_visitable < solid.num_visitable


def test_no_fly_zones_remove_cells():
    spec = metric_field(10.0, 45.0, [rect(0, 0, 100, 100)])
    # The no-fly zone: everything east of x = 52 m, given in lon/lat.
    zone = metric_field(10.0, 45.0, [rect(52, -10, 120, 110)]).polygon
    grid = rasterise(spec, cell_size_m=10, no_fly=[zone])
    assert grid.num_visitable == 60
    assert grid.visitable[:, :6].all() and not grid.visitable[:, 6:].any()
    np.testing.assert_allclose(grid.fraction[:, 5], 0.2, rtol=1e-3)
    assert rasterise(spec, cell_size_m=10, no_fly=[zone], min_fraction=0.5).num_visitable == 50
    assert grid.field_m.area == pytest.approx(5200.0, rel=1e-4)
    with pytest.raises(FieldError, match="no visitable cell"):
        rasterise(spec, cell_size_m=10, no_fly=[spec.polygon])
    with pytest.raises(FieldError, match="no_fly"):
        rasterise(spec, cell_size_m=10, no_fly=[shapely.Point(10, 45)])


def test_unreachable_cells_dropped_with_warning():
    spec = metric_field(
        10.0, 45.0, [rect(0, 0, 50, 50), rect(80, 0, 100, 20)]
    )  # MultiPolygon: 25 + 4 cells with a 30 m gap
    assert spec.polygon.geom_type == "MultiPolygon"
    with pytest.warns(FieldWarning, match=r"\b4 visitable cells are not 4-connected"):
        grid = rasterise(spec, cell_size_m=10)
    assert grid.dropped_cells == 4 and grid.num_visitable == 25
    assert grid.start == (0, 0) and not grid.visitable[:, 5:].any()
    # Starting in the small square keeps it and drops the big one instead.
    with pytest.warns(FieldWarning, match=r"\b25 visitable"):
        other = rasterise(spec, cell_size_m=10, start=(4, 9))
    assert other.num_visitable == 4 and other.dropped_cells == 25
    # Diagonal neighbours are not connected (4-connectivity).
    diag = metric_field(10.0, 45.0, [rect(0, 10, 10, 20), rect(10, 0, 20, 10)])
    with pytest.warns(FieldWarning, match=r"\b1 visitable"):
        assert rasterise(diag, cell_size_m=10).num_visitable == 1


def test_connected_field_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        grid = rasterise(load_field(DATA / "nl_field_188.wkt"), cell_size_m=3.0)
    assert grid.dropped_cells == 0


def test_rotated_rectangle_wastes_fewer_cells():
    spec = metric_field(6.5, 51.9, [rotated_rect(200.0, 50.0, 30.0)])
    axis = rasterise(spec, cell_size_m=10)
    rot = rasterise(spec, cell_size_m=10, rotated=True)
    assert axis.angle_deg == 0.0
    assert rot.angle_deg == pytest.approx(30.0, abs=1e-3)
    assert rot.shape == (5, 20)  # long side along the columns
    assert rot.num_visitable == 100
    waste = lambda g: g.rows * g.cols - g.num_visitable  # noqa: E731
    assert waste(rot) < waste(axis) and waste(rot) == 0
    # Steeper than 45 degrees: the long side still becomes the column axis.
    steep = metric_field(6.5, 51.9, [rotated_rect(200.0, 50.0, 120.0)])
    grid = rasterise(steep, cell_size_m=10, rotated=True)
    assert grid.shape == (5, 20) and grid.angle_deg == pytest.approx(-60.0, abs=1e-3)
    # Row 0 lies on the northern long side.
    top = grid.cell_centres_m(np.array([[0, 10]]))[0]
    bottom = grid.cell_centres_m(np.array([[4, 10]]))[0]
    assert top[1] > bottom[1]


def test_non_square_shapes():
    spec = load_field(DATA / "nl_field_188.wkt")
    for shape in [(3, 7), (7, 3), (1, 5), (12, 20)]:
        grid = rasterise(spec, shape=shape)
        assert grid.shape == shape and grid.visitable.shape == shape
        assert grid.fraction.shape == shape
        assert grid.visitable[grid.start]
    grid = rasterise(spec, cell_size_m=(5.0, 10.0))
    # ~135 m wide, ~110 m tall.
    assert grid.rows > grid.cols
    assert grid.cell_size_m == (5.0, 10.0)


# ---------------------------------------------------------------------------------- inverse maps

HEMISPHERE_FIELDS = {
    "south_west": [
        (-47.9301, -15.7801),
        (-47.9262, -15.7811),
        (-47.9270, -15.7845),
        (-47.9310, -15.7839),
    ],
    "north_east": [
        (6.54142, 51.89677),
        (6.54234, 51.89685),
        (6.54191, 51.89750),
        (6.54077, 51.89766),
    ],
}


@pytest.mark.parametrize("name", sorted(HEMISPHERE_FIELDS))
@pytest.mark.parametrize("rotated", [False, True])
def test_round_trip_cell_centres(name, rotated):
    poly = shapely.Polygon(HEMISPHERE_FIELDS[name])
    spec = FieldSpec(poly, None, (), name)
    grid = rasterise(spec, cell_size_m=(7.0, 11.0), rotated=rotated)
    cells = np.argwhere(grid.visitable)
    lonlat = grid.cell_centres_lonlat(cells)
    np.testing.assert_array_equal(grid.lonlat_to_cells(lonlat), cells)
    # Every visitable centre lies inside the polygon or within one cell diagonal of it.
    diag_m = math.hypot(*grid.cell_size_m)
    lat = poly.centroid.y
    tol_deg = diag_m / (111_000.0 * math.cos(math.radians(lat)))
    dist = shapely.distance(poly, shapely.points(lonlat))
    assert (dist <= tol_deg).all()
    assert (shapely.contains(poly, shapely.points(lonlat))).mean() > 0.6
    # Cell polygons in lon/lat contain their own centres and are row-major.
    polys = grid.cell_polygons_lonlat()
    assert polys.shape == (grid.rows * grid.cols,)
    flat = cells[:, 0] * grid.cols + cells[:, 1]
    assert shapely.contains(polys[flat], shapely.points(lonlat)).all()
    if name == "south_west":
        assert grid.crs == "EPSG:32723"
    else:
        assert grid.crs == "EPSG:32632"


def test_lonlat_outside_grid_is_minus_one():
    grid = rasterise(load_field(DATA / "nl_field_188.wkt"), cell_size_m=10.0)
    west, south, east, north = grid.field_m.bounds
    pts = np.array([[6.0, 51.9], [6.5418, 52.5], [np.nan, 51.0], [6.5418, 51.8972]])
    out = grid.lonlat_to_cells(pts)
    np.testing.assert_array_equal(out[:3], -1)
    assert (out[3] >= 0).all()
    with pytest.raises(FieldError, match=r"\(n, 2\)"):
        grid.lonlat_to_cells(np.array([6.5, 51.9]))
    with pytest.raises(FieldError, match=r"\(n, 2\)"):
        grid.cell_centres_m(np.array([1, 2, 3]))


@given(
    width=st.floats(30.0, 300.0),
    height=st.floats(30.0, 300.0),
    angle=st.floats(-180.0, 180.0),
    cell=st.floats(4.0, 40.0),
    rotated=st.booleans(),
    lat=st.sampled_from([-60.0, -5.0, 0.5, 45.0, 78.0]),
)
def test_round_trip_property(width, height, angle, cell, rotated, lat):
    spec = metric_field(-70.0 if lat < 0 else 20.0, lat, [rotated_rect(width, height, angle)])
    grid = rasterise(spec, cell_size_m=cell, rotated=rotated)
    cells = all_cells(grid)
    back = grid.lonlat_to_cells(grid.cell_centres_lonlat(cells))
    np.testing.assert_array_equal(back, cells)
    assert grid.visitable[grid.start]
    assert grid.rows * grid.cols <= fld.MAX_CELLS
    if rotated:
        assert grid.cell_size_m[1] * grid.cols >= max(width, height) - 1e-6
        # The grid hugs the rectangle (overhang under half a cell per side): nothing is wasted.
        assert grid.num_visitable == grid.rows * grid.cols


# ---------------------------------------------------------------------------------- square grids


def test_square_grid_and_parse_map():
    grid = square_grid(5, 7)
    assert grid.shape == (5, 7) and grid.num_visitable == 35 and grid.start == (0, 0)
    assert grid.crs is None and grid.origin_m is None and grid.cell_size_m == (1.0, 1.0)
    with pytest.raises(ValueError):
        grid.visitable[0, 0] = False  # read-only
    with pytest.raises(FieldError, match="geo-reference"):
        grid.cell_centres_lonlat(np.array([[0, 0]]))
    assert parse_map("9x9") == (9, 9)
    assert parse_map("5x7") == (5, 7)
    assert parse_map(" 3X4 ") == (3, 4)
    for bad in ["0x5", "9x", "x9", "-1x3", "abc", "5x0", "3x4x5", "", "2.5x3"]:
        with pytest.raises(FieldError, match="ROWSxCOLS"):
            parse_map(bad)
    with pytest.raises(FieldError):
        parse_map("1000x1000")
    for bad in [(0, 3), (3, -1), (2.0, 3), (True, 3)]:
        with pytest.raises(FieldError):
            square_grid(*bad)


def test_grid_is_frozen_and_read_only():
    grid = rasterise(load_field(DATA / "nl_field_188.wkt"), cell_size_m=10.0)
    with pytest.raises(AttributeError):
        grid.start = (1, 1)
    with pytest.raises(ValueError):
        grid.fraction[0, 0] = 1.0
    assert not grid.visitable.flags.writeable
    with pytest.raises(FieldError, match="not a visitable"):
        Grid(visitable=np.zeros((2, 3), bool), start=(0, 0))


# ---------------------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize(
    "text, match",
    [
        ("POLYGON EMPTY", "empty geometry"),
        ('{"type": "Polygon", "coordinates": []}', "empty geometry"),
        ('{"type": "Feature", "properties": {}, "geometry": null}', "empty geometry"),
        ("POLYGON ((0 0, 1 1, 1 0, 0 1, 0 0))", "Self-intersection"),
        ('{"type": "LineString", "coordinates": [[0, 0], [1, 1]]}', "unsupported GeoJSON type"),
        ('{"type": "Point", "coordinates": [0, 0]}', "empty geometry"),
        ("LINESTRING (0 0, 1 1)", "unsupported WKT type"),
        ("POLYGON ((0 0, 1 1, 2 2, 0 0))", "invalid field polygon|zero area"),
        ("POLYGON ((0 0, 200 0, 200 1, 0 1, 0 0))", "out of range"),
        ("POLYGON ((35.6 139.6, 35.6 139.7, 35.7 139.7, 35.6 139.6))", "swapped"),
        ("POLYGON ((500000 4000000, 500100 4000000, 500100 4000100, 500000 4000000))", "projected"),
        (
            '{"points": [{"lat": 139.6, "long": 35.6}, {"lat": 139.7, "long": 35.6}, '
            '{"lat": 139.7, "long": 35.7}]}',
            "'lat' and 'long' look swapped",
        ),
        ('{"points": [{"lat": 1, "long": 2}]}', "at least 3"),
        (
            '{"points": [{"lat": 1, "long": 2}, {"lat": 1, "long": 3}, {"lat": 2, "long": 3}], '
            '"operator_position": {"lat": 120.0, "long": 2.0}}',
            "'lat' and 'long' look swapped",
        ),
        ('{"points": [{"lat": 1}, {"lat": 2}, {"lat": 3}]}', "'lat' and 'long'"),
        (
            '{"points": [{"lat": "a", "long": 1}, {"lat": 1, "long": 1}, {"lat": 1, "long": 2}]}',
            "must be a number",
        ),
        ('{"type": "Polygon", "coordinates": [[[0, 0], [1, 0]', "invalid JSON"),
        ("hello world", "not GeoJSON, data.json or valid WKT"),
        ("", "empty input"),
        (
            '{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": '
            '{"type": "Point", "coordinates": [0, 0]}}, {"type": "Feature", "geometry": '
            '{"type": "Point", "coordinates": [1, 0]}}, {"type": "Feature", "geometry": '
            '{"type": "Polygon", "coordinates": [[[0,0],[1,0],[1,1],[0,0]]]}}]}',
            "2 points",
        ),
        (
            '{"type": "Polygon", "crs": {"type": "name", "properties": {"name": "EPSG:3857"}}, '
            '"coordinates": [[[0,0],[1,0],[1,1],[0,0]]]}',
            "crs",
        ),
        ("POLYGON ((179 0, -179 0, -179 1, 179 0))", "antimeridian"),
    ],
)
def test_bad_fields(text, match):
    with pytest.raises(FieldError, match=match) as info:
        parse_field(text)
    assert "\n" not in str(info.value)


def test_swapped_axes_detected_in_geojson():
    tokyo = parse_field("POLYGON ((139.6 35.6, 139.7 35.6, 139.7 35.7, 139.6 35.6))")
    assert tokyo.polygon.bounds == (139.6, 35.6, 139.7, 35.7)
    ring = [[35.6, 139.6], [35.6, 139.7], [35.7, 139.7], [35.6, 139.6]]
    with pytest.raises(FieldError, match="GeoJSON and WKT are \\(lon, lat\\)"):
        parse_field(json.dumps({"type": "Polygon", "coordinates": [ring]}))


def test_unreadable_files(tmp_path):
    with pytest.raises(FieldError, match="cannot read field file"):
        load_field(tmp_path / "missing.geojson")
    with pytest.raises(FieldError, match="cannot read field file"):
        load_field(tmp_path)
    binary = tmp_path / "field.wkt"
    binary.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(FieldError, match="not UTF-8"):
        load_field(binary)


def test_bad_rasterise_arguments():
    spec = load_field(DATA / "nl_field_188.wkt")
    with pytest.raises(FieldError, match="exactly one of"):
        rasterise(spec)
    with pytest.raises(FieldError, match="exactly one of"):
        rasterise(spec, shape=(3, 3), cell_size_m=5.0)
    for bad in [(0, 3), (3,), (2.5, 3), "9x9"]:
        with pytest.raises(FieldError, match="shape"):
            rasterise(spec, shape=bad)
    for bad in [0.0, -1.0, float("nan"), (1.0, 0.0), (1.0, 2.0, 3.0), "5"]:
        with pytest.raises(FieldError, match="cell_size_m"):
            rasterise(spec, cell_size_m=bad)
    for bad in [-0.1, 1.5, float("nan")]:
        with pytest.raises(FieldError, match="min_fraction"):
            rasterise(spec, cell_size_m=5.0, min_fraction=bad)
    with pytest.raises(FieldError, match=r"exceeds 250000.*larger cell"):
        rasterise(spec, cell_size_m=0.1)
    with pytest.raises(FieldError, match="FieldSpec"):
        rasterise(spec.polygon, cell_size_m=5.0)


def test_field_smaller_than_a_cell():
    spec = metric_field(10.0, 45.0, [rect(0, 0, 5, 5)])
    # Any positive overlap counts by default: one big cell.
    grid = rasterise(spec, cell_size_m=100.0)
    assert grid.shape == (1, 1) and grid.num_visitable == 1
    with pytest.raises(FieldError, match="smaller than a cell"):
        rasterise(spec, cell_size_m=100.0, min_fraction=0.5)
