"""The per-rank helper process: :class:`RunExecutor` runs one run at a time in it.

Every MPI rank (and every local worker of ``study run --workers N``) runs its runs in a helper
process, spawned once and reused: the rank's own process only talks to the coordinator, and a run
that crashes its process (segfault, out of memory) is a failed run, not a dead campaign. Part of
the campaign coordinator (:mod:`study.coordinator`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from pathlib import Path
from typing import Any

from study.record import RunRecord
from study.spec import RunSpec
from study.stopping import request_stop, stop_requested

#: Prefixes of the launcher's per-rank variables, withheld from the helper processes.
_LAUNCHER_ENV_PREFIXES = ("PMI_", "PMIX_", "OMPI_", "HYDRA_", "MPI_LOCAL")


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

    @property
    def pipe(self):
        """The parent's end of the pipe to the helper (None before it starts and in process); it
        becomes readable when the helper reports or dies."""
        return self._conn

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
        """Ask the run in flight to checkpoint at its next chance and come back as a pending record
        (SIGTERM to the helper process; in process, the flag of :func:`study.stopping.request_stop`)."""
        if self.in_process:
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
        if code == -signal.SIGTERM and stop_requested():
            # SIGTERM reached the helper before it could handle it (while it started): the campaign
            # is stopping, the run is interrupted, not failed (its checkpoint, if any, is intact)
            from study.runner import interrupted_record

            self._current = self._proc = self._conn = None
            return interrupted_record(run, attempt=attempt, host=self.host, rank=self.rank)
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
