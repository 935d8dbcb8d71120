"""Shared test helpers."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering

import numpy as np
import pytest

from allscan_sim import kinematics


def rotation_angle(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Angle (rad) of r1^T r2 for (..., 3, 3) rotations, robust near 0 (atan2, not arccos)."""
    delta = np.swapaxes(r1, -1, -2) @ r2
    axis = np.stack(
        [
            delta[..., 2, 1] - delta[..., 1, 2],
            delta[..., 0, 2] - delta[..., 2, 0],
            delta[..., 1, 0] - delta[..., 0, 1],
        ],
        axis=-1,
    )
    sin = 0.5 * np.linalg.norm(axis, axis=-1)
    cos = 0.5 * (np.trace(delta, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(sin, cos)


def random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    """n joint vectors (n, 6) uniform within the joint limits."""
    return rng.uniform(kinematics.LIMITS.lower, kinematics.LIMITS.upper, size=(n, 6))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20161)
