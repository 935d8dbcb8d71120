"""Every script in scripts/ runs once on a small case."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


def run_script(name: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPTS / name), *args], capture_output=True, text=True, timeout=600, check=False
    )


def test_render_cell_writes_a_picture_of_the_robot(tmp_path):
    out = tmp_path / "cell.png"
    result = run_script("render_cell.py", "--out", str(out), "--width", "320", "--height", "240")
    assert result.returncode == 0, result.stderr
    image = np.asarray(Image.open(out))
    assert image.shape == (240, 320, 3)
    yellow = (image[..., 0] > 180) & (image[..., 1] > 130) & (image[..., 2] < 80)
    assert yellow.mean() > 0.01  # the FANUC-yellow robot is in the picture


def test_render_cell_rejects_an_unknown_keyframe(tmp_path):
    result = run_script("render_cell.py", "--out", str(tmp_path / "x.png"), "--keyframe", "nope")
    assert result.returncode == 2
    assert "--keyframe 'nope' not found; valid choices: home, beam_down" in result.stderr
    assert not (tmp_path / "x.png").exists()


def test_bench_quick_runs_and_writes_markdown(tmp_path):
    out = tmp_path / "BENCH.md"
    result = run_script("bench.py", "--quick", "--out", str(out))
    assert result.returncode == 0, result.stderr
    text = out.read_text()
    assert "## Kinematics" in text and "py-opw-kinematics" in text and "cores usable" in text


def assert_regenerated(fresh_path: Path, name: str) -> None:
    """The mesh a script wrote at ``fresh_path`` is the committed ``scenarios/parts/<name>``:
    watertight, the same faces, vertices within 1e-4 of its units (STL keeps float32)."""
    import trimesh

    fresh = trimesh.load(fresh_path)
    committed = trimesh.load(SCRIPTS.parent / "scenarios" / "parts" / name)
    assert fresh.is_watertight
    np.testing.assert_allclose(fresh.vertices, committed.vertices, atol=1e-4)
    np.testing.assert_array_equal(fresh.faces, committed.faces)


def test_make_parts_regenerates_the_committed_hub(tmp_path):
    result = run_script("make_parts.py", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert_regenerated(tmp_path / "hub.stl", "hub.stl")


def test_make_scene_regenerates_the_committed_scene(tmp_path):
    """models/scene.xml is what scripts/make_scene.py writes (test_models: it is the default cell)."""
    out = tmp_path / "scene.xml"
    result = run_script("make_scene.py", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_text() == (SCRIPTS.parent / "models" / "scene.xml").read_text()


def test_bench_study_quick_runs_every_section(tmp_path):
    out = tmp_path / "BENCH.md"
    out.write_text("# Benchmarks\n\n## Profiling findings\n")
    result = run_script("bench_study.py", "--quick", "--out", str(out))
    assert result.returncode == 0, result.stderr
    text = out.read_text()
    for heading in (
        "## Studies",
        "### 2-D sweep",
        "### Work window",
        "### Per-point overhead",
        "### Scaling",
    ):
        assert heading in text
    assert text.index("## Studies") < text.index("## Profiling findings")


def test_calibrate_reports_the_spacing_and_probing_figures():
    result = run_script("calibrate.py", "coarse", "--seeds", "3", "--probing", "1")
    assert result.returncode == 0, result.stderr
    assert "worst |SD| per mm of tracker error over 3 seeds" in result.stdout
    assert "seed 1: P_F" in result.stdout
