"""Compare the pass planner with the fixed paths and the greedy next-best-view, part by part.

    python scripts/compare_planners.py [--cases default mesh_hub ...] [--no-greedy] [--quick]
        [--json FILE] [--out BENCHMARKS.md] [--from-json FILE]

For each comparison scenario (the default sphere; the hub, bracket, panel, blade and pebble
meshes) it runs, with ``allscan run``'s pipeline:

- the fixed path: raster (the scenario's direction and overlap; on the sphere also its rings);
- the best raster: the fastest of rasters along x and y at overlaps 0.1, 0.3 and 0.5 that meets
  the scenario's coverage check (where none does, the one of the highest coverage);
- the planned path (``[path] strategy = "planned"``), its coverage goal set to the best raster's
  measured coverage + 0.2 % (so that the time is compared at equal or better coverage; where no
  raster passes the check, at least the scenario's own ``coverage_goal``);
- the greedy next-best-view of ``scripts/plan_baselines.py`` in the planning environment
  (``--no-greedy`` leaves it out; it takes minutes per part).

and prints a markdown table: coverage (as ``allscan run`` measures it), passes, scan + travel
time (s), the time's change against the best raster, the planning wall time (s: making the path
and its trajectory; for the greedy planner its whole episode), and for the planner the
selection's method, optimality gap and candidate count. ``--out`` replaces the section
"## Pass planning" of that markdown file with the table, the machine and the date.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from allscan_sim import pipeline
from allscan_sim.errors import AllscanError
from allscan_sim.scenario import Scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
CASES = ("default", "mesh_hub", "mesh_bracket", "mesh_panel", "mesh_blade", "mesh_pebble")
MARGIN = 0.002  # the planner's goal: the best raster's coverage + 0.2 % (its estimate's error)
RASTER_OVERLAPS = (0.1, 0.3, 0.5)  # the raster grid the best raster is chosen from
RASTER_DIRECTIONS = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
SECTION = "## Pass planning"


def _load(name: str, values: dict) -> Scenario:
    scenario = Scenario.load(None if name == "default" else SCENARIOS / f"{name}.toml")
    return scenario.with_values(values) if values else scenario


def fixed(name: str, strategy: str, values: dict) -> dict:
    """Run the scenario with a fixed ``strategy``; its row."""
    scenario = _load(name, {**values, "path.strategy": strategy})
    t0 = time.perf_counter()
    job = scenario.build()
    planned = pipeline.plan(job)
    planning = time.perf_counter() - t0
    run = pipeline.run(planned)
    row = _row(strategy, job, run, planning)
    direction = scenario.key("path.direction")
    row.update(
        overlap=scenario.key("path.overlap"), heading="along x" if abs(direction[0]) > 0.5 else "along y"
    )
    return row


def planned(name: str, goal: float, values: dict) -> dict:
    """Run the scenario with the pass planner at coverage goal ``goal``; its row."""
    scenario = _load(name, {**values, "path.strategy": "planned", "path.coverage_goal": goal})
    t0 = time.perf_counter()
    surface, scanner = scenario.surface(), scenario.scanner()
    target = scenario.target(surface)
    passes = scenario.pass_plan(surface, scanner, target)
    job = scenario.build(passes=passes)
    plan = pipeline.plan(job)
    planning = time.perf_counter() - t0
    run = pipeline.run(plan)
    row = _row("planned", job, run, planning)
    row.update(
        goal=goal,
        estimate=passes.coverage,
        candidates=len(passes.candidates),
        method=passes.cover.method,
        gap=passes.cover.gap,
        planner_s=sum(passes.seconds.values()),
        estimated_time_s=passes.scan_time + passes.travel_time,
    )
    return row


def greedy(name: str, values: dict, *, candidates: int, seed: int) -> dict:
    """The greedy next-best-view episode (scripts/plan_baselines.py); its row."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import plan_baselines  # a sibling script

    from allscan_sim.env import ScanEnv

    t0 = time.perf_counter()
    env = ScanEnv(_load(name, values), mode="pass")
    s = plan_baselines.greedy(env, candidates=candidates, seed=seed)
    wall = time.perf_counter() - t0
    return {
        "path": "greedy NBV", "coverage": s["coverage"], "passes": s["steps"], "scan_s": s["scan_time_s"],
        "travel_s": s["travel_time_s"], "time_s": s["time_s"], "planning_s": wall,
        "min_coverage": env.job.checks.min_coverage,
    }  # fmt: skip


def _row(label: str, job, run, planning: float) -> dict:
    m = run.metrics
    return {
        "path": label,
        "coverage": m.coverage,
        "passes": len(np.unique(job.waypoints.pass_index)),
        "scan_s": m.scan_time_s,
        "travel_s": m.travel_time_s,
        "time_s": m.scan_time_s + m.travel_time_s,
        "planning_s": planning,
        "passed": run.passed,
        "min_coverage": job.checks.min_coverage,
    }


def compare(name: str, *, with_greedy: bool, quick: bool, candidates: int) -> list[dict]:
    values = {"scanner.model": "coarse", "path.speed_mm_s": 200.0, "path.headings": 2} if quick else {}
    rows = [fixed(name, "raster", values)]
    if name == "default":
        rows.append(fixed(name, "rings", values))
    # The best raster: the fastest of the grid that meets the scenario's coverage check (or, if
    # none does, the one of the highest coverage); the planner is compared with it.
    grid = [
        fixed(name, "raster", {**values, "path.overlap": overlap, "path.direction": direction})
        for overlap in RASTER_OVERLAPS
        for direction in RASTER_DIRECTIONS
    ]
    meets = [r for r in grid if r["coverage"] >= r["min_coverage"]]
    best = min(meets, key=lambda r: r["time_s"]) if meets else max(grid, key=lambda r: r["coverage"])
    best["path"] = f"best raster ({best['overlap']:g} overlap, {best['heading']})"
    best["baseline"] = True
    rows.append(best)
    goal = best["coverage"] + MARGIN
    if not meets:  # no raster passes the check: at least the scenario's own goal
        goal = max(goal, _load(name, values).key("path.coverage_goal"))
    goal = float(min(1.0, goal))
    rows.append(planned(name, round(goal, 4), values))
    if with_greedy:
        rows.append(greedy(name, values, candidates=candidates, seed=0))
    for r in rows:
        r["case"] = name
    return rows


def table(rows: list[dict]) -> str:
    lines = [
        "| part | path | coverage | passes | time: scan + travel (s) | vs best raster | planning (s) "
        "| selection |",
        "|---|---|---|---|---|---|---|---|",
    ]
    raster = {r["case"]: r for r in rows if r.get("baseline")}
    for r in rows:
        base = raster.get(r["case"])
        change = f"{r['time_s'] / base['time_s'] - 1:+.0%}" if base and r is not base else ""
        selection = ""
        if r["path"] == "planned":
            gap = "n/a" if not np.isfinite(r["gap"]) or r["gap"] >= 1.0 else f"{r['gap']:.1%}"  # 1: bound 0
            selection = f"{r['method']}, gap {gap}, {r['candidates']} candidates, goal {r['goal']:.1%}"
        below = " (below the check)" if r["coverage"] < r.get("min_coverage", 0.0) else ""
        lines.append(
            f"| {r['case']} | {r['path']} | {r['coverage']:.2%}{below} | {r['passes']} | {r['time_s']:.1f} "
            f"({r['scan_s']:.1f} + {r['travel_s']:.1f}) | {change} | {r['planning_s']:.1f} | {selection} |"
        )
    return "\n".join(lines)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def write_section(path: Path, body: str) -> None:
    """Replace (or append) the SECTION of the markdown file ``path`` with ``body``."""
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    start = text.find(SECTION)
    section = f"{SECTION}\n\n{body}\n"
    if start < 0:
        text = text.rstrip("\n") + "\n\n" + section
    else:
        end = text.find("\n## ", start + len(SECTION))
        text = text[:start] + section + ("" if end < 0 else text[end + 1 :])
    path.write_text(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    parser.add_argument("--no-greedy", action="store_true", help="leave the greedy next-best-view out")
    parser.add_argument("--candidates", type=int, default=32, help="greedy: candidate passes per step")
    parser.add_argument(
        "--quick", action="store_true", help="the coarse scanner at 200 mm/s, two headings (a smoke test)"
    )
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    parser.add_argument("--out", type=Path, help=f"replace the section {SECTION!r} of this markdown file")
    parser.add_argument(
        "--from-json", type=Path, help="render the rows of an earlier --json instead of running"
    )
    args = parser.parse_args(argv)
    rows: list[dict] = json.loads(args.from_json.read_text()) if args.from_json else []
    try:
        for name in [] if args.from_json else args.cases:
            rows += compare(
                name, with_greedy=not args.no_greedy, quick=args.quick, candidates=args.candidates
            )
            print(table([r for r in rows if r["case"] == name]).split("\n", 2)[-1], flush=True)
    except AllscanError as exc:
        print(f"compare_planners: error: {exc}", file=sys.stderr)
        return 2
    text = table(rows)
    print(text)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2, default=float) + "\n")
    if args.out is not None:
        stamp = datetime.date.today().isoformat()
        write_section(args.out, f"{machine()}, {stamp}; `python scripts/compare_planners.py`.\n\n{text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
