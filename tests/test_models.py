"""The shipped MJCF models: compile cleanly, match the DH model, carry the documented names."""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest
from conftest import random_joints, rotation_angle

from allscan_sim import cell, kinematics


def test_every_shipped_model_compiles_without_warnings(capfd):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = mujoco.MjModel.from_xml_path(str(cell.scene_path()))
        robot = mujoco.MjModel.from_xml_path(str(cell.models_dir() / "s430iw.xml"))
    for m in (model, robot):
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        assert all(w.number == 0 for w in data.warning)
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err


def test_sites_equal_dh_forward_kinematics(rng):
    c = cell.Cell.default()
    q = random_joints(rng, 200)
    worst_position = worst_angle = 0.0
    for qi in q:
        c.set_joints(qi)
        for frame in kinematics.FRAMES:
            expected = kinematics.fk(qi, frame)
            got = c.site_pose(frame)
            worst_position = max(worst_position, np.linalg.norm(got[:3, 3] - expected[:3, 3]))
            worst_angle = max(worst_angle, rotation_angle(got[:3, :3], expected[:3, :3]))
    assert worst_position < 1e-9
    assert worst_angle < 1e-9


def test_joint_ranges_are_the_limits_table():
    model = cell.Cell.default().model
    for i, name in enumerate(cell.JOINT_NAMES):
        joint = model.joint(name)
        assert joint.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(
            model.jnt_range[joint.id], [kinematics.LIMITS.lower[i], kinematics.LIMITS.upper[i]], atol=1e-12
        )


@pytest.mark.parametrize("key", ["home", "beam_down"])
def test_keyframes_are_collision_free(key):
    c = cell.Cell.default()
    mujoco.mj_resetDataKeyframe(c.model, c.data, c.model.key(key).id)
    mujoco.mj_forward(c.model, c.data)
    assert c.data.ncon == 0
    if key == "home":
        np.testing.assert_allclose(c.site_pose("beam")[:3, 3], [2.6136, 0.0, 2.065], atol=1e-12)


def test_names_groups_and_classes():
    c = cell.Cell.default()
    m = c.model
    for site in cell.SITES:
        assert m.site(site).id >= 0
    assert m.geom(cell.PART).group[0] == cell.GROUP_PART
    np.testing.assert_allclose(m.geom(cell.PART).size[0], 0.6358)
    np.testing.assert_allclose(m.body(cell.PART).pos, [1.8, 0.0, 0.0])
    groups = m.geom_group
    visual = groups == cell.GROUP_VISUAL
    collision = groups == cell.GROUP_COLLISION
    assert visual.any() and collision.any()
    assert np.all(m.geom_contype[visual] == 0) and np.all(m.geom_conaffinity[visual] == 0)
    assert np.all(m.geom_contype[collision] == 1)
    # Every moving body (links, scanner) has collision geometry.
    for body in [*(f"link{i}" for i in range(1, 7)), cell.SCANNER_BODY]:
        bid = m.body(body).id
        assert np.any(collision & (m.geom_bodyid == bid)), body


def test_scanner_sites_along_the_approach_axis():
    c = cell.Cell.default()
    c.set_joints(np.zeros(6))
    flange = c.site_pose("flange")
    approach = flange[:3, 2]
    for site, distance in [("scanner", 0.3936), ("emitter", 0.3936), ("beam", 0.7936)]:
        np.testing.assert_allclose(c.site_pose(site)[:3, 3], flange[:3, 3] + distance * approach, atol=1e-12)
    left, right = c.site_pose("camera_left")[:3, 3], c.site_pose("camera_right")[:3, 3]
    np.testing.assert_allclose(np.linalg.norm(left - right), 0.32, atol=1e-12)
    np.testing.assert_allclose(np.dot(left - right, approach), 0.0, atol=1e-12)
