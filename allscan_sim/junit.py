"""The checks of one or more runs as JUnit XML (``allscan run --junit FILE``), the report format
that GitLab, Jenkins and GitHub test reporters display.

One ``<testsuite>`` per scenario (``allscan.<scenario>``) inside ``<testsuites>``; one
``<testcase>`` per check (classname ``allscan.<scenario>``, name the check's name), with a
``<failure>`` whose message says the value, the comparison and the threshold where the check
failed, and the value in ``<system-out>`` either way. The suite's ``<properties>`` carry the
headline metrics (coverage, largest hole, points, deviation). Python's own XML writer escapes
every text.
"""

from __future__ import annotations

import datetime
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

from .checks import CheckResult
from .metrics import Metrics
from .pipeline import Run
from .report import check_value


@dataclass(frozen=True)
class Suite:
    """What the JUnit file says about one run (plain data: it crosses process boundaries)."""

    name: str
    checks: tuple[CheckResult, ...]
    metrics: Metrics
    seconds: float

    @classmethod
    def of(cls, run: Run) -> Suite:
        seconds = float(run.metrics.wall_time_s.get("total", 0.0)) + run.metrics_seconds
        return cls(run.job.name, run.checks, run.metrics, seconds)


def _failure_message(check: CheckResult) -> str:
    opposite = {">=": "<", "<=": ">"}[check.op]
    shown = check_value(check).replace(check.op, opposite, 1)
    return f"{check.name}: {shown} (required {check.op} {check.threshold:g})"


def _properties(m: Metrics) -> dict[str, str]:
    props = {
        "coverage": f"{m.coverage:.6f}",
        "target_area_mm2": f"{m.target_area_mm2:.1f}",
        "max_gap_mm": f"{m.coverage_samples.max_gap_mm:g}",
        "holes": str(m.holes.count),
        "largest_hole_mm2": f"{m.holes.largest_mm2:.1f}",
        "points": str(m.points),
        "qualified_points": str(m.qualified.points),
    }
    if m.deviation.points:
        props["deviation_sigma_mm"] = f"{m.deviation.sigma_mm:.6f}"
        props["deviation_within_tolerance"] = f"{m.deviation.within_tolerance:.6f}"
    return props


def document(suites: Sequence[Suite], *, timestamp: datetime.datetime | None = None) -> bytes:
    """The JUnit XML of the checks of ``suites`` (UTF-8, with an XML declaration)."""
    stamp = (timestamp or datetime.datetime.now(datetime.UTC)).replace(microsecond=0).isoformat()
    root = ET.Element("testsuites", name="allscan")
    total = failed = 0
    seconds = 0.0
    for run in suites:
        name = f"allscan.{run.name}"
        time_s = run.seconds
        fails = sum(not c.passed for c in run.checks)
        suite = ET.SubElement(
            root,
            "testsuite",
            name=name,
            tests=str(len(run.checks)),
            failures=str(fails),
            errors="0",
            skipped="0",
            time=f"{time_s:.3f}",
            timestamp=stamp,
        )
        props = ET.SubElement(suite, "properties")
        for key, value in _properties(run.metrics).items():
            ET.SubElement(props, "property", name=key, value=value)
        for check in run.checks:
            case = ET.SubElement(suite, "testcase", classname=name, name=check.name, time="0")
            if not check.passed:
                failure = ET.SubElement(case, "failure", type="CheckFailed", message=_failure_message(check))
                failure.text = f"{check.name}: value {check.value!r}, required {check.op} {check.threshold!r}"
            out = ET.SubElement(case, "system-out")
            out.text = f"{check.name}: {check_value(check)} ({'passed' if check.passed else 'failed'})"
        total += len(run.checks)
        failed += fails
        seconds += time_s
    root.set("tests", str(total))
    root.set("failures", str(failed))
    root.set("errors", "0")
    root.set("time", f"{seconds:.3f}")
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"
