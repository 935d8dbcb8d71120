"""The fast ray casting gives the points of casting every ray against the whole cell, bit for bit.

``allscan_sim.raycast`` intersects a sphere part analytically (MuJoCo's arithmetic), a mesh part
with Embree, and asks MuJoCo only for the rays an occluder's bounding volume can reach
(``occluders``); ``tests/reference_raycast.py`` keeps the code before that, which casts every
laser and witness ray against everything. Both scan the same frames here: a sphere (the default
scanner and the 750-class preset, which sees the floor), the hub mesh and the concave pan (the
scanner inside its hull), every field equal.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from helpers import SCENARIOS
from reference_raycast import ReferenceCaster

from allscan_sim import pipeline
from allscan_sim.occluders import Occluders
from allscan_sim.raycast import RayCaster
from allscan_sim.scenario import Scenario
from allscan_sim.workcell import GROUP_PART

CASES = {
    "sphere, metrascan_r": (None, {}, 60),
    "sphere, metrascan_750": (None, {"scanner.model": "metrascan_750"}, 6),
    "sphere, 750 rings down to the floor": (
        None,
        {"scanner.model": "metrascan_750", "target.beta_max_deg": 85.0, "path.beta_max_deg": 80.0},
        6,
    ),
    "hub mesh": ("mesh_hub.toml", {}, 60),
    "concave pan mesh": ("mesh_pan.toml", {}, 60),
}


def planned(name: str | None, values: dict):
    scenario = Scenario.load(None if name is None else SCENARIOS / name).with_values(values)
    return pipeline.plan(scenario.build())


@pytest.mark.parametrize("case", list(CASES))
def test_the_fast_cast_gives_the_reference_points(case):
    name, values, count = CASES[case]
    plan = planned(name, values)
    cell, trajectory, scanner = plan.workcell, plan.trajectory, plan.job.scanner
    frames = np.flatnonzero(trajectory.scanning & trajectory.reachable)
    frames = frames[np.linspace(0, len(frames) - 1, count).astype(int)]
    fast, reference = RayCaster(cell, scanner), ReferenceCaster(cell, scanner)
    assert (fast.part_sphere is not None) == (name is None)
    points = 0
    for f in frames:
        cell.set_joints(trajectory.q[f])
        ours, theirs = fast.scan(int(f)), reference.scan(int(f))
        for field in ("points", "normals", "incidence", "standoff_error", "faces", "rejected"):
            np.testing.assert_array_equal(getattr(ours, field), getattr(theirs, field), err_msg=field)
        np.testing.assert_array_equal(ours.hits, theirs.hits)
        points += len(ours.points)
    assert points > 1000
    assert fast.rays_cast == reference.rays_cast


def test_the_occluder_bounds_flag_every_segment_mujoco_finds_a_hit_on():
    """Random segments from around the scanner: each one that ``mj_multiRay`` hits within its
    length on a geom other than the part is flagged (the bounds are conservative)."""
    plan = planned(None, {})
    cell, scanner = plan.workcell, plan.job.scanner
    caster = RayCaster(cell, scanner)
    occluders = Occluders(cell, caster.geomgroup)
    rng = np.random.default_rng(3)
    found = 0
    for q in plan.trajectory.q[:: max(1, len(plan.trajectory.q) // 20)]:
        cell.set_joints(q)
        origin = cell.site_pose("scanner")[:3, 3] + rng.normal(scale=0.2, size=3)
        ends = origin + rng.normal(scale=1.0, size=(4000, 3))
        offset = ends - origin
        length = np.linalg.norm(offset, axis=1)
        directions = offset / length[:, None]
        n = len(ends)
        geomid, dist, normal = np.empty(n, np.int32), np.empty(n), np.empty(3 * n)
        mujoco.mj_multiRay(
            cell.model, cell.data, origin, directions.ravel(), caster.other_group, 1, cell.scanner_body,
            geomid, dist, normal, n, mujoco.mjMAXVAL,
        )  # fmt: skip
        blocked = (dist >= 0) & (dist <= length)
        assert not np.any(cell.model.geom_group[geomid[blocked]] == GROUP_PART)
        flagged = occluders.blocking(origin, ends)
        assert np.all(flagged[blocked])
        found += int(blocked.sum())
    assert found > 1000  # the floor and the robot's links were in the way of many
