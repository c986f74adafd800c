"""The coordinator's shared bookkeeping: campaign set-up, the queue and the catalogue, the end.

What the MPI coordinator (:mod:`study.coordinator_mpi`) and the local-worker pool
(:mod:`study.coordinator_local`) share: :func:`open_campaign` (rank 0 takes the directory lock,
writes the spec copy, reconciles the catalogue with the run files, :func:`prepare`),
:class:`CoordinatorBase` (the queue longest run first, hand-out, the records coming back, batched
catalogue writes, the progress display) and :func:`conclude` (the summary line, the exit code,
:class:`CampaignResult`). Part of the campaign coordinator (:mod:`study.coordinator`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from collections import deque
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from solver.atomic import atomic_write_text, is_temporary
from study import catalogue as cat
from study import io as study_io
from study import layout
from study.comm import polite_barrier
from study.progress import ProgressDisplay, format_duration
from study.record import RunProgress, RunRecord
from study.runid import canonical_json
from study.spec import CampaignSpec, RunSpec, SpecError, load_spec, runs_by_cost
from study.stopping import EXIT_FAILED_RUNS, EXIT_OK, EXIT_RESUBMIT, stop_requested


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


def write_spec_copy(spec: CampaignSpec, directory: Path) -> None:
    dst = directory / layout.SPEC_COPY
    if dst.exists() and dst.read_text() == spec.text:
        return
    atomic_write_text(dst, spec.text)


#: Endings of the temporary files of earlier versions (``<id>.ckpt.h5.tmp``, ``.<name>.<pid>.tmp``).
_LEGACY_TEMPORARY = ".tmp"


def clean_stale_temporaries(directory: Path) -> None:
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
    clean_stale_temporaries(directory)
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


# ---- the coordinator's state (rank 0) -------------------------------------------------------------
class CoordinatorBase:
    """Rank 0's queue and bookkeeping. A subclass hands a run to a rank (:meth:`_send`), stops the
    runs in flight (:meth:`_stop_in_flight`, from :meth:`begin_stop`: on SIGTERM, or when a run comes
    back checkpointed) and runs the loop."""

    def __init__(
        self,
        comm,
        spec: CampaignSpec,
        directory: Path,
        catalogue: cat.Catalogue,
        todo: list[RunSpec],
        display: ProgressDisplay | None,
    ):
        self.comm = comm
        self.spec = spec
        self.directory = directory
        self.cat = catalogue
        self.queue = deque(todo)
        self.display = display
        self.hosts: dict[int, str] = {}  # rank -> host, set by the subclass
        self.running: dict[str, dict] = {}  # run_id -> {"rank", "cost", "fraction", "collisions"}
        self.attempts = {r.run_id: (self.cat.get(r.run_id).attempts or 0) for r in todo}
        self.records: list[RunRecord] = []
        self.runs_by_rank: dict[int, int] = {}
        self.updates: dict[str, dict] = {}
        self.cost_total = sum(r.expected_cost() for r in spec.runs)
        self.cost_done_before = self.cost_total - sum(r.expected_cost() for r in todo)
        self.cost_done_session = 0.0
        self.collisions_session = 0.0
        self.t_start = time.monotonic()
        self._last_flush = 0.0
        self.done_before = len(spec.runs) - len(todo)
        self.n_done = self.n_failed = 0
        self._last_show = -1e9
        self.stopping = False  # SIGTERM (or an interrupted run): hand out nothing more
        self.n_interrupted = 0  # runs in flight that came back checkpointed (pending)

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
        raise NotImplementedError

    # -- stopping --
    def check_stop(self) -> None:
        """On SIGTERM (to this process, or to a helper that came back with a checkpointed run): hand
        out nothing more and have every run in flight checkpoint at its next chance
        (:mod:`study.runner`). Idempotent."""
        if not self.stopping and stop_requested():
            self.begin_stop()

    def begin_stop(self) -> None:
        """Empty the queue (those runs stay pending) and stop the runs in flight
        (:meth:`_stop_in_flight`). Idempotent."""
        if self.stopping:
            return
        self.stopping = True
        self.queue.clear()
        self._stop_in_flight()
        if self.display is not None:
            lead = "\n" if self.display.enabled else ""
            self.display.stream.write(
                f"{lead}study: stopping (SIGTERM): checkpointing {len(self.running)} run(s) in flight\n"
            )

    def _stop_in_flight(self) -> None:
        raise NotImplementedError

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


def open_campaign(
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
    write_spec_copy(spec, directory)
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


def warn_invalid(spec: CampaignSpec, stream) -> None:
    """A warning line for every run whose scene is impossible (it will fail, the others run)."""
    for run, msg in spec.invalid:
        stream.write(
            f"study: warning: {run.label} ({run.run_id[:12]}) has an impossible scene and will fail: {msg}\n"
        )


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


def conclude(co: CoordinatorBase, display: ProgressDisplay, stream, t0: float) -> CampaignResult:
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
    polite_barrier(comm)
    if co.stopping and unfinished:
        code = EXIT_RESUBMIT
    else:
        code = EXIT_FAILED_RUNS if counts["failed"] or unfinished else EXIT_OK
    return CampaignResult(
        code, counts=counts, failed=failed, runs_by_rank=dict(co.runs_by_rank), wall_time=wall
    )
