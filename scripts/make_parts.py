"""Generate the example mesh parts in scenarios/parts/ (committed; rerun to regenerate).

    python scripts/make_parts.py [--out scenarios/parts]

hub.stl: a turned hub (mm), revolved from its half profile: a base flange, a conical shoulder,
a boss and a blind bore, so that a scan meets slopes, steps and a concave pocket.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent.parent / "scenarios" / "parts"
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    mesh = hub()
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    path = args.out / "hub.stl"
    mesh.export(path)
    print(f"wrote {path}: {len(mesh.faces)} faces, {mesh.extents.round(1).tolist()} mm, watertight")
    return 0


if __name__ == "__main__":
    sys.exit(main())
