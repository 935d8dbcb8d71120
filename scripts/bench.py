"""Benchmarks: allscan_sim against peers, side by side in one run; writes BENCHMARKS.md tables.

    python scripts/bench.py                    # full sizes, prints markdown
    python scripts/bench.py --out BENCHMARKS.md
    python scripts/bench.py --quick            # tiny sizes (the smoke test)

Each figure is the best of ``--repeat`` runs (the minimum is the least noisy estimate on a
shared machine). Ratios compare figures taken in the same process, minutes apart at most.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from allscan_sim import kinematics


def best_time(function: Callable[[], object], repeat: int) -> float:
    """Minimum wall time (s) of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [
            line.split(":", 1)[1].strip()
            for line in cpuinfo.read_text().splitlines()
            if line.startswith("model name")
        ]
        cpu = names[0] if names else cpu
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{cpu}, {cores} cores usable, Python {platform.python_version()}, {platform.system()}"


def opw_robot():
    """py-opw-kinematics (Rust) with this robot's OPW parameters (DESIGN.md), radians."""
    import py_opw_kinematics as opw

    model = opw.KinematicModel(
        a1=305.0,
        a2=-250.0,
        b=0.0,
        c1=740.0,
        c2=1075.0,
        c3=1275.0,
        c4=240.0,
        offsets=(0.0, 0.0, -np.pi / 2, 0.0, 0.0, np.pi),
        flip_axes=(False, False, True, True, True, True),
    )
    return opw.Robot(model, degrees=False)


def bench_kinematics(n: int, repeat: int) -> str:
    """Batched FK and all-branch IK vs py-opw-kinematics (and ikpy, numerical, on n/100)."""
    from scipy.spatial.transform import RigidTransform

    rng = np.random.default_rng(0)
    q = rng.uniform(kinematics.LIMITS.lower, kinematics.LIMITS.upper, size=(n, 6))
    flange = kinematics.fk(q, "flange")
    flange_mm = flange.copy()
    flange_mm[:, :3, 3] *= 1e3
    robot = opw_robot()
    poses = RigidTransform.from_matrix(flange_mm)

    measured = [  # (task group, implementation, seconds)
        ("IK", "allscan_sim `ik` (8 branches)", best_time(lambda: kinematics.ik(flange, "flange"), repeat)),
        ("IK", "py-opw-kinematics `reach` (8 branches)", best_time(lambda: robot.reach(poses), repeat)),
        (
            "IK",
            "py-opw-kinematics `batch_inverse` (1, nearest)",
            best_time(lambda: robot.batch_inverse(poses), repeat),
        ),
        ("FK", "allscan_sim `fk`", best_time(lambda: kinematics.fk(q, "flange"), repeat)),
        ("FK", "py-opw-kinematics `batch_forward`", best_time(lambda: robot.batch_forward(q), repeat)),
    ]
    return "## Kinematics\n\n" + table(measured, n, unit="pose")


def table(measured: list[tuple[str, str, float]], count: int, *, unit: str) -> str:
    """Markdown table of µs per ``unit``; the ratio is the peer's time over ours in its group."""
    ours = {group: seconds for group, who, seconds in measured if who.startswith("allscan_sim")}
    lines = [f"| task | implementation | {unit}s | µs per {unit} | ours faster by |", "|---|---|---|---|---|"]
    for group, who, seconds in measured:
        ratio = "—" if who.startswith("allscan_sim") else f"{seconds / ours[group]:.2f}×"
        lines.append(f"| {group} | {who} | {count} | {seconds / count * 1e6:.3f} | {ratio} |")
    return "\n".join(lines) + "\n"


def timed_run(scenario, *, workers: int = 1, recording: bool = True) -> dict:
    """Run ``scenario`` and write its outputs (as `allscan run` does, imports excluded): wall
    time by stage, total, and the recording's size."""
    import tempfile

    from allscan_sim.outputs import staging_dir
    from allscan_sim.record import write_recording
    from allscan_sim.runner import run_scenario, write_run

    with tempfile.TemporaryDirectory() as tmp, staging_dir(Path(tmp)) as staging:
        start = time.perf_counter()
        run = run_scenario(scenario, workdir=staging, workers=workers, keep_hits=recording)
        simulated = time.perf_counter() - start
        t0 = time.perf_counter()
        write_run(run, Path(tmp), staging=staging, recording=False)
        files = time.perf_counter() - t0
        t0 = time.perf_counter()
        if recording:
            write_recording(staging / "scan.rrd", run)
        rec = time.perf_counter() - t0
        size = (staging / "scan.rrd").stat().st_size if recording else 0
    return {**run.metrics["wall_time_s"], "run": simulated, "writing files": files, "recording": rec,
            "total": time.perf_counter() - start, "rrd_bytes": size, "run_metrics": run.metrics}  # fmt: skip


def bench_end_to_end(points_per_line: int, repeat: int) -> str:
    """The default scenario: wall time by stage, real-time factor, and the Rerun recording's
    size and cost (best of ``repeat``)."""
    from allscan_sim.scenario import Scenario

    scenario = Scenario.load()
    scenario.data["scanner"]["points_per_line"] = points_per_line
    runs = [timed_run(scenario) for _ in range(repeat)]
    best = {k: min(r[k] for r in runs) for k in runs[0] if k != "run_metrics"}
    m = runs[0]["run_metrics"]
    scan_time = m["total_time_s"]
    without = best["total"] - best["recording"]
    stages = ("setup", "ik", "kinematics_collision", "rays", "metrics", "writing files", "recording", "total")
    rows = [f"| {k} | {best[k]:.3f} |" for k in stages]
    return (
        f"## End to end: the default scenario ({points_per_line} points per line, "
        f"{m['frames']} frames, {m['points']:,} points)\n\n"
        "Wall time of `run_scenario` + `write_run` (what `allscan run` does after its imports), "
        f"best of {repeat}.\n\n"
        "| stage | wall time (s) |\n|---|---|\n" + "\n".join(rows) + "\n\n"
        f"- Simulated scan and travel time: {scan_time:.1f} s.\n"
        f"- Real-time factor (scan time ÷ wall time): **{scan_time / best['total']:.1f} with the "
        f"recording**, {scan_time / without:.1f} without it (target ≥ 20 with it).\n"
        f"- Recording `scan.rrd`: **{best['rrd_bytes'] / 1e6:.1f} MB** (target < 50 MB); writing it adds "
        f"{best['recording']:.2f} s = **{100 * best['recording'] / without:.0f} %** to the run's wall time "
        f"without it (target ≤ 50 %).\n"
    )


SECTIONS: dict[str, Callable[[int, int], str]] = {
    "kinematics": bench_kinematics,
    "end_to_end": bench_end_to_end,
}
FULL_SIZES = {"kinematics": 100_000, "end_to_end": 200}
QUICK_SIZES = {"kinematics": 100, "end_to_end": 10}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, one repeat (smoke test)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only these sections")
    parser.add_argument("--out", type=Path, help="write the markdown here (else print it)")
    args = parser.parse_args(argv)

    names = args.only or list(SECTIONS)
    repeat = 1 if args.quick else args.repeat
    parts = [
        "# Benchmarks\n",
        f"Generated by `python scripts/bench.py` on {datetime.date.today().isoformat()}.\n",
        f"- Machine: {machine()}",
        "- Versions: "
        + ", ".join(
            f"{p} {version(p)}" for p in ("allscan-sim", "numpy", "mujoco", "py-opw-kinematics", "trimesh")
        ),
        "",
    ]
    for name in names:
        size = QUICK_SIZES[name] if args.quick else FULL_SIZES[name]
        parts.append(SECTIONS[name](size, repeat))
    text = "\n".join(parts)
    if args.out:
        args.out.write_text(text)
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
