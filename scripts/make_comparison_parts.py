"""Generate the planner comparison's mesh parts in scenarios/parts/ (committed; rerun to regenerate).

    python scripts/make_comparison_parts.py [--out scenarios/parts] [--no-decompose] [--only NAME ...]

All in mm, standing on the floor (z = 0), centred on the part origin in x and y:

- bracket.stl: a machined bracket: a 400 x 300 x 100 base with a 240 x 160 pocket 60 deep, an
  upright web at its far end (250 tall) and a 45 degree gusset between them;
- panel.stl: a door-like panel: an 800 x 500 crowned skin (30 mm crown) with a 60 mm flange
  standing up along its edge (20 mm thick), the kind of part a body shop scans;
- blade.stl: a turbine-blade-like twisted airfoil (NACA 4412 section, 160 mm chord, 500 mm span,
  35 degrees of twist) cantilevered from a root block, lying along y;
- pebble.stl: an organic, convex egg-shaped pebble (600 x 423 x 220) of 99 372 faces, the
  part that times the planner on a large mesh (convex: it collides through its hull, no CoACD).

The hub (scripts/make_parts.py) is the fourth industrial part. Each concave part also gets its
convex decomposition (``<part>.coacd.npz``, ``allscan_sim.decompose``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh
from make_parts import write_part


def _box(extents, center) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))


def bracket() -> trimesh.Trimesh:
    """The bracket (see the module docstring): booleans of boxes and a prism (manifold3d)."""
    base = _box([400.0, 300.0, 100.0], [0.0, 0.0, 50.0])
    pocket = _box([240.0, 160.0, 61.0], [-30.0, 0.0, 100.0 - 30.0 + 0.5])
    web = _box([30.0, 300.0, 250.0], [185.0, 0.0, 125.0])
    # Gusset: a right prism in x-z (legs 80 mm), along y over the middle 100 mm.
    corners = np.array([[170.0, 100.0], [90.0, 100.0], [170.0, 180.0]])
    gusset = trimesh.convex.convex_hull(np.array([[x, y, z] for x, z in corners for y in (-50.0, 50.0)]))
    mesh = trimesh.boolean.union([base.difference(pocket), web, gusset])
    mesh.fix_normals()
    return mesh


def _heightfield(x: np.ndarray, y: np.ndarray, top: np.ndarray) -> trimesh.Trimesh:
    """A closed solid over the grid ``x`` (nx,) by ``y`` (ny,): flat bottom at z = 0, top z (nx, ny)."""
    nx, ny = len(x), len(y)
    xx, yy = np.meshgrid(x, y, indexing="ij")
    upper = np.c_[xx.ravel(), yy.ravel(), top.ravel()]
    lower = np.c_[xx.ravel(), yy.ravel(), np.zeros(nx * ny)]
    vertices = np.vstack([upper, lower])
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = [np.c_[a, b, c], np.c_[a, c, d]]  # top, counter-clockwise from above
    off = nx * ny
    faces += [np.c_[a + off, c + off, b + off], np.c_[a + off, d + off, c + off]]  # bottom
    ring = np.concatenate([idx[:, 0], idx[-1, 1:], idx[-2::-1, -1], idx[0, -2:0:-1]])  # boundary loop
    nxt = np.roll(ring, -1)
    faces += [np.c_[ring, ring + off, nxt], np.c_[nxt, ring + off, nxt + off]]
    mesh = trimesh.Trimesh(vertices, np.vstack(faces), process=True)
    mesh.fix_normals()
    return mesh


def panel() -> trimesh.Trimesh:
    """The door-like panel (see the module docstring)."""
    x = np.linspace(-400.0, 400.0, 81)
    y = np.linspace(-250.0, 250.0, 51)
    xx, yy = np.meshgrid(x, y, indexing="ij")
    top = 50.0 + 30.0 * (1.0 - (xx / 400.0) ** 2) * (1.0 - 0.5 * (yy / 250.0) ** 2)
    skin = _heightfield(x, y, top)
    # The flange: a 20 mm wall standing 60 mm above the skin's edge (z 50 .. 110).
    walls = [
        _box([800.0, 20.0, 110.0], [0.0, 240.0, 55.0]),
        _box([800.0, 20.0, 110.0], [0.0, -240.0, 55.0]),
        _box([20.0, 500.0, 110.0], [390.0, 0.0, 55.0]),
        _box([20.0, 500.0, 110.0], [-390.0, 0.0, 55.0]),
    ]
    mesh = trimesh.boolean.union([skin, *walls])
    mesh.fix_normals()
    return mesh


def _naca4412(points: int) -> np.ndarray:
    """A closed NACA 4412 section (2 * points - 2, 2), unit chord, leading edge at 0."""
    m, p, t = 0.04, 0.4, 0.12
    beta = np.linspace(0.0, np.pi, points)
    x = 0.5 * (1.0 - np.cos(beta))
    yt = 5 * t * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1036 * x**4)
    yc = np.where(x < p, m / p**2 * (2 * p * x - x**2), m / (1 - p) ** 2 * (1 - 2 * p + 2 * p * x - x**2))
    dyc = np.where(x < p, 2 * m / p**2 * (p - x), 2 * m / (1 - p) ** 2 * (p - x))
    theta = np.arctan(dyc)
    upper = np.c_[x - yt * np.sin(theta), yc + yt * np.cos(theta)]
    lower = np.c_[x + yt * np.sin(theta), yc - yt * np.cos(theta)]
    return np.vstack([upper[::-1], lower[1:-1]])  # trailing edge, over the top, back underneath


def blade(sections: int = 60, points: int = 60) -> trimesh.Trimesh:
    """The twisted airfoil on its root block (see the module docstring)."""
    section = (_naca4412(points) - [0.35, 0.0]) * 160.0  # chord 160 mm, twisted about 35 % chord
    span = np.linspace(-200.0, 300.0, sections)  # y
    twist = np.radians(np.linspace(0.0, 35.0, sections))
    rings = []
    for y, a in zip(span, twist, strict=True):
        c, s = np.cos(a), np.sin(a)
        u, w = section[:, 0] * c - section[:, 1] * s, section[:, 0] * s + section[:, 1] * c
        rings.append(np.c_[u, np.full(len(u), y), 150.0 + w])
    n = len(section)
    vertices = np.vstack(rings + [[[0.0, span[0], 150.0]], [[0.0, span[-1], 150.0]]])
    faces = []
    for k in range(sections - 1):
        i = k * n + np.arange(n)
        j = (k + 1) * n + np.arange(n)
        faces += [np.c_[i, np.roll(i, -1), j], np.c_[np.roll(i, -1), np.roll(j, -1), j]]
    first, last = len(vertices) - 2, len(vertices) - 1
    ring0, ring1 = np.arange(n), (sections - 1) * n + np.arange(n)
    faces += [
        np.c_[np.full(n, first), np.roll(ring0, -1), ring0],
        np.c_[np.full(n, last), ring1, np.roll(ring1, -1)],
    ]
    airfoil = trimesh.Trimesh(vertices, np.vstack(faces), process=True)
    airfoil.fix_normals()
    root = _box([220.0, 80.0, 200.0], [0.0, -240.0, 100.0])
    mesh = trimesh.boolean.union([airfoil, root])
    mesh.fix_normals()
    return mesh


def _cube_sphere(n: int) -> trimesh.Trimesh:
    """A unit sphere from the six faces of a cube, each an n x n grid (12 n² faces; no poles, so
    at most six faces meet at a vertex)."""
    t = np.linspace(-1.0, 1.0, n + 1)
    uu, vv = np.meshgrid(t, t, indexing="ij")
    grid = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = grid[:-1, :-1].ravel(), grid[1:, :-1].ravel(), grid[1:, 1:].ravel(), grid[:-1, 1:].ravel()
    vertices, faces = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            p = np.empty(((n + 1) ** 2, 3))
            p[:, axis] = sign
            p[:, (axis + 1) % 3], p[:, (axis + 2) % 3] = uu.ravel(), vv.ravel()
            offset = sum(len(v) for v in vertices)
            quads = np.c_[a, b, c, a, c, d].reshape(-1, 3) + offset
            faces.append(quads if sign > 0 else quads[:, ::-1])
            vertices.append(p)
    points = np.vstack(vertices)
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    mesh = trimesh.Trimesh(points, np.vstack(faces), process=True)
    mesh.fix_normals()
    return mesh


def pebble(n: int = 91) -> trimesh.Trimesh:
    """The convex egg-shaped pebble (see the module docstring), 99 372 faces."""
    v = _cube_sphere(n)
    egg = 1.0 + 0.12 * v.vertices[:, 0]  # wider at +x: an egg's taper, still convex
    x, y, z = v.vertices.T
    mesh = trimesh.Trimesh(np.c_[300.0 * x, 210.0 * y * egg, 110.0 * (z + 1.0)], v.faces, process=True)
    mesh.fix_normals()
    return mesh


PARTS = {"bracket": bracket, "panel": panel, "blade": blade, "pebble": pebble}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent.parent / "scenarios" / "parts"
    )
    parser.add_argument("--no-decompose", action="store_true", help="skip the convex decompositions")
    parser.add_argument("--only", nargs="+", choices=tuple(PARTS), help="make only these parts")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.only or PARTS:
        mesh = PARTS[name]()
        if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
            print(f"make_comparison_parts: error: {name} is not a closed solid", file=sys.stderr)
            return 1
        write_part(mesh, args.out / f"{name}.stl", decompose_it=not args.no_decompose)
    return 0


if __name__ == "__main__":
    sys.exit(main())
