"""Local workers: one process coordinates N helper processes (``study run --workers N``, no MPI).

:func:`run_local` is the coordinator of :func:`study.coordinator_mpi.run_campaign` in one process:
:class:`LocalCoordinator` drives N :class:`study.executor.RunExecutor` helpers, worker *i* recorded
as rank *i* (:class:`LocalComm`); the progress displays of the Python API (:class:`TqdmDisplay`).
Part of the campaign coordinator (:mod:`study.coordinator`).
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection
import sys
import time
from contextlib import ExitStack
from pathlib import Path

from study import io as study_io
from study import layout
from study.comm import SerialComm
from study.coordinator_base import CampaignResult, CoordinatorBase, conclude, open_campaign, warn_invalid
from study.executor import RunExecutor
from study.progress import ProgressDisplay, format_duration
from study.spec import CampaignSpec, RunSpec
from study.stopping import stop_on_sigterm


class LocalComm(SerialComm):
    """The coordinator's communicator for N local workers driven by one process (no MPI).

    The coordinating process is rank 0 and talks to no other process over MPI: its "ranks" 0..N-1
    are N :class:`RunExecutor` helper processes (the ones every MPI rank runs its runs in). So the
    catalogue (``ranks`` in its meta, the ``rank`` of each run), the run files and the summary read as
    those of an N-rank MPI campaign.
    """

    def __init__(self, size: int):
        self.size = int(size)


class LocalCoordinator(CoordinatorBase):
    """The coordinator with rank *i*'s runs in the local helper ``executors[i]`` instead of on MPI
    rank *i*: the queue, assignment, bookkeeping, catalogue writes and display are those of the MPI
    coordinator (:class:`study.coordinator_base.CoordinatorBase`)."""

    def __init__(self, comm, spec, directory, catalogue, todo, executors: list[RunExecutor], display):
        super().__init__(comm, spec, directory, catalogue, todo, display)
        self.executors = list(executors)
        self.hosts = {rank: ex.host for rank, ex in enumerate(self.executors)}

    def _send(self, rank: int, run: RunSpec, attempt: int) -> None:
        self.executors[rank].submit(run, attempt)

    def _stop_in_flight(self) -> None:
        """The MPI path's stop, with the helpers in place of the worker ranks."""
        for ex in self.executors:
            if ex.busy:
                ex.interrupt()  # SIGTERM to its helper (a helper signalled already ignores a second)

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
            pipes = [ex.pipe for ex in busy if ex.pipe is not None]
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
    return ProgressDisplay(total, stream=stream, enabled=progress)  # None or a bool (run_local checks)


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
    handed out, every run in flight is checkpointed at its next chance (the helpers are signalled)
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
    try:
        for ex in executors:
            ex.start()
        with ExitStack() as stack:
            # SIGTERM (a batch system's time limit) checkpoints the runs in flight, as under MPI
            stack.enter_context(stop_on_sigterm())
            spec, catalogue, todo = open_campaign(
                stack, spec, directory, comm, host, retry_failed, stream, wall_time
            )
            if not Path(spec.path).is_file():  # TOML text or a dict: the copy in the directory is its file
                catalogue.set_meta(spec=str((directory / layout.SPEC_COPY).resolve()))
            warn_invalid(spec, stream)
            display = _make_display(progress, len(spec.runs), stream, spec.name)
            co = LocalCoordinator(comm, spec, directory, catalogue, todo, executors, display)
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
            result = conclude(co, display, stream, t0)
    except BaseException:
        for ex in executors:
            ex.kill()
        raise
    for ex in executors:
        ex.close()
    result.directory = directory
    result.workers = workers
    return result
