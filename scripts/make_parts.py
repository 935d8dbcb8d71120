"""Generate the example mesh parts in scenarios/parts/ (committed; rerun to regenerate).

    python scripts/make_parts.py [--out scenarios/parts]

hub.stl: a turned hub (mm), revolved from its half profile: a base flange, a conical shoulder,
a boss and a blind bore, so that a scan meets slopes, steps and a concave pocket.
pan.stl: a deep round pan (mm): a 1.5 m dish whose pocket (1.4 m across, 500 mm deep) is deeper
than the scanner's stand-off, so that scanning its floor puts the scanner inside the pocket,
inside the part's convex hull but clear of the part.

Each concave part also gets its convex decomposition (``<part>.coacd.npz``, CoACD, keyed by the
file's hash: ``allscan_sim.decompose``), so that runs on the shipped parts need not compute it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

from allscan_sim import decompose

# Half profile (radius, height) in mm, from the axis at the bottom round to the axis at the top.
HUB_PROFILE_MM = [
    (0.0, 0.0),
    (300.0, 0.0),
    (300.0, 40.0),
    (280.0, 50.0),
    (180.0, 70.0),
    (150.0, 100.0),
    (150.0, 220.0),
    (135.0, 240.0),
    (70.0, 240.0),
    (60.0, 230.0),
    (60.0, 170.0),
    (0.0, 170.0),
]


def hub(sections: int = 128) -> trimesh.Trimesh:
    """The hub as a closed triangle mesh in mm, axis = +z, base at z = 0."""
    mesh = trimesh.creation.revolve(np.array(HUB_PROFILE_MM), sections=sections)
    mesh.fix_normals()
    return mesh


# Half profile of the pan (radius, height) in mm: floor 50 mm, wall 50 mm, 550 mm tall.
PAN_PROFILE_MM = [(0.0, 0.0), (750.0, 0.0), (750.0, 550.0), (700.0, 550.0), (700.0, 50.0), (0.0, 50.0)]


def pan(sections: int = 96) -> trimesh.Trimesh:
    """The pan as a closed triangle mesh in mm, axis = +z, base at z = 0."""
    mesh = trimesh.creation.revolve(np.array(PAN_PROFILE_MM), sections=sections)
    mesh.fix_normals()
    return mesh


def write_part(mesh: trimesh.Trimesh, path: Path, *, decompose_it: bool) -> None:
    """Write ``mesh`` (mm) to the STL ``path`` and, with ``decompose_it`` and unless it is convex,
    its convex pieces to the sidecar allscan_sim reads (``decompose``)."""
    mesh.export(path)
    print(f"wrote {path}: {len(mesh.faces)} faces, {mesh.extents.round(1).tolist()} mm, watertight")
    if not decompose_it:
        return
    loaded = trimesh.load_mesh(path, process=True)  # as allscan_sim reads it
    loaded.fix_normals()
    if decompose.is_convex(loaded.vertices, loaded.faces):
        print(f"{path.stem}: convex, no decomposition")
        return
    start = time.perf_counter()
    pieces = decompose.compute(np.asarray(loaded.vertices), np.asarray(loaded.faces))
    decompose.save(decompose.sidecar(path), pieces, decompose.key(path))
    seconds = time.perf_counter() - start
    print(f"wrote {decompose.sidecar(path)}: {len(pieces)} convex pieces ({seconds:.0f} s)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent.parent / "scenarios" / "parts"
    )
    parser.add_argument("--no-decompose", action="store_true", help="skip the convex decompositions")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, make in (("hub", hub), ("pan", pan)):
        mesh = make()
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
        write_part(mesh, args.out / f"{name}.stl", decompose_it=not args.no_decompose)
    return 0


if __name__ == "__main__":
    sys.exit(main())
