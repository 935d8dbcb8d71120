"""The ``allscan`` command.

    allscan run [SCENARIO] --out DIR [--seed N] [--no-rrd]   simulate a scan, write outputs
    allscan sweep SWEEP.toml --out DIR                        a study: parameters varied
    allscan workspace [SCENARIO] --out DIR                    the work window: part placements
    allscan acceptance [PRESET|SCENARIO] [--out DIR]          virtual VDI/VDE 2634-3 acceptance test
    allscan view DIR|FILE.rrd [--web]                         open the recording in Rerun
    allscan export RUN_DIR|SCENARIO [--fanuc] [--name N]     the robot program (.LS, joints CSV/JSON)
    allscan defaults                                          print every scenario key and default

Exit codes: 0 all checks passed (a study: every point ran), 1 a check failed (a study: a point
failed), 2 invalid input (one-line message), 70 internal error, 74 input/output error,
130 interrupted (SIGINT), 143 terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import os
import signal
import sys
import time
import tomllib
from pathlib import Path

# The command draws nothing with MuJoCo's OpenGL: unless the user chose a backend, MuJoCo's import
# then skips loading one (GLFW: about 40 ms of the start-up, BENCHMARKS.md).
os.environ.setdefault("MUJOCO_GL", "disable")

from . import (
    acceptance,
    config,
    engine,
    export,
    junit,
    outputs,
    pipeline,
    report,
    scanning,
    study,
    sweep,
    workspace,
)
from .errors import AllscanError
from .estimate import MAX_POINTS
from .scenario import Scenario

EXIT_OK, EXIT_CHECK_FAILED, EXIT_INVALID, EXIT_INTERNAL, EXIT_IO = 0, 1, 2, 70, 74


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived; unwinds like KeyboardInterrupt so cleanups run."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


EPILOG = """\
outputs (in --out DIR, written atomically):
  metrics.json  metrics, the resolved scenario, each check with value, threshold, pass/fail
  cloud.ply     accepted points (m, world frame) with normal, incidence, stand-off error, frame
  joints.csv    per frame: time, q1..q6 (deg, DH), FANUC J3, waypoint and its status
  waypoints.csv per waypoint: position, normal, status, tilt and roll used, why unreachable
  cells.csv     per target cell: area, points, density, sampled fraction, deviation
  coverage.png  the target coloured by coverage, holes marked
  report.md     summary, checks, holes, deviation and the picture
  scan.rrd      Rerun recording (skip with --no-rrd)
  --junit FILE  the checks as JUnit XML (one test suite per scenario), for CI test reporters

exit codes: 0 all checks passed, 1 a check failed, 2 invalid input (or a run beyond its
            budget), 70 internal error, 74 input/output error (disk full, unwritable),
            130 interrupted (SIGINT), 143 terminated (SIGTERM); on 2, 70, 74, 130 and 143 the
            outputs of the scenario that failed stay as they were (the message says what was
            written)
"""


STUDY_EPILOG = """\
outputs (in --out DIR):
  points/<id>/     per point the outputs of `allscan run` on its scenario (metrics.json holds it);
                   <id> is a hash of the resolved scenario: a re-run skips the finished points
  results.parquet  one row per point: the varied values, status, every scalar metric, wall time
  results.csv      the same table
  plots/*.png      the plots; index.html shows them with the table

engines: --engine auto (Ray if installed, else a process pool), ray (a local Ray instance, or the
cluster at --address / RAY_ADDRESS), pool, inline (this process)

exit codes: 0 every point ran, 1 a point failed (its row says why), 2 invalid input (nothing
            written), 70 internal error, 130 interrupted (SIGINT), 143 terminated (SIGTERM); an
            interrupted study keeps its finished points: run the same command again to finish it
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own errors: one line, exit 2
        self.exit(EXIT_INVALID, f"allscan: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="allscan",
        description="Simulate scan paths of a FANUC S-430iW with a MetraSCAN-R laser line scanner in MuJoCo.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser(
        "run",
        help="simulate a scenario and write its outputs",
        description="Simulate the scan of SCENARIO (a TOML file; none: the embedded default)"
        " and write its outputs.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    run.add_argument(
        "scenario",
        nargs="*",
        type=Path,
        help="scenario TOML file(s) (default: the embedded default scenario); with several, each "
        "writes to DIR/<its file name without .toml>/",
    )
    run.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="output directory (created if needed)"
    )
    run.add_argument("--seed", type=int, help="override scanner.seed (the noise seed)")
    run.add_argument("--no-rrd", action="store_true", help="do not write the Rerun recording scan.rrd")
    run.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="processes to use: one scenario's frames are spread over them, several scenarios run "
        "side by side (results are identical to --workers 1)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    run.add_argument(
        "--junit",
        type=Path,
        metavar="FILE",
        help="also write the checks as JUnit XML to FILE (one test suite per scenario, one test case "
        "per check), for the test reporters of GitLab, Jenkins and GitHub",
    )
    run.add_argument(
        "--dry-run",
        action="store_true",
        help="plan the path and print the plan and the cost estimate (frames, rays, points, disk); "
        "scan nothing, write nothing",
    )
    run.add_argument(
        "--max-points",
        type=int,
        default=MAX_POINTS,
        metavar="N",
        help=f"refuse a run that could measure more than N points (default {MAX_POINTS:,})",
    )
    view = sub.add_parser(
        "view",
        help="open a recording in the Rerun viewer",
        description="Open a run's recording (DIR/scan.rrd, or an .rrd file) in Rerun's native viewer, "
        "or with --web serve the web viewer on localhost and print its URL (Ctrl-C stops it).",
    )
    view.add_argument("path", type=Path, metavar="DIR|FILE.rrd", help="a run's --out folder or a recording")
    view.add_argument(
        "--web",
        action="store_true",
        help="serve the recording and the web viewer on one port (read-only) and print its URL",
    )
    view.add_argument(
        "--port", type=int, default=9090, help="port of the web viewer (default 9090; 0: any free port)"
    )
    view.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0: every interface, "
        "so that other machines can open it)",
    )
    sub.add_parser("defaults", help="print every scenario key with its default, and the scanner presets")
    _export_parser(sub)
    sweep_cmd = sub.add_parser(
        "sweep",
        help="run a study: a base scenario with parameters varied (grid, random, LHS, Optuna)",
        description="Run the study of SWEEP.toml: every point an ordinary scenario, run on Ray or a "
        "process pool, collected into a table, plots and a page. The file format: README, Studies.",
        epilog=STUDY_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sweep_cmd.add_argument("sweep", type=Path, metavar="SWEEP.toml", help="the sweep file")
    _study_options(sweep_cmd)
    space = sub.add_parser(
        "workspace",
        help="the work window: part placements on the floor, their reach, coverage and cycle time",
        description="Place the part of SCENARIO (none: the embedded default) at every point of a floor "
        "grid (optionally turned about z), compute the reachable fraction of its target from the IK of "
        "the waypoints, scan each placement, and map the floor.",
        epilog=STUDY_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    space.add_argument(
        "scenario", nargs="?", type=Path, help="scenario TOML file (default: the embedded default)"
    )
    space.add_argument(
        "--x",
        default=workspace.DEFAULT_X,
        metavar="MIN:MAX:STEP",
        help=f"part x positions, mm: MIN:MAX:STEP or a,b,c (default {workspace.DEFAULT_X})",
    )
    space.add_argument(
        "--y",
        default=workspace.DEFAULT_Y,
        metavar="MIN:MAX:STEP",
        help=f"part y positions, mm (default {workspace.DEFAULT_Y})",
    )
    space.add_argument(
        "--rz",
        default="0",
        metavar="DEG,...",
        help="turns of the part about z, degrees (mesh parts; default 0)",
    )
    space.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a scenario key on the base (TOML value), e.g. scanner.frame_rate_hz=10",
    )
    space.add_argument(
        "--reach-only", action="store_true", help="only the reachable fraction (IK, seconds); no scans"
    )
    _study_options(space)
    test = sub.add_parser(
        "acceptance",
        help="a virtual VDI/VDE 2634 Part 3 acceptance test of a scanner preset",
        description="Scan calibrated artefacts (a sphere in 5 positions, a ball bar in 7, a plate in 5 "
        "orientations) in the cell with the scanner of PRESET (a scanner.model; default: that of the "
        "default scenario) or of a SCENARIO file's [scanner] table, and compare the probing errors "
        "P_F and P_S, the sphere-spacing error SD and the flatness error F with its specification.",
        epilog="exit codes: 0 every figure within its specification, 1 one exceeds it, 2 invalid input",
    )
    test.add_argument(
        "scanner",
        nargs="?",
        metavar="PRESET|SCENARIO",
        help=f"one of {', '.join(config.PRESETS)}, or a .toml file",
    )
    test.add_argument("--out", type=Path, metavar="DIR", help="write acceptance.json and acceptance.rrd here")
    test.add_argument("--no-rrd", action="store_true", help="with --out: no recording")
    test.add_argument("--seed", type=int, help="override scanner.seed (the errors' seed)")
    test.add_argument("--quiet", action="store_true", help="no progress and no table")
    return parser


EXPORT_EPILOG = """\
files (in --out DIR; default: the run folder), written atomically:
  NAME.LS       FANUC ASCII program: joint P[] (controller convention, J3 coupled, deg), J moves
                between passes, L moves along them, the laser on a digital output; a long one is
                a main NAME.LS CALLing NAME_01.LS, NAME_02.LS ... (--max-lines)
  NAME.csv      one row per frame: time_s, j1_deg .. j6_deg (controller convention), laser
  NAME.json     the frames and the program's points
without --fanuc, --csv or --json all three are written

exit codes: 0 written, 2 invalid input (nothing written), 74 input/output error
"""


def _export_parser(sub) -> None:
    cmd = sub.add_parser(
        "export",
        help="the robot program of a run (FANUC .LS) and its joints (CSV, JSON)",
        description="Write the motion of a run (an `allscan run --out` folder: its metrics.json and "
        "joints.csv) or of a SCENARIO file (planned here, not scanned) as a robot program.",
        epilog=EXPORT_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cmd.add_argument(
        "source", type=Path, metavar="RUN_DIR|SCENARIO", help="a run's --out folder or a scenario .toml"
    )
    cmd.add_argument("--fanuc", action="store_true", help="write the FANUC ASCII program NAME.LS")
    cmd.add_argument("--csv", action="store_true", help="write the joints NAME.csv")
    cmd.add_argument("--json", action="store_true", help="write the joints and program points NAME.json")
    cmd.add_argument("--name", metavar="NAME", help="program name (default: the scenario's name in capitals)")
    cmd.add_argument(
        "--out", type=Path, metavar="DIR", help="output folder (default: RUN_DIR; needed for a SCENARIO)"
    )
    cmd.add_argument(
        "--controller",
        default=export.DEFAULT_CONTROLLER,
        metavar="NAME|FILE.toml",
        help=f"controller generation: {', '.join(export.controller_presets())} or a controller file "
        f"(default {export.DEFAULT_CONTROLLER})",
    )
    for flag, key, kind, text in (
        ("--uframe", "uframe", int, "UFRAME_NUM of the program"),
        ("--utool", "utool", int, "UTOOL_NUM of the program (the scanner's beam point)"),
        ("--laser-output", "laser_output", int, "DO[n] that switches the laser"),
        ("--cnt", "cnt", int, "CNT of the L moves along a pass (FINE at its end)"),
        ("--joint-speed", "joint_speed_percent", float, "speed of the J moves, %% of the axis speeds"),
        ("--max-lines", "max_lines", int, "instructions per program before splitting into sub-programs"),
        (
            "--link-tolerance-deg",
            "link_tolerance_deg",
            float,
            "J moves stay this close to the simulated links",
        ),
    ):
        cmd.add_argument(flag, dest=key, type=kind, help=f"{text} (default: the controller file's)")


def _export(args) -> int:
    source = Path(args.source)
    if source.is_dir():
        metrics = source / outputs.METRICS
        try:
            document = json.loads(metrics.read_text())["scenario"]
        except FileNotFoundError:
            raise AllscanError(f"{metrics}: not found (is {source} an `allscan run --out` folder?)") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise AllscanError(f"{metrics}: cannot read the run's scenario: {exc}") from exc
        scenario = Scenario.from_run(document, base_dir=Path.cwd())
        robot, scanner = scenario.robot(), scenario.scanner()
        q, t, scanning = export.read_joints_csv(source / outputs.JOINTS)
        motion = export.Motion(
            q, t, scanning, robot.start, scenario.key("path.speed_mm_s") * 1e-3, 1.0 / scanner.frame_rate
        )
        out = Path(args.out) if args.out is not None else source
    elif source.suffix == ".toml":
        if args.out is None:
            raise AllscanError("--out: needed when exporting a scenario (where to write the program)")
        scenario = Scenario.load(source)
        job = scenario.build()
        planned = pipeline.plan(job)
        robot, scanner = job.robot, job.scanner
        motion = export.Motion.of(planned.trajectory, robot, speed=job.speed, frame_rate=scanner.frame_rate)
        out = Path(args.out)
    else:
        raise AllscanError(f"{source}: not a run folder or a scenario .toml file")
    overrides = {k: getattr(args, k, None) for k in export.CONTROLLER_KEYS}
    controller = export.load_controller(args.controller, overrides)
    name = args.name or export.default_name(scenario.name)
    formats = tuple(f for f in export.FORMATS if getattr(args, f)) or export.FORMATS
    stamp = os.environ.get("SOURCE_DATE_EPOCH")
    when = (
        dt.datetime.fromtimestamp(int(stamp), dt.UTC)
        if stamp and stamp.isdigit()
        else dt.datetime.now(dt.UTC)
    )
    files = export.program_files(
        motion, robot, controller, name=name, formats=formats, comment=scenario.name,
        standoff=scanner.standoff, when=when,
    )  # fmt: skip
    taken = [f for f in files if f.lower() in {n.lower() for n in outputs.OUTPUT_NAMES}]
    if taken:
        raise AllscanError(f"--name: {name!r} would overwrite the run's {taken[0]}; choose another name")
    outputs.check_output_dir(out)
    out = outputs.prepare_output_dir(out)
    with outputs.staging_dir(out) as staging:
        written = outputs.write_outputs(out, {n: _text_writer(t) for n, t in files.items()}, staging=staging)
    _print("wrote " + ", ".join(str(p) for p in written))
    return EXIT_OK


def _text_writer(text: str):
    """A writer of ``text`` into the file it is given (for ``outputs.write_outputs``)."""

    def write(path: Path) -> None:
        path.write_text(text)

    return write


def _study_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="the study folder (created if needed)"
    )
    parser.add_argument(
        "--engine",
        choices=engine.ENGINES,
        default="auto",
        help="where points run (default auto: Ray if installed, else a process pool)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="workers (default: one per CPU of this machine, or of the Ray cluster)",
    )
    parser.add_argument(
        "--address",
        metavar="HOST:PORT",
        help="a Ray cluster to run on (default: RAY_ADDRESS, else a local Ray instance)",
    )
    parser.add_argument(
        "--runtime-env",
        metavar="JSON",
        help='Ray runtime environment for the workers, e.g. \'{"py_modules": ["dist/x.whl"]}\'',
    )
    parser.add_argument(
        "--retries",
        type=int,
        default=1,
        metavar="N",
        help="runs of a point again after its worker died (default 1)",
    )
    parser.add_argument("--rrd", action="store_true", help="write each point's Rerun recording scan.rrd")
    parser.add_argument("--quiet", action="store_true", help="no line per point and no summary")


def _progress(enabled: bool, *, desc: str = "scanning", unit: str = "frame"):
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=0, unit=unit, desc=desc, file=sys.stderr, leave=False)

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)  # tqdm redraws at most every 0.1 s

    return update, bar.close


def _run_one(
    planned: pipeline.Plan,
    out_dir: Path,
    staging: Path,
    *,
    recording: bool,
    workers: int,
    show_progress: bool,
    max_points: int,
) -> tuple[str, list[str], junit.Suite]:
    """Run one job, staged in ``staging``, into ``out_dir``; its summary, its failed checks and
    its JUnit suite."""
    progress, close = _progress(show_progress)
    try:
        run = pipeline.run(
            planned,
            workdir=staging,
            workers=workers,
            progress=progress,
            keep_hits=recording,
            max_points=max_points,
        )
    finally:
        close()
    writer = None
    if recording:
        from . import record  # Rerun is imported only when a recording is made

        writer = record.write_recording
    files = outputs.write_run(run, out_dir, staging=staging, recording=writer)
    return report.summary(run, files), run.failed, junit.Suite.of(run)


def _run(args) -> int:
    if args.workers < 1:
        raise AllscanError(f"--workers: must be at least 1, got {args.workers}")
    if args.max_points < 1:
        raise AllscanError(f"--max-points: must be at least 1, got {args.max_points}")
    paths = args.scenario or [None]
    scenarios = [Scenario.load(p, seed=args.seed) for p in paths]
    jobs = [s.build() for s in scenarios]  # every input error before the first scan
    names = [s.name for s in scenarios]
    if len(set(names)) < len(names):
        raise AllscanError(
            f"scenario: file names must differ, they name the output folders: {', '.join(names)}"
        )
    outputs.check_output_dir(args.out)
    folders = [Path(args.out)] if len(jobs) == 1 else [outputs.subfolder(Path(args.out), n) for n in names]
    for scenario, folder in zip(scenarios, folders, strict=True):
        outputs.refuse_overwriting_inputs(folder, scenario.inputs())
    if args.junit is not None:
        outputs.check_junit_path(args.junit)
        for scenario in scenarios:
            if any(Path(args.junit).resolve() == Path(f).resolve() for f in scenario.inputs()):
                raise AllscanError(f"--junit: {args.junit} would overwrite the input {args.junit}")
    plans = [pipeline.plan(job, max_points=args.max_points) for job in jobs]
    for planned in plans:
        if args.dry_run:
            _print(report.plan_summary(planned))
        planned.estimate.check(max_points=args.max_points, workdir=outputs.existing_parent(args.out))
    if args.dry_run:
        return EXIT_OK
    outputs.prepare_output_dir(args.out)
    dirs = [outputs.prepare_output_dir(folder) for folder in folders]
    workers, note = scanning.usable_workers(args.workers)
    if note:
        print(f"allscan: {note}", file=sys.stderr)
    recording, show = not args.no_rrd, not args.quiet and sys.stderr.isatty()
    options = {"recording": recording, "max_points": args.max_points}
    failed: list[str] = []
    written: dict[str, Path] = {}
    suites: list[junit.Suite] = []

    def finished(name: str, folder: Path, summary: str, failures: list[str], suite: junit.Suite) -> None:
        written[name] = folder
        suites.append(suite)
        if not args.quiet:
            _print(summary)
        failed.extend(f"{name}: {f}" if len(jobs) > 1 else f for f in failures)

    try:
        with contextlib.ExitStack() as stack:
            stagings = [stack.enter_context(outputs.staging_dir(folder)) for folder in dirs]
            work = list(zip(names, plans, dirs, stagings, strict=True))
            if len(jobs) > 1 and workers > 1:
                with scanning.worker_pool(min(workers, len(jobs))) as pool:
                    pending = [
                        (
                            n,
                            d,
                            pool.apply_async(
                                _run_one, (j, d, st), {**options, "workers": 1, "show_progress": False}
                            ),
                        )
                        for n, j, d, st in work
                    ]
                    for name, folder, result in pending:
                        finished(name, folder, *result.get())
            else:
                for name, job, folder, staging in work:
                    finished(
                        name,
                        folder,
                        *_run_one(job, folder, staging, workers=workers, show_progress=show, **options),
                    )
    except BaseException as exc:
        if len(jobs) > 1:
            done = ", ".join(f"{n} ({d})" for n, d in written.items()) or "none"
            exc.add_note(f"written: {done}; not written: {', '.join(n for n in names if n not in written)}")
        elif written:
            exc.add_note(f"the outputs were written to {dirs[0]}")
        raise
    if args.junit is not None:
        outputs.write_junit(args.junit, suites)
        if not args.quiet:
            _print(f"wrote {args.junit}")
    if failed:
        print(f"allscan: checks failed: {', '.join(failed)}", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return EXIT_OK


def _print(text: str) -> None:
    """Print to stdout; a failure to write there is an I/O error of its own."""
    try:
        print(text, flush=True)
    except OSError as exc:
        raise outputs.OutputError(f"standard output: cannot write ({exc.strerror})") from exc


def _runtime_env(text: str | None) -> dict | None:
    if text is None:
        return None
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise AllscanError(f"--runtime-env: not JSON: {exc}") from exc
    if not isinstance(value, dict):
        raise AllscanError(f"--runtime-env: expected a JSON object, got {text!r}")
    return value


def _settings(items: list[str]) -> dict:
    values = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            raise AllscanError(f"--set: expected KEY=VALUE, got {item!r}")
        try:
            values[key.strip()] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            values[key.strip()] = text  # a bare word: a string
    return values


def _progress_printer(args):
    if args.quiet:
        return None

    def show(result: study.PointResult, done: int, total: int) -> None:
        if not result.ran:
            return
        head = f"[{done:>{len(str(total))}}/{total}] {result.id}"
        if result.status != "ok" or result.document is None:
            print(f"{head} failed: {result.error}", file=sys.stderr, flush=True)
            return
        m = result.document["metrics"]
        print(
            f"{head} coverage {m['coverage']:.1%}, cycle {m['total_time_s']:.1f} s "
            f"({result.seconds:.2f} s on {result.host} pid {result.pid})",
            file=sys.stderr,
            flush=True,
        )

    return show


def _engine(args):
    if args.retries < 0:
        raise AllscanError(f"--retries: must be at least 0, got {args.retries}")
    return engine.open_engine(
        args.engine, workers=args.workers, address=args.address, runtime_env=_runtime_env(args.runtime_env)
    )


def _finished(outcome: sweep.Outcome, out_dir: Path, quiet: bool, extra: list[str]) -> int:
    if not quiet:
        print(
            f"study: {len(outcome.rows)} points, {outcome.ran} run now, {outcome.reused} finished before, "
            f"{outcome.failed} failed, in {outcome.seconds:.1f} s on {outcome.engine}"
        )
        for line in extra:
            print(line)
        print(f"wrote {out_dir / 'results.parquet'}, {out_dir / 'results.csv'}, {out_dir / 'index.html'}")
    if outcome.failed:
        print(
            f"allscan: {outcome.failed} point(s) failed; see the status column of the table", file=sys.stderr
        )
        return EXIT_CHECK_FAILED
    return EXIT_OK


def _acceptance(args) -> int:
    if args.scanner is not None and args.scanner.endswith(".toml"):
        scenario = Scenario.load(Path(args.scanner), seed=args.seed)
    else:
        model = config.DEFAULT_SCANNER if args.scanner is None else args.scanner
        text = f"[scanner]\nmodel = {config.toml_value(config.check_value('scanner.model', model))}\n"
        scenario = Scenario(config.parse(text), Path.cwd(), model)
        scenario = scenario if args.seed is None else scenario.with_seed(args.seed, key="--seed")
    scanner = scenario.scanner()
    out_dir = outputs.prepare_output_dir(args.out) if args.out is not None else None
    progress, close = _progress(not args.quiet and sys.stderr.isatty(), desc="placements", unit="placement")
    try:
        result = acceptance.run(
            scanner, scenario.specification(), model=scenario.scanner_model, progress=progress
        )
    finally:
        close()
    files: list[Path] = []
    if out_dir is not None:
        writer = None
        if not args.no_rrd:
            from . import record  # Rerun is imported only when a recording is made

            writer = record.write_acceptance_recording
        with outputs.staging_dir(out_dir) as staging:
            files = outputs.write_acceptance(result, out_dir, staging=staging, recording=writer)
    if not args.quiet:
        print(report.acceptance_text(result))
        if files:
            print("wrote " + ", ".join(str(f) for f in files))
    if not result.passed:
        print(
            f"allscan: acceptance failed: {', '.join(result.failed) or 'unreachable frames'}", file=sys.stderr
        )
        return EXIT_CHECK_FAILED
    return EXIT_OK


def _sweep(args) -> int:
    spec = study.load_sweep(args.sweep)
    points = sweep.plan(spec)  # every point checked before anything runs or is written
    with _engine(args) as eng:
        out_dir = outputs.prepare_output_dir(args.out)
        outcome = sweep.run(
            spec,
            points,
            out_dir,
            eng,
            recording=args.rrd,
            retries=args.retries,
            progress=_progress_printer(args),
        )
    best = sweep.best_line(spec, outcome.rows, outcome.best) if outcome.best else []
    return _finished(outcome, out_dir, args.quiet, best)


def _workspace(args) -> int:
    base = Scenario.load(args.scenario)
    if args.set:
        values = _settings(args.set)
        for key in values:
            config.resolve_key(key, base.part_type)
        base = base.with_values(values)
    window = workspace.layout(
        workspace.axis(args.x, name="--x"),
        workspace.axis(args.y, name="--y"),
        workspace.axis(args.rz, name="--rz"),
    )
    points = workspace.plan(base, window)  # every placement checked before anything runs or is written
    if args.reach_only:
        out_dir = outputs.prepare_output_dir(args.out)
        outcome, top, _ = workspace.run(base, window, points, out_dir, None)
    else:
        with _engine(args) as eng:
            out_dir = outputs.prepare_output_dir(args.out)
            outcome, top, _ = workspace.run(
                base, window, points, out_dir, eng, recording=args.rrd, retries=args.retries,
                progress=_progress_printer(args),
            )  # fmt: skip
    marks = [workspace.mark_line(m.label, m.x_mm, m.y_mm, outcome.rows) for m in workspace.MARKS]
    return _finished(
        outcome, out_dir, args.quiet, [*marks, f"best: {workspace.describe_row(top)}" if top else ""]
    )


def _view(args) -> int:
    from . import viewer  # http.server and Rerun: only this command needs them

    rrd = viewer.recording_path(args.path)
    if not args.web:
        return viewer.open_native(rrd)
    with viewer.serve_web(rrd, port=args.port, bind=args.bind) as url:
        print(f"serving {rrd} in the Rerun web viewer (Ctrl-C to stop):\n{url}", flush=True)
        try:
            while True:
                time.sleep(3600)
        except Interrupted:
            return EXIT_OK


def _one_line(message: object) -> str:
    return " ".join(str(message).split())


def _described(exc: BaseException) -> str:
    """The error's message and its notes (what a multi-scenario run wrote), on one line."""
    return _one_line("; ".join([str(exc), *getattr(exc, "__notes__", [])]))


def _error(line: str) -> None:
    """Print an error line to stderr, even where stdout is broken (stdout is then dropped)."""
    try:
        sys.stdout.flush()
    except OSError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's exit flush must not fail
    print(line, file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    previous = {
        signum: signal.signal(signum, _raise_interrupted) for signum in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        if args.command == "view":
            return _view(args)
        if args.command == "defaults":
            print(config.defaults_toml())
            return EXIT_OK
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "workspace":
            return _workspace(args)
        if args.command == "acceptance":
            return _acceptance(args)
        if args.command == "export":
            return _export(args)
        return _run(args)
    except outputs.OutputError as exc:
        _error(f"allscan: error: {_described(exc)}")
        return EXIT_IO
    except AllscanError as exc:
        _error(f"allscan: error: {_described(exc)}")
        return EXIT_INVALID
    except Interrupted as stop:
        name = signal.Signals(stop.signum).name
        if args.command in ("sweep", "workspace"):
            _error(
                f"allscan: interrupted by {name}; the finished points are kept in {args.out}, the table was "
                "not written: run the same command again to finish the study"
            )
        else:
            done = "; ".join(getattr(stop, "__notes__", [])) or "outputs not written or changed"
            _error(f"allscan: interrupted by {name}; {done}")
        return 128 + stop.signum
    except Exception as exc:  # a bug: still one line, outputs untouched, the traceback on request
        if os.environ.get("ALLSCAN_DEBUG"):
            raise
        done = "; ".join(getattr(exc, "__notes__", [])) or "outputs not written or changed"
        _error(
            f"allscan: internal error: {type(exc).__name__}: {_one_line(exc)}; {done} "
            "(set ALLSCAN_DEBUG=1 for the traceback, and please report it)"
        )
        return EXIT_INTERNAL
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
