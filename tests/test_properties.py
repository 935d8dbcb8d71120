"""Property-based tests (hypothesis) and a bounded fuzz of the scenario loader."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
from helpers import ROBOT, ROOT, THESIS_STANDOFF
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from allscan_sim import config, kinematics, paths
from allscan_sim.coverage import Sampler, Samples
from allscan_sim.errors import ScenarioError
from allscan_sim.scenario import Scenario
from allscan_sim.surfaces import Sphere

LIMITS = ROBOT.limits
FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def joints(margin: float = 0.0):
    """Joint vectors within the limits (the box of the joint angles shrunk by ``margin`` rad, and
    the coupled J3 and the J2/J3 band kept ``margin`` inside too)."""
    inner = dataclasses.replace(
        LIMITS,
        lower=LIMITS.lower + margin,
        upper=LIMITS.upper - margin,
        elbow=(LIMITS.elbow[0] + margin, LIMITS.elbow[1] - margin),
    )
    return (
        st.tuples(
            *(
                st.floats(float(lo) + margin, float(hi) - margin)
                for lo, hi in zip(LIMITS.joint_lower, LIMITS.joint_upper, strict=True)
            )
        )
        .map(np.array)
        .filter(lambda q: bool(inner.contains(q)))
    )


@FAST
@given(q=joints())
def test_fk_ik_round_trip_over_the_joint_space(q):
    target = kinematics.fk(q, "beam", standoff=THESIS_STANDOFF)
    solutions = kinematics.ik(target, standoff=THESIS_STANDOFF)
    found = np.isfinite(solutions[:, 0])
    assert found.any()
    reached = kinematics.fk(solutions[found], "beam", standoff=THESIS_STANDOFF)
    np.testing.assert_allclose(reached, np.broadcast_to(target, reached.shape), atol=1e-9)
    if abs(math.sin(q[4])) > 1e-3:
        distance = np.abs(kinematics.wrap_angle(solutions[found] - q)).max(axis=1)
        assert distance.min() < 1e-8


def regular(q: np.ndarray) -> bool:
    """Away from the wrist, elbow and shoulder singularities (and from limits)."""
    frames = kinematics.link_frames(q)
    wrist = frames[4, :3, 3]
    elbow_angle = math.cos(q[2] + math.atan2(0.25, 1.275))  # cos(gamma): 0 with the arm stretched
    return abs(math.sin(q[4])) > 0.2 and abs(elbow_angle) > 0.2 and math.hypot(*wrist[:2]) > 0.3


@FAST
@given(q=joints(margin=0.05), step=st.tuples(*[st.floats(-1e-3, 1e-3)] * 6).map(np.array))
def test_ik_nearest_is_continuous(q, step):
    """A small pose change gives a small joint change (away from singularities)."""
    assume(regular(q) and regular(q + step))
    solved = kinematics.ik_nearest(
        kinematics.fk(q + step, "beam", standoff=THESIS_STANDOFF), q, standoff=THESIS_STANDOFF, limits=LIMITS
    )
    assert np.abs(solved - q).max() < 0.02
    np.testing.assert_allclose(solved, q + step, atol=1e-8)


@FAST
@given(
    alpha=st.floats(0, 2 * np.pi),
    beta=st.floats(0, np.pi),
    center=st.tuples(*[st.floats(-3, 3)] * 3),
    radius=st.floats(0.01, 2.0),
)
def test_sphere_points_lie_on_the_sphere_with_unit_normals(alpha, beta, center, radius):
    sphere = Sphere(np.array(center), radius)
    point, normal = sphere.point(alpha, beta), sphere.normal(alpha, beta)
    assert abs(np.linalg.norm(point - sphere.center) - radius) < 1e-12
    assert abs(np.linalg.norm(normal) - 1) < 1e-12
    np.testing.assert_allclose(sphere.project(point + 0.1 * normal)[0], point, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(beta_max=st.floats(5, 80), spacing=st.floats(0.05, 0.3))
def test_ring_waypoints_lie_on_the_sphere(beta_max, spacing):
    sphere = Sphere(np.array([1.8, 0.0, 0.0]), 0.6358)
    wp = paths.rings(
        sphere, beta_max=np.radians(beta_max), spacing=spacing, swath=spacing * 1.25, waypoint_spacing=0.03
    )
    np.testing.assert_allclose(np.linalg.norm(wp.points - sphere.center, axis=1), sphere.radius, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(wp.travel, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(wp.travel * wp.normals, axis=1), 0.0, atol=1e-12)


SPHERE = Sphere(np.array([0.0, 0.0, 0.0]), 1.0)
TARGET = SPHERE.target_cells(0.1, beta_max=np.radians(60))


@FAST
@given(
    first=st.lists(st.tuples(st.floats(0, 2 * np.pi), st.floats(0, np.pi)), max_size=300),
    added=st.lists(st.tuples(st.floats(0, 2 * np.pi), st.floats(0, np.pi)), max_size=300),
    gap=st.floats(0.01, 0.2),
)
def test_coverage_never_drops_when_points_are_added(first, added, gap):
    samples = Samples.of(TARGET, gap / 2)

    def cover(angles):
        a = np.array(angles, dtype=float).reshape(-1, 2)
        sampler = Sampler(samples, gap)
        sampler.mark(SPHERE.point(a[:, 0], a[:, 1]), np.zeros(len(a), dtype=int))
        return sampler.fraction

    assert cover(first + added) >= cover(first)


def scenario_values():
    """Valid resolved scenarios: each key drawn within its documented range."""

    def value(spec: config.Key):
        if spec.kind == "float":
            low = 0.0 if spec.low is None else spec.low
            high = low + 1e4 if spec.high is None else spec.high
            return st.floats(
                low, high, exclude_min=spec.open_low, exclude_max=spec.open_high, allow_nan=False
            )
        if spec.kind == "int":
            low = 0 if spec.low is None else int(spec.low)
            return st.integers(low, int(spec.high) if spec.high is not None else low + 1000)
        if spec.kind == "str":
            return st.sampled_from(spec.choices) if spec.choices else st.just(spec.default)
        return st.just(spec.default)

    def default(key: str, spec: config.Key):  # a preset key's default: the default preset's value
        if spec.preset and spec.kind not in ("float", "int", "str"):
            return st.just(config.preset(config.DEFAULT_SCANNER).scanner[key])
        return value(spec)

    tables = {}
    for table, keys in config.SCHEMA.items():
        fields = {
            k: default(k, s)
            for k, s in keys.items()
            if isinstance(s, config.Key) and s.only in (None, "sphere")
        }
        if table == "component":
            fields["type"] = st.just("sphere")
        if table == "path":
            fields["strategy"] = st.sampled_from(["rings", "meridians"])
        if table == "scanner":  # (fraction of the stand-off the band reaches either side, as a width?)
            fields["standoff_mm"] = st.floats(
                50.0, 2000.0
            )  # its documented range (the band is drawn from it)
            fields["depth_of_field_mm"] = st.tuples(st.floats(0.01, 0.99), st.booleans())
        if table == "target":  # as a fraction of beta_max_deg
            fields["beta_min_deg"] = st.floats(0.0, 0.99)
        tables[table] = st.fixed_dictionaries(fields)
    return st.fixed_dictionaries(tables).map(_consistent)


def _consistent(data: dict) -> dict:
    """Turn the fractions drawn for the cross-field keys into values the cross checks accept."""
    scanner, target = data["scanner"], data["target"]
    (reach, as_width), standoff = scanner["depth_of_field_mm"], scanner["standoff_mm"]
    band = [standoff * (1 - reach), standoff * (1 + reach)]
    scanner["depth_of_field_mm"] = band[1] - band[0] if as_width else band
    scanner["dropout_incidence_deg"] = scanner["dropout_incidence_deg"] / 90.0 * scanner["max_incidence_deg"]
    scanner["cross_spacing_mm"] += 1.0  # crosses at the same place are no pattern
    target["beta_min_deg"] *= target["beta_max_deg"]
    return data


@settings(max_examples=150, deadline=None)
@given(data=scenario_values())
def test_scenario_files_round_trip_through_the_loader(data):
    try:
        resolved = config.validate(data)
        Scenario(resolved, ROOT, "round_trip").scanner()  # the scanner spec's own rules too
    except ScenarioError:
        assume(False)  # should not happen; many rejections fail hypothesis's health check
    assert config.parse(config.to_toml(resolved)) == resolved


# A fuzz of the loader: arbitrary TOML-shaped documents from the schema's own names plus noise.
NAMES = sorted({name for keys in config.SCHEMA.values() for name in keys} | set(config.SCHEMA))
leaf = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**63 - 1)
    | st.floats()
    | st.text(max_size=12)
    | st.sampled_from(["sphere", "mesh", "rings", "raster", "waypoints", "both", "mm", "parts/hub.stl"])
)
toml_values = st.recursive(
    leaf,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(NAMES), inner, max_size=4),
    max_leaves=12,
)
documents = st.dictionaries(st.sampled_from(NAMES) | st.text(max_size=6), toml_values, max_size=6)


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(document=documents)
def test_fuzz_validate_raises_only_scenario_errors(document):
    """Validation, then the scanner spec's own rules (checked when a scenario is loaded)."""
    try:
        Scenario(config.validate(document), ROOT, "fuzz").scanner()
    except ScenarioError as error:
        assert "\n" not in str(error)


@settings(max_examples=1500, deadline=None)
@given(text=st.text(max_size=200) | st.binary(max_size=200).map(lambda b: b.decode("latin-1")))
def test_fuzz_parse_raises_only_scenario_errors(text):
    try:
        Scenario(config.parse(text), ROOT, "fuzz").scanner()
    except ScenarioError as error:
        assert "\n" not in str(error)
    except tomllib.TOMLDecodeError:  # pragma: no cover - must not escape parse()
        raise
