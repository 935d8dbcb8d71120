"""Outputs that CI systems and people read: the JUnit XML of the checks (validated against a
JUnit schema), coverage.png (missed area drawn in the hole colour), report.md and cells.csv."""

from __future__ import annotations

import csv
import dataclasses
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import xmlschema
from helpers import ROOT, SCENARIOS
from PIL import Image

from allscan_sim import outputs, paths, picture, pipeline, report
from allscan_sim.cli import main
from allscan_sim.scenario import Scenario

SCHEMA = ROOT / "tests" / "data" / "junit.xsd"


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory) -> tuple[Path, int]:
    """The default scenario (passes) and the thesis's placement (fails) in one run, --junit."""
    out = tmp_path_factory.mktemp("runs")
    code = main(
        [
            "run",
            str(SCENARIOS / "default.toml"),
            str(SCENARIOS / "thesis_sphere.toml"),
            "--out",
            str(out),
            "--no-rrd",
            "--quiet",
            "--junit",
            str(out / "ci" / "junit.xml"),
        ]
    )
    return out, code


def test_junit_file_validates_and_names_every_check_and_failure(cli_runs):
    out, code = cli_runs
    assert code == 1  # thesis_sphere fails its checks
    path = out / "ci" / "junit.xml"
    xmlschema.XMLSchema(str(SCHEMA)).validate(str(path))  # raises with the reason if invalid
    root = ET.parse(path).getroot()
    assert root.tag == "testsuites"
    suites = {s.get("name"): s for s in root.findall("testsuite")}
    assert set(suites) == {"allscan.default", "allscan.thesis_sphere"}
    for name in ("default", "thesis_sphere"):
        document = json.loads((out / name / outputs.METRICS).read_text())
        suite = suites[f"allscan.{name}"]
        cases = suite.findall("testcase")
        assert [c.get("name") for c in cases] == [c["name"] for c in document["checks"]]
        assert {c.get("classname") for c in cases} == {f"allscan.{name}"}
        failed = [c["name"] for c in document["checks"] if not c["passed"]]
        assert [c.get("name") for c in cases if c.find("failure") is not None] == failed
        assert int(suite.get("tests")) == len(cases) and int(suite.get("failures")) == len(failed)
        props = {p.get("name"): p.get("value") for p in suite.iter("property")}
        assert float(props["coverage"]) == pytest.approx(document["metrics"]["coverage"], abs=1e-6)
        for check in document["checks"]:
            case = next(c for c in cases if c.get("name") == check["name"])
            assert check["name"] in case.findtext("system-out")
            if not check["passed"]:
                message = case.find("failure").get("message")
                assert message.startswith(f"{check['name']}: ")
                assert f"required {check['op']} {check['threshold']:g}" in message
    assert int(root.get("failures")) == sum(int(s.get("failures")) for s in suites.values()) > 0
    thesis = next(
        c for c in suites["allscan.thesis_sphere"].findall("testcase") if c.get("name") == "max_unreachable"
    )
    assert " > 0 (required <= 0)" in thesis.find("failure").get("message")


def test_every_run_writes_its_picture_report_and_cells(cli_runs):
    out, _ = cli_runs
    for name in ("default", "thesis_sphere"):
        folder = out / name
        document = json.loads((folder / outputs.METRICS).read_text())
        report = (folder / outputs.REPORT).read_text()
        assert "![Coverage" in report and f"]({outputs.PICTURE})" in report
        assert "| check | value | threshold | result |" in report
        for check in document["checks"]:
            assert f"| {check['name']} |" in report
        with Image.open(folder / outputs.PICTURE) as image:
            assert image.format == "PNG" and image.size[0] > 800
        rows = list(csv.DictReader((folder / outputs.CELLS).open()))
        assert len(rows) == document["metrics"]["cells"]
        area = np.array([float(r["area_mm2"]) for r in rows])
        fraction = np.array([float(r["sampled_fraction"]) for r in rows])
        assert area.sum() == pytest.approx(document["metrics"]["target_area_mm2"], rel=1e-6)
        assert (fraction @ area) / area.sum() == pytest.approx(document["metrics"]["coverage"], abs=2e-3)
        assert sum(int(r["covered"]) for r in rows) == document["metrics"]["cells_covered"]
        assert sum(int(r["qualified_points"]) for r in rows) <= document["metrics"]["qualified"]["points"]


def test_coverage_png_draws_the_missed_area_in_the_hole_colour(tmp_path):
    job = Scenario.load().build()
    wp = job.waypoints
    keep = wp.pass_index != 1  # the middle ring left out: a wide band unsampled
    waypoints = paths.Waypoints(wp.points[keep], wp.normals[keep], wp.travel[keep], wp.pass_index[keep])
    run = pipeline.run(dataclasses.replace(job, waypoints=waypoints))
    path = tmp_path / "coverage.png"
    picture.write_png(path, run)
    with Image.open(path) as image:
        view = picture.Raster.from_json(image.text[picture.METADATA_KEY])
        rgb = np.asarray(image.convert("RGB"))
    pixel = view.png_pixels(run.job.samples.points)
    colour = rgb[pixel[:, 1], pixel[:, 0]]
    hole = np.all(colour == picture.HOLE, axis=1)
    missed = ~run.sampled
    assert missed.sum() > 10_000
    assert hole[missed].mean() > 0.95  # all but where a circle, a label or a line is drawn over it
    assert hole[~missed].mean() < 0.002  # sampled area is never drawn as a hole (edges aside)


@pytest.mark.parametrize(
    ("fraction", "digits", "text"),
    [(1.0, 1, "100.0%"), (0.99996, 1, ">99.9%"), (0.99996, 2, ">99.99%"), (0.9994, 1, "99.9%"),
     (0.0, 1, "0.0%"), (1e-5, 1, "<0.1%"), (0.5, 2, "50.00%")],
)  # fmt: skip
def test_a_share_reads_100_or_0_percent_only_when_it_is(fraction, digits, text):
    assert report.share(fraction, digits) == text
