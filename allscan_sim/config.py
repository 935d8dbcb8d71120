"""Scenario files: the schema of every key, the scanner presets, validation, the TOML round trip.

``SCHEMA`` below defines every key: its unit, valid range and doc, and its default, except for
the scanner keys marked ``preset``: their defaults are the values of the scanner preset that
``scanner.model`` names, a data file ``models/scanners/<model>.toml`` (each value with its
source), which also holds the scanner's specification (the figures the acceptance test checks)
and the sampling figures its sampling keys follow from. ``allscan defaults`` prints it all as a
commented TOML file. Validation errors are one-line :class:`ScenarioError` messages naming the
key (``table.key``) and what is allowed. This module reads and checks documents only (mm,
degrees, file units); turning a validated document into domain objects (SI) is ``scenario``'s
job. It imports nothing but ``errors``.
"""

from __future__ import annotations

import copy
import difflib
import functools
import importlib.resources
import json
import math
import tomllib
from dataclasses import dataclass, field
from typing import Any

from .errors import ScenarioError

UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254}
SPHERE_STRATEGIES = ("rings", "meridians", "waypoints")
AXES = ("j1", "j2", "j3", "j4", "j5", "j6")


def robot_presets() -> tuple[str, ...]:
    """The shipped robot presets: the robot files of ``models/robots/`` (package data)."""
    folder = importlib.resources.files("allscan_sim.models").joinpath("robots")
    return tuple(sorted(p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")))


@dataclass(frozen=True)
class Key:
    """One scenario key: kind, default, doc; numeric bounds (inclusive unless ``open_*``),
    choices for strings, and ``only`` = the component type it applies to (None: all)."""

    kind: str  # float | int | str | vec3 | pairs | box | list2 | band | cameras | axes_range | axes_value
    default: Any
    doc: str
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple[str, ...] | None = None
    only: str | None = None
    preset: bool = False  # the default is the scanner preset's value (``default`` is None)


POSE = {
    "position_mm": Key("vec3", [1800.0, 0.0, 0.0], "part origin in the world (robot base) frame"),
    "wpr_deg": Key("vec3", [0.0, 0.0, 0.0], "FANUC W, P, R: rotations about fixed x, y, z"),
}

DEFAULT_PART_TYPE = "sphere"
MAX_COORDINATE = 100_000.0  # mm (or a unit vector's component): 100 m, beyond any robot cell
MAX_LIST = 100_000  # entries of a list key
MIN_SPAN = 0.1  # of a [low, high] range (deg, mm): narrower ones hold nothing to scan
# Where each kind of part is placed: (position key, orientation key or None). A work-window study
# moves the part with these keys; the sphere has no orientation.
PLACEMENT_KEYS: dict[str, tuple[str, str | None]] = {
    "sphere": ("component.center_mm", None),
    "mesh": ("component.pose.position_mm", "component.pose.wpr_deg"),
}
# Tables that never change the MuJoCo cell (robot + scanner + part): scenarios that differ only in
# these can share one compiled cell.
CELL_FREE_TABLES = ("path", "target", "checks")
DEFAULT_SCANNER = "metrascan_r"  # the thesis's scanner (README: why the default scenario uses it)


def _preset_files() -> dict[str, Any]:
    folder = importlib.resources.files("allscan_sim.models").joinpath("scanners")
    return {f.name.removesuffix(".toml"): f for f in folder.iterdir() if f.name.endswith(".toml")}


PRESETS: tuple[str, ...] = tuple(sorted(_preset_files()))
# strategy = "program": the robot drives an existing program (README: Evaluating a program).
PROGRAM_KEYS = {
    "program": Key(
        "str", "", "strategy = program: a FANUC .LS file or a joints .csv, relative to the scenario file"
    ),
    "utool": Key(
        "int",
        1,
        "strategy = program: the UTOOL number of the scanner's beam point (0 is the flange)",
        low=1,
        high=29,
    ),
    "uframe": Key(
        "int",
        0,
        "strategy = program: a UFRAME number besides 0 (the world) given by uframe_*",
        low=0,
        high=61,
    ),
    "uframe_position_mm": Key(
        "vec3", [0.0, 0.0, 0.0], "strategy = program: that user frame's origin in the controller's world"
    ),
    "uframe_wpr_deg": Key(
        "vec3", [0.0, 0.0, 0.0], "strategy = program: that user frame's W, P, R in the controller's world"
    ),
    "laser_output": Key(
        "int", 1, "strategy = program: the DO[n] that switches the laser", low=1, high=100_000
    ),
}


# The pass planner's keys (strategy = planned, allscan_sim/passplan.py).
PLANNED_KEYS = {
    "coverage_goal": Key(
        "float", 0.97, "strategy = planned: share of the target's area the chosen passes must cover",
        low=0, high=1, open_low=True,
    ),
    "headings": Key("int", 4, "strategy = planned: sweep directions over a half turn", low=1, high=36),
    "lanes_per_swath": Key(
        "int", 2, "strategy = planned: candidate lanes per swath width (their offset: swath / this)",
        low=1, high=8,
    ),
    "tilt_deg": Key(
        "float", 30.0, "strategy = planned: tilt of the sideways looks from the vertical (0: none)",
        low=0, high=60,
    ),
    "time_limit_s": Key(
        "float", 10.0, "strategy = planned: time limit of the selection's integer programme",
        low=0, high=600, open_low=True,
    ),
}  # fmt: skip
SCHEMA: dict[str, dict[str, Key | dict]] = {
    "component": {
        "type": Key("str", DEFAULT_PART_TYPE, "part kind", choices=("sphere", "mesh")),
        "radius_mm": Key("float", 635.8, "sphere radius (thesis: 635.8)", low=2.5, high=5000, only="sphere"),
        "center_mm": Key("vec3", [1800.0, 0.0, 0.0], "sphere centre, world frame", only="sphere"),
        "path": Key("str", "", "mesh file (STL, OBJ, PLY), relative to the scenario file", only="mesh"),
        "unit": Key("str", "mm", "length unit of the mesh file", choices=tuple(UNIT_SCALE), only="mesh"),
        "crease_angle_deg": Key(
            "float",
            30.0,
            "normals are smoothed across edges flatter than this, not across sharper ones (0: faces)",
            low=0,
            high=180,
            only="mesh",
        ),
        "pose": {**POSE, "_only": "mesh"},
    },
    "path": {
        "strategy": Key(
            "str",
            "rings",
            "rings | meridians | waypoints (sphere), raster or planned (any part), "
            "or program (drive path.program)",
            choices=(*SPHERE_STRATEGIES, "raster", "planned", "program"),
        ),
        "beta_max_deg": Key(
            "float", 45.0, "rings/meridians: polar extent to cover", low=0, high=180, open_low=True
        ),
        "overlap": Key(
            "float",
            0.2,
            "fraction of the swath shared by neighbouring passes (beyond 0.9: every point scanned 10 times)",
            low=0,
            high=0.9,
        ),
        "speed_mm_s": Key("float", 100.0, "scan speed along the path (robot TCP speeds)", low=1, high=2000),
        "max_tilt_deg": Key(
            "float", 30.0, "largest tilt from the normal searched when unreachable", low=0, high=60
        ),
        "waypoint_spacing_mm": Key("float", 20.0, "spacing of the path's waypoints", low=0.1, high=1000),
        "waypoints_deg": Key("pairs", [], "strategy = waypoints: [[alpha, beta], ...] on the sphere"),
        "direction": Key("vec3", [1.0, 0.0, 0.0], "strategy = raster: pass direction (horizontal)"),
        "clearance_mm": Key(
            "float",
            100.0,
            "link moves retract this far along the scanner axis first (0: none)",
            low=0,
            high=2000,
        ),
        **PROGRAM_KEYS,
        **PLANNED_KEYS,
    },
    "robot": {
        "preset": Key(
            "str", "s430iw", "a shipped robot (models/robots/<preset>.toml)", choices=robot_presets()
        ),
        "file": Key("str", "", "or a robot file of the same format, relative to the scenario file"),
        "limits": Key(
            "str", "default", "the robot file's limits, or one of its presets (s430iw: thesis-cell)"
        ),
        "range_deg": Key(
            "axes_range",
            {},
            "per-axis [min, max], controller convention: { j2 = [-54.0, 17.0] }",
            low=-720,
            high=720,
        ),
        "speed_deg_s": Key("axes_value", {}, "per-axis speed limits: { j1 = 80.0 }", high=1000),
        "acceleration_deg_s2": Key("axes_value", {}, "per-axis acceleration limits", high=20_000),
        "jerk_deg_s3": Key("axes_value", {}, "per-axis jerk limits (link moves)", high=1_000_000),
        "interference_deg": Key(
            "list2", [], "J2/J3 interference band on J2 + J3 ([]: the robot file's)", low=-720, high=720
        ),
        "base_position_mm": Key("vec3", [0.0, 0.0, 0.0], "robot base in the world frame"),
        "base_wpr_deg": Key("vec3", [0.0, 0.0, 0.0], "robot base orientation: FANUC W, P, R"),
        "mount_position_mm": Key(
            "vec3", [0.0, 0.0, 393.6], "scanner reference in the flange frame (thesis: 393.6 along z)"
        ),
        "mount_wpr_deg": Key("vec3", [0.0, 0.0, 0.0], "scanner orientation on the flange: W, P, R"),
    },
    "scanner": {
        "model": Key(
            "str",
            DEFAULT_SCANNER,
            "scanner preset (models/scanners/<model>.toml): the defaults of the keys below marked 'preset'",
            choices=PRESETS,
        ),
        "standoff_mm": Key(
            "float", None, "scanner reference to the laser-line crossing", low=50, high=2000, preset=True
        ),
        "depth_of_field_mm": Key(
            "band",
            None,
            "[near, far] depth from the scanner reference, or a width around the stand-off",
            high=5000,
            preset=True,
        ),
        "stripe_length_mm": Key(
            "float", None, "length of a laser line at the stand-off", low=10, high=2000, preset=True
        ),
        "points_per_line": Key(
            "int", None, "points measured along each laser line", low=2, high=100000, preset=True
        ),
        "lines": Key(
            "int", None, "laser lines per cross (crossing at its centre)", low=1, high=64, preset=True
        ),
        "crosses": Key(
            "int", None, "laser crosses, side by side along the travel direction", low=1, high=32, preset=True
        ),
        "cross_spacing_mm": Key(
            "float",
            None,
            "distance between neighbouring crosses at the stand-off",
            low=0,
            high=2000,
            preset=True,
        ),
        "cross_angle_deg": Key(
            "float", None, "angle between the outermost lines of a cross", low=0, high=170, preset=True
        ),
        "frame_rate_hz": Key("float", None, "frames per second", low=0.1, high=1000, preset=True),
        "max_incidence_deg": Key(
            "float",
            None,
            "largest laser incidence angle measured",
            low=1,
            high=89,
            preset=True,
        ),
        "camera_positions_mm": Key(
            "cameras", None, "the two camera centres (scanner frame, from the reference)", preset=True
        ),
        "cameras": Key("str", None, "cameras that must see a point", choices=("both", "one"), preset=True),
        "noise_mm": Key(
            "float",
            None,
            "range noise sigma0: normal component at the stand-off and normal incidence (errormodel); "
            "scanners: 0.002-0.1",
            low=0,
            high=1,
            preset=True,
        ),
        "noise_floor_mm": Key(
            "float",
            None,
            "speckle floor of the normal noise, added in quadrature",
            low=0,
            high=1,
            preset=True,
        ),
        "noise_depth_gain": Key(
            "float",
            None,
            "k: sigma0 grows by (1 + k u^2), u = +-1 at the depth of field's ends",
            low=0,
            high=100,
            preset=True,
        ),
        "dropout_incidence_deg": Key(
            "float",
            None,
            "incidence where dropouts start, rising to certain loss at max_incidence_deg",
            low=0,
            high=90,
            preset=True,
        ),
        "dropout_depth": Key(
            "float",
            None,
            "|u| where dropouts start, rising to certain loss at the depth of field's ends (1: none)",
            low=0,
            high=1,
            preset=True,
        ),
        "edge_dropout": Key(
            "float", None, "probability of losing a point next to a silhouette", low=0, high=1, preset=True
        ),
        "referencing": Key(
            "str",
            None,
            "where a frame's pose comes from: the optical tracker, or the robot's nominal pose",
            choices=("tracker", "robot"),
            preset=True,
        ),
        "tracker_error_mm": Key(
            "float",
            None,
            "tracker mode: rms error per axis, smooth over the cell",
            low=0,
            high=10,
            preset=True,
        ),
        "tracker_jitter_mm": Key(
            "float", None, "tracker mode: rms error at the beam point, per frame", low=0, high=10, preset=True
        ),
        "robot_error_mm": Key(
            "float",
            0.5,
            "robot mode: rms positioning error, smooth over the cell (estimate: uncalibrated large "
            "industrial robots are accurate to about 0.5-1 mm; no S-430iW figure available)",
            low=0,
            high=10,
        ),
        "robot_jitter_mm": Key(
            "float",
            0.02,
            "robot mode: rms positioning error per frame (estimate: path vibration, well below the "
            "repeatability)",
            low=0,
            high=10,
        ),
        "pose_correlation_mm": Key(
            "float",
            2000.0,
            "correlation length of the smooth pose error (estimate: about the size of the volume a "
            "tracker or robot works in; the C-Track's 9.1 m^3 is about 2.1 m across)",
            low=1,
            high=100_000,
        ),
        "seed": Key("int", 1, "seed of the errors", low=0, high=2**63 - 1),
    },
    "target": {
        "cell_mm": Key("float", 20.0, "size of the target cells coverage is reported in", low=1, high=1000),
        "max_gap_mm": Key(
            "float",
            3.0,
            "a surface point is sampled when a qualified point lies within this distance",
            low=0.2,
            high=100,
        ),
        "min_hole_mm2": Key(
            "float", 25.0, "holes (unsampled regions) from this area on are listed", low=0, high=1e8
        ),
        "max_sigma_mm": Key(
            "float",
            0.1,
            "qualified points: predicted sigma (scanner error model, along the normal) at most",
            low=0,
            high=10,
            open_low=True,
        ),
        "max_incidence_deg": Key(
            "float",
            50.0,
            "qualified points: laser incidence angle at most",
            low=0,
            high=90,
            open_low=True,
            open_high=True,
        ),
        "max_depth_offset": Key(
            "float",
            0.8,
            "qualified points: |depth - stand-off| in half depths of field at most (1: the whole band)",
            low=0,
            high=1,
            open_low=True,
        ),
        "tolerance_mm": Key(
            "float",
            0.1,
            "deviation from the part: the share of points within +-tolerance is reported",
            low=0,
            high=100,
            open_low=True,
        ),
        "beta_max_deg": Key(
            "float", 45.0, "sphere: polar cap to cover", low=0, high=180, open_low=True, only="sphere"
        ),
        "beta_min_deg": Key("float", 0.0, "sphere: inner polar limit", low=0, high=180, only="sphere"),
        "alpha_range_deg": Key(
            "list2", [0.0, 360.0], "sphere: azimuth range", low=0, high=360, only="sphere"
        ),
        "box_mm": Key("box", [], "mesh: [[x, y, z] min, [x, y, z] max] in part coordinates", only="mesh"),
        "facing": Key(
            "vec3", [0.0, 0.0, 0.0], "mesh: keep faces whose normal is near this (part frame)", only="mesh"
        ),
        "facing_max_deg": Key(
            "float", 90.0, "mesh: largest angle from `facing`", low=0, high=180, only="mesh"
        ),
        "seed": Key(
            "int",
            0,
            "mesh: seed of the partition into cells (apart from the noise seed)",
            low=0,
            high=2**63 - 1,
            only="mesh",
        ),
    },
    "checks": {
        "min_coverage": Key("float", 0.95, "coverage at least", low=0, high=1),
        "max_unreachable": Key("int", 0, "unreachable waypoints at most", low=0, high=10**9),
        "max_collisions": Key("int", 0, "frames in collision at most", low=0, high=10**9),
        "min_density_per_mm2": Key(
            "float", 0.05, "5th-percentile density of covered cells at least", low=0, high=10**6
        ),
        "min_points": Key(
            "int", 1, "accepted points at least (a run that measures nothing fails)", low=0, high=10**12
        ),
        "max_hole_mm2": Key(
            "float", 1000.0, "area of the largest hole (unsampled region) at most", low=0, high=1e12
        ),
    },
}
# Keys of earlier versions, and what took their place.
RETIRED = {
    "target.min_points_per_cell": "coverage now counts the area within target.max_gap_mm of a "
    "qualified point (see the README's Coverage); remove the key",
}


# The scanner's specification and sampling figures, from its preset file (not scenario keys).
SPECIFICATION = {
    "probing_form_mm": Key(
        "float",
        None,
        "probing error, form P_F: range of a least-squares sphere's radial residuals",
        low=0,
        open_low=True,
    ),
    "probing_size_mm": Key(
        "float", None, "probing error, size P_S: |fitted - calibrated sphere diameter|", low=0, open_low=True
    ),
    "sphere_spacing_mm": Key(
        "float",
        None,
        "sphere-spacing error SD: |measured - calibrated ball-bar length|",
        low=0,
        open_low=True,
    ),
    "flatness_mm": Key(
        "float", None, "flatness error F: range of a least-squares plane's residuals", low=0, open_low=True
    ),
}
SAMPLING = {
    "measurement_rate_hz": Key("float", None, "measurements (points) per second", low=0, open_low=True),
    "resolution_mm": Key(
        "float", None, "point spacing along a laser line at the stand-off", low=0, open_low=True
    ),
}
PRESET_TABLES = {"sampling": SAMPLING, "specification": SPECIFICATION}


@dataclass(frozen=True)
class Preset:
    """A scanner preset (``models/scanners/<name>.toml``): the values of the scanner keys marked
    ``preset`` (file units, validated; a depth of field given as a width resolved to its band),
    the specification and sampling figures, and the source of every value ("table.key")."""

    name: str
    title: str
    description: str
    scanner: dict[str, Any]
    specification: dict[str, float]
    sampling: dict[str, float]
    sources: dict[str, str] = field(repr=False)


def _preset_entry(where: str, entry: Any) -> tuple[Any, str]:
    if not (isinstance(entry, dict) and set(entry) == {"value", "source"}) or not isinstance(
        entry["source"], str
    ):
        raise ScenarioError(f'{where}: expected {{ value = ..., source = "..." }}, got {entry!r}')
    return entry["value"], entry["source"]


@functools.cache
def preset(name: str) -> Preset:
    """The scanner preset ``name`` (one of ``PRESETS``), validated; cached."""
    check_value("scanner.model", name)
    label = f"models/scanners/{name}.toml"
    try:
        document = tomllib.loads(_preset_files()[name].read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: TOML syntax error: {exc}") from exc
    tables = {"scanner": {k: s for k, s in SCHEMA["scanner"].items() if isinstance(s, Key) and s.preset}}
    tables |= PRESET_TABLES
    unknown = set(document) - {"title", "description", *tables}
    if unknown:
        raise ScenarioError(f"{label}: unknown entries {sorted(unknown)}")
    values: dict[str, dict[str, Any]] = {}
    sources: dict[str, str] = {}
    for table, schema in tables.items():
        given = document.get(table, {})
        missing, extra = set(schema) - set(given), set(given) - set(schema)
        if missing or extra:
            raise ScenarioError(f"{label}: [{table}] lacks {sorted(missing)} / has unknown {sorted(extra)}")
        values[table] = {}
        for key, spec in schema.items():
            where = f"{label}: {table}.{key}"
            value, sources[f"{table}.{key}"] = _preset_entry(where, given[key])
            values[table][key] = _value(where, value, spec)
    scanner = values["scanner"]
    if not isinstance(scanner["depth_of_field_mm"], list):
        half = scanner["depth_of_field_mm"] / 2
        scanner["depth_of_field_mm"] = [scanner["standoff_mm"] - half, scanner["standoff_mm"] + half]
    return Preset(
        name,
        str(document.get("title", name)),
        str(document.get("description", "")),
        scanner,
        values["specification"],
        values["sampling"],
        sources,
    )


def with_model(scanner: dict, model: str) -> dict:
    """A resolved ``[scanner]`` table switched to the preset ``model``: the keys still at the old
    preset's values take the new preset's; the others (set by the scenario) stay."""
    old, new = preset(scanner["model"]).scanner, preset(model).scanner
    switched = {k: new[k] if k in new and v == old[k] else v for k, v in scanner.items()}
    return {**switched, "model": model}


def _printable(name: str) -> str:
    """A key as it can be shown on one line: as is if it is a plain name, else quoted."""
    return name if name.replace("_", "a").isalnum() and name.isascii() else repr(name)


def _suggest(name: str, valid) -> str:
    close = difflib.get_close_matches(name, list(valid), n=1)
    return f"did you mean {close[0]!r}? " if close else ""


def _type_name(value: Any) -> str:
    return {
        bool: "boolean",
        int: "integer",
        float: "number",
        str: "string",
        list: "array",
        dict: "table",
    }.get(type(value), type(value).__name__)


def _number(key: str, value: Any, spec: Key, integer: bool) -> float | int:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or (integer and not isinstance(value, int))
    ):
        want = "an integer" if integer else "a number"
        raise ScenarioError(f"{key}: expected {want}, got {value!r} ({_type_name(value)})")
    if not math.isfinite(value):
        raise ScenarioError(f"{key}: must be a finite number, got {value}")
    low_ok = spec.low is None or (value > spec.low if spec.open_low else value >= spec.low)
    high_ok = spec.high is None or (value < spec.high if spec.open_high else value <= spec.high)
    if not (low_ok and high_ok):
        parts = []
        if spec.low is not None:
            parts.append(f"{'>' if spec.open_low else '>='} {_bound(spec.low)}")
        if spec.high is not None:
            parts.append(f"{'<' if spec.open_high else '<='} {_bound(spec.high)}")
        raise ScenarioError(f"{key}: must be {' and '.join(parts)}, got {value!r}")
    return float(value) if not integer else int(value)


def _bound(limit: float) -> str:
    return str(limit) if isinstance(limit, int) else f"{limit:g}"


def _vector(key: str, value: Any, length: int, spec: Key) -> list[float]:
    if not isinstance(value, list) or len(value) != length:
        raise ScenarioError(f"{key}: expected an array of {length} numbers, got {value!r}")
    return [_number(f"{key}[{i}]", v, spec, integer=False) for i, v in enumerate(value)]


def _value(key: str, value: Any, spec: Key) -> Any:
    """Validate one value against its key spec; returns it normalised (floats, lists)."""
    if spec.kind == "float":
        return _number(key, value, spec, integer=False)
    if spec.kind == "int":
        return _number(key, value, spec, integer=True)
    if spec.kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{key}: expected a string, got {value!r} ({_type_name(value)})")
        if spec.choices and value not in spec.choices:
            raise ScenarioError(f"{key}: {value!r} is not one of {', '.join(spec.choices)}")
        return value
    unbounded = Key("float", None, "", low=-MAX_COORDINATE, high=MAX_COORDINATE)
    if spec.kind == "vec3":
        return _vector(key, value, 3, unbounded)
    if spec.kind == "list2":
        if value == [] and spec.default == []:  # optional: [] keeps what the referenced file says
            return []
        pair = _vector(key, value, 2, spec)
        if not pair[0] + MIN_SPAN <= pair[1]:
            raise ScenarioError(
                f"{key}: expected [low, high] with high at least {MIN_SPAN:g} above low, got {value!r}"
            )
        return pair
    if spec.kind == "band":  # a width centred on the stand-off (resolved in _cross_checks) or [near, far]
        if isinstance(value, int | float) and not isinstance(value, bool):
            return _number(
                key, value, Key("float", None, "", low=0, high=spec.high, open_low=True), integer=False
            )
        return _value(key, value, Key("list2", None, "", low=0, high=spec.high))
    if spec.kind == "cameras":
        if not isinstance(value, list) or len(value) != 2:
            raise ScenarioError(f"{key}: expected two [x, y, z] camera positions, got {value!r}")
        return [_vector(f"{key}[{i}]", v, 3, unbounded) for i, v in enumerate(value)]
    if spec.kind in ("axes_range", "axes_value"):
        if not isinstance(value, dict):
            raise ScenarioError(f"{key}: expected a table of axes ({', '.join(AXES)}), got {value!r}")
        out = {}
        for axis, v in value.items():
            if axis not in AXES:
                raise ScenarioError(f"{key}.{_printable(axis)}: unknown axis; valid axes: {', '.join(AXES)}")
            if spec.kind == "axes_range":
                out[axis] = _value(f"{key}.{axis}", v, Key("list2", None, "", low=spec.low, high=spec.high))
            else:
                out[axis] = _number(
                    f"{key}.{axis}",
                    v,
                    Key("float", None, "", low=0, high=spec.high, open_low=True),
                    integer=False,
                )
        return out
    if spec.kind == "pairs":
        if not isinstance(value, list):
            raise ScenarioError(f"{key}: expected an array of [alpha, beta] pairs, got {value!r}")
        if len(value) > MAX_LIST:
            raise ScenarioError(f"{key}: at most {MAX_LIST:,} waypoints, got {len(value):,}")
        pairs = [_vector(f"{key}[{i}]", v, 2, unbounded) for i, v in enumerate(value)]
        for i, (_, beta) in enumerate(pairs):
            if not 0.0 <= beta <= 180.0:
                raise ScenarioError(f"{key}[{i}]: beta must be within [0, 180] degrees, got {beta!r}")
        return pairs
    if spec.kind == "box":
        if value == []:
            return []
        if not isinstance(value, list) or len(value) != 2:
            raise ScenarioError(f"{key}: expected [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {value!r}")
        box = [_vector(f"{key}[{i}]", v, 3, unbounded) for i, v in enumerate(value)]
        if not all(a < b for a, b in zip(*box, strict=True)):
            raise ScenarioError(f"{key}: every min must be below its max, got {value!r}")
        return box
    raise AssertionError(spec.kind)


def check_value(key: str, value: Any, *, name: str | None = None) -> Any:
    """``value`` validated against the schema of the dotted ``key``, normalised; ``name``
    names it in an error instead of the key (e.g. a command-line option)."""
    return _value(name or key, value, dotted_keys()[key])


def dotted_keys(schema: dict | None = None, prefix: str = "") -> dict[str, Key]:
    """Every scenario key as ``{"table.key": Key}`` (nested tables dotted: ``component.pose.wpr_deg``)."""
    out: dict[str, Key] = {}
    for name, spec in (SCHEMA if schema is None else schema).items():
        if name.startswith("_"):
            continue
        if isinstance(spec, dict):
            out |= dotted_keys(spec, f"{prefix}{name}.")
        else:
            out[f"{prefix}{name}"] = spec
    return out


def resolve_key(key: str, component_type: str) -> Key:
    """The schema of the dotted ``key`` for a part of ``component_type``; a one-line error naming
    the key, with the closest existing keys, if there is no such key or it does not apply."""
    keys = dotted_keys()
    if key not in keys:
        scored = sorted(((difflib.SequenceMatcher(None, key, k).ratio(), k) for k in keys), reverse=True)
        close = [k for r, k in scored[:3] if r >= max(0.6, scored[0][0] - 0.1)]  # the best and its near ties
        hint = f"did you mean {' or '.join(repr(c) for c in close)}?" if close else "see `allscan defaults`"
        raise ScenarioError(f"{_printable_dotted(key)}: no such scenario key; {hint}")
    table, *inner = key.split(".")[:-1]
    node: Any = SCHEMA[table]
    for name in inner:
        node = node[name]
        only = node.get("_only")
        if only not in (None, component_type):
            raise ScenarioError(f"{key}: does not apply to component.type = {component_type!r}")
    spec = keys[key]
    if spec.only not in (None, component_type):
        raise ScenarioError(f"{key}: does not apply to component.type = {component_type!r}")
    return spec


def _printable_dotted(key: str) -> str:
    return ".".join(_printable(part) for part in key.split("."))


def canonical_json(data: Any) -> str:
    """``data`` as canonical JSON (sorted keys, no spaces, exact floats): equal documents give equal
    text, so its hash names a resolved scenario."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _table(name: str, given: Any, schema: dict, component_type: str, presets: dict | None = None) -> dict:
    """Validate table ``name`` (dotted) against ``schema``; returns it with defaults filled (those
    of keys marked ``preset`` from ``presets``)."""
    if not isinstance(given, dict):
        raise ScenarioError(f"{name}: expected a table, got {given!r} ({_type_name(given)})")
    applicable = {
        k: s
        for k, s in schema.items()
        if not k.startswith("_")
        and (s.get("_only") if isinstance(s, dict) else s.only) in (None, component_type)
    }
    for key in given:
        if f"{name}.{key}" in RETIRED:
            raise ScenarioError(f"{name}.{key}: no longer a key: {RETIRED[f'{name}.{key}']}")
        if key not in applicable:
            if key in schema and not key.startswith("_"):
                raise ScenarioError(f"{name}.{key}: does not apply to component.type = {component_type!r}")
            raise ScenarioError(
                f"{name}.{_printable(key)}: unknown key; {_suggest(key, applicable)}"
                f"valid keys: {', '.join(applicable)}"
            )
    resolved = {}
    for key, spec in applicable.items():
        dotted = f"{name}.{key}"
        if isinstance(spec, dict):
            resolved[key] = _table(dotted, given.get(key, {}), spec, component_type)
        else:
            if key in given:
                resolved[key] = _value(dotted, given[key], spec)
            else:
                resolved[key] = copy.deepcopy(presets[key] if spec.preset and presets else spec.default)
    return resolved


def validate(document: dict) -> dict:
    """Validate a parsed TOML document; returns the resolved scenario (defaults filled)."""
    for table in document:
        if table not in SCHEMA:
            raise ScenarioError(
                f"[{_printable(table)}]: unknown table; {_suggest(table, SCHEMA)}"
                f"valid tables: {', '.join(SCHEMA)}"
            )
    component = document.get("component", {})
    ctype = component.get("type", DEFAULT_PART_TYPE) if isinstance(component, dict) else DEFAULT_PART_TYPE
    check_value("component.type", ctype)  # before the keys that depend on it
    scanner = document.get("scanner", {})
    model = scanner.get("model", DEFAULT_SCANNER) if isinstance(scanner, dict) else DEFAULT_SCANNER
    check_value("scanner.model", model)  # before the keys whose defaults it supplies
    presets = {"scanner": preset(model).scanner}
    resolved = {
        name: _table(name, document.get(name, {}), schema, ctype, presets.get(name))
        for name, schema in SCHEMA.items()
    }
    _cross_checks(resolved)
    return resolved


def _cross_checks(s: dict) -> None:
    ctype, strategy = s["component"]["type"], s["path"]["strategy"]
    if ctype == "mesh" and strategy in SPHERE_STRATEGIES:
        raise ScenarioError(f"path.strategy: {strategy!r} needs a sphere part; for a mesh use 'raster'")
    if ctype == "mesh" and not s["component"]["path"]:
        raise ScenarioError("component.path: required for component.type = 'mesh' (an STL, OBJ or PLY file)")
    if strategy == "program" and not s["path"]["program"]:
        raise ScenarioError("path.program: strategy = 'program' needs a program file (.LS or joints .csv)")
    if strategy == "waypoints" and not s["path"]["waypoints_deg"]:
        raise ScenarioError(
            "path.waypoints_deg: strategy = 'waypoints' needs a non-empty list of [alpha, beta]"
        )
    scanner, standoff = s["scanner"], s["scanner"]["standoff_mm"]
    if not isinstance(scanner["depth_of_field_mm"], list):  # a width: centred on the stand-off
        width = scanner["depth_of_field_mm"]
        scanner["depth_of_field_mm"] = [standoff - width / 2, standoff + width / 2]
    if ctype == "sphere" and s["target"]["beta_min_deg"] + MIN_SPAN > s["target"]["beta_max_deg"]:
        raise ScenarioError(f"target.beta_min_deg: must be at least {MIN_SPAN:g} below target.beta_max_deg")
    if (
        ctype == "mesh"
        and s["target"]["facing"] != [0.0, 0.0, 0.0]
        and math.hypot(*s["target"]["facing"]) == 0
    ):
        raise ScenarioError("target.facing: must be a non-zero vector")
    if strategy == "raster" and math.hypot(*s["path"]["direction"][:2]) < 1e-9:
        raise ScenarioError("path.direction: must have a horizontal (x, y) component")


def parse(text: str, *, source: str = "scenario") -> dict:
    """Parse and validate TOML ``text``; ``source`` names it in error messages."""
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: TOML syntax error: {exc}") from exc
    return validate(document)


def default_text() -> str:
    """The embedded default scenario (``scenarios/default.toml``)."""
    return importlib.resources.files("allscan_sim.scenarios").joinpath("default.toml").read_text()


def toml_value(value: Any) -> str:
    """A scenario value as TOML: strings quoted, floats exact (repr), arrays and inline tables."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    return str(value)


def to_toml(data: dict) -> str:
    """A resolved scenario (``validate``'s result) as a TOML document that parses back to it."""
    lines = []
    for table, values in data.items():
        lines.append(f"[{table}]")
        lines += [f"{key} = {toml_value(value)}" for key, value in values.items()]
        lines.append("")
    return "\n".join(lines)


def defaults_toml() -> str:
    """Every key with its default and doc, as a commented TOML document; the scanner keys marked
    ``preset`` with the default model's values and sources, then every preset's values."""
    default = preset(DEFAULT_SCANNER)
    lines = ["# allscan scenario: every key, its default and meaning (mm, degrees, seconds).", ""]
    for table, schema in SCHEMA.items():
        lines.append(f"[{table}]")
        for key, spec in schema.items():
            if isinstance(spec, dict):
                inner = {k: v.default for k, v in spec.items() if not k.startswith("_")}
                lines.append(f"# part pose (type = 'mesh' only)\n# {key} = {toml_value(inner)}")
                continue
            choices = f" [{' | '.join(spec.choices)}]" if spec.choices else ""
            if spec.preset:
                source = default.sources[f"scanner.{key}"]
                lines.append(f"# {spec.doc}{choices} (preset; {DEFAULT_SCANNER}: {source})")
                lines.append(f"{key} = {toml_value(default.scanner[key])}")
            elif spec.only and spec.only != DEFAULT_PART_TYPE:  # other part types
                lines.append(f"# {spec.doc}{choices} (type = '{spec.only}' only)")
                lines.append(f"# {key} = {toml_value(spec.default)}")
            else:
                only = f" (type = '{spec.only}' only)" if spec.only else ""
                lines.append(f"# {spec.doc}{choices}{only}")
                lines.append(f"{key} = {toml_value(spec.default)}")
        lines.append("")
    lines += ["# Scanner presets: `model = NAME` in [scanner] sets the keys marked 'preset' to these:", ""]
    for name in PRESETS:
        p = preset(name)
        lines.append(f"# model = {toml_value(name)}: {p.title}")
        for key, value in p.scanner.items():
            lines.append(f"#   {key} = {toml_value(value)}")
        for table, figures in (("sampling", p.sampling), ("specification", p.specification)):
            lines.append(f"#   {table}: " + ", ".join(f"{k} = {v:g}" for k, v in figures.items()))
        lines.append("")
    return "\n".join(lines)
