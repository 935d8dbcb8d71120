"""The one formatter of a run's metrics and checks: the CLI summary (text) and the recording's
metrics document (markdown) are two layouts of the same lines; likewise the acceptance test's
table."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from .acceptance import AcceptanceResult
from .checks import CheckResult
from .metrics import HoleEntry
from .pipeline import Plan, Run
from .planning import WaypointStatus

UNREACHABLE_SHOWN = 5  # unreachable waypoints listed in the summary (all are in metrics.json)


def share(fraction: float, digits: int) -> str:
    """``fraction`` as a percentage with ``digits`` decimals that never reads 100 % (or 0 %)
    unless it is: 0.99996 is ">99.9%" to one decimal, not "100.0%"."""
    text = f"{fraction:.{digits}%}"
    step = 10.0**-digits
    if fraction < 1.0 and float(text[:-1]) >= 100.0:
        return f">{100.0 - step:.{digits}f}%"
    if fraction > 0.0 and float(text[:-1]) <= 0.0:
        return f"<{step:.{digits}f}%"
    return text


def _number(x: float) -> str:
    return f"{x:,}" if isinstance(x, int) else f"{x:.4g}"


def check_value(check: CheckResult) -> str:
    return f"{_number(check.value)} {check.op} {_number(check.threshold)}"


def _coverage(run: Run) -> str:
    m = run.metrics
    return f"coverage {share(m.coverage, 1)} of {m.target_area_mm2 / 1e6:.3f} m²"


def _gap(run: Run) -> str:
    return f"within {run.metrics.coverage_samples.max_gap_mm:g} mm of a qualified point"


def _qualified(run: Run) -> str:
    q, m = run.metrics.qualified, run.metrics
    limits = {
        "sigma": f"sigma > {q.max_sigma_mm:g} mm",
        "incidence": f"incidence > {q.max_incidence_deg:g}°",
        "depth_of_field": f"depth offset > {q.max_depth_offset:g}",
    }
    excluded = ", ".join(f"{n:,} {limits[k]}" for k, n in q.excluded.items())
    return f"{q.points:,} of {m.points:,} points qualified; excluded: {excluded}"


def _where(label: Mapping) -> str:
    if "alpha_deg" in label:
        return f"alpha {label['alpha_deg']}°, beta {label['beta_deg']}°"
    return f"at {label['position_mm']} mm"


def _hole(hole: HoleEntry) -> str:
    near = ", ".join(str(w.waypoint) for w in hole.nearest_waypoints)
    return f"{hole.area_mm2:,.0f} mm², {hole.width_mm:.0f} mm wide, {_where(hole.center)}" + (
        f" (nearest waypoints {near})" if near else ""
    )


def _holes(run: Run) -> str:
    h = run.metrics.holes
    if not h.count:
        return "holes: none"
    listed = f"; {len(h.listed)} of at least {h.min_listed_mm2:g} mm²" if h.count > 1 else ""
    assert h.largest is not None
    return f"holes: {h.count} ({h.area_mm2:,.0f} mm² in all{listed}); largest {_hole(h.largest)}"


def _predicted(run: Run) -> str:
    """What the error model predicts of the deviation's sigma: the range noise's, and whether the
    frames' pose error (not in that figure) comes on top."""
    pose = run.job.scanner.errors.pose
    on_top = f"; the {pose.referencing}'s pose error on top" if pose.active else ""
    return f"range noise predicts {run.metrics.deviation.predicted_sigma_rms_mm:.4f}{on_top}"


def _deviation(run: Run) -> str:
    d = run.metrics.deviation
    if not d.points:
        return "deviation from the part: no points"
    return (
        f"deviation from the part: mean {d.mean_mm:+.4f} mm, sigma {d.sigma_mm:.4f} mm "
        f"({_predicted(run)}), "
        f"P5/P95 {d.p5_mm:+.4f}/{d.p95_mm:+.4f} mm, "
        f"min/max {d.min_mm:+.4f}/{d.max_mm:+.4f} mm; "
        f"{share(d.within_tolerance, 1)} within ±{d.tolerance_mm:g} mm"
    )


def _waypoints(run: Run) -> str:
    wp = run.metrics.waypoints
    return (
        f"{wp.reached} reached, {wp.tilted} tilted (max {wp.max_tilt_deg or 0:.1f}°), "
        f"{wp.unreachable} unreachable, {wp.collision} in collision while scanning"
    )


def _density(run: Run) -> str:
    d = run.metrics.density_per_mm2
    return f"qualified density p5 {d.p5:.3f} /mm² (median {d.median:.3f}) of covered cells"


def _collisions(run: Run) -> str:
    c = run.metrics.collisions
    if not c.frames:
        return "collisions: none"
    pairs = ", ".join(f"{'/'.join(p.bodies)} {p.frames}" for p in c.pairs[:3])
    more = f" and {len(c.pairs) - 3} more pairs" if len(c.pairs) > 3 else ""
    return (
        f"collisions: {c.frames} frames ({c.scan_frames} scanning, {c.link_frames} in link moves): "
        f"{pairs}{more}"
    )


def _times(run: Run) -> str:
    m = run.metrics
    js = m.joint_speed
    slowed = ""
    if js.slowdown_s > 0.05:
        worst = (
            max(js.slowdown_by_limit_s.items(), key=lambda kv: kv[1])[0] if js.slowdown_by_limit_s else "path"
        )
        slowed = f" ({js.slowdown_s:.1f} s slowed, most by {worst})"
    return f"scan {m.scan_time_s:.1f} s{slowed} + travel {m.travel_time_s:.1f} s"


def _left_out(run: Run) -> list[str]:
    left = {k: v for k, v in run.metrics.left_out_frames.items() if v}
    if not left:
        return []
    why = ", ".join(
        f"{v} for {'contacts' if k == 'collision' else 'the joint limits'}" for k, v in left.items()
    )
    return [f"left out {sum(left.values())} scan frames no arm configuration reaches ({why})"]


def _unreachable(run: Run) -> list[str]:
    entries = run.metrics.waypoints.unreachable_list
    lines = []
    for entry in entries[:UNREACHABLE_SHOWN]:
        reason = f"{entry.reason}: {entry.limits}" if entry.limits else entry.reason
        lines.append(f"unreachable waypoint {entry.waypoint}: {_where(entry.label)} ({reason})")
    if len(entries) > UNREACHABLE_SHOWN:
        lines.append(f"... and {len(entries) - UNREACHABLE_SHOWN} more (metrics.json)")
    return lines


def summary(run: Run, files: Sequence[Path]) -> str:
    """The CLI's summary of a run: coverage, waypoints, times, checks and the files written."""
    m = run.metrics
    lines = [
        f"scenario {run.job.name}: {_coverage(run)} ({_gap(run)}), {m.points:,} points, {_density(run)}",
        _qualified(run),
        _holes(run),
        _deviation(run),
        f"waypoints: {_waypoints(run)}; {_collisions(run)}",
        *(f"  {line}" for line in _unreachable(run)),
        *(f"  {line}" for line in _left_out(run)),
        f"time: {_times(run)} = {m.total_time_s:.1f} s, simulated in {m.wall_time_s['total']:.1f} s",
        *(f"{'PASS' if c.passed else 'FAIL'} {c.name}: {check_value(c)}" for c in run.checks),
        "wrote " + ", ".join(str(f) for f in files),
    ]
    return "\n".join(lines)


def plan_summary(planned: Plan) -> str:
    """The plan of a run (``allscan run --dry-run``): waypoints, frames, times and the cost."""
    status = planned.waypoint_plan.status
    count = {s: int((status == s).sum()) for s in WaypointStatus}
    tr = planned.trajectory
    total = float(tr.time[-1]) if len(tr.time) else 0.0
    return "\n".join(
        [
            f"scenario {planned.job.name} (dry run: nothing scanned, nothing written)",
            f"waypoints: {len(status)}: {count[WaypointStatus.REACHED]} reached, "
            f"{count[WaypointStatus.TILTED]} tilted, {count[WaypointStatus.UNREACHABLE]} unreachable",
            f"time: {total:.1f} s of robot motion planned",
            planned.estimate.describe(),
        ]
    )


def markdown(run: Run, *, picture: str | None = None) -> str:
    """The metrics and checks as a markdown document: the recording's ``metrics`` entity and,
    with ``picture`` (the coverage picture's file name), ``report.md``."""
    m = run.metrics
    d = m.density_per_mm2
    verdict = "all checks passed" if run.passed else f"**checks failed: {', '.join(run.failed)}**"
    lines = [
        f"# Scan of `{run.job.name}`: {verdict}",
        "",
        f"Coverage **{share(m.coverage, 2)}** of {m.target_area_mm2 / 1e6:.4f} m² ({_gap(run)}); "
        f"{_qualified(run)}.",
        "",
        "| check | value | threshold | result |",
        "|---|---|---|---|",
        *(
            f"| {c.name} | {_number(c.value)} | {c.op} {_number(c.threshold)} | "
            + ("PASS |" if c.passed else "**FAIL** |")
            for c in run.checks
        ),
        "",
    ]
    if picture is not None:
        lines += [
            f"![Coverage of the target: sampled area by density of qualified points, holes red]({picture})",
            "",
        ]
    h = m.holes
    if h.count:
        lines += [
            f"**Holes**: {h.count}, {h.area_mm2:,.0f} mm² in all"
            + (f" (listed: from {h.min_listed_mm2:g} mm² on)" if h.count > 1 else ""),
            "",
            "| hole | area (mm²) | width (mm) | centre | nearest waypoints (pass, mm) |",
            "|---|---|---|---|---|",
            *(
                f"| {i + 1} | {e.area_mm2:,.0f} | {e.width_mm:.0f} | {_where(e.center)} | "
                + ", ".join(f"{w.waypoint} ({w.pass_}, {w.distance_mm:.0f})" for w in e.nearest_waypoints)
                + " |"
                for i, e in enumerate(h.listed or ((h.largest,) if h.largest is not None else ()))
            ),
            "",
        ]
    dev = m.deviation
    lines += [
        "| metric | value |",
        "|---|---|",
        f"| coverage | {share(m.coverage, 2)} of {m.target_area_mm2 / 1e6:.4f} m² "
        f"({m.cells_covered}/{m.cells} cells wholly covered) |",
        f"| qualified density (points/mm²) | 5th percentile {d.p5:.3f}, median {d.median:.3f} "
        "(covered cells) |",
    ]
    if dev.points:
        lines.append(
            f"| deviation from the part (mm) | mean {dev.mean_mm:+.4f}, σ {dev.sigma_mm:.4f} "
            f"({_predicted(run)}), RMS {dev.rms_mm:.4f}, "
            f"P5/P95 {dev.p5_mm:+.4f}/{dev.p95_mm:+.4f}, min/max {dev.min_mm:+.4f}/{dev.max_mm:+.4f}; "
            f"{share(dev.within_tolerance, 2)} within ±{dev.tolerance_mm:g} |"
        )
    lines += [
        f"| points / frames / rays | {m.points:,} / {m.frames:,} / {m.rays_cast:,} |",
        f"| rejected rays | {', '.join(f'{k} {v:,}' for k, v in m.rejected.items())} |",
        f"| waypoints | {_waypoints(run)} (of {m.waypoints.total}) |",
        *(f"| | {line} |" for line in _unreachable(run)),
        *(f"| | {line} |" for line in _left_out(run)),
        f"| collisions | {_collisions(run).removeprefix('collisions: ')} |",
        f"| time | {_times(run)}; real-time factor {m.real_time_factor or 0:.1f} |",
    ]
    if m.sphere_fit is not None:
        fit = m.sphere_fit
        lines.append(
            f"| least-squares sphere of the cloud | diameter error {fit.diameter_error_mm * 1e3:.2f} µm, "
            f"centre error {fit.center_error_mm * 1e3:.2f} µm, form range {fit.form_range_mm * 1e3:.1f} µm "
            f"({fit.form_range_trimmed_mm * 1e3:.1f} µm without the worst 0.3 %), "
            f"residual rms {fit.residual_rms_mm * 1e3:.2f} µm of {fit.points:,} points |"
        )
    lines += [
        "",
        "Colours — part: covered area by the density of qualified points (pale to dark green, low to "
        "high), holes red, outside the target grey; cloud: incidence angle (viridis: purple 0° to "
        "yellow at the limit); deviation layer: blue inside the part, white on it, red outside "
        "(±3σ); waypoints: green reached, amber tilted, red unreachable, magenta in collision.",
    ]
    return "\n".join(lines)


# -- the acceptance test ----------------------------------------------------------------------
ARTEFACTS = {"P_F": "spheres", "P_S": "spheres", "SD": "ball bars", "F": "plates"}


def _acceptance_rows(result: AcceptanceResult) -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = []
    for f in result.figures:
        points = f"{min(f.points):,}-{max(f.points):,}" if f.points else "0"
        rows.append(
            (
                f"{f.name} {f.symbol}",
                f"{f.value * 1e3:.4f}",
                f"{f.specification * 1e3:.3f}",
                "PASS" if f.passed else "FAIL",
                f"{len(f.values)} {ARTEFACTS[f.symbol]}",
                points,
            )
        )
    return rows


def _acceptance_head(result: AcceptanceResult) -> str:
    frames, points = result.scan_frames, result.points
    return (
        f"acceptance test of {result.model} (virtual, after VDI/VDE 2634 Part 3): "
        f"{len(result.placements)} placements, {frames:,} frames, {points:,} points, "
        f"simulated in {result.wall_time_s:.1f} s"
    )


ACCEPTANCE_COLUMNS = ("figure", "worst (mm)", "spec (mm)", "result", "positions", "points each")
ACCEPTANCE_RULES = (
    "each figure: the largest |value| over its positions; fits without the 0.3 % of the points "
    "that deviate most (VDI/VDE 2634's exclusion); 50 mm spheres, a 1200 mm ball bar, a 250 x 50 mm plate"
)


def acceptance_text(result: AcceptanceResult) -> str:
    """The acceptance test as a text table, with the verdict."""
    rows = [ACCEPTANCE_COLUMNS, *_acceptance_rows(result)]
    widths = [max(len(r[i]) for r in rows) for i in range(len(ACCEPTANCE_COLUMNS))]
    lines = [_acceptance_head(result)]
    lines += ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.append(ACCEPTANCE_RULES)
    if result.unreachable_frames:
        lines.append(f"{result.unreachable_frames} frames unreachable: the test is incomplete (FAIL)")
    lines.append("PASS" if result.passed else f"FAIL: {', '.join(result.failed) or 'unreachable frames'}")
    return "\n".join(lines)


def acceptance_markdown(result: AcceptanceResult) -> str:
    """The acceptance test as a markdown document (the recording's ``acceptance`` entity)."""
    lines = [
        f"# {_acceptance_head(result)}",
        "",
        "| " + " | ".join(ACCEPTANCE_COLUMNS) + " |",
        "|" + "---|" * len(ACCEPTANCE_COLUMNS),
        *("| " + " | ".join(r) + " |" for r in _acceptance_rows(result)),
        "",
        ACCEPTANCE_RULES + ".",
        "",
        f"**{'PASS' if result.passed else 'FAIL'}**",
    ]
    return "\n".join(lines)
