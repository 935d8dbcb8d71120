"""The ``allscan`` command.

    allscan run [SCENARIO] --out DIR [--seed N] [--no-rrd]   simulate a scan, write outputs
    allscan view DIR|FILE.rrd [--web]                         open the recording in Rerun
    allscan defaults                                          print every scenario key and default

Exit codes: 0 all checks passed, 1 a check failed, 2 invalid input (one-line message),
70 internal error, 74 input/output error, 130 interrupted (SIGINT), 143 terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
from pathlib import Path

from . import config, junit, outputs, pipeline, report, scanning, viewer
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
    sub.add_parser("defaults", help="print every scenario key with its default, as TOML")
    return parser


def _progress(enabled: bool):
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=0, unit="frame", desc="scanning", file=sys.stderr, leave=False)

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
    out_dir = outputs.prepare_output_dir(args.out)
    dirs = (
        [out_dir]
        if len(jobs) == 1
        else [outputs.prepare_output_dir(outputs.subfolder(out_dir, n)) for n in names]
    )
    for scenario, folder in zip(scenarios, dirs, strict=True):
        outputs.refuse_overwriting_inputs(folder, scenario.inputs())
    workers, note = scanning.usable_workers(args.workers)
    if note:
        print(f"allscan: {note}", file=sys.stderr)
    recording, show = not args.no_rrd, not args.quiet and sys.stderr.isatty()
    options = {"recording": recording, "max_points": args.max_points}
    failed: list[str] = []
    written: list[str] = []
    suites: list[junit.Suite] = []

    def finished(name: str, folder: Path, summary: str, failures: list[str], suite: junit.Suite) -> None:
        written.append(f"{name} ({folder})")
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
            left = [n for n in names if not any(w.startswith(f"{n} (") for w in written)]
            exc.add_note(f"written: {', '.join(written) or 'none'}; not written: {', '.join(left)}")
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


def _view(args) -> int:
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
        return _run(args)
    except outputs.OutputError as exc:
        _error(f"allscan: error: {_described(exc)}")
        return EXIT_IO
    except AllscanError as exc:
        _error(f"allscan: error: {_described(exc)}")
        return EXIT_INVALID
    except Interrupted as stop:
        name = signal.Signals(stop.signum).name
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
