"""The campaign coordinator: rank 0 hands out runs, every rank (rank 0 too) runs them.

Scheme (mpi4py; the same code runs in one process without MPI):

* Rank 0 takes the directory lock (:func:`study.catalogue.campaign_lock`), reconciles the catalogue
  with the run files (files are the truth), and queues the unfinished runs longest expected first
  (:meth:`study.spec.RunSpec.expected_cost`). Its outcome is broadcast, so every rank stops
  cleanly when, e.g., another coordinator holds the directory.
* Workers (ranks >= 1) send ``REQUEST``, get ``WORK`` = ``(run, attempt)`` or ``None`` (stop),
  run it, send back the record (``RESULT``; a failure is a record too, with its traceback) and
  are given the next run. While running they send ``PROGRESS`` about once a second.
* Every rank runs its runs in a helper process (:class:`RunExecutor`, spawned once and reused).
  The rank's own process only talks MPI and waits politely (probe + short sleeps; MPICH's blocking
  receive spins a core). So rank 0 answers requests within milliseconds even while its own run
  holds the GIL in a numba kernel, and a run that crashes its process (segfault, out of memory) is
  a failed run, not a dead campaign.
* Only rank 0 writes the catalogue (batched, one transaction per ~second).
* SIGTERM (a batch system's time limit; ``sbatch --signal``, forwarded by mpiexec/srun to every
  rank) stops the campaign without losing work: no run is handed out any more, every run in flight
  checkpoints at its next sample time (the rank forwards the signal to its helper process; rank 0
  also sends ``STOP`` to the workers, so one signalled rank is enough) and comes back as a pending
  record, the catalogue is flushed, and every rank exits with :data:`EXIT_RESUBMIT`. The next
  ``study run`` continues the checkpointed runs bit for bit.

Messages are small pickled Python objects: results are :class:`study.record.RunRecord`, progress
reports :class:`study.record.RunProgress`, never arrays: workers write their own run files.

Without MPI, :func:`run_local` (``study.run_campaign``, ``study run --workers N``) is the same
coordinator in one process driving N helper processes, worker *i* recorded as rank *i*
(:class:`LocalComm`, :class:`_LocalCoordinator`): same lock, catalogue, run files and resume.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import multiprocessing.connection
import os
import shutil
import signal
import sys
import time
from collections import deque
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from solver.atomic import atomic_write_text, is_temporary
from study import catalogue as cat
from study import io as study_io
from study import layout
from study.progress import ProgressDisplay, format_duration
from study.record import RunProgress, RunRecord
from study.runid import canonical_json
from study.spec import CampaignSpec, RunSpec, SpecError, load_spec, runs_by_cost

TAG_REQUEST = 11  # worker -> 0: {"host": ...}; ready for its first run
TAG_RESULT = 12  # worker -> 0: record of the run just finished; ready for the next
TAG_PROGRESS = 13  # worker -> 0: progress of the run in flight
TAG_WORK = 14  # 0 -> worker: (RunSpec, attempt) or None = no more work
TAG_STOP = 15  # 0 -> worker: checkpoint the run in flight and send it back (the campaign stops)

EXIT_OK, EXIT_FAILED_RUNS, EXIT_USAGE, EXIT_LOCKED = 0, 1, 2, 3
#: Stopped by SIGTERM (a time limit): runs in flight are checkpointed, the campaign is unfinished;
#: run the same command again (resubmit the job). 75 is EX_TEMPFAIL of sysexits.h.
EXIT_RESUBMIT = 75

#: Environment variables that show the process was started by an MPI launcher.
_MPI_ENV = ("PMI_RANK", "PMI_SIZE", "PMIX_RANK", "OMPI_COMM_WORLD_SIZE", "MPI_LOCALNRANKS")
#: Prefixes of the launcher's per-rank variables, withheld from the helper processes.
_LAUNCHER_ENV_PREFIXES = ("PMI_", "PMIX_", "OMPI_", "HYDRA_", "MPI_LOCAL")


def launched_by_mpi() -> bool:
    """True under ``mpiexec``/``srun`` (or when mpi4py.MPI is already imported, e.g. -m mpi4py)."""
    if os.environ.get("COOLGAS_MPI", "") in ("0", "1"):
        return os.environ["COOLGAS_MPI"] == "1"
    return "mpi4py.MPI" in sys.modules or any(k in os.environ for k in _MPI_ENV)


class SerialComm:
    """The part of an MPI communicator the coordinator uses, for one process without MPI."""

    rank = 0
    size = 1

    def bcast(self, obj, root=0):
        return obj

    def Abort(self, code=1):  # noqa: N802 (MPI spelling)
        os._exit(code)


def get_comm():
    """``MPI.COMM_WORLD`` when launched by MPI, else a :class:`SerialComm`."""
    if launched_by_mpi():
        from mpi4py import MPI

        return MPI.COMM_WORLD
    return SerialComm()


#: Longest sleep between polls (s). The sleep doubles from 25 us while nothing happens and
#: starts again at any message, so a busy campaign (short runs) answers within a fraction of a
#: millisecond and a quiet one (long runs) wakes 50 times a second (< 1 % of a core).
MAX_POLL_SLEEP = 0.02


def _backoff(idle: int) -> float:
    """0, 25 us, 50 us, ... up to MAX_POLL_SLEEP as *idle* (polls without news) grows."""
    return 0.0 if idle <= 0 else min(2.5e-5 * (1 << min(idle, 10)), MAX_POLL_SLEEP)


def _sleep_backoff(idle: int) -> None:
    if idle > 0:
        time.sleep(_backoff(idle))


def _polite_recv(comm, source: int, tag: int):
    idle = 0
    while not comm.iprobe(source=source, tag=tag):
        idle += 1
        _sleep_backoff(idle)
    return comm.recv(source=source, tag=tag)


def _polite_barrier(comm) -> None:
    """Barrier that sleeps while it waits (a stopped worker must not spin a core)."""
    if comm.size == 1:
        return
    req = comm.Ibarrier()
    idle = 0
    while not req.Test():
        idle = min(idle + 1, 200)
        time.sleep(min(1e-4 * idle, 0.02))


# ---- stopping on SIGTERM ---------------------------------------------------------------------------
@contextmanager
def stop_on_sigterm():
    """While active, SIGTERM asks this process to stop the campaign (:func:`study.runner.request_stop`;
    the loops poll :func:`study.runner.stop_requested`) instead of killing it. The handler only sets
    a flag; the previous handler is restored afterwards. Outside the main thread (where Python cannot
    install handlers) it does nothing."""
    from study import runner

    runner.clear_stop()
    try:
        previous = signal.signal(signal.SIGTERM, runner.request_stop)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _stop_requested() -> bool:
    from study.runner import stop_requested

    return stop_requested()


# ---- the per-rank helper process -----------------------------------------------------------------
class RunExecutor:
    """Runs one run at a time in a helper process (spawned on first use, reused after).

    Parameters
    ----------
    directory : path
        Campaign directory (run files go to ``<directory>/runs``).
    rank : int
        MPI rank (recorded in the files).
    in_process : bool
        Run in this process instead (no isolation; the caller blocks while a run runs).
    """

    def __init__(self, directory: str | Path, rank: int, host: str, in_process: bool = False):
        self.directory = str(directory)
        self.rank = rank
        self.host = host
        self.in_process = in_process
        self._proc = None
        self._conn = None
        self._current: tuple[RunSpec, int, float] | None = None
        self._inbox: list = []
        self._used = False  # a run was submitted to the helper

    @property
    def busy(self) -> bool:
        return self._current is not None

    def start(self) -> RunExecutor:
        """Start the helper process now (it imports the engine while the rank does other things)."""
        if not self.in_process and (self._proc is None or not self._proc.is_alive()):
            self._start()
        return self

    def _start(self) -> None:
        from study.runner import child_main

        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=child_main,
            name=f"coolgas-run-r{self.rank}",
            args=(child, self.directory, self.rank, self.host, os.getpid()),
            daemon=True,
        )
        # The helper is not an MPI process. A spawned child re-imports the main module: if that
        # imports mpi4py.MPI (a wrapper script), MPI_Init would find the rank's PMI variables but
        # not the rank's PMI socket and fail ("PMIU_write error ... Bad file descriptor").
        # Without them it initialises as a singleton, which is harmless.
        withheld = {k: os.environ.pop(k) for k in list(os.environ) if k.startswith(_LAUNCHER_ENV_PREFIXES)}
        try:
            self._proc.start()
        finally:
            os.environ.update(withheld)
        child.close()
        self._conn = parent

    def submit(self, run: RunSpec, attempt: int) -> None:
        if self.busy:
            raise RuntimeError("RunExecutor is busy")
        self._current = (run, attempt, time.time())
        self._used = True
        if self.in_process:
            from study.runner import run_safely

            self._inbox = []
            rec = run_safely(
                run,
                self.directory,
                rank=self.rank,
                host=self.host,
                attempt=attempt,
                progress=lambda d: self._inbox.append(("progress", d)),
            )
            self._inbox.append(("result", rec))
            return
        for _ in range(2):  # a helper that died while idle is replaced once
            if self._proc is None or not self._proc.is_alive():
                self._start()
            try:
                self._conn.send((run, attempt))
                return
            except (BrokenPipeError, OSError):
                self._proc = None
        raise RuntimeError(f"rank {self.rank}: cannot start a helper process for runs")

    def interrupt(self) -> None:
        """Ask the run in flight to checkpoint at its next sample and come back as a pending record
        (SIGTERM to the helper process; in process, the flag of :func:`study.runner.request_stop`)."""
        if self.in_process:
            from study.runner import request_stop

            request_stop()
            return
        if self._current is None or self._proc is None or self._proc.pid is None:
            return
        try:
            os.kill(self._proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass

    def poll(self, timeout: float = 0.0) -> list[tuple[str, Any]]:
        """Messages of the run in flight: ``("progress", dict)``, finally ``("result", record)``."""
        if self.in_process:
            out, self._inbox = self._inbox, []
            if any(kind == "result" for kind, _ in out):
                self._current = None
            return out
        out: list = []
        if self._current is None:
            return out
        try:
            ready = self._conn.poll(timeout)
            while ready:
                kind, payload = self._conn.recv()
                out.append((kind, payload))
                if kind == "result":
                    self._current = None
                    return out
                ready = self._conn.poll(0)
        except (EOFError, OSError):
            pass
        if not self._proc.is_alive() and self._current is not None:
            out.append(("result", self._crashed()))
        return out

    def _crashed(self) -> RunRecord:
        from study.runner import failure_record, record_failure

        run, attempt, start = self._current
        self._proc.join(1.0)
        code = self._proc.exitcode
        if code == -signal.SIGTERM and _stop_requested():
            # SIGTERM reached the helper before it could handle it (while it started): the campaign
            # is stopping, the run is interrupted, not failed (its checkpoint, if any, is intact)
            from study.runner import INTERRUPTED

            self._current = self._proc = self._conn = None
            return RunRecord(
                run_id=run.run_id,
                label=run.label,
                params=canonical_json(run.identity()),
                status="pending",
                attempts=attempt,
                host=self.host,
                rank=self.rank,
                stop_reason=INTERRUPTED,
                expected_cost=run.expected_cost(),
            )
        how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        rec = failure_record(
            run,
            error=f"the process running this run died ({how}); nothing was returned",
            host=self.host,
            rank=self.rank,
            attempt=attempt,
            start_time=start,
            wall_time=time.time() - start,
        )
        try:
            record_failure(self.directory, run, rec)
        except OSError:
            pass
        self._current = None
        self._proc = None
        self._conn = None
        return rec

    def close(self) -> None:
        if self._proc is not None and not self._used:
            # never given a run (e.g. the campaign was refused): no need to wait for its start-up
            self._proc.kill()
            self._proc.join()
        elif self._proc is not None:
            try:
                self._conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            self._proc.join(5.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
        self._proc = None

    def kill(self) -> None:
        """End the helper at once (an interrupted campaign). The run in flight is lost back to its
        last checkpoint; a file it was writing exists only under a temporary name, never as done."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.join()
        self._proc = None
        self._conn = None
        self._current = None


# ---- campaign set-up (rank 0) --------------------------------------------------------------------
@dataclass
class CampaignResult:
    """Outcome of :func:`run_campaign` (on rank 0; workers get counts of their own runs)."""

    exit_code: int
    counts: dict = field(default_factory=dict)
    failed: list = field(default_factory=list)  # (label, run_id, error)
    message: str = ""
    runs_by_rank: dict = field(default_factory=dict)  # rank -> runs it ran in this session
    wall_time: float = 0.0
    directory: Path | None = None  # the campaign directory (run_local)
    workers: int | None = None  # local worker processes (run_local; None: MPI or serial)

    @property
    def ok(self) -> bool:
        """Every run of the campaign is done."""
        return self.exit_code == EXIT_OK

    def open_ensemble(self):
        """The finished runs as one indexed ``xarray.Dataset`` (:func:`study.ensemble.open_ensemble`)."""
        from study.ensemble import open_ensemble

        if self.directory is None:
            raise ValueError("this result names no campaign directory")
        return open_ensemble(self.directory)

    def catalogue(self):
        """The catalogue as a ``pandas.DataFrame``, one row per run
        (:meth:`study.catalogue.Catalogue.to_dataframe`)."""
        if self.directory is None:
            raise ValueError("this result names no campaign directory")
        with cat.Catalogue(Path(self.directory) / layout.CATALOGUE_NAME, readonly=True) as c:
            return c.to_dataframe()


def _write_spec_copy(spec: CampaignSpec, directory: Path) -> None:
    dst = directory / layout.SPEC_COPY
    if dst.exists() and dst.read_text() == spec.text:
        return
    atomic_write_text(dst, spec.text)


#: Endings of the temporary files of earlier versions (``<id>.ckpt.h5.tmp``, ``.<name>.<pid>.tmp``).
_LEGACY_TEMPORARY = ".tmp"


def _clean_stale_temporaries(directory: Path) -> None:
    """Temporary files in ``runs/`` of writers that were killed (we hold the lock: nobody else writes
    there; the campaign directory itself is left alone, ``study merge`` may be writing in it)."""
    for p in layout.runs_dir(directory).iterdir():
        if is_temporary(p) or p.name.endswith(_LEGACY_TEMPORARY):
            p.unlink(missing_ok=True)


def prepare(
    spec: CampaignSpec,
    directory: Path,
    catalogue: cat.Catalogue,
    retry_failed: bool = True,
    warn=None,
) -> list[RunSpec]:
    """Enter the spec's runs in the catalogue, reconcile it with the files; return runs to do.

    Every file under a final name is checked (its header read): an unreadable one is moved aside
    to ``<id>.nc.corrupt`` (kept for inspection, never merged) and its run is done again.
    """
    warn = warn or (lambda msg: sys.stderr.write(msg + "\n"))
    _clean_stale_temporaries(directory)
    todo = []
    with catalogue.transaction():
        for run in spec.runs:
            final = layout.run_file(directory, run.run_id)
            catalogue.add(
                run.run_id,
                canonical_json(run.identity()),
                label=run.label,
                expected_cost=run.expected_cost(),
                path=layout.relative(directory, final),
            )
            row = catalogue.get(run.run_id)
            if final.exists():
                found = study_io.read_run_record(final, directory)
                if found is None:
                    aside = layout.corrupt_file(final)
                    os.replace(final, aside)
                    warn(
                        f"study: {run.label} ({run.run_id[:12]}): {final} is unreadable or "
                        f"incomplete; moved to {aside.name}, the run is done again"
                    )
                else:
                    if row.status != "done":
                        values = found.outcome_values()
                        # the catalogue may not have seen the attempt yet (batched writes)
                        values["attempts"] = max(int(row.attempts or 0), int(found.attempts or 1))
                        catalogue.update(run.run_id, **values)
                    layout.checkpoint_file(directory, run.run_id).unlink(missing_ok=True)
                    continue
            if row.status == "failed" and not retry_failed:
                continue
            if row.status in ("done", "running"):  # file missing, or a coordinator was killed
                catalogue.update(run.run_id, status="pending")
            todo.append(run)
    return runs_by_cost(todo)


# ---- the coordinator (rank 0) --------------------------------------------------------------------
class _Coordinator:
    def __init__(
        self,
        comm,
        spec: CampaignSpec,
        directory: Path,
        catalogue: cat.Catalogue,
        todo: list[RunSpec],
        executor: RunExecutor,
        display: ProgressDisplay | None,
    ):
        self.comm = comm
        self.spec = spec
        self.directory = directory
        self.cat = catalogue
        self.queue = deque(todo)
        self.executor = executor
        self.display = display
        self.hosts = {0: executor.host}
        self.active = set(range(1, comm.size))  # workers not yet told to stop
        self.running: dict[str, dict] = {}  # run_id -> {"rank", "cost", "fraction", "collisions"}
        self.attempts = {r.run_id: (self.cat.get(r.run_id).attempts or 0) for r in todo}
        self.records: list[RunRecord] = []
        self.runs_by_rank: dict[int, int] = {}
        self.updates: dict[str, dict] = {}
        self.cost_total = sum(r.expected_cost() for r in spec.runs)
        self.cost_done_before = sum(r.expected_cost() for r in spec.runs) - sum(
            r.expected_cost() for r in todo
        )
        self.cost_done_session = 0.0
        self.collisions_session = 0.0
        self.t_start = time.monotonic()
        self._last_flush = 0.0
        self.done_before = len(spec.runs) - len(todo)
        self.n_done = self.n_failed = 0
        self._last_show = -1e9
        self.stopping = False  # SIGTERM (or an interrupted run): hand out nothing more
        self.n_interrupted = 0  # runs in flight that came back checkpointed (pending)
        self._own_interrupted = False

    # -- bookkeeping --
    def _update(self, run_id: str, **values) -> None:
        self.updates.setdefault(run_id, {}).update(values)

    def flush(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_flush < 1.0:
            return
        self._last_flush = now
        for rid, info in self.running.items():
            self._update(rid, progress=info["fraction"])
        if not self.updates and not force:
            return
        with self.cat.transaction():
            for rid, values in self.updates.items():
                self.cat.update(rid, **values)
            elapsed = now - self.t_start
            done_now = self.cost_done_session + sum(i["fraction"] * i["cost"] for i in self.running.values())
            self.cat.set_meta(
                updated=time.time(),
                cost_rate=done_now / elapsed if elapsed > 0 else None,
                collision_rate=self._collisions_now() / elapsed if elapsed > 0 else None,
                ranks=self.comm.size,
            )
        self.updates = {}

    def _collisions_now(self) -> float:
        return self.collisions_session + sum(i["collisions"] for i in self.running.values())

    def show(self, force: bool = False) -> None:
        if self.display is None or not self.display.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last_show < self.display.min_interval:
            return
        self._last_show = now
        counts_done, failed = self.n_done, self.n_failed
        in_flight = sum(i["fraction"] * i["cost"] for i in self.running.values())
        self.display.update(
            force=True,  # throttled above, before the state is summed up
            done=self.done_before + counts_done,
            failed=failed,
            running=len(self.running),
            collisions=self._collisions_now(),
            remaining_cost=max(
                self.cost_total - self.cost_done_before - self.cost_done_session - in_flight, 0.0
            ),
            cost_done=self.cost_done_session + in_flight,
        )

    # -- stopping --
    def check_stop(self) -> None:
        """On SIGTERM: empty the queue (those runs stay pending), tell the workers with a run in
        flight to checkpoint it (TAG_STOP) and interrupt the own run. Idempotent."""
        if not self.stopping and _stop_requested():
            self.begin_stop()
        if self.stopping and self.executor.busy and not self._own_interrupted:
            self._own_interrupted = True
            self.executor.interrupt()

    def begin_stop(self) -> None:
        if self.stopping:
            return
        self.stopping = True
        self.queue.clear()
        for rank in sorted({i["rank"] for i in self.running.values() if i["rank"] != 0}):
            self.comm.send(None, dest=rank, tag=TAG_STOP)
        if self.display is not None:
            lead = "\n" if self.display.enabled else ""
            self.display.stream.write(
                f"{lead}study: stopping (SIGTERM): checkpointing {len(self.running)} run(s) in flight\n"
            )

    # -- work --
    def assign(self, rank: int) -> bool:
        """Give the next run to *rank* (0: the local executor). False if the queue is empty."""
        if not self.queue or self.stopping:
            return False
        run = self.queue.popleft()
        attempt = self.attempts.get(run.run_id, 0) + 1
        self.attempts[run.run_id] = attempt
        self._send(rank, run, attempt)
        self.running[run.run_id] = {
            "rank": rank,
            "cost": run.expected_cost(),
            "fraction": 0.0,
            "collisions": 0.0,
        }
        self._update(
            run.run_id,
            status="running",
            attempts=attempt,
            rank=rank,
            host=self.hosts.get(rank),
            start_time=time.time(),
            error=None,
            progress=0.0,
        )
        return True

    def _send(self, rank: int, run: RunSpec, attempt: int) -> None:
        """Hand *run* to *rank*: rank 0's own executor, or an MPI worker."""
        if rank == 0:
            self.executor.submit(run, attempt)
        else:
            self.comm.send((run, attempt), dest=rank, tag=TAG_WORK)

    def on_progress(self, d: RunProgress) -> None:
        info = self.running.get(d.run_id)
        if info is not None:
            info["fraction"] = float(d.fraction)
            info["collisions"] = float(d.attempt_collisions)

    def on_result(self, rec: RunRecord, rank: int) -> None:
        if isinstance(rec, dict):  # a record as a plain mapping of its fields (test doubles of the runner)
            rec = RunRecord.from_mapping(rec)
        rid = rec.run_id
        self.running.pop(rid, None)
        self.records.append(rec)
        self.runs_by_rank[rank] = self.runs_by_rank.get(rank, 0) + 1
        if rec.status == "done":
            self.n_done += 1
            self.cost_done_session += rec.expected_cost or 0.0
            self.collisions_session += float(rec.attempt_collisions or 0)
        if rec.status == "pending":  # interrupted at a checkpoint: a signalled rank, so stop everywhere
            self.n_interrupted += 1
            self._update(
                rid,
                status="pending",
                attempts=rec.attempts or self.attempts.get(rid),
                progress=rec.progress,
                samples_done=rec.samples_done,
                collisions=rec.collisions,
                final_tau=rec.final_tau,
                stop_reason=rec.stop_reason,
                wall_time=rec.wall_time,
                end_time=rec.end_time,
                error=None,
            )
            self.begin_stop()
            return
        values = rec.outcome_values()
        values["attempts"] = rec.attempts or self.attempts.get(rid)
        values["progress"] = 1.0 if rec.status == "done" else None
        if rec.status == "failed":
            self.n_failed += 1
            values["path"] = None
            first = (rec.error or "").strip().splitlines()
            if self.display is not None:
                msg = first[-1] if first else "?"
                lead = "\n" if self.display.enabled else ""
                self.display.stream.write(
                    f"{lead}study: run {rec.label} ({rid[:12]}) failed on rank {rank}: {msg}\n"
                )
        self._update(rid, **values)

    def handle_messages(self) -> bool:
        """Serve every pending message; True if there was any."""
        if self.comm.size == 1:
            return False
        from mpi4py import MPI

        status = MPI.Status()
        news = False
        while self.comm.iprobe(source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG, status=status):
            src, tag = status.Get_source(), status.Get_tag()
            msg = self.comm.recv(source=src, tag=tag)
            news = True
            if tag == TAG_PROGRESS:
                self.on_progress(msg)
                continue
            if tag == TAG_REQUEST:
                self.hosts[src] = msg.get("host")
            elif tag == TAG_RESULT:
                self.on_result(msg, src)
            else:  # pragma: no cover
                raise RuntimeError(f"unexpected message tag {tag} from rank {src}")
            if not self.assign(src):
                self.comm.send(None, dest=src, tag=TAG_WORK)
                self.active.discard(src)
        return news

    def loop(self) -> None:
        idle = 0
        while True:
            self.check_stop()
            news = self.handle_messages()
            self.check_stop()
            if not self.executor.busy and self.queue:
                self.assign(0)
                news = True
            # wait on the own run's pipe (wakes at once when it reports), not longer than the
            # MPI poll interval
            wait = _backoff(idle) if self.executor.busy else 0.0
            for kind, payload in self.executor.poll(wait):
                news = True
                if kind == "progress":
                    self.on_progress(payload)
                else:
                    self.on_result(payload, 0)
            if not self.executor.busy and not self.queue and not self.active and not self.running:
                break
            self.flush()
            self.show()
            if news:
                idle = 0
            else:
                idle += 1
                if not self.executor.busy:
                    _sleep_backoff(idle)
        self.flush(force=True)


def run_campaign(
    spec: CampaignSpec | str | Path,
    directory: str | Path,
    *,
    comm=None,
    in_process: bool = False,
    retry_failed: bool = True,
    show_progress: bool | None = None,
    stream=None,
    wall_time: float | None = None,
) -> CampaignResult:
    """Run (or resume) a campaign into *directory*; collective over *comm* (all ranks call it).

    Parameters
    ----------
    spec : CampaignSpec or path
        The campaign (read on rank 0 only).
    directory : path
        Output directory: ``runs/``, ``catalogue.sqlite``, ``campaign.toml``, ``.lock``.
    comm : mpi4py communicator, optional
        Defaults to :func:`get_comm`.
    in_process : bool
        Run the runs in the rank's own process (debugging) instead of a helper process.
    retry_failed : bool
        Run previously failed runs again (default).
    show_progress : bool, optional
        Live progress line on rank 0 (default: when *stream* is a terminal).
    wall_time : float, optional
        Overrides the spec's ``[stop] wall_time`` (s per run, summed over its sessions) for every
        run (``study run --wall-time``); the run ids do not depend on it.

    Returns
    -------
    CampaignResult
        ``exit_code`` 0 when every run of the spec is done, 1 if any failed, 2 for a bad spec,
        3 when another coordinator holds the directory, :data:`EXIT_RESUBMIT` (75) when SIGTERM
        stopped it (runs in flight checkpointed: run it again to continue).
    """
    comm = get_comm() if comm is None else comm
    directory = Path(directory)
    host = study_io.host_name()
    t0 = time.monotonic()
    stream = sys.stderr if stream is None else stream
    if comm.rank != 0:
        with stop_on_sigterm():
            return _run_worker(comm, directory, host, in_process, t0)
    with ExitStack() as stack:
        stack.enter_context(stop_on_sigterm())
        # started first: the helper's imports and kernel loading overlap with the preparation
        executor = RunExecutor(directory, 0, host, in_process=in_process).start()
        stack.callback(executor.close)
        try:
            spec, catalogue, todo = _open_campaign(
                stack, spec, directory, comm, host, retry_failed, stream, wall_time
            )
            status = (EXIT_OK, "")
        except SpecError as exc:
            status = (EXIT_USAGE, str(exc))
        except cat.CampaignLocked as exc:
            status = (EXIT_LOCKED, str(exc))
        except cat.CatalogueError as exc:
            status = (EXIT_USAGE, str(exc))
        except BaseException:
            comm.bcast((EXIT_USAGE, "rank 0 failed while preparing the campaign"), root=0)
            raise
        comm.bcast(status, root=0)
        if status[0] != EXIT_OK:
            return CampaignResult(status[0], message=status[1])

        for run, msg in spec.invalid:
            stream.write(
                f"study: warning: {run.label} ({run.run_id[:12]}) has an impossible scene and will "
                f"fail: {msg}\n"
            )
        display = ProgressDisplay(len(spec.runs), stream=stream, enabled=show_progress)
        co = _Coordinator(comm, spec, directory, catalogue, todo, executor, display)
        loop_started = time.time()
        co.loop()
        catalogue.set_meta(loop_started=loop_started, loop_ended=time.time(), session_runs=len(co.records))
        return _conclude(co, display, stream, t0)


def _run_worker(comm, directory: Path, host: str, in_process: bool, t0: float) -> CampaignResult:
    """:func:`run_campaign` on a rank >= 1: wait for rank 0's verdict, then run what it hands out."""
    # the helper process imports the engine while rank 0 prepares the campaign
    executor = RunExecutor(directory, comm.rank, host, in_process=in_process).start()
    code, _msg = comm.bcast(None, root=0)
    if code != EXIT_OK:
        executor.close()
        return CampaignResult(code)
    n, stopped = _work(comm, executor)
    _polite_barrier(comm)
    code = EXIT_RESUBMIT if stopped else EXIT_OK
    return CampaignResult(code, runs_by_rank={comm.rank: n}, wall_time=time.monotonic() - t0)


def _open_campaign(
    stack: ExitStack, spec, directory: Path, comm, host: str, retry_failed: bool, stream, wall_time=None
) -> tuple[CampaignSpec, cat.Catalogue, list[RunSpec]]:
    """Rank 0: load the spec, take the directory, open the catalogue; return the runs to do."""
    if not isinstance(spec, CampaignSpec):
        spec = load_spec(spec)
    if wall_time is not None:
        spec = with_wall_time(spec, wall_time)
    directory.mkdir(parents=True, exist_ok=True)
    layout.runs_dir(directory).mkdir(exist_ok=True)
    stack.enter_context(cat.campaign_lock(directory))
    _write_spec_copy(spec, directory)
    catalogue = stack.enter_context(cat.Catalogue(directory / layout.CATALOGUE_NAME))
    todo = prepare(
        spec,
        directory,
        catalogue,
        retry_failed=retry_failed,
        warn=lambda msg: stream.write(msg + "\n"),
    )
    catalogue.set_meta(
        name=spec.name,
        spec=str(Path(spec.path).resolve()),
        started=time.time(),
        ranks=comm.size,
        host=host,
        total=len(spec.runs),
    )
    return spec, catalogue, todo


def with_wall_time(spec: CampaignSpec, seconds: float) -> CampaignSpec:
    """*spec* with ``[stop] wall_time = seconds`` for every run (the run ids stay: budgets are not
    part of a run's identity)."""
    try:
        value = float(seconds)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise SpecError(f"wall_time override = {seconds!r} is invalid: allowed a positive number of seconds")
    seconds = value
    stop = dataclasses.replace(spec.stop, wall_time=seconds)
    runs = tuple(
        dataclasses.replace(r, stop=dataclasses.replace(r.stop, wall_time=seconds)) for r in spec.runs
    )
    return dataclasses.replace(spec, stop=stop, runs=runs)


def _conclude(co: _Coordinator, display: ProgressDisplay, stream, t0: float) -> CampaignResult:
    """Rank 0 after the last run: the summary line, the failures, the exit code."""
    spec, comm = co.spec, co.comm
    ids = {r.run_id for r in spec.runs}
    rows = [r for r in co.cat.rows() if r.run_id in ids]
    counts = dict.fromkeys(cat.STATUSES, 0)
    for r in rows:
        counts[r.status] += 1
    failed = [(r.label, r.run_id, r.error) for r in rows if r.status == "failed"]
    wall = time.monotonic() - t0
    ran = len(co.records)
    cps = co.collisions_session / wall if wall > 0 else 0.0
    summary = (
        f"study: {spec.name}: {counts['done']}/{len(rows)} runs done"
        + (f", {counts['failed']} FAILED" if counts["failed"] else "")
        + f" ({ran} run{'s' if ran != 1 else ''} in this session on {comm.size} "
        f"rank{'s' if comm.size > 1 else ''}, "
        f"{format_duration(wall)}, {cps:.3g} collisions/s) -> {co.directory}"
    )
    display.close(summary)
    for label, rid, err in failed:
        last = (err or "").strip().splitlines()
        stream.write(f"study:   failed {label} ({rid[:12]}): {last[-1] if last else '?'}\n")
    unfinished = counts["pending"] + counts["running"]
    if co.stopping and unfinished:
        stream.write(
            f"study: stopped by SIGTERM: {co.n_interrupted} run(s) checkpointed, {unfinished} not done; "
            f"exit code {EXIT_RESUBMIT} (resubmit): the same `study run` continues\n"
        )
    if comm.size > 1:
        _polite_barrier(comm)
    if co.stopping and unfinished:
        code = EXIT_RESUBMIT
    else:
        code = EXIT_FAILED_RUNS if counts["failed"] or unfinished else EXIT_OK
    return CampaignResult(
        code, counts=counts, failed=failed, runs_by_rank=dict(co.runs_by_rank), wall_time=wall
    )


def _work(comm, executor: RunExecutor) -> tuple[int, bool]:
    """Worker loop (rank >= 1): request, run, report, until told to stop. Returns the runs done and
    whether the campaign was stopped (SIGTERM here or on rank 0: the run in flight was checkpointed)."""
    host = executor.host
    n = 0
    stopped = False
    try:
        comm.send({"host": host}, dest=0, tag=TAG_REQUEST)
        while True:
            msg = _polite_recv(comm, 0, TAG_WORK)
            if msg is None:
                break
            run, attempt = msg
            executor.submit(run, attempt)
            last_sent = 0.0
            record = None
            interrupted = False
            while record is None:
                if not interrupted and (_stop_requested() or comm.iprobe(source=0, tag=TAG_STOP)):
                    interrupted = stopped = True
                    executor.interrupt()
                latest = None
                for kind, payload in executor.poll(0.25):
                    if kind == "progress":
                        latest = payload
                    else:
                        record = payload
                if latest is not None and record is None and time.monotonic() - last_sent >= 1.0:
                    comm.send(latest, dest=0, tag=TAG_PROGRESS)
                    last_sent = time.monotonic()
            n += 1
            status = record.get("status") if isinstance(record, dict) else record.status
            stopped = stopped or status == "pending"  # its helper was signalled directly
            comm.send(record, dest=0, tag=TAG_RESULT)
        while comm.iprobe(source=0, tag=TAG_STOP):  # a stop that crossed the last result
            comm.recv(source=0, tag=TAG_STOP)
            stopped = True
    finally:
        executor.close()
    return n, stopped or _stop_requested()


def mpiexec_path() -> str | None:
    """The ``mpiexec`` of this environment (``sys.prefix/bin``; else the one on PATH)."""
    own = Path(sys.prefix) / "bin" / "mpiexec"
    if own.exists():
        return str(own)
    return shutil.which("mpiexec")


# ---- local workers: one process drives N helper processes (no MPI) -------------------------------
class LocalComm(SerialComm):
    """The coordinator's communicator for N local workers driven by one process (no MPI).

    The coordinating process is rank 0 and talks to no other process over MPI: its "ranks" 0..N-1
    are N :class:`RunExecutor` helper processes (the ones every MPI rank runs its runs in). So the
    catalogue (``ranks`` in its meta, the ``rank`` of each run), the run files and the summary read as
    those of an N-rank MPI campaign.
    """

    def __init__(self, size: int):
        self.size = int(size)

    def Ibarrier(self):  # noqa: N802 (MPI spelling)
        """Nothing to wait for: every worker is a helper process of this one."""
        return _CompletedRequest()


class _CompletedRequest:
    def Test(self) -> bool:  # noqa: N802 (MPI spelling)
        return True


class _LocalCoordinator(_Coordinator):
    """:class:`_Coordinator` with rank *i*'s runs in the local helper ``executors[i]`` instead of on
    MPI rank *i*: the queue, assignment, bookkeeping, catalogue writes and display are the MPI ones."""

    def __init__(self, comm, spec, directory, catalogue, todo, executors: list[RunExecutor], display):
        super().__init__(comm, spec, directory, catalogue, todo, executors[0], display)
        self.executors = list(executors)
        self.hosts = {rank: ex.host for rank, ex in enumerate(self.executors)}
        self.active = set()  # no MPI workers to stop

    def _send(self, rank: int, run: RunSpec, attempt: int) -> None:
        self.executors[rank].submit(run, attempt)

    def handle_messages(self) -> bool:
        return False

    # -- stopping: the MPI path's, with the helpers in place of the worker ranks --
    def check_stop(self) -> None:
        """On SIGTERM (to this process, or to a helper that came back with a checkpointed run): hand
        out nothing more and have every run in flight checkpoint at its next sample. Idempotent."""
        if not self.stopping and _stop_requested():
            self.begin_stop()

    def begin_stop(self) -> None:
        if self.stopping:
            return
        self.stopping = True
        self.queue.clear()
        for ex in self.executors:
            if ex.busy:
                ex.interrupt()  # SIGTERM to its helper (a helper signalled already ignores a second)
        if self.display is not None:
            lead = "\n" if self.display.enabled else ""
            self.display.stream.write(
                f"{lead}study: stopping (SIGTERM): checkpointing {len(self.running)} run(s) in flight\n"
            )

    def loop(self) -> None:
        while True:
            self.check_stop()
            news = False
            for rank, ex in enumerate(self.executors):
                if not ex.busy and self.queue:
                    self.assign(rank)
                    news = True
            busy = [ex for ex in self.executors if ex.busy]
            if not busy and not self.queue:
                break
            pipes = [ex._conn for ex in busy if ex._conn is not None]
            if pipes and not news:
                # wakes at once when any helper reports (or dies: its pipe reads EOF)
                mp.connection.wait(pipes, timeout=0.1)
            for rank, ex in enumerate(self.executors):
                for kind, payload in ex.poll(0):
                    if kind == "progress":
                        self.on_progress(payload)
                    else:
                        self.on_result(payload, rank)
            self.flush()
            self.show()
        self.flush(force=True)
        self.show(force=True)  # the final state, before the summary line

    def interrupted(self) -> None:
        """After an exception or Ctrl-C in the loop: stop every helper at once, put the runs in flight
        back to pending (their checkpoints are kept) and write what is known to the catalogue."""
        for ex in self.executors:
            ex.kill()
        for rid in list(self.running):
            self._update(rid, status="pending", progress=None)
        self.running.clear()
        try:
            self.flush(force=True)
        except Exception as exc:  # noqa: BLE001 - the run files are the truth; resume reconciles
            self.display.stream.write(
                f"study: could not update the catalogue after the interruption: {exc}\n"
            )


class _TqdmStream:
    """A text stream that prints through ``tqdm.write`` (lines above the bar, not through it)."""

    def __init__(self, tqdm_cls, file):
        self._tqdm, self._file = tqdm_cls, file

    def write(self, text: str) -> None:
        text = text.strip("\n")
        if text:
            self._tqdm.write(text, file=self._file)

    def flush(self) -> None:
        self._file.flush()


class TqdmDisplay(ProgressDisplay):
    """The campaign's progress as a ``tqdm.auto`` bar: a widget in Jupyter (with ipywidgets), a text
    bar in a terminal or a notebook without widgets. The bar counts finished runs; its postfix is the
    work-weighted rate and ETA of :mod:`study.progress` (runs differ in cost: tqdm's own ETA, runs
    per second, would mislead)."""

    def __init__(self, total: int, stream=None, desc: str = "", min_interval: float = 0.5):
        super().__init__(total, stream=stream, enabled=True, min_interval=min_interval)
        import warnings

        with warnings.catch_warnings():
            # without ipywidgets tqdm.auto warns once and falls back to the text bar, which works
            warnings.simplefilter("ignore")
            from tqdm.auto import tqdm
        self._file = self.stream
        self.bar = tqdm(
            total=total,
            desc=desc or "runs",
            unit="run",
            file=self._file,
            dynamic_ncols=True,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} runs [{elapsed}{postfix}]",
        )
        self.stream = _TqdmStream(tqdm, self._file)

    def update(self, force: bool = False, **state) -> None:
        from study.progress import eta

        elapsed = time.monotonic() - self.start
        rate = state["collisions"] / elapsed if elapsed > 0 else 0.0
        left = eta(state["remaining_cost"], state["cost_done"], elapsed)
        parts = [f"{state['failed']} failed"] if state["failed"] else []
        parts += [
            f"{state['running']} running",
            f"{rate:.3g} collisions/s",
            f"ETA {format_duration(left) if state['remaining_cost'] > 0 else '0s'}",
        ]
        self.bar.n = state["done"] + state["failed"]
        self.bar.set_postfix_str(", ".join(parts), refresh=False)
        self.bar.refresh()

    def close(self, summary: str) -> None:
        self.bar.close()
        if summary:
            self._file.write(summary + "\n")
            self._file.flush()


class _QuietDisplay(ProgressDisplay):
    """No progress and no summary line (failures of runs are still written to the stream)."""

    def __init__(self, total: int, stream=None):
        super().__init__(total, stream=stream, enabled=False)

    def close(self, summary: str) -> None:
        pass


def _make_display(progress, total: int, stream, desc: str) -> ProgressDisplay:
    if progress == "tqdm":
        return TqdmDisplay(total, stream=stream, desc=desc)
    if progress == "quiet":
        return _QuietDisplay(total, stream=stream)
    if progress is None or isinstance(progress, bool):
        return ProgressDisplay(total, stream=stream, enabled=progress)
    raise ValueError(f"progress = {progress!r}: allowed 'tqdm', 'quiet', True, False or None")


def run_local(
    spec: CampaignSpec | str | Path,
    directory: str | Path,
    workers: int,
    *,
    in_process: bool = False,
    retry_failed: bool = True,
    progress: str | bool | None = None,
    stream=None,
    wall_time: float | None = None,
) -> CampaignResult:
    """Run (or resume) a campaign into *directory* on *workers* local processes (no MPI, no mpiexec).

    The process that calls it coordinates (the coordinator of :func:`run_campaign`: same directory
    lock, reconciliation with the run files, queue longest run first, catalogue, run files, resume)
    and runs each run in one of *workers* helper processes (:class:`RunExecutor`, which MPI ranks use
    too). Worker *i* is recorded as rank *i*.

    An exception or Ctrl-C (``KeyboardInterrupt``) here kills the helpers at once (none is left
    running), puts their runs back to pending and flushes the catalogue, then propagates: the runs in
    flight continue from their last checkpoint when the campaign is run again; their unfinished files
    exist only under temporary names, which are never taken for done (and are removed on resume).

    SIGTERM (a batch system's time limit) stops it as it stops an MPI campaign: nothing more is
    handed out, every run in flight is checkpointed at its next sample (the helpers are signalled)
    and comes back pending, the catalogue is written, and ``exit_code`` is :data:`EXIT_RESUBMIT`.

    Parameters
    ----------
    spec : CampaignSpec or path
    directory : path
    workers : int
        Helper processes (>= 1).
    in_process : bool
        Run the runs in this process (debugging; only with ``workers = 1``).
    retry_failed : bool
        Run previously failed runs again (default).
    progress : "tqdm", "quiet", bool or None
        ``"tqdm"``: a ``tqdm.auto`` bar (Jupyter or terminal); ``"quiet"``: no progress and no summary
        line; True/False/None: the terminal line of ``study run`` (None: when *stream* is a terminal).
    stream : file, optional
        Where progress, warnings and the summary go (default ``sys.stderr``).
    wall_time : float, optional
        Overrides the spec's ``[stop] wall_time`` for every run, as in :func:`run_campaign`.

    Returns
    -------
    CampaignResult
        ``exit_code`` 0 when every run is done, 1 if any failed, :data:`EXIT_RESUBMIT` (75) when
        SIGTERM stopped it; ``directory`` and ``workers`` set.

    Raises
    ------
    SpecError
        A bad spec. :class:`study.catalogue.CampaignLocked`: another coordinator holds *directory*.
        :class:`study.catalogue.CatalogueError`: an unreadable catalogue.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: must be an integer >= 1")
    if in_process and workers > 1:
        raise ValueError(
            f"in_process runs the runs one after another in this process; not with workers = {workers}"
        )
    directory = Path(directory)
    host = study_io.host_name()
    t0 = time.monotonic()
    stream = sys.stderr if stream is None else stream
    comm = LocalComm(workers)
    if not (progress in ("tqdm", "quiet") or progress is None or isinstance(progress, bool)):
        raise ValueError(f"progress = {progress!r}: allowed 'tqdm', 'quiet', True, False or None")
    # started first: the helpers' imports and kernel loading overlap with the preparation
    executors = [RunExecutor(directory, rank, host, in_process=in_process) for rank in range(workers)]
    co = None
    try:
        for ex in executors:
            ex.start()
        with ExitStack() as stack:
            # SIGTERM (a batch system's time limit) checkpoints the runs in flight, as under MPI
            stack.enter_context(stop_on_sigterm())
            spec, catalogue, todo = _open_campaign(
                stack, spec, directory, comm, host, retry_failed, stream, wall_time
            )
            if not Path(spec.path).is_file():  # TOML text or a dict: the copy in the directory is its file
                catalogue.set_meta(spec=str((directory / layout.SPEC_COPY).resolve()))
            for run, msg in spec.invalid:
                stream.write(
                    f"study: warning: {run.label} ({run.run_id[:12]}) has an impossible scene and will "
                    f"fail: {msg}\n"
                )
            display = _make_display(progress, len(spec.runs), stream, spec.name)
            co = _LocalCoordinator(comm, spec, directory, catalogue, todo, executors, display)
            loop_started = time.time()
            try:
                co.loop()
            except BaseException:
                co.interrupted()
                display.close(
                    f"study: {spec.name}: interrupted; the runs in flight were stopped "
                    f"({co.done_before + co.n_done}/{len(spec.runs)} runs done); running it again resumes"
                )
                raise
            catalogue.set_meta(
                loop_started=loop_started, loop_ended=time.time(), session_runs=len(co.records)
            )
            result = _conclude(co, display, stream, t0)
    except BaseException:
        for ex in executors:
            ex.kill()
        raise
    for ex in executors:
        ex.close()
    result.directory = directory
    result.workers = workers
    return result
