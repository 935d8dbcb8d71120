"""The pass planner's scripts run on a small case: the comparison parts regenerate as committed,
and the comparison writes its table into a markdown file."""

from __future__ import annotations

from test_scripts import assert_regenerated, run_script


def test_make_comparison_parts_regenerates_the_committed_bracket(tmp_path):
    result = run_script(
        "make_comparison_parts.py", "--out", str(tmp_path), "--only", "bracket", "--no-decompose"
    )
    assert result.returncode == 0, result.stderr
    assert_regenerated(tmp_path / "bracket.stl", "bracket.stl")


def test_compare_planners_quick_writes_its_section(tmp_path):
    out = tmp_path / "BENCH.md"
    out.write_text("# Benchmarks\n\n## Pass planning\n\nold\n\n## Other\n\nkept\n")
    result = run_script(
        "compare_planners.py", "--quick", "--cases", "mesh_bracket", "--no-greedy", "--out", str(out)
    )
    assert result.returncode == 0, result.stderr
    text = out.read_text()
    assert "| mesh_bracket | raster |" in text and "| mesh_bracket | planned |" in text
    assert "old" not in text and "## Other\n\nkept" in text and "cores" in text
