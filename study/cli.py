"""The ``study`` command line (docs/campaigns.md).

::

    study run SPEC [--out DIR] [--ranks N | --workers N] [--report]
                              # plain: one process; under mpiexec: MPI; --workers: local processes
    study status DIR [--json] # counts by status, failures with their errors, progress, ETA
    study merge DIR           # -> DIR/ensemble.nc           (study.ensemble.merge_campaign)
    study analyze DIR         # -> DIR/analysis.nc + table   (study.analysis.analyze_campaign)
    study report DIR [--html] # -> figures + report.md (+ report.html: study.html_report)
    study bench [ARGS...]     # speed tables                 (study.bench.main)
    study reindex DIR         # rebuild DIR/catalogue.sqlite from the run files
    study --version           # coolgas, git commit, numba, mpi4py, the MPI library, ...

``study run ... --report`` writes report.md and report.html. Every subcommand but ``bench`` takes
``-q/--quiet`` (no progress line, no result lines on success; warnings and errors still go to
stderr) and ``-v/--verbose`` (whole tracebacks of failures); ``bench`` has its own ``-q``, the same
as ``--no-progress``.

``study run --ranks N`` starts ``sys.prefix/bin/mpiexec -n N python -m mpi4py -m study.cli run ...``
itself. Under MPI an unhandled exception on any rank aborts the whole job (``comm.Abort``), so
no rank waits forever for a dead one.

Exit codes: see :data:`EXIT_CODES` (printed by ``study --help``). ``study run`` exits with 75 when SIGTERM (a
batch system's time limit) stopped it with work left: the runs in flight were checkpointed; run the same
command again (resubmit the job) to continue (jobs/slurm/campaign.sbatch does).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

# the campaign's exit codes (``study run`` stopped by SIGTERM with work left: EXIT_RESUBMIT, 75)
from study.stopping import EXIT_FAILED_RUNS as EXIT_FAILED
from study.stopping import EXIT_LOCKED, EXIT_OK, EXIT_RESUBMIT, EXIT_USAGE

EXIT_INTERRUPTED = 130
#: Every exit code of ``study`` (the epilog of ``study --help``; ``bench`` has its own, 0/1/2).
EXIT_CODES = (
    (EXIT_OK, "success: every run of the campaign is done (run), the command did its work (others)"),
    (EXIT_FAILED, "some run failed (run, status), or the command failed (merge, analyze, report, --report)"),
    (EXIT_USAGE, "bad usage: bad arguments or spec, no such campaign directory, unreadable catalogue"),
    (
        EXIT_LOCKED,
        "the campaign directory could not be locked: another `study run` or `study reindex` holds it, "
        "or its file system has no file locks (then COOLGAS_NO_LOCK=1 runs without the lock)",
    ),
    (
        EXIT_RESUBMIT,
        "`study run` stopped by SIGTERM (e.g. a batch system's time limit, `sbatch --signal`) with work "
        "left: every run in flight was checkpointed where it stopped and the catalogue written; run the "
        "same command again (resubmit the job) to continue, bit for bit (jobs/slurm/campaign.sbatch does)",
    ),
    (EXIT_INTERRUPTED, "interrupted by Ctrl-C (a plain `study run`; run it again to resume)"),
)
#: Seconds a failing rank waits between writing its traceback and MPI_Abort: the launcher tears the
#: job down on the abort and can drop stderr it has not forwarded yet.
ABORT_GRACE_S = 1.0


def _default_out(spec: str) -> str:
    """``./<campaign name>`` ([campaign].name of the spec, else the file's stem)."""
    try:
        from study.spec import tomllib

        name = tomllib.loads(Path(spec).read_text()).get("campaign", {}).get("name")
        if isinstance(name, str) and name and "/" not in name:
            return name
    except Exception:  # noqa: BLE001 - the spec's errors are reported by `run` itself
        pass
    return Path(spec).stem


def _optional(module: str, func: str, what: str):
    """Import ``module.func`` lazily; raise a clear error when that part is not installed."""
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        if exc.name != module and not (exc.name or "").startswith(module):
            raise
        raise LookupError(f"`study {what}` is not available: module {module} is missing ({exc})") from None
    fn = getattr(mod, func, None)
    if fn is None:
        raise LookupError(f"`study {what}` is not available: {module}.{func} is missing")
    return fn


# ---- --version ----------------------------------------------------------------------------------
def version_text() -> str:
    """``study --version``: coolgas and its git commit, and every library that affects results,
    with the MPI library's own version string (first line; run files keep all of it)."""
    from study.io import provenance

    prov = provenance()
    mpi = " ".join((prov["mpi_library_version"].strip().splitlines() or ["unknown"])[0].split())
    lines = [
        f"coolgas {prov['coolgas_version']} (git commit {prov['git_commit']})",
        f"numba {prov['numba_version']} (llvmlite {prov['llvmlite_version']})",
        f"mpi4py {prov['mpi4py_version']}",
        f"MPI library: {mpi}",
        f"numpy {prov['numpy_version']}, scipy {prov['scipy_version']}, xarray {prov['xarray_version']}, "
        f"netCDF4 {prov['netCDF4_version']}, h5py {prov['h5py_version']}",
        f"Python {prov['python_version']} on {prov['platform']}",
    ]
    return "\n".join(lines)


class _VersionAction(argparse.Action):
    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit(EXIT_OK)


# ---- run ----------------------------------------------------------------------------------------
def _run_report(out: str, quiet: bool = False) -> int:
    """merge + analyze + report (report.md, then report.html) on a finished campaign directory
    (each step if it exists; report.html only when report.md was just written)."""
    code = EXIT_OK
    reported = False
    for module, func, what in (
        ("study.ensemble", "merge_campaign", "merge"),
        ("study.analysis", "analyze_campaign", "analyze"),
        ("study.report", "report_campaign", "report"),
        ("study.html_report", "write_html_report", "report --html"),
    ):
        if what == "report --html" and not reported:
            continue
        try:
            fn = _optional(module, func, what)
        except LookupError as exc:
            print(f"study: --report: skipped: {exc}", file=sys.stderr)
            continue
        try:
            result = fn(out)
        except Exception:  # noqa: BLE001 - report the step's failure and go on
            traceback.print_exc()
            print(f"study: --report: `study {what} {out}` failed", file=sys.stderr)
            code = EXIT_FAILED
            continue
        reported = reported or what == "report"
        if not quiet:
            _print_result(what, result)
    return code


def _launch(args, argv_rest: list[str]) -> int:
    from study.coordinator import mpiexec_path

    mpiexec = mpiexec_path()
    if mpiexec is None:
        print(
            f"study: --ranks {args.ranks}: no mpiexec in {sys.prefix}/bin or on PATH "
            "(pip install mpich, or see docs/campaigns.md#using-the-clusters-own-mpi)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    cmd = [
        mpiexec,
        "-n",
        str(args.ranks),
        sys.executable,
        "-m",
        "mpi4py",
        "-m",
        "study.cli",
        "run",
        args.spec,
        "--out",
        args.out,
        *argv_rest,
    ]
    if args.progress is None and sys.stderr.isatty():
        cmd.append("--progress")  # mpiexec pipes the ranks' stderr: tell rank 0 it is a terminal
    elif args.progress is False:
        cmd.append("--no-progress")
    if args.wall_time is not None:
        cmd += ["--wall-time", repr(args.wall_time)]
    job = subprocess.Popen(cmd)
    # SIGTERM to this process (a time limit) goes on to mpiexec, which forwards it to the ranks
    previous = signal.signal(signal.SIGTERM, lambda *_: job.send_signal(signal.SIGTERM))
    try:
        rc = job.wait()
    finally:
        signal.signal(signal.SIGTERM, previous)
    if rc in (EXIT_OK, EXIT_FAILED):
        _print_failures(args)
    if args.report and rc in (EXIT_OK, EXIT_FAILED):
        rc = max(rc, _run_report(args.out, quiet=args.quiet))
    return rc


def _print_failures(args) -> None:
    """``study run -v``: the whole error text of every failed run (from the catalogue)."""
    if not args.verbose:
        return
    try:
        failed = status_summary(args.out)["failed"]
    except Exception:  # noqa: BLE001 - an extra; the run's own summary has been printed
        return
    for r in failed:
        print(f"study: {r['label']} ({r['run_id'][:12]}) failed:", file=sys.stderr)
        print("  " + "\n  ".join(r["traceback"].splitlines() or ["?"]), file=sys.stderr)


def cmd_run(args) -> int:
    from study.coordinator import get_comm, launched_by_mpi, run_campaign

    args.out = args.out or _default_out(args.spec)
    if args.quiet and args.progress is None:
        args.progress = False
    if getattr(args, "workers", None) is not None:
        return _run_workers(args)
    if args.ranks is not None and not launched_by_mpi():
        if args.ranks < 1:
            print(f"study: --ranks {args.ranks}: must be >= 1", file=sys.stderr)
            return EXIT_USAGE
        rest = [
            a
            for a, on in (
                ("--in-process", args.in_process),
                ("--no-retry-failed", args.no_retry_failed),
                ("--quiet", args.quiet),
            )
            if on
        ]
        return _launch(args, rest)
    comm = get_comm()

    def go() -> int:
        result = run_campaign(
            args.spec,
            args.out,
            comm=comm,
            in_process=args.in_process,
            retry_failed=not args.no_retry_failed,
            show_progress=args.progress,
            wall_time=args.wall_time,
        )
        if comm.rank != 0:
            return EXIT_OK if result.exit_code in (EXIT_OK, EXIT_FAILED) else result.exit_code
        if result.message:
            print(f"study: {result.message}", file=sys.stderr)
        code = result.exit_code
        if code in (EXIT_OK, EXIT_FAILED):
            _print_failures(args)
        if args.report and code in (EXIT_OK, EXIT_FAILED):
            code = max(code, _run_report(args.out, quiet=args.quiet))
        return code

    if not launched_by_mpi():
        try:
            return go()
        except KeyboardInterrupt:
            print(
                f"\nstudy: interrupted; `study run {args.spec} --out {args.out}` resumes",
                file=sys.stderr,
            )
            return EXIT_INTERRUPTED
    try:
        code = go()
    except BaseException:  # noqa: BLE001 - any escape on one rank would leave the others waiting
        _abort_job(comm, args.out)
        raise
    if code != EXIT_OK:
        # A clean ending with a non-zero code (failed runs, locked directory): finalize MPI here,
        # so that `python -m mpi4py` does not turn the exit code into an MPI_Abort of the job.
        from mpi4py import MPI

        if not MPI.Is_finalized():
            MPI.Finalize()
    return code


def _run_workers(args) -> int:
    """``study run SPEC --workers N``: N local worker processes, no MPI (study.coordinator.run_local)."""
    from study import catalogue as cat
    from study.coordinator import launched_by_mpi, run_local
    from study.spec import SpecError

    if launched_by_mpi():
        print(
            "study: --workers starts local worker processes without MPI; under mpiexec leave it out "
            "(every MPI rank is a worker)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    if args.workers < 1:
        print(f"study: --workers {args.workers}: must be >= 1", file=sys.stderr)
        return EXIT_USAGE
    if args.in_process and args.workers > 1:
        print(
            f"study: --in-process runs the runs in one process; not with --workers {args.workers}",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        result = run_local(
            args.spec,
            args.out,
            args.workers,
            in_process=args.in_process,
            retry_failed=not args.no_retry_failed,
            progress=args.progress,
            wall_time=args.wall_time,
        )
    except (SpecError, cat.CatalogueError) as exc:
        print(f"study: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except cat.CampaignLocked as exc:
        print(f"study: {exc}", file=sys.stderr)
        return EXIT_LOCKED
    except KeyboardInterrupt:
        print(f"\nstudy: interrupted; `study run {args.spec} --out {args.out}` resumes", file=sys.stderr)
        return 130
    code = result.exit_code
    if args.report and code in (EXIT_OK, EXIT_FAILED):
        code = max(code, _run_report(args.out, quiet=args.quiet))
    return code


def _abort_job(comm, out) -> None:
    """Report an unhandled error of this rank and abort the whole MPI job (never returns normally).

    The traceback goes to stderr and to ``<out>/abort-rank<R>.txt``: the file survives when the
    launcher loses the output of a job it kills (or the batch system's log is gone).
    """
    from solver.atomic import atomic_write_text
    from study import layout

    text = traceback.format_exc()
    saved = layout.abort_file(out, comm.rank)
    try:
        saved.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(saved, f"{time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n{text}")
    except OSError:
        saved = None
    sys.stderr.write(text)
    sys.stderr.write(f"study: rank {comm.rank}: unhandled error; aborting the MPI job\n")
    if saved is not None:
        sys.stderr.write(f"study: rank {comm.rank}: traceback saved in {saved}\n")
    sys.stderr.flush()
    time.sleep(ABORT_GRACE_S)
    comm.Abort(1)


# ---- status -------------------------------------------------------------------------------------
def status_summary(directory: str | Path) -> dict:
    """What ``study status`` shows, as plain data (``study status DIR --json`` prints it).

    Keys: ``campaign``, ``directory`` (as given), ``coordinator_running``, ``ranks`` (of the running
    coordinator, else None), ``runs`` (``total`` and the count of every status), ``progress``
    (fraction of the expected work done, None without cost estimates), ``eta_s`` (seconds, only while
    a coordinator runs and its rate is known), ``collision_rate`` (collisions/s of the running
    coordinator), ``resume_needed`` (work left and no coordinator), ``done`` (``runs``,
    ``run_time_s``, ``collisions``), ``running`` and ``failed`` (one entry per run: ``label``,
    ``run_id``, ``attempts``, ``rank``, ``host``; ``progress`` for running runs, ``error`` (last line)
    and ``traceback`` (the whole error text) for failed ones).

    Raises FileNotFoundError or :class:`study.catalogue.CatalogueError` without a readable catalogue.
    """
    from study import catalogue as cat
    from study import layout

    directory = Path(directory)
    with cat.Catalogue(directory / layout.CATALOGUE_NAME, readonly=True) as catalogue:
        rows = catalogue.rows()
        meta = catalogue.meta()
    counts = dict.fromkeys(cat.STATUSES, 0)
    for r in rows:
        counts[r.status] += 1
    active = cat.is_locked(directory)
    total = sum(r.expected_cost or 0.0 for r in rows)
    done = sum(
        (r.expected_cost or 0.0)
        * (1.0 if r.status == "done" else (r.progress or 0.0) if r.status == "running" else 0.0)
        for r in rows
    )
    left = sum((r.expected_cost or 0.0) for r in rows if r.status == "pending") + sum(
        (r.expected_cost or 0.0) * (1.0 - (r.progress or 0.0)) for r in rows if r.status == "running"
    )
    rate = meta.get("cost_rate")
    walls = [r.wall_time for r in rows if r.status == "done" and r.wall_time]
    return {
        "campaign": str(meta.get("name", directory.name)),
        "directory": str(directory),
        "coordinator_running": bool(active),
        "ranks": meta.get("ranks") if active else None,
        "runs": {"total": len(rows), **counts},
        "progress": done / total if total else None,
        "eta_s": left / rate if active and rate else None,
        "collision_rate": meta.get("collision_rate") if active and rate else None,
        "resume_needed": bool(left and not active),
        "done": {
            "runs": len(walls),
            "run_time_s": float(sum(walls)),
            "collisions": int(sum(r.collisions or 0 for r in rows if r.status == "done")),
        },
        "running": [
            {
                "label": r.label,
                "run_id": r.run_id,
                "rank": r.rank,
                "host": r.host,
                "progress": r.progress or 0.0,
                "attempts": r.attempts,
            }
            for r in rows
            if r.status == "running"
        ],
        "failed": [
            {
                "label": r.label,
                "run_id": r.run_id,
                "attempts": r.attempts,
                "rank": r.rank,
                "host": r.host,
                "error": ((r.error or "").strip().splitlines() or ["?"])[-1],
                "traceback": (r.error or "").strip(),
            }
            for r in rows
            if r.status == "failed"
        ],
    }


def _print_status(st: dict, verbose: bool, quiet: bool) -> None:
    from study import catalogue as cat
    from study.progress import format_duration

    active = st["coordinator_running"]
    print(
        f"campaign {st['campaign']} in {st['directory']}: "
        + ("a coordinator is running" if active else "no coordinator running")
        + (f" ({st['ranks']} ranks)" if active and st["ranks"] else "")
    )
    runs = st["runs"]
    print(f"  runs: {runs['total']} total, " + ", ".join(f"{runs[s]} {s}" for s in cat.STATUSES))
    if quiet:
        return
    line = (
        f"  progress: {100.0 * st['progress']:.1f} % of the expected work"
        if st["progress"] is not None
        else "  progress: -"
    )
    if st["eta_s"] is not None:
        line += f", ETA {format_duration(st['eta_s'])}"
        if st["collision_rate"]:
            line += f" at {st['collision_rate']:.3g} collisions/s"
    elif st["resume_needed"]:
        line += "; not running (resume with `study run`)"
    print(line)
    d = st["done"]
    if d["runs"]:
        print(
            f"  done: {d['runs']} run{'s' if d['runs'] != 1 else ''}, "
            f"{d['run_time_s']:.1f} s of run time, {d['collisions']:.3g} collisions after t = 0"
        )
    for r in st["running"]:
        print(
            f"  running: {r['label']} ({r['run_id'][:12]}) on rank {r['rank']} ({r['host']}): "
            f"{100.0 * r['progress']:.0f} %, attempt {r['attempts']}"
        )
    if st["failed"]:
        print(f"  failed ({len(st['failed'])}):")
        for r in st["failed"]:
            print(
                f"    {r['label']} ({r['run_id'][:12]}), attempt {r['attempts']}, rank {r['rank']} "
                f"({r['host']}): {r['error']}"
            )
            if verbose and r["traceback"]:
                print("      " + "\n      ".join(r["traceback"].splitlines()))


def cmd_status(args) -> int:
    from study import catalogue as cat

    try:
        st = status_summary(args.dir)
    except (FileNotFoundError, cat.CatalogueError) as exc:
        print(f"study: {exc}", file=sys.stderr)
        return EXIT_USAGE
    code = EXIT_FAILED if st["failed"] else EXIT_OK
    if args.json:
        print(json.dumps({**st, "exit_code": code}, indent=2))
    else:
        _print_status(st, verbose=args.verbose, quiet=args.quiet)
    return code


# ---- reindex ------------------------------------------------------------------------------------
def cmd_reindex(args) -> int:
    from study import catalogue as cat
    from study import layout
    from study.spec import SpecError, load_spec

    directory = Path(args.dir)
    if not directory.is_dir():
        print(f"study: {directory}: no such campaign directory", file=sys.stderr)
        return EXIT_USAGE
    if not layout.runs_dir(directory).is_dir() and not (directory / layout.SPEC_COPY).exists():
        print(
            f"study: {directory}: not a campaign directory "
            f"(no {layout.RUNS_DIR}/ and no {layout.SPEC_COPY}); "
            "nothing to reindex",
            file=sys.stderr,
        )
        return EXIT_USAGE
    runs = ()
    spec_path = Path(args.spec) if args.spec else directory / layout.SPEC_COPY
    if spec_path.exists():
        try:
            runs = load_spec(spec_path).runs
        except SpecError as exc:
            print(f"study: reindex: ignoring the spec ({exc}); files only", file=sys.stderr)
    try:
        with cat.campaign_lock(directory):
            counts = cat.reindex(directory, runs)
    except cat.CampaignLocked as exc:
        print(f"study: {exc}", file=sys.stderr)
        return EXIT_LOCKED
    if not args.quiet:
        print(
            f"study: rebuilt {directory / layout.CATALOGUE_NAME} from the run files: "
            + ", ".join(f"{n} {s}" for s, n in counts.items())
        )
    return EXIT_OK


# ---- merge / analyze / report / bench -----------------------------------------------------------
def _dispatch(module: str, func: str, what: str, *fn_args, quiet: bool = False, verbose: bool = False) -> int:
    if what != "bench":
        directory = Path(fn_args[0])
        if not directory.is_dir():
            print(f"study {what}: {directory}: no such campaign directory", file=sys.stderr)
            return EXIT_USAGE
    try:
        fn = _optional(module, func, what)
    except LookupError as exc:
        print(f"study: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        result = fn(*fn_args)
    except (OSError, ValueError, KeyError, RuntimeError) as exc:
        # bad inputs (unreadable or inconsistent run files): a message, not a traceback (-v: both)
        if verbose:
            traceback.print_exc()
        print(f"study {what}: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if what == "bench":
        return int(result or 0)
    if not quiet:
        _print_result(what, result)
    return EXIT_OK


def _print_result(what: str, result) -> None:
    """What merge / analyze / report produced: the table (analyze) and the path."""
    if what == "analyze" and isinstance(result, tuple):
        path, table = result
        print(table)
        print(f"study: analysis -> {path}")
    elif what == "report --html":
        print(f"study: html report -> {result}")
    else:
        print(f"study: {what} -> {result}")


def cmd_merge(args) -> int:
    return _dispatch(
        "study.ensemble", "merge_campaign", "merge", args.dir, quiet=args.quiet, verbose=args.verbose
    )


def cmd_analyze(args) -> int:
    return _dispatch(
        "study.analysis", "analyze_campaign", "analyze", args.dir, quiet=args.quiet, verbose=args.verbose
    )


def cmd_report(args) -> int:
    flags = {"quiet": args.quiet, "verbose": args.verbose}
    code = _dispatch("study.report", "report_campaign", "report", args.dir, **flags)
    if code == EXIT_OK and args.html:
        code = _dispatch("study.html_report", "write_html_report", "report --html", args.dir, **flags)
    return code


def cmd_bench(args) -> int:
    return _dispatch("study.bench", "main", "bench", args.args)


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of seconds")
    return value


def _item(key: str, text: str) -> str:
    import textwrap

    return textwrap.fill(text, 100, initial_indent=f"  {key:<4s}", subsequent_indent=" " * 6)


def _exit_codes_text() -> str:
    """The exit codes of :data:`EXIT_CODES`, one item each (``study --help``, ``study run --help``)."""
    return "\n".join(["exit codes:", *(_item(str(code), text) for code, text in EXIT_CODES)])


def _epilog() -> str:
    item = _item
    return "\n".join(
        [
            _exit_codes_text(),
            "",
            "-q/--quiet and -v/--verbose mean the same in every subcommand (bench has its own -q: no "
            "progress lines):",
            item(
                "-q",
                "no progress line and no result lines on success (warnings, errors and the run "
                "summary still go to stderr)",
            ),
            item("-v", "whole tracebacks of failures (failed runs, a failing step)"),
        ]
    )


def _output_flags() -> argparse.ArgumentParser:
    """-q / -v, the same in every subcommand (see the epilog of ``study --help``)."""
    f = argparse.ArgumentParser(add_help=False)
    g = f.add_argument_group("output")
    x = g.add_mutually_exclusive_group()
    x.add_argument("-q", "--quiet", action="store_true", help="no progress line, no result lines on success")
    x.add_argument("-v", "--verbose", action="store_true", help="whole tracebacks of failures")
    return f


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="study",
        description="coolgas campaigns: run, inspect, merge, analyse.",
        epilog=_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--version",
        action=_VersionAction,
        help="print coolgas, its git commit, numba, mpi4py, the MPI library and the other libraries",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    flags = [_output_flags()]

    r = sub.add_parser(
        "run",
        parents=flags,
        help="run or resume a campaign (MPI under mpiexec, else one process)",
        epilog=_exit_codes_text(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("spec", help="campaign spec (TOML), e.g. jobs/demo.toml")
    r.add_argument("--out", help="campaign directory (default: ./<campaign name>)")
    how = r.add_mutually_exclusive_group()
    how.add_argument("--ranks", type=int, help="start mpiexec -n RANKS from this environment")
    how.add_argument(
        "--workers",
        type=int,
        help="run on WORKERS local processes of this machine, without MPI (study.run_campaign)",
    )
    r.add_argument(
        "--report",
        action="store_true",
        help="afterwards: merge, analyze and report (report.md and report.html)",
    )
    r.add_argument(
        "--in-process",
        action="store_true",
        help="run the runs in the rank's own process (debugging; no crash isolation)",
    )
    r.add_argument("--no-retry-failed", action="store_true", help="leave previously failed runs alone")
    r.add_argument(
        "--wall-time",
        type=_seconds,
        metavar="SECONDS",
        help="override [stop] wall_time, the per-run budget (summed over the sessions of a run: "
        "a run that reaches it ends early, stop_reason 'wall_time'); run ids do not change",
    )
    g = r.add_mutually_exclusive_group()
    g.add_argument(
        "--progress",
        dest="progress",
        action="store_const",
        const=True,
        default=None,
        help="live progress line on stderr (default: when stderr is a terminal and not -q)",
    )
    g.add_argument("--no-progress", dest="progress", action="store_const", const=False)
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("status", parents=flags, help="counts by status, failures, progress and ETA")
    s.add_argument("dir")
    s.add_argument(
        "--json",
        action="store_true",
        help="print the status as one JSON object (for scripts; -q/-v do not change it)",
    )
    s.set_defaults(func=cmd_status)

    for name, fn, help_ in (
        ("merge", cmd_merge, "merge the run files into DIR/ensemble.nc"),
        ("analyze", cmd_analyze, "fits -> DIR/analysis.nc and a printed table"),
        ("report", cmd_report, "figures and DIR/report/report.md (--html: also report.html)"),
    ):
        q = sub.add_parser(name, parents=flags, help=help_)
        q.add_argument("dir")
        if name == "report":
            q.add_argument(
                "--html",
                action="store_true",
                help="also write DIR/report/report.html: one self-contained page (figures embedded, "
                "tables, definitions, provenance)",
            )
        q.set_defaults(func=fn)

    b = sub.add_parser("bench", help="speed and run-time-versus-error tables", add_help=False)
    b.add_argument("args", nargs=argparse.REMAINDER)
    b.set_defaults(func=cmd_bench)

    x = sub.add_parser("reindex", parents=flags, help="rebuild DIR/catalogue.sqlite from the run files")
    x.add_argument("dir")
    x.add_argument("--spec", help="campaign spec to list pending runs (default: DIR/campaign.toml)")
    x.set_defaults(func=cmd_reindex)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``study`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["bench"]:  # all of its arguments (--help too) belong to study.bench.main
        return _dispatch("study.bench", "main", "bench", argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:  # `study status DIR | head`: the reader left, nothing is wrong
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0


if __name__ == "__main__":
    sys.exit(main())
