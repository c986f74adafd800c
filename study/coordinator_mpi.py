"""The MPI coordinator: rank 0 hands out runs, every rank (rank 0 too) runs them.

Rank 0 (:class:`MpiCoordinator`, on :class:`study.coordinator_base.CoordinatorBase`) serves the
workers' messages; a worker (ranks >= 1, :func:`work`) sends ``REQUEST``, gets ``WORK`` =
``(run, attempt)`` or ``None`` (stop), runs it in its helper process, sends back the record
(``RESULT``) and ``PROGRESS`` about once a second while it runs; ``STOP`` (rank 0 -> worker) asks
for the run in flight to be checkpointed. The protocol and the scheme: :mod:`study.coordinator`.
"""

from __future__ import annotations

import shutil
import sys
import time
from contextlib import ExitStack
from pathlib import Path

from study import catalogue as cat
from study import io as study_io
from study.comm import backoff, get_comm, polite_barrier, polite_recv, sleep_backoff
from study.coordinator_base import CampaignResult, CoordinatorBase, conclude, open_campaign, warn_invalid
from study.executor import RunExecutor
from study.progress import ProgressDisplay
from study.spec import CampaignSpec, RunSpec, SpecError
from study.stopping import EXIT_LOCKED, EXIT_OK, EXIT_RESUBMIT, EXIT_USAGE, stop_on_sigterm, stop_requested

TAG_REQUEST = 11  # worker -> 0: {"host": ...}; ready for its first run
TAG_RESULT = 12  # worker -> 0: record of the run just finished; ready for the next
TAG_PROGRESS = 13  # worker -> 0: progress of the run in flight
TAG_WORK = 14  # 0 -> worker: (RunSpec, attempt) or None = no more work
TAG_STOP = 15  # 0 -> worker: checkpoint the run in flight and send it back (the campaign stops)


class MpiCoordinator(CoordinatorBase):
    """Rank 0 of an MPI campaign (or the one process without MPI): its own runs in its executor,
    the workers' over MPI."""

    def __init__(self, comm, spec, directory, catalogue, todo, executor: RunExecutor, display):
        super().__init__(comm, spec, directory, catalogue, todo, display)
        self.executor = executor  # rank 0's own runs
        self.hosts = {0: executor.host}
        self.active = set(range(1, comm.size))  # workers not yet told to stop

    # -- stopping --
    def _stop_in_flight(self) -> None:
        """Have every run in flight checkpoint: rank 0's own (its helper interrupted, as the local
        workers' are) and the workers' (TAG_STOP)."""
        if self.executor.busy:
            self.executor.interrupt()
        for rank in sorted({i["rank"] for i in self.running.values() if i["rank"] != 0}):
            self.comm.send(None, dest=rank, tag=TAG_STOP)

    def _send(self, rank: int, run: RunSpec, attempt: int) -> None:
        """Hand *run* to *rank*: rank 0's own executor, or an MPI worker."""
        if rank == 0:
            self.executor.submit(run, attempt)
        else:
            self.comm.send((run, attempt), dest=rank, tag=TAG_WORK)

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
            wait = backoff(idle) if self.executor.busy else 0.0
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
                    sleep_backoff(idle)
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
            return run_worker(comm, directory, host, in_process, t0)
    with ExitStack() as stack:
        stack.enter_context(stop_on_sigterm())
        # started first: the helper's imports and kernel loading overlap with the preparation
        executor = RunExecutor(directory, 0, host, in_process=in_process).start()
        stack.callback(executor.close)
        try:
            spec, catalogue, todo = open_campaign(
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

        warn_invalid(spec, stream)
        display = ProgressDisplay(len(spec.runs), stream=stream, enabled=show_progress)
        co = MpiCoordinator(comm, spec, directory, catalogue, todo, executor, display)
        loop_started = time.time()
        co.loop()
        catalogue.set_meta(loop_started=loop_started, loop_ended=time.time(), session_runs=len(co.records))
        return conclude(co, display, stream, t0)


def run_worker(comm, directory: Path, host: str, in_process: bool, t0: float) -> CampaignResult:
    """:func:`run_campaign` on a rank >= 1: wait for rank 0's verdict, then run what it hands out."""
    # the helper process imports the engine while rank 0 prepares the campaign
    executor = RunExecutor(directory, comm.rank, host, in_process=in_process).start()
    code, _msg = comm.bcast(None, root=0)
    if code != EXIT_OK:
        executor.close()
        return CampaignResult(code)
    n, stopped = work(comm, executor)
    polite_barrier(comm)
    code = EXIT_RESUBMIT if stopped else EXIT_OK
    return CampaignResult(code, runs_by_rank={comm.rank: n}, wall_time=time.monotonic() - t0)


def work(comm, executor: RunExecutor) -> tuple[int, bool]:
    """Worker loop (rank >= 1): request, run, report, until told to stop. Returns the runs done and
    whether the campaign was stopped (SIGTERM here or on rank 0: the run in flight was checkpointed)."""
    host = executor.host
    n = 0
    stopped = False
    try:
        comm.send({"host": host}, dest=0, tag=TAG_REQUEST)
        while True:
            msg = polite_recv(comm, 0, TAG_WORK)
            if msg is None:
                break
            run, attempt = msg
            executor.submit(run, attempt)
            last_sent = 0.0
            record = None
            interrupted = False
            while record is None:
                if not interrupted and (stop_requested() or comm.iprobe(source=0, tag=TAG_STOP)):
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
    return n, stopped or stop_requested()


def mpiexec_path() -> str | None:
    """The ``mpiexec`` of this environment (``sys.prefix/bin``; else the one on PATH)."""
    own = Path(sys.prefix) / "bin" / "mpiexec"
    if own.exists():
        return str(own)
    return shutil.which("mpiexec")
