"""Benchmarks of studies (`allscan sweep` / `allscan workspace`); writes the "Studies" section of
BENCHMARKS.md (between its markers; before the profiling findings where it has none).

    python scripts/bench_study.py --out BENCHMARKS.md   # full sizes (about 6 minutes on 2 cores)
    python scripts/bench_study.py --quick               # tiny sizes on the pool: the smoke test (prints)

1. the shipped 2-D sweep (scenarios/studies/standoff_overlap.toml, 25 points) on Ray, 2 workers;
2. the work window of the default sphere (the default grid) on Ray, 2 workers;
3. the per-point overhead with warm actors: one Ray worker runs N points that share a cell; the
   overhead is its round trip per point less the point's own simulation (plan, scan, metrics),
   and less its writing;
4. a 40-point study on 1 and 2 workers (Ray and the pool): the speed-up.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import os
import platform
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from allscan_sim import engine, study, sweep, workspace
from allscan_sim.scenario import Scenario

REPO = Path(__file__).resolve().parent.parent
START, END = "<!-- studies:start -->", "<!-- studies:end -->"
QUICK_BASE = {"scanner.frame_rate_hz": 5.0, "scanner.points_per_line": 20, "path.beta_max_deg": 20.0,
              "target.beta_max_deg": 20.0, "target.max_gap_mm": 10.0}  # fmt: skip


def kind(quick: bool) -> str:
    """The engine: Ray for the numbers, the pool (seconds to start) for the smoke test."""
    return "pool" if quick else "ray"


def machine() -> str:
    names = [
        line.split(":", 1)[1].strip()
        for line in Path("/proc/cpuinfo").read_text().splitlines()
        if line.startswith("model name")
    ] if Path("/proc/cpuinfo").exists() else []  # fmt: skip
    cores = len(os.sched_getaffinity(0))
    cpu = names[0] if names else platform.processor()
    return f"{cpu}, {cores} cores usable, Python {platform.python_version()}"


def timed_sweep(spec: study.Sweep, out: Path, kind: str, workers: int) -> dict:
    """One study from scratch: engine start, the points, the report, engine end (seconds each),
    and the CPU seconds the workers spent on the points."""
    points = sweep.plan(spec)
    cpu: list[float] = []
    t0 = time.perf_counter()
    with engine.open_engine(kind, workers=workers) as eng:
        t1 = time.perf_counter()
        outcome = sweep.run(spec, points, out, eng, progress=lambda r, *_: cpu.append(r.cpu_seconds))
        t2 = time.perf_counter()
    t3 = time.perf_counter()
    walls = [r["wall_time_s"] for r in outcome.rows]
    return {"start": t1 - t0, "study": t2 - t1, "stop": t3 - t2, "total": t3 - t0, "outcome": outcome,
            "point_wall": float(np.mean(walls)), "engine": outcome.engine, "cpu": sum(cpu)}  # fmt: skip


def grid_sweep(base: Scenario, parameters: dict, source: str) -> study.Sweep:
    params = tuple(study.Parameter(k, tuple(v)) for k, v in parameters.items())
    return study.Sweep(source, base, params)


def bench_sweep(quick: bool, root: Path) -> tuple[str, dict]:
    spec = study.load_sweep(REPO / "scenarios" / "studies" / "standoff_overlap.toml")
    if quick:
        spec = grid_sweep(spec.base.with_values(QUICK_BASE), {"scanner.standoff_mm": [375.0, 425.0],
                          "path.overlap": [0.0, 0.2]}, spec.source)  # fmt: skip
    t = timed_sweep(spec, root / "sweep", kind(quick), 2)
    rows = t["outcome"].rows
    best = max(rows, key=lambda r: (r["coverage"], -r["total_time_s"]))
    coverage = [r["coverage"] for r in rows]
    cycle = [r["total_time_s"] for r in rows]
    text = (
        f"### 2-D sweep: `scenarios/studies/standoff_overlap.toml` ({len(rows)} points, "
        f"stand-off × overlap), {t['engine']}\n\n"
        f"Wall time {t['total']:.1f} s: engine start {t['start']:.1f} s, the points and the report "
        f"{t['study']:.1f} s, shutdown {t['stop']:.1f} s; a point's own wall time "
        f"{t['point_wall']:.2f} s on average. Coverage {min(coverage):.1%} to {max(coverage):.1%}, "
        f"cycle time {min(cycle):.1f} to {max(cycle):.1f} s; "
        f"most coverage in the least time: stand-off {best['scanner.standoff_mm']:g} mm, overlap "
        f"{best['path.overlap']:g} ({best['coverage']:.1%}, {best['total_time_s']:.1f} s).\n"
    )
    return text, t


def bench_workspace(quick: bool, root: Path) -> str:
    base = Scenario.load(None)
    if quick:
        base = base.with_values(QUICK_BASE)
        window = workspace.layout(np.array([1600.0, 2400.0]), np.array([0.0]), np.array([0.0]))
    else:
        window = workspace.layout(workspace.axis(workspace.DEFAULT_X, name="x"),
                                  workspace.axis(workspace.DEFAULT_Y, name="y"), np.array([0.0]))  # fmt: skip
    points = workspace.plan(base, window)
    t0 = time.perf_counter()
    with engine.open_engine(kind(quick), workers=2) as eng:
        outcome, top, timing = workspace.run(base, window, points, root / "workspace", eng)
    total = time.perf_counter() - t0
    marks = [workspace.mark_line(m.label, m.x_mm, m.y_mm, outcome.rows) for m in workspace.MARKS]
    full = sum(r["reachable_fraction"] == 1.0 for r in outcome.rows)
    return (
        f"### Work window of the default sphere: {len(outcome.rows)} placements "
        f"(x {workspace.DEFAULT_X}, y {workspace.DEFAULT_Y} mm and the marked ones), {outcome.engine}\n\n"
        f"Wall time {total:.1f} s in all; the reach map (IK of the waypoints, in the driver) "
        f"{timing['reach_s']:.2f} s for all placements. {full} placements reach the whole target.\n\n"
        + "".join(f"- {line}\n" for line in [*marks, f"best: {workspace.describe_row(top)}" if top else ""])
    )


def bench_overhead(quick: bool, root: Path) -> str:
    """Round trip per point on one warm Ray worker, less the point's own times."""
    count = 4 if quick else 20
    base = Scenario.load(None).with_values(QUICK_BASE if quick else {})
    overlaps = np.linspace(0.0, 0.38, count + 1)
    points = study.make_points(base, [{"path.overlap": float(v)} for v in overlaps], source="overhead")
    with engine.open_engine(kind(quick), workers=1) as eng:
        list(eng.run([study.task_of(points[0], root / "overhead", recording=False)]))  # warm: imports, cell
        tasks = [study.task_of(p, root / "overhead", recording=False) for p in points[1:]]
        t0 = time.perf_counter()
        found = list(eng.run(tasks))
        elapsed = time.perf_counter() - t0
    per_point = elapsed / len(tasks)
    walls = [r.document["metrics"]["wall_time_s"] for r in found if r.document]
    simulation = float(np.mean([w["total"] + w["metrics"] for w in walls]))
    writing = float(np.mean([w["writing"] for w in walls]))
    reused = sum(r.cell_reused for r in found)
    beyond = per_point - simulation
    return (
        f"### Per-point overhead with a warm actor ({len(tasks)} points on one Ray worker, one cell)\n\n"
        f"| per point | s |\n|---|---|\n"
        f"| round trip seen by the driver | {per_point:.3f} |\n"
        f"| the point's simulation (plan, scan, metrics) | {simulation:.3f} |\n"
        f"| its output files (what `allscan run` writes too) | {writing:.3f} |\n"
        f"| **overhead beyond the simulation** | **{beyond:.3f}** |\n"
        f"| overhead beyond the simulation and its files | {beyond - writing:.3f} |\n\n"
        f"Cells reused: {reused} of {len(tasks)}. "
        f"Target < 0.2 s: {'met' if beyond < 0.2 else '**not met**'}.\n"
    )


def bench_scaling(quick: bool, root: Path) -> str:
    base = Scenario.load(None).with_values(QUICK_BASE if quick else {})
    standoff = np.linspace(360.0, 440.0, 2 if quick else 8)
    overlap = np.linspace(0.0, 0.4, 2 if quick else 5)
    spec = grid_sweep(
        base, {"scanner.standoff_mm": standoff.tolist(), "path.overlap": overlap.tolist()}, "scaling"
    )
    lines = [
        "| engine | workers | start (s) | points (s) | shutdown (s) | total (s) | workers' CPU s per s |",
        "|---|---|---|---|---|---|---|",
    ]
    measured = {}
    engines = ("pool",) if quick else ("ray", "pool")
    for name, workers in [(e, w) for e in engines for w in (1, 2)]:
        t = timed_sweep(spec, root / f"scaling-{name}-{workers}", name, workers)
        measured[(name, workers)] = t
        cells = [t[k] for k in ("start", "study", "stop", "total")]
        use = t["cpu"] / t["study"]
        lines.append(f"| {name} | {workers} | " + " | ".join(f"{v:.1f}" for v in cells) + f" | {use:.2f} |")
    n = len(standoff) * len(overlap)
    out = [f"### Scaling: a {n}-point study (stand-off × overlap on the default scenario)\n", *lines, ""]
    for name in engines:
        one, two = measured[(name, 1)], measured[(name, 2)]
        points, total = one["study"] / two["study"], one["total"] / two["total"]
        out.append(
            f"- {name}: 2 workers {points:.2f}× faster than 1 on the points, {total:.2f}× with the engine's "
            f"start and shutdown (target ≥ 1.6×: {'met' if points >= 1.6 else '**not met**'})."
        )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes (smoke test)")
    parser.add_argument("--out", type=Path, help="the BENCHMARKS.md to update (else print)")
    parser.add_argument("--only-scaling", action="store_true", help="print the scaling subsection only")
    args = parser.parse_args(argv)
    if args.only_scaling:
        with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
            load = os.getloadavg()[0]
            text = bench_scaling(args.quick, Path(tmp))
        print(f"{text}\nLoad average (1 min) {load:.1f} before, {os.getloadavg()[0]:.1f} after.")
        return 0
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
        root = Path(tmp)
        sweep_text, _ = bench_sweep(args.quick, root)
        print("bench_study: sweep done", file=sys.stderr, flush=True)
        parts = [sweep_text, bench_workspace(args.quick, root)]
        print("bench_study: workspace done", file=sys.stderr, flush=True)
        parts.append(bench_overhead(args.quick, root))
        print("bench_study: overhead done", file=sys.stderr, flush=True)
        parts.append(bench_scaling(args.quick, root))
    versions = ", ".join(
        f"{p} {importlib.metadata.version(p)}" for p in ("allscan-sim", "ray", "mujoco", "numpy")
    )
    section = "\n".join([
        START,
        f"## Studies (`python scripts/bench_study.py` on {datetime.date.today().isoformat()}"
        f"{', quick sizes' if args.quick else ''})\n",
        f"Machine: {machine()}; {versions}. One run each (not best of 3): a study's wall time is "
        f"what a user waits. Load average (1 min) {load_before:.1f} before, {os.getloadavg()[0]:.1f} "
        "after (other processes on the machine share its cores).\n",
        *parts,
        END,
    ])  # fmt: skip
    if not args.out:
        print(section)
        return 0
    text = args.out.read_text() if args.out.exists() else "# Benchmarks\n"
    if START in text:
        text = re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _: section, text, flags=re.S)
    elif "## Profiling findings" in text:
        text = text.replace("## Profiling findings", section + "\n\n## Profiling findings", 1)
    else:
        text += "\n" + section + "\n"
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
