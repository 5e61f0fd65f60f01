"""Drone specifications: camera footprint -> grid cell size; battery and speed -> step budget.

Host only (no JAX). A drone is described as in the published code's ``data.json`` (keys ``name``,
``battery_time`` in minutes, ``image_size {w, h}`` in pixels, ``image_angle`` in degrees,
``speed`` in m/s, ``height`` in metres) or in TOML with our snake_case names::

    [[drone]]
    name = "Xiaomi Mi Drone"
    battery_min = 27
    speed_m_s = 18
    image_width_px = 3840
    image_height_px = 2160
    view_angle_deg = 104
    height_m = 12

Camera footprint (as the original): ground width = 2 x height x tan(angle / 2) across the image
width, ground height = ground width x image height / image width. The swarm's cell is the
footprint of smallest area among its drones, so every drone's photo covers a whole cell.

Overlap: a grid path changes direction, so "forward" and "side" cannot follow the flight
direction. We fix them to the image axes: ``side_overlap`` shrinks the cell *width* (image
width, across track for a drone flying along the image's height axis) and ``forward_overlap``
shrinks the cell *height*: cell = footprint x (1 - overlap).
"""

from __future__ import annotations

import json
import math
import numbers
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

# A multirotor stops over each cell centre for a still photo: decelerate, settle the gimbal,
# expose, accelerate again. 2 s is a typical figure for a small quadcopter (about 1 s settle +
# shot, plus the extra time of braking and re-accelerating against flying straight through).
DEFAULT_PHOTO_STOP_S = 2.0

_PACKAGED_FIELD = "coruna_field.json"

# data.json key -> DroneSpec field (image_size is a nested dict handled separately).
_LEGACY_KEYS = {
    "name": "name",
    "battery_time": "battery_min",
    "image_angle": "view_angle_deg",
    "speed": "speed_m_s",
    "height": "height_m",
    "image_size": None,
}


class DroneError(ValueError):
    """Invalid drone specification; the message names the drone and the field."""


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_values(values: Mapping[str, Any], where: str) -> None:
    """Raise ``DroneError`` for the first invalid field; ``where`` names the drone."""
    name = values["name"]
    if not isinstance(name, str) or not name.strip():
        raise DroneError(f"{where}: 'name' must be a non-empty string, got {name!r}")
    for key in ("battery_min", "speed_m_s", "height_m", "view_angle_deg"):
        value = values[key]
        if not _is_number(value) or not math.isfinite(value) or value <= 0:
            raise DroneError(f"{where}: '{key}' must be a positive number, got {value!r}")
    angle = values["view_angle_deg"]
    if angle >= 180:
        raise DroneError(f"{where}: 'view_angle_deg' must be in (0, 180) degrees, got {angle!r}")
    for key in ("image_width_px", "image_height_px"):
        value = values[key]
        if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value <= 0:
            raise DroneError(f"{where}: '{key}' must be a positive integer, got {value!r}")


@dataclass(frozen=True)
class DroneSpec:
    """One drone: battery (minutes), speed (m/s), camera (pixels, degrees), flight height (m)."""

    name: str
    battery_min: float
    speed_m_s: float
    image_width_px: int
    image_height_px: int
    view_angle_deg: float
    height_m: float

    def __post_init__(self) -> None:
        _check_values({f.name: getattr(self, f.name) for f in fields(self)}, f"drone {self.name!r}")

    @property
    def battery_s(self) -> float:
        """Flight time on one battery, seconds."""
        return 60.0 * float(self.battery_min)

    @property
    def footprint_m(self) -> tuple[float, float]:
        """Ground footprint of one photo, ``(height_m, width_m)`` (image height, image width)."""
        width = 2.0 * self.height_m * math.tan(math.radians(self.view_angle_deg) / 2.0)
        return (width * self.image_height_px / self.image_width_px, width)

    def to_dict(self) -> dict[str, Any]:
        """Snake_case dict (the TOML table), JSON-serialisable."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


_FIELD_NAMES = tuple(f.name for f in fields(DroneSpec))


def _where(index: int, raw: Mapping[str, Any]) -> str:
    name = raw.get("name") if isinstance(raw, Mapping) else None
    return f"drone {index}" + (f" ({name!r})" if isinstance(name, str) else "")


def _from_legacy(raw: Mapping[str, Any], where: str) -> dict[str, Any]:
    for key in raw:
        if key not in _LEGACY_KEYS:
            raise DroneError(f"{where}: unknown key {key!r}; expected {sorted(_LEGACY_KEYS)}")
    for key in _LEGACY_KEYS:
        if key not in raw:
            raise DroneError(f"{where}: missing key {key!r}")
    size = raw["image_size"]
    if not isinstance(size, Mapping) or set(size) != {"w", "h"}:
        raise DroneError(f"{where}: 'image_size' must be a table {{w, h}} in pixels, got {size!r}")
    values = {field: raw[key] for key, field in _LEGACY_KEYS.items() if field is not None}
    values["image_width_px"] = size["w"]
    values["image_height_px"] = size["h"]
    return values


def _from_snake(raw: Mapping[str, Any], where: str) -> dict[str, Any]:
    for key in raw:
        if key not in _FIELD_NAMES:
            raise DroneError(f"{where}: unknown key {key!r}; expected {list(_FIELD_NAMES)}")
    for key in _FIELD_NAMES:
        if key not in raw:
            raise DroneError(f"{where}: missing key {key!r}")
    return dict(raw)


def drones_from_dicts(raw: Iterable[Mapping[str, Any]]) -> tuple[DroneSpec, ...]:
    """Drones from dicts in the data.json form (``battery_time``, ``image_size``...) or ours.

    Each dict is read in the form its keys show (``image_size`` or ``battery_time`` present:
    data.json, otherwise snake_case). Raises ``DroneError`` naming the drone (index and name).
    """
    if isinstance(raw, (str, bytes, Mapping)):
        raise DroneError(f"drones must be a list of tables, got {type(raw).__name__}")
    drones = []
    for index, item in enumerate(raw):
        where = _where(index, item)
        if not isinstance(item, Mapping):
            raise DroneError(f"{where}: must be a table of drone fields, got {item!r}")
        legacy = "image_size" in item or "battery_time" in item
        values = _from_legacy(item, where) if legacy else _from_snake(item, where)
        _check_values(values, where)
        drones.append(DroneSpec(**values))
    if not drones:
        raise DroneError("no drones given: at least one drone is required")
    return tuple(drones)


def load_drones(path: str | Path) -> tuple[DroneSpec, ...]:
    """Drones from a data.json-style JSON file (``drones`` list) or a TOML file (``[[drone]]``).

    The format is taken from the suffix (``.json`` / ``.toml``); any other suffix is read as
    JSON if it parses as JSON, else as TOML. Raises ``DroneError`` on bad content, ``OSError``
    if the file cannot be read.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    suffix = path.suffix.lower()
    is_json = suffix == ".json"
    if suffix not in (".json", ".toml"):
        try:  # a TOML file starting with [[drone]] looks like JSON to a one-character sniff
            json.loads(text)
            is_json = True
        except json.JSONDecodeError:
            is_json = False
    if is_json:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise DroneError(f"{path}: not valid JSON ({err})") from None
        raw = data.get("drones") if isinstance(data, dict) else data
        if isinstance(data, dict) and raw is None:
            raise DroneError(f"{path}: no 'drones' list in this JSON file")
    else:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise DroneError(f"{path}: not valid TOML ({err})") from None
        extra = sorted(set(data) - {"drone"})
        if extra:
            raise DroneError(f"{path}: unknown top-level key {extra[0]!r}; expected [[drone]]")
        raw = data.get("drone")
        if raw is None:
            raise DroneError(f"{path}: no [[drone]] tables in this TOML file")
    try:
        return drones_from_dicts(raw)
    except DroneError as err:
        raise DroneError(f"{path}: {err}") from None


def default_drones() -> tuple[DroneSpec, ...]:
    """The three drones of the packaged A Coruna ``data.json`` (two at 12 m, one at 6 m)."""
    text = resources.files("jaxswarm.data").joinpath(_PACKAGED_FIELD).read_text(encoding="utf-8")
    return drones_from_dicts(json.loads(text)["drones"])


def _check_swarm(drones: Sequence[DroneSpec]) -> None:
    if len(drones) == 0:
        raise DroneError("no drones given: at least one drone is required")
    for index, drone in enumerate(drones):
        if not isinstance(drone, DroneSpec):
            raise DroneError(f"drone {index}: expected a DroneSpec, got {type(drone).__name__}")


def _check_overlap(name: str, value: float) -> None:
    if not _is_number(value) or not 0.0 <= value < 1.0:
        raise DroneError(f"{name} must be a fraction in [0, 1), got {value!r}")


def smallest_footprint_index(drones: Sequence[DroneSpec]) -> int:
    """Index of the drone whose photo footprint has the smallest area (first on ties)."""
    _check_swarm(drones)
    areas = [d.footprint_m[0] * d.footprint_m[1] for d in drones]
    return min(range(len(drones)), key=areas.__getitem__)


def swarm_cell_size_m(
    drones: Sequence[DroneSpec], forward_overlap: float = 0.0, side_overlap: float = 0.0
) -> tuple[float, float]:
    """Grid cell ``(height_m, width_m)``: the smallest footprint, shrunk by the overlaps.

    ``forward_overlap`` applies to the height (image height axis), ``side_overlap`` to the width
    (image width axis); both are fractions in [0, 1).
    """
    _check_overlap("forward_overlap", forward_overlap)
    _check_overlap("side_overlap", side_overlap)
    height, width = drones[smallest_footprint_index(drones)].footprint_m
    return (height * (1.0 - forward_overlap), width * (1.0 - side_overlap))


@dataclass(frozen=True)
class DroneBudget:
    """One drone's share of a ``BudgetDerivation`` (seconds, steps)."""

    name: str
    battery_s: float
    speed_m_s: float
    seconds_per_step: float
    max_steps: int


@dataclass(frozen=True)
class BudgetDerivation:
    """How many simultaneous steps the swarm can fly, and why (see ``step_budget``)."""

    max_steps: int
    cell_size_m: tuple[float, float]  # (height_m, width_m)
    cell_length_m: float  # distance flown per step: the larger cell side
    photo_stop_s: float
    per_drone: tuple[DroneBudget, ...]
    limiting_index: int  # the drone with the fewest steps (first on ties)

    def explain(self) -> str:
        """Multi-line derivation with the numbers."""
        height, width = self.cell_size_m
        lines = [
            f"cell {height:.3f} m (height) x {width:.3f} m (width); a step flies one cell side,"
            f" budgeted at the larger side {self.cell_length_m:.3f} m",
            f"each step: fly {self.cell_length_m:.3f} m, then stop {self.photo_stop_s:g} s"
            " for the photo",
        ]
        for index, d in enumerate(self.per_drone):
            fly = self.cell_length_m / d.speed_m_s
            lines.append(
                f"drone {index} ({d.name}): battery {d.battery_s:g} s / ({self.cell_length_m:.3f} m"
                f" / {d.speed_m_s:g} m/s + {self.photo_stop_s:g} s = {fly:.3f} s +"
                f" {self.photo_stop_s:g} s = {d.seconds_per_step:.3f} s per step)"
                f" = {d.max_steps} steps"
            )
        limit = self.per_drone[self.limiting_index]
        lines.append(
            f"limiting drone: {self.limiting_index} ({limit.name}); swarm budget"
            f" max_steps = {self.max_steps}"
        )
        return "\n".join(lines)


def step_budget(
    drones: Sequence[DroneSpec],
    cell_size_m: tuple[float, float],
    photo_stop_s: float = DEFAULT_PHOTO_STOP_S,
) -> BudgetDerivation:
    """Step budget from physics: min over drones of floor(battery_s / seconds per step).

    Seconds per step = cell length / speed + ``photo_stop_s``. The environment moves one cell
    left/up/right/down per step, so a step flies either the cell width or the cell height; we
    budget every step at the *larger* side. That is the worst case, so the budget never promises
    more steps than a battery gives, whatever mix of moves a policy picks (the mean would
    overrun the battery on a path that runs mostly along the long side).
    """
    _check_swarm(drones)
    if len(cell_size_m) != 2 or not all(
        _is_number(v) and math.isfinite(v) and v > 0 for v in cell_size_m
    ):
        raise DroneError(
            f"cell_size_m must be two positive metres (height, width), got {cell_size_m!r}"
        )
    if not _is_number(photo_stop_s) or not math.isfinite(photo_stop_s) or photo_stop_s < 0:
        raise DroneError(f"photo_stop_s must be a number of seconds >= 0, got {photo_stop_s!r}")
    cell = (float(cell_size_m[0]), float(cell_size_m[1]))
    length = max(cell)
    per_drone = []
    for drone in drones:
        per_step = length / drone.speed_m_s + photo_stop_s
        # Tiny epsilon: 1620 s / 2.7 s must give 600, not 599, despite float rounding.
        steps = int(math.floor(drone.battery_s / per_step + 1e-9))
        per_drone.append(
            DroneBudget(drone.name, drone.battery_s, float(drone.speed_m_s), per_step, steps)
        )
    limiting = min(range(len(per_drone)), key=lambda i: per_drone[i].max_steps)
    return BudgetDerivation(
        max_steps=per_drone[limiting].max_steps,
        cell_size_m=cell,
        cell_length_m=length,
        photo_stop_s=float(photo_stop_s),
        per_drone=tuple(per_drone),
        limiting_index=limiting,
    )
