"""Field polygon -> metric grid: visitable mask, start cell and the inverse geo-mapping (host only).

Input formats (sniffed from the content, not the file name):

- GeoJSON (RFC 7946, **lon/lat**): ``Polygon``, ``MultiPolygon``, ``Feature``,
  ``FeatureCollection`` or ``GeometryCollection``. Polygon parts are merged; at most one ``Point``
  is read as the operator position.
- WKT (**lon lat**): ``POLYGON``, ``MULTIPOLYGON`` or a ``GEOMETRYCOLLECTION`` of those plus at
  most one ``POINT`` (the operator).
- The published code's ``data.json`` (**lat/long**): ``points`` as ``[{"lat", "long"}, ...]``,
  optional ``operator_position`` ``{"lat", "long"}`` and ``drones``.

``rasterise`` projects the field to the UTM zone of its centroid (WGS 84; a local transverse
Mercator beyond 84 degrees of latitude), encloses it in a rectangle (axis-aligned, or the minimum
rotated rectangle) and splits that into ``(rows, cols)`` cells. Row 0 is the top (north for an
axis-aligned grid), column 0 the left (west); action "up" (1) is row - 1. Cell sizes are metres
in the projected CRS (UTM's scale error is below 0.1% inside a zone).
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyproj
import shapely
import shapely.geometry
from scipy import ndimage

# Refuse grids above this many cells (the environment holds several (rows, cols) maps per UAV).
MAX_CELLS = 250_000
# Longest lon/lat edge kept straight before projecting: RFC 7946 edges are straight in lon/lat.
_SEGMENT_DEG = 1e-3
# A side within 1/1000 of a cell of N cells gets N cells, not N + 1: straight lon/lat edges bow
# by millimetres in UTM, and a sliver row would waste a whole row of cells. The grid is centred,
# so at most 1/2000 of a cell per side is left outside.
_CEIL_SLACK = 1e-3
# Overlaps at or below this share of a cell count as "no positive area": a field edge on a cell
# edge leaves slivers (straight lon/lat edges bow by up to millimetres in UTM, plus float noise).
_AREA_EPS = 1e-3
# Points this close (in cells) outside the grid's outer edge are snapped onto it.
_EDGE_SNAP = 1e-6
_WGS84_NAMES = {
    "urn:ogc:def:crs:OGC:1.3:CRS84",
    "urn:ogc:def:crs:OGC::CRS84",
    "urn:ogc:def:crs:EPSG::4326",
    "urn:ogc:def:crs:EPSG:4326",
    "EPSG:4326",
    "CRS84",
}


class FieldError(ValueError):
    """Bad field input: the message is one line naming the input and what to fix."""


class FieldWarning(UserWarning):
    """Something about the field was changed on the user's behalf (e.g. unreachable cells)."""


@dataclass(frozen=True)
class FieldSpec:
    """A field as read: lon/lat geometry (validated), operator position, raw drone dicts."""

    polygon: shapely.Polygon | shapely.MultiPolygon  # lon/lat WGS 84
    operator_lonlat: tuple[float, float] | None  # (lon, lat) degrees
    drones: tuple[dict, ...] = ()  # raw drone dicts of data.json; drone.py parses them
    source: str = "<string>"  # file name or "<string>"


# --------------------------------------------------------------------------------------------
# Reading


def load_field(path: str | Path) -> FieldSpec:
    """Read a field file (GeoJSON, WKT or data.json; the format is sniffed from the content)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise FieldError(f"field file {path}: not UTF-8 text ({err.reason})") from None
    except OSError as err:
        raise FieldError(f"cannot read field file {path}: {err.strerror or err}") from None
    return parse_field(text, source=str(path))


def parse_field(text: str, source: str = "<string>") -> FieldSpec:
    """Parse GeoJSON, WKT or data.json text into a validated lon/lat ``FieldSpec``."""
    stripped = text.strip().lstrip("\ufeff")
    if not stripped:
        raise FieldError(f"field {source}: empty input; give GeoJSON, WKT or data.json")
    if stripped[0] in "{[":
        try:
            obj = json.loads(stripped)
        except json.JSONDecodeError as err:
            raise FieldError(
                f"field {source}: invalid JSON at line {err.lineno} column {err.colno}: {err.msg}"
            ) from None
        if isinstance(obj, dict) and "points" in obj and "type" not in obj:
            return _parse_data_json(obj, source)
        if not isinstance(obj, dict):
            raise FieldError(f"field {source}: JSON must be an object (GeoJSON or data.json)")
        polygon, operator = _parse_geojson(obj, source)
        return _make_spec(polygon, operator, (), source)
    return _parse_wkt(stripped, source)


def default_field() -> FieldSpec:
    """The published code's A Coruna field (packaged data.json, three drones)."""
    resource = importlib.resources.files("jaxswarm") / "data" / "coruna_field.json"
    return parse_field(resource.read_text(encoding="utf-8"), source="coruna_field.json")


def _number(value: Any, what: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FieldError(f"field {source}: {what} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise FieldError(f"field {source}: {what} must be finite, got {value!r}")
    return float(value)


def _latlong(entry: Any, what: str, source: str) -> tuple[float, float]:
    """(lon, lat) of a data.json ``{"lat": .., "long": ..}`` entry."""
    if not isinstance(entry, dict):
        raise FieldError(f"field {source}: {what} must be an object with lat and long")
    lon_key = next((k for k in ("long", "lon", "lng") if k in entry), None)
    if "lat" not in entry or lon_key is None:
        raise FieldError(f"field {source}: {what} needs keys 'lat' and 'long', got {sorted(entry)}")
    lat = _number(entry["lat"], f"{what}.lat", source)
    lon = _number(entry[lon_key], f"{what}.{lon_key}", source)
    return lon, lat


def _parse_data_json(obj: dict, source: str) -> FieldSpec:
    points = obj["points"]
    if not isinstance(points, list) or len(points) < 3:
        raise FieldError(f"field {source}: 'points' must be a list of at least 3 {{lat, long}}")
    ring = [_latlong(p, f"points[{i}]", source) for i, p in enumerate(points)]
    _check_lonlat_range(np.asarray(ring), source, latlong_keys=True)
    operator = None
    if obj.get("operator_position") is not None:
        operator = _latlong(obj["operator_position"], "operator_position", source)
    drones = obj.get("drones", [])
    if not isinstance(drones, list) or not all(isinstance(d, dict) for d in drones):
        raise FieldError(f"field {source}: 'drones' must be a list of objects")
    return _make_spec(shapely.Polygon(ring), operator, tuple(drones), source, latlong_keys=True)


def _parse_geojson(obj: dict, source: str) -> tuple[Any, tuple[float, float] | None]:
    crs = obj.get("crs")
    if crs is not None:
        name = crs.get("properties", {}).get("name") if isinstance(crs, dict) else None
        if name not in _WGS84_NAMES:
            raise FieldError(
                f"field {source}: GeoJSON crs {name!r} is not supported; give lon/lat WGS 84"
            )
    polygons: list[Any] = []
    points: list[Any] = []
    _collect_geojson(obj, polygons, points, source)
    return _combine(polygons, points, source)


def _collect_geojson(obj: Any, polygons: list, points: list, source: str) -> None:
    if not isinstance(obj, dict) or "type" not in obj:
        raise FieldError(f"field {source}: expected a GeoJSON object with a 'type'")
    kind = obj["type"]
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list):
            raise FieldError(f"field {source}: FeatureCollection needs a 'features' list")
        for feature in features:
            _collect_geojson(feature, polygons, points, source)
    elif kind == "Feature":
        if obj.get("geometry") is None:
            raise FieldError(f"field {source}: a Feature has no geometry (empty geometry)")
        _collect_geojson(obj["geometry"], polygons, points, source)
    elif kind == "GeometryCollection":
        for geom in obj.get("geometries") or []:
            _collect_geojson(geom, polygons, points, source)
    elif kind in ("Polygon", "MultiPolygon", "Point"):
        try:
            geom = shapely.geometry.shape(obj)
        except Exception as err:  # shapely raises several types on malformed coordinates
            raise FieldError(f"field {source}: malformed GeoJSON {kind}: {err}") from None
        (points if kind == "Point" else polygons).append(geom)
    else:
        raise FieldError(
            f"field {source}: unsupported GeoJSON type {kind!r}; give a Polygon, MultiPolygon, "
            "Feature or FeatureCollection (a Point is read as the operator)"
        )


def _parse_wkt(text: str, source: str) -> FieldSpec:
    try:
        geom = shapely.from_wkt(text)
    except Exception as err:  # shapely.errors.ShapelyError / GEOSException
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise FieldError(f"field {source}: not GeoJSON, data.json or valid WKT ({first})") from None
    parts = list(geom.geoms) if geom.geom_type == "GeometryCollection" else [geom]
    polygons = [g for g in parts if g.geom_type in ("Polygon", "MultiPolygon")]
    points = [g for g in parts if g.geom_type == "Point"]
    others = [g.geom_type for g in parts if g not in polygons and g not in points]
    if others:
        raise FieldError(
            f"field {source}: unsupported WKT type {others[0]}; give a POLYGON or MULTIPOLYGON"
        )
    polygon, operator = _combine(polygons, points, source)
    return _make_spec(polygon, operator, (), source)


def _combine(polygons: list, points: list, source: str) -> tuple[Any, tuple[float, float] | None]:
    polygons = [shapely.force_2d(p) for p in polygons if not p.is_empty]
    points = [p for p in points if not p.is_empty]
    if not polygons:
        raise FieldError(f"field {source}: empty geometry (no polygon with coordinates)")
    if len(points) > 1:
        raise FieldError(
            f"field {source}: {len(points)} points given; at most one (the operator) is allowed"
        )
    for poly in polygons:
        _check_valid(poly, source)
    polygon = polygons[0] if len(polygons) == 1 else shapely.union_all(polygons)
    operator = (float(points[0].x), float(points[0].y)) if points else None
    return polygon, operator


def _check_valid(geom: Any, source: str, what: str = "field polygon") -> None:
    if geom.is_empty:
        raise FieldError(f"field {source}: empty geometry ({what})")
    if geom.geom_type not in ("Polygon", "MultiPolygon"):
        raise FieldError(f"field {source}: {what} must be a Polygon or MultiPolygon")
    _check_lonlat_range(shapely.get_coordinates(geom), source)
    if not shapely.is_valid(geom):
        raise FieldError(
            f"field {source}: invalid {what}: {shapely.is_valid_reason(geom)}; fix the ring "
            "(no self-intersections, holes inside the shell)"
        )
    if geom.area <= 0.0:
        raise FieldError(f"field {source}: {what} has zero area")


def _check_lonlat_range(lonlat: np.ndarray, source: str, latlong_keys: bool = False) -> None:
    """Raise on lon outside [-180, 180] or lat outside [-90, 90], naming a likely axis swap."""
    lon, lat = lonlat[:, 0], lonlat[:, 1]
    if np.all(np.abs(lon) <= 180.0) and np.all(np.abs(lat) <= 90.0):
        return
    bad = np.flatnonzero((np.abs(lon) > 180.0) | (np.abs(lat) > 90.0))[0]
    where = f"({lon[bad]:g}, {lat[bad]:g}) as (lon, lat)"
    if np.all(np.abs(lat) <= 180.0) and np.all(np.abs(lon) <= 90.0):
        hint = (
            "'lat' and 'long' look swapped"
            if latlong_keys
            else "the axes look swapped: GeoJSON and WKT are (lon, lat), not (lat, lon)"
        )
    else:
        hint = "coordinates must be WGS 84 degrees, not projected metres"
    raise FieldError(f"field {source}: coordinate {where} out of range; {hint}")


def _make_spec(
    polygon: Any,
    operator: tuple[float, float] | None,
    drones: tuple,
    source: str,
    latlong_keys: bool = False,
) -> FieldSpec:
    _check_valid(polygon, source)
    west, _, east, _ = polygon.bounds
    if east - west > 180.0:
        raise FieldError(
            f"field {source}: spans {east - west:.0f} degrees of longitude; fields crossing the "
            "antimeridian are not supported"
        )
    if operator is not None:
        _check_lonlat_range(np.asarray([operator]), source, latlong_keys)
    return FieldSpec(polygon=polygon, operator_lonlat=operator, drones=drones, source=source)


# --------------------------------------------------------------------------------------------
# Projection


def utm_crs(lon: float, lat: float) -> str:
    """CRS of the WGS 84 UTM zone containing (lon, lat): "EPSG:326zz" north, "EPSG:327zz" south.

    Beyond 84 degrees of latitude (no UTM) a transverse Mercator centred on the point is returned
    as a PROJ string. The Norway/Svalbard zone exceptions are not applied.
    """
    if abs(lat) > 84.0:
        return f"+proj=tmerc +lat_0={lat:.6f} +lon_0={lon:.6f} +k=1 +datum=WGS84 +units=m +type=crs"
    zone = min(int((lon + 180.0) // 6.0) + 1, 60)
    return f"EPSG:{(32600 if lat >= 0.0 else 32700) + zone}"


@functools.lru_cache(maxsize=32)
def _transformer(crs: str, inverse: bool) -> pyproj.Transformer:
    src, dst = ("EPSG:4326", crs) if not inverse else (crs, "EPSG:4326")
    return pyproj.Transformer.from_crs(src, dst, always_xy=True)


def _project(geom: Any, crs: str) -> Any:
    """lon/lat geometry -> projected metres, keeping lon/lat edges straight (segmentized)."""
    tr = _transformer(crs, inverse=False)
    geom = shapely.segmentize(geom, _SEGMENT_DEG)

    def fwd(xy: np.ndarray) -> np.ndarray:
        return np.column_stack(tr.transform(xy[:, 0], xy[:, 1]))

    out = shapely.transform(geom, fwd)
    # Projection can make near-touching vertices cross by float noise; a zero buffer repairs it.
    return out if shapely.is_valid(out) else shapely.buffer(out, 0.0)


# --------------------------------------------------------------------------------------------
# Grid


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Grid:
    """A coverage grid: visitable mask, start cell and (optionally) its geo-reference.

    Cell ``(row, col)`` covers, in the projected CRS, the parallelogram with top-left corner
    ``origin_m + col * width * u_col + row * height * u_down`` where ``u_col`` points
    ``angle_deg`` counter-clockwise from east and ``u_down`` is ``u_col`` turned 90 degrees
    clockwise (south for an axis-aligned grid). Arrays are read-only; equality is identity.
    """

    visitable: np.ndarray  # (rows, cols) bool, unreachable cells already dropped
    start: tuple[int, int]  # (row, col)
    cell_size_m: tuple[float, float] = (1.0, 1.0)  # (height, width) metres
    crs: str | None = None  # e.g. "EPSG:32629"; None for square_grid
    origin_m: tuple[float, float] | None = None  # (easting, northing) of the top-left corner
    angle_deg: float = 0.0  # column axis from east, counter-clockwise; 0 axis-aligned
    field_m: Any = None  # flyable area (field - holes - no-fly) in the projected CRS
    dropped_cells: int = 0  # visitable cells dropped as not 4-connected to the start
    fraction: np.ndarray | None = None  # (rows, cols) flyable share of each cell (before drops)
    source: str = "<grid>"  # the field's source, "square" for square_grid

    def __post_init__(self) -> None:
        mask = np.asarray(self.visitable)
        if mask.ndim != 2 or mask.shape[0] < 1 or mask.shape[1] < 1:
            raise FieldError(f"grid: visitable must be a non-empty 2-D mask, got {mask.shape}")
        object.__setattr__(self, "visitable", _readonly(mask.astype(bool)))
        if self.fraction is not None:
            object.__setattr__(self, "fraction", _readonly(np.asarray(self.fraction, float)))
        row, col = (int(v) for v in self.start)
        if not (0 <= row < mask.shape[0] and 0 <= col < mask.shape[1]) or not mask[row, col]:
            raise FieldError(f"grid: start {(row, col)} is not a visitable cell")
        object.__setattr__(self, "start", (row, col))

    @property
    def rows(self) -> int:
        return int(self.visitable.shape[0])

    @property
    def cols(self) -> int:
        return int(self.visitable.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def num_visitable(self) -> int:
        return int(self.visitable.sum())

    @property
    def georeferenced(self) -> bool:
        return self.crs is not None and self.origin_m is not None

    def _axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(origin, column step, row step) in metres, each (2,) easting/northing."""
        if not self.georeferenced:
            raise FieldError("grid has no geo-reference (square_grid); rasterise a field instead")
        a = math.radians(self.angle_deg)
        height, width = self.cell_size_m
        u_col = np.array([math.cos(a), math.sin(a)])
        u_down = np.array([math.sin(a), -math.cos(a)])
        return np.asarray(self.origin_m, float), width * u_col, height * u_down

    def _cells(self, cells: np.ndarray) -> np.ndarray:
        cells = np.asarray(cells)
        if cells.ndim != 2 or cells.shape[1] != 2:
            raise FieldError(f"cells must have shape (n, 2) as (row, col), got {cells.shape}")
        return cells

    def cell_centres_m(self, cells: np.ndarray) -> np.ndarray:
        """(n, 2) (row, col) -> (n, 2) (easting, northing) metres of the cell centres."""
        cells = self._cells(cells).astype(float)
        origin, step_col, step_row = self._axes()
        return origin + (cells[:, 1:2] + 0.5) * step_col + (cells[:, 0:1] + 0.5) * step_row

    def cell_centres_lonlat(self, cells: np.ndarray) -> np.ndarray:
        """(n, 2) (row, col) -> (n, 2) (lon, lat) degrees WGS 84 of the cell centres."""
        return _to_lonlat(self.crs, self.cell_centres_m(cells))

    def m_to_cells(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) (easting, northing) -> (n, 2) int (row, col); both -1 outside the grid."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        origin, step_col, step_row = self._axes()
        d = xy - origin
        col = d @ step_col / (step_col @ step_col)  # fractional, in cells
        row = d @ step_row / (step_row @ step_row)
        inside = (
            (row >= -_EDGE_SNAP)
            & (row <= self.rows + _EDGE_SNAP)
            & (col >= -_EDGE_SNAP)
            & (col <= self.cols + _EDGE_SNAP)
        )  # False for NaN
        row = np.clip(np.floor(np.where(inside, row, 0.0)), 0, self.rows - 1)
        col = np.clip(np.floor(np.where(inside, col, 0.0)), 0, self.cols - 1)
        out = np.column_stack([row, col]).astype(np.int64)
        out[~inside] = -1
        return out

    def lonlat_to_cells(self, lonlat: np.ndarray) -> np.ndarray:
        """(n, 2) (lon, lat) degrees -> (n, 2) int (row, col); both -1 outside the grid."""
        lonlat = np.asarray(lonlat, float)
        if lonlat.ndim != 2 or lonlat.shape[1] != 2:
            raise FieldError(f"lonlat must have shape (n, 2) as (lon, lat), got {lonlat.shape}")
        tr = _transformer(self._crs_checked(), inverse=False)
        x, y = tr.transform(lonlat[:, 0], lonlat[:, 1])
        out = self.m_to_cells(np.column_stack([x, y]))
        out[~np.all(np.isfinite(np.column_stack([x, y])), axis=1)] = -1
        return out

    def _crs_checked(self) -> str:
        self._axes()
        return str(self.crs)

    def cell_corners_m(self) -> np.ndarray:
        """(rows * cols, 4, 2) corners (TL, TR, BR, BL) of every cell, row-major, metres."""
        origin, step_col, step_row = self._axes()
        rr, cc = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        tl = origin + cc.reshape(-1, 1) * step_col + rr.reshape(-1, 1) * step_row
        return np.stack([tl, tl + step_col, tl + step_col + step_row, tl + step_row], axis=1)

    def cell_polygons_m(self) -> np.ndarray:
        """(rows * cols,) object array of shapely cell polygons, row-major, projected metres."""
        return shapely.polygons(self.cell_corners_m())

    def cell_polygons_lonlat(self) -> np.ndarray:
        """(rows * cols,) object array of shapely cell polygons, row-major, lon/lat degrees.

        Corners are exact; edges are straight in lon/lat (they are straight in metres), which is
        off by far less than a centimetre for cells of tens of metres.
        """
        corners = self.cell_corners_m()
        lonlat = _to_lonlat(self.crs, corners.reshape(-1, 2)).reshape(corners.shape)
        return shapely.polygons(lonlat)


def _to_lonlat(crs: str | None, xy: np.ndarray) -> np.ndarray:
    tr = _transformer(str(crs), inverse=True)
    lon, lat = tr.transform(xy[:, 0], xy[:, 1])
    return np.column_stack([lon, lat])


def square_grid(rows: int, cols: int) -> Grid:
    """The paper's all-visitable ``(rows, cols)`` map with start (0, 0), no geo-reference."""
    for name, v in (("rows", rows), ("cols", cols)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise FieldError(f"square_grid: {name} must be a positive integer, got {v!r}")
    if rows * cols > MAX_CELLS:
        raise FieldError(f"square_grid: {rows}x{cols} exceeds {MAX_CELLS} cells; use fewer cells")
    return Grid(visitable=np.ones((int(rows), int(cols)), bool), start=(0, 0), source="square")


_MAP_RE = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*")


def parse_map(text: str) -> tuple[int, int]:
    """``"9x9"`` / ``"5x7"`` -> ``(rows, cols)``; ``FieldError`` on anything else."""
    m = _MAP_RE.fullmatch(text) if isinstance(text, str) else None
    if m is None or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise FieldError(f"bad map {text!r}: expected ROWSxCOLS with positive integers, e.g. 9x9")
    rows, cols = int(m.group(1)), int(m.group(2))
    if rows * cols > MAX_CELLS:
        raise FieldError(f"bad map {text!r}: {rows * cols} cells exceeds {MAX_CELLS}")
    return rows, cols


def _frame(field_m: Any, rotated: bool) -> tuple[float, float, float, float, float]:
    """(angle_deg, left, top, width, height) of the enclosing rectangle in its own frame.

    The frame's coordinates are (along u_col, along u_up). Rotated: the long side of the minimum
    rotated rectangle is the column axis, its angle folded into (-90, 90] so that "up" (row - 1)
    points north-ish; a square picks the side closer to east.
    """
    angle = 0.0
    if rotated:
        ring = np.asarray(shapely.oriented_envelope(field_m).exterior.coords)[:3]
        edges = [ring[1] - ring[0], ring[2] - ring[1]]
        cands = []
        for e in edges:
            a = math.degrees(math.atan2(e[1], e[0]))
            a = (a + 90.0) % 180.0 - 90.0  # -> [-90, 90)
            a = 90.0 if a == -90.0 else a
            cands.append((-round(float(np.hypot(*e)), 9), abs(a), a))
        angle = min(cands)[2]
    a = math.radians(angle)
    u_col = np.array([math.cos(a), math.sin(a)])
    u_up = np.array([-math.sin(a), math.cos(a)])
    xy = shapely.get_coordinates(field_m)
    lc, lu = xy @ u_col, xy @ u_up
    return (
        angle,
        float(lc.min()),
        float(lu.max()),
        float(lc.max() - lc.min()),
        float(lu.max() - lu.min()),
    )


def _cell_size(cell_size_m: Any) -> tuple[float, float]:
    size = (cell_size_m, cell_size_m) if np.isscalar(cell_size_m) else tuple(cell_size_m)
    if len(size) != 2 or any(
        isinstance(v, bool) or not isinstance(v, int | float | np.number) for v in size
    ):
        raise FieldError(
            f"cell_size_m must be a number or (height_m, width_m), got {cell_size_m!r}"
        )
    if not all(math.isfinite(v) and v > 0 for v in size):
        raise FieldError(f"cell_size_m must be positive and finite, got {cell_size_m!r}")
    return float(size[0]), float(size[1])


def rasterise(
    field: FieldSpec,
    *,
    shape: tuple[int, int] | None = None,
    cell_size_m: float | tuple[float, float] | None = None,
    rotated: bool = False,
    min_fraction: float = 0.0,
    no_fly: Sequence[Any] = (),
    start: tuple[int, int] | None = None,
) -> Grid:
    """Rasterise a field into a ``Grid`` (row 0 at the top, col 0 at the left).

    Grid size: exactly one of
      - ``shape=(rows, cols)``: the cells exactly tile the enclosing rectangle;
      - ``cell_size_m``: metres, a number or ``(height_m, width_m)``; rows = ceil(rectangle
        height / cell height), cols = ceil(rectangle width / cell width) (a side within 1/1000 of
        a cell of a whole number is not rounded up), the grid centred on the rectangle so the
        overhang is split evenly between opposite sides.
    Rectangle: axis-aligned (``rotated=False``, row 0 north, col 0 west), or the minimum rotated
    rectangle with its long side along the columns and row 0 on its northern side
    (``angle_deg`` in (-90, 90]).
    Visitable: the flyable area (field minus its holes minus the ``no_fly`` polygons, lon/lat)
    covers a positive share of the cell (``min_fraction=0``: more than 1/1000, so slivers along a
    shared edge do not count), or at least ``min_fraction`` of it.
    Start: ``start=(row, col)`` if given; else the operator's cell if visitable, or else the
    visitable cell whose centre is nearest the operator; without an operator, the visitable cell
    whose centre is nearest the grid's top-left corner (ties: top row first, then left).
    Visitable cells not 4-connected to the start are dropped with a ``FieldWarning`` and counted
    in ``dropped_cells``. Raises ``FieldError`` on bad arguments, on more than ``MAX_CELLS``
    cells, and when no cell is visitable.
    """
    src = _check_rasterise_args(field, shape, cell_size_m, min_fraction)
    lon0, lat0 = shapely.centroid(field.polygon).coords[0]
    crs = utm_crs(lon0, lat0)
    outline_m, flyable = _flyable_m(field, no_fly, crs)
    angle, left, top, width, height = _frame(outline_m, rotated)
    rows, cols, cell_h, cell_w = _grid_size(src, shape, cell_size_m, width, height)
    frame = _frame_grid(crs, angle, left, top, width, height, (rows, cols), (cell_h, cell_w))
    fraction, visitable = _visitable_cells(src, frame, flyable, min_fraction)
    start_cell, reachable, dropped = _reachable_from_start(src, frame, visitable, field, start)
    return Grid(
        visitable=reachable,
        start=start_cell,
        cell_size_m=(cell_h, cell_w),
        crs=crs,
        origin_m=frame.origin_m,
        angle_deg=angle,
        field_m=flyable,
        dropped_cells=dropped,
        fraction=fraction,
        source=src,
    )


def _check_rasterise_args(field: Any, shape: Any, cell_size_m: Any, min_fraction: Any) -> str:
    """The field's source, after checking the arguments that need no geometry."""
    if not isinstance(field, FieldSpec):
        raise FieldError(f"rasterise: field must be a FieldSpec, got {type(field).__name__}")
    src = field.source
    if (shape is None) == (cell_size_m is None):
        raise FieldError(
            f"field {src}: give exactly one of shape=(rows, cols) or cell_size_m (metres)"
        )
    if isinstance(min_fraction, bool) or not (
        isinstance(min_fraction, int | float) and 0.0 <= min_fraction <= 1.0
    ):
        raise FieldError(f"field {src}: min_fraction must be in [0, 1], got {min_fraction!r}")
    return src


def _flyable_m(field: FieldSpec, no_fly: Sequence[Any], crs: str) -> tuple[Any, Any]:
    """(field outline, field minus the ``no_fly`` polygons), both projected to ``crs``."""
    outline_m = _project(field.polygon, crs)
    flyable = outline_m
    for i, zone in enumerate(no_fly):
        if not isinstance(zone, shapely.Geometry):
            raise FieldError(
                f"field {field.source}: no_fly[{i}] must be a shapely polygon (lon/lat)"
            )
        _check_valid(zone, field.source, what=f"no_fly[{i}]")
        flyable = shapely.difference(flyable, _project(zone, crs))
    return outline_m, flyable


def _grid_size(
    src: str, shape: Any, cell_size_m: Any, width: float, height: float
) -> tuple[int, int, float, float]:
    """(rows, cols, cell height m, cell width m) of a ``width`` x ``height`` metre rectangle."""
    if shape is not None:
        if (
            not isinstance(shape, Sequence)
            or len(shape) != 2
            or any(isinstance(v, bool) or not isinstance(v, int | np.integer) for v in shape)
            or min(shape) < 1
        ):
            raise FieldError(
                f"field {src}: shape must be two positive ints (rows, cols), got {shape!r}"
            )
        rows, cols = int(shape[0]), int(shape[1])
        cell_h, cell_w = height / rows, width / cols
    else:
        cell_h, cell_w = _cell_size(cell_size_m)
        rows = max(1, math.ceil(height / cell_h - _CEIL_SLACK))
        cols = max(1, math.ceil(width / cell_w - _CEIL_SLACK))
    if rows * cols > MAX_CELLS:
        hint = math.sqrt(width * height / MAX_CELLS)
        raise FieldError(
            f"field {src}: {rows}x{cols} = {rows * cols} cells exceeds {MAX_CELLS}; use a larger "
            f"cell (at least ~{hint:.2f} m) or a smaller shape"
        )
    if cell_h <= 0 or cell_w <= 0:
        raise FieldError(f"field {src}: degenerate field rectangle {width:g} x {height:g} m")
    return rows, cols, cell_h, cell_w


def _frame_grid(
    crs: str,
    angle: float,
    left: float,
    top: float,
    width: float,
    height: float,
    shape: tuple[int, int],
    cell_m: tuple[float, float],
) -> Grid:
    """An all-visitable ``Grid`` centred on the rectangle, for its geometry helpers."""
    (rows, cols), (cell_h, cell_w) = shape, cell_m
    a = math.radians(angle)
    u_col = np.array([math.cos(a), math.sin(a)])
    u_up = np.array([-math.sin(a), math.cos(a)])
    # Centre the grid on the rectangle (no overhang when shape= is given).
    c0 = left - (cols * cell_w - width) / 2.0
    r0 = top + (rows * cell_h - height) / 2.0
    origin = c0 * u_col + r0 * u_up
    return Grid(
        visitable=np.ones((rows, cols), bool),  # placeholder for the geometry helpers
        start=(0, 0),
        cell_size_m=(cell_h, cell_w),
        crs=crs,
        origin_m=(float(origin[0]), float(origin[1])),
        angle_deg=angle,
    )


def _visitable_cells(
    src: str, frame: Grid, flyable: Any, min_fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) flyable share of each cell of ``frame`` and its visitable mask."""
    rows, cols = frame.shape
    cell_h, cell_w = frame.cell_size_m
    fraction = _overlap_fraction(frame.cell_polygons_m(), flyable, cell_h * cell_w)
    fraction = fraction.reshape(rows, cols)
    threshold = max(min_fraction - _AREA_EPS, _AREA_EPS)
    visitable = fraction > _AREA_EPS if min_fraction == 0 else fraction >= threshold
    if not visitable.any():
        raise FieldError(
            f"field {src}: no visitable cell ({rows}x{cols} cells of {cell_h:.3g} x "
            f"{cell_w:.3g} m, min_fraction {min_fraction:g}); the field (or what no_fly leaves "
            "of it) is smaller than a cell: use smaller cells or a lower min_fraction"
        )
    return fraction, visitable


def _reachable_from_start(
    src: str,
    frame: Grid,
    visitable: np.ndarray,
    field: FieldSpec,
    start: tuple[int, int] | None,
) -> tuple[tuple[int, int], np.ndarray, int]:
    """(start cell, visitable cells 4-connected to it, number of visitable cells dropped)."""
    start_cell = _start_cell(frame, visitable, field, start)
    labels, _ = ndimage.label(visitable)  # default structure: 4-connectivity
    reachable = labels == labels[start_cell]
    dropped = int(visitable.sum() - reachable.sum())
    if dropped:
        warnings.warn(
            f"field {src}: {dropped} visitable cells are not 4-connected to the start "
            f"{start_cell} and were dropped (they can never be covered)",
            FieldWarning,
            stacklevel=3,  # the caller of rasterise
        )
    return start_cell, reachable, dropped


def _overlap_fraction(cells: np.ndarray, flyable: Any, cell_area: float) -> np.ndarray:
    """(n,) share of each cell polygon covered by ``flyable``; exact areas only on the border."""
    shapely.prepare(flyable)
    touching = shapely.intersects(flyable, cells)
    inside = touching & shapely.contains(flyable, cells)
    border = touching & ~inside
    fraction = inside.astype(float)
    if border.any():
        fraction[border] = shapely.area(shapely.intersection(cells[border], flyable)) / cell_area
    return np.clip(fraction, 0.0, 1.0)


def _start_cell(
    grid: Grid, visitable: np.ndarray, spec: FieldSpec, start: tuple[int, int] | None
) -> tuple[int, int]:
    rows, cols = visitable.shape
    if start is not None:
        if (
            not isinstance(start, Sequence)
            or len(start) != 2
            or any(isinstance(v, bool) or not isinstance(v, int | np.integer) for v in start)
        ):
            raise FieldError(f"field {spec.source}: start must be (row, col) ints, got {start!r}")
        row, col = int(start[0]), int(start[1])
        if not (0 <= row < rows and 0 <= col < cols):
            raise FieldError(
                f"field {spec.source}: start {(row, col)} is outside the {rows}x{cols} grid"
            )
        if not visitable[row, col]:
            raise FieldError(
                f"field {spec.source}: start {(row, col)} is not a visitable cell; pick another"
            )
        return row, col
    if spec.operator_lonlat is not None:
        cell = grid.lonlat_to_cells(np.asarray([spec.operator_lonlat]))[0]
        if cell[0] >= 0 and visitable[cell[0], cell[1]]:
            return int(cell[0]), int(cell[1])
        tr = _transformer(str(grid.crs), inverse=False)
        target = np.asarray(tr.transform(*spec.operator_lonlat))
    else:
        target = np.asarray(grid.origin_m)
    cells = np.argwhere(visitable)  # row-major: ties go to the first (top, then left)
    dist = np.linalg.norm(grid.cell_centres_m(cells) - target, axis=1)
    row, col = cells[int(np.argmin(dist))]
    return int(row), int(col)
