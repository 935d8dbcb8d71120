"""The MuJoCo scanning cell: loads ``models/scene.xml`` and exposes its names and poses.

Models are composed with MuJoCo's own ``mujoco.MjSpec`` (loaded from the shipped MJCF, edited
in place, compiled). dm_control.mjcf was evaluated first: it cannot parse MJCF elements newer
than its schema (e.g. ``<model>``/``<attach>``), and mjSpec is maintained with the compiler
itself and takes meshes straight from numpy arrays, so it is the one used here.
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .errors import ModelError
from .kinematics import tool_offset
from .surfaces import MeshSurface, Sphere

JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 7))
SCANNER_BODY = "metrascan_r"
PART = "part"  # body, site and (for primitives) geom name of the part
# Site names: the same strings name the frames in kinematics and the Rerun entities.
CAMERA_SITES = ("camera_left", "camera_right")
SITES = ("base", "flange", "scanner", "beam", "emitter", *CAMERA_SITES, "part")
# Geom groups (scene.xml): rays and coverage address the part by its group.
GROUP_FLOOR, GROUP_PART, GROUP_VISUAL, GROUP_COLLISION, GROUP_SITES = 0, 1, 2, 3, 4


def models_dir() -> Path:
    """Directory of the shipped MJCF files (``models/`` of the repository)."""
    return Path(str(importlib.resources.files("allscan_sim.models")))


def scene_path() -> Path:
    """Path of ``scene.xml``: robot + scanner + floor + lights + the thesis sphere."""
    return models_dir() / "scene.xml"


def load_scene_spec(path: Path | None = None) -> mujoco.MjSpec:
    """The cell as an editable ``MjSpec`` (from ``scene.xml`` unless ``path`` is given)."""
    path = scene_path() if path is None else Path(path)
    try:
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:  # MuJoCo reports parse errors as ValueError
        raise ModelError(f"{path}: {exc}".replace("\n", " ")) from exc


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile ``spec``; a compiler error becomes a one-line :class:`ModelError`."""
    try:
        return spec.compile()
    except ValueError as exc:
        raise ModelError(f"MJCF compile error: {exc}".replace("\n", " ")) from exc


def set_part(spec: mujoco.MjSpec, part: Sphere | MeshSurface) -> None:
    """Replace the part of ``spec`` by ``part`` (a primitive sphere or a mesh, world frame)."""
    body, geom = spec.body(PART), spec.geom(PART)
    if isinstance(part, Sphere):
        body.pos = part.center
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [part.radius, 0.0, 0.0]
        return
    body.pos = [0.0, 0.0, 0.0]
    spec.add_mesh(
        name=PART,
        uservert=np.asarray(part.mesh.vertices, dtype=np.float32).ravel().tolist(),
        userface=np.asarray(part.mesh.faces, dtype=np.int32).ravel().tolist(),
    )
    geom.type = mujoco.mjtGeom.mjGEOM_MESH
    geom.meshname = PART


def set_scanner_sites(spec: mujoco.MjSpec, *, standoff: float, camera_offsets: np.ndarray) -> None:
    """Move the ``beam`` site to ``standoff`` (m) beyond the scanner reference and the camera
    sites to ``camera_offsets`` ((2, 3) m, scanner frame, relative to the scanner reference)."""
    spec.site("beam").pos = [0.0, 0.0, tool_offset("beam", standoff=standoff)]
    for name, offset in zip(CAMERA_SITES, camera_offsets, strict=True):
        spec.site(name).pos = np.asarray(offset) + [0.0, 0.0, tool_offset("scanner")]


@dataclass
class Cell:
    """A compiled cell: model, data and the ids the simulation needs."""

    model: mujoco.MjModel
    data: mujoco.MjData

    @classmethod
    def from_spec(cls, spec: mujoco.MjSpec) -> Cell:
        model = compile_spec(spec)
        return cls(model, mujoco.MjData(model))

    @classmethod
    def with_part(cls, part: Sphere | MeshSurface, *, standoff: float, camera_offsets: np.ndarray) -> Cell:
        """The shipped cell with ``part`` in place of the sphere and the scanner's sites moved."""
        spec = load_scene_spec()
        set_part(spec, part)
        set_scanner_sites(spec, standoff=standoff, camera_offsets=camera_offsets)
        cell = cls.from_spec(spec)
        cell.part_surface = part
        return cell

    @classmethod
    def default(cls) -> Cell:
        """The cell of ``scene.xml`` as shipped."""
        return cls.from_spec(load_scene_spec())

    def __post_init__(self) -> None:
        self.part_surface: Sphere | MeshSurface | None = None  # set by with_part
        self.qpos_adr = np.array([self.model.joint(n).qposadr[0] for n in JOINT_NAMES])
        self.scanner_body = self.model.body(SCANNER_BODY).id

    def set_joints(self, q) -> None:
        """Set the six joint angles (rad, DH convention) and update the kinematics."""
        self.data.qpos[self.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)

    def site_pose(self, name: str) -> np.ndarray:
        """``world_from_site`` (4, 4) at the current kinematics."""
        site = self.data.site(name)
        pose = np.eye(4)
        pose[:3, :3] = site.xmat.reshape(3, 3)
        pose[:3, 3] = site.xpos
        return pose
