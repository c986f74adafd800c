"""One run of a campaign: scene -> equilibrate -> sample on the tau grid with probes -> netCDF.

The run's time line (Luding 2002, Sec. 3.1): ``equilibrate`` elastic collisions per particle,
then t = 0 and cooling with restitution r; samples at the campaign's tau grid (tau = 0 first),
``t_k = 4 t_E(0) tau_k / (1 - r^2)``. At each sample the runner records ``t``, the cumulative
pair ``collisions`` and the mean per-particle ``collision_rate`` since the previous sample,
``2 (C_k - C_{k-1}) / (N (t_k - t_{k-1}))`` (NaN at tau = 0), and calls every probe.

A run is a :class:`RunSession`: start or resume, equilibrate, sample, checkpoint, finish; it
returns the run's :class:`~study.record.RunRecord`. :func:`execute_run` runs one session.

Resume: at a sample time, or inside a long sample interval at one of the engine's periodic
synchronisations (every ``max(50 N, 1e5)`` events; :meth:`solver.Simulation.advance_to`'s ``on_sync``,
which changes nothing in the trajectory), when waiting for the next such chance would leave more than
``checkpoint_interval`` wall seconds since the last checkpoint (:meth:`RunSession.checkpoint_due`; a
kill then loses at most about one interval), the whole state goes to ``runs/<id>.ckpt.h5`` (written
atomically by
:meth:`solver.Simulation.save_checkpoint`) with the series so far, the probe states and the
session's :class:`Bookkeeping` (sample index, wall-time accounts) in ``extra``. A restarted run
continues from there; the engine's continuation is exact, so the result equals that of an
uninterrupted run. The finished file is written atomically (:func:`study.io.write_run`); only then
is the checkpoint removed.

Budgets (``[stop]``) are checked at sample times: a run that exhausts its wall time or collision
budget is finished early (``stop_reason``), its later samples stay NaN / -1.

Stopping (a batch system's time limit): after :func:`request_stop` (the helper process calls it on
SIGTERM) a session checkpoints at its next chance: a sample time, or the engine's next periodic
synchronisation inside the sample interval (every ``max(50 N, 1e5)`` events, a few seconds of
work), except where a probe's counting window of fixed length is open, which runs to its sample.
It returns a record with ``status = "pending"`` and ``stop_reason = "interrupted"`` instead of
finishing: the run continues from that checkpoint, bit for bit, when the campaign is resumed.
Nothing done before the signal is lost. The wait is one synchronisation interval, or the
equilibration in progress, or an open window.

:func:`child_main` is the loop of the helper process in which the coordinator runs each rank's
runs (see :mod:`study.coordinator`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from study import catalogue as cat
from study import io as study_io
from study import layout, runid
from study.record import RunProgress, RunRecord
from study.runid import canonical_json
from study.spec import RunSpec
from study.stopping import request_stop, stop_requested

ProgressFn = Callable[[RunProgress], None]

#: ``stop_reason`` of a run stopped by :func:`request_stop` (checkpointed, status pending).
INTERRUPTED = "interrupted"

_TAU_ATTRS = {
    "units": "1",
    "long_name": "reduced time tau = (1 - r^2) t / (4 t_E(0))",
    "comment": "Luding 2002, Sec. 3.1; shared log-spaced grid of the campaign, tau = 0 first",
}
_BASE_VARIABLES = {
    "t": (np.dtype("float64"), {"units": "s", "long_name": "time since the end of equilibration"}),
    "collisions": (
        np.dtype("int64"),
        {"units": "1", "long_name": "pair collisions since t = 0 (cumulative)"},
    ),
    "collision_rate": (
        np.dtype("float64"),
        {
            "units": "s-1",
            "long_name": "mean per-particle collision rate since the previous sample",
            "comment": "2 (C_k - C_{k-1}) / (N (t_k - t_{k-1})); NaN at tau = 0",
        },
    ),
}


def _fill(dtype: np.dtype):
    return np.nan if dtype.kind == "f" else -1


class _Series:
    """The sampled time series of one run (base variables + probe variables), NaN/-1 filled."""

    def __init__(self, n_samples: int, probes: list):
        self.specs: dict[str, tuple[tuple, np.dtype, dict]] = {}
        self.coords: dict[str, tuple[np.ndarray, dict]] = {}
        for name, (dtype, attrs) in _BASE_VARIABLES.items():
            self.specs[name] = (("tau",), dtype, attrs)
        for p in probes:
            self.coords.update(p.coords())
            for name, spec in p.variables().items():
                if name in self.specs:
                    raise ValueError(f"probe {p.name!r} declares variable {name!r} twice")
                self.specs[name] = spec
        self.data: dict[str, np.ndarray] = {}
        for name, (dims, dtype, _) in self.specs.items():
            if dims[0] != "tau":
                raise ValueError(f"variable {name!r}: dims {dims} do not start with 'tau'")
            shape = (n_samples, *(len(self.coords[d][0]) for d in dims[1:]))
            self.data[name] = np.full(shape, _fill(np.dtype(dtype)), dtype=dtype)


def _bytes(s: str) -> np.ndarray:
    return np.frombuffer(s.encode("utf-8"), dtype=np.uint8).copy()


def _text(a: np.ndarray) -> str:
    return np.asarray(a, dtype=np.uint8).tobytes().decode("utf-8")


# ---- the bookkeeping kept in a checkpoint -------------------------------------------------------
#: Checkpoint key of the :class:`Bookkeeping` (JSON, UTF-8 bytes).
BOOKKEEPING_KEY = "session"


@dataclass
class Bookkeeping:
    """What a run session keeps across a restart besides the engine state, the series and the probe
    states: saved in the checkpoint under :data:`BOOKKEEPING_KEY`, restored by a resumed session."""

    run_id: str
    k: int = 0  # last sample taken
    wall_before: float = 0.0  # wall time of the earlier sessions of this run, s
    equilibration_wall_time: float = 0.0  # s
    probe_wall_time: float = 0.0  # s
    advance_wall_time: float = 0.0  # s
    start_time: float = 0.0  # unix time of the first session's start, s
    equilibration_collisions: int = 0
    resumed: int = 0  # times the run has continued from a checkpoint (this session included)
    #: ``history`` lines of the earlier sessions of this run (:meth:`RunSession.session_line`); ""
    #: also for a checkpoint written before sessions were recorded
    history: str = ""

    def to_extra(self) -> dict[str, np.ndarray]:
        return {BOOKKEEPING_KEY: _bytes(json.dumps(dataclasses.asdict(self)))}

    @classmethod
    def from_extra(cls, extra: dict[str, np.ndarray]) -> Bookkeeping:
        """Read it back from a checkpoint's ``extra`` (also the ``runner:*`` keys of earlier versions)."""
        if BOOKKEEPING_KEY in extra:
            return cls(**json.loads(_text(extra[BOOKKEEPING_KEY])))
        if "runner:run_id" in extra:
            return cls._from_runner_keys(extra)
        raise ValueError("it holds no run bookkeeping")

    @classmethod
    def _from_runner_keys(cls, extra: dict[str, np.ndarray]) -> Bookkeeping:
        """The layout of checkpoints written before :class:`Bookkeeping` (one array per key)."""
        acc = extra["runner:accounting"]  # wall time, equilibration, probe, advance wall, first start
        wall, equil_wall, probe_wall, advance_wall, first_start = (float(x) for x in acc[:5])
        return cls(
            run_id=_text(extra["runner:run_id"]),
            k=int(extra["runner:k"][0]),
            wall_before=wall,
            equilibration_wall_time=equil_wall,
            probe_wall_time=probe_wall,
            advance_wall_time=advance_wall,
            start_time=first_start,
            equilibration_collisions=int(extra["runner:equilibration_collisions"][0]),
            resumed=int(extra["runner:resumed"][0]),
        )


# ---- one session of a run -----------------------------------------------------------------------
class RunSession:
    """One session of a run: start or resume, equilibrate, sample, checkpoint, finish.

    :meth:`execute` does them in order and returns the run's :class:`~study.record.RunRecord`
    (``status = "done"``; ``skipped = True`` if the run file already existed). Exceptions propagate:
    :func:`run_safely` turns them into failure records.
    """

    def __init__(
        self,
        run: RunSpec,
        directory: str | Path,
        *,
        rank: int = 0,
        host: str | None = None,
        attempt: int = 1,
        progress: ProgressFn | None = None,
        should_stop: Callable[[], bool] | None = None,
    ):
        self.run = run
        self.directory = Path(directory)
        self.rank = rank
        self.host = host or study_io.host_name()
        self.attempt = attempt
        self.progress = progress
        #: polled at sample times and at the engine's synchronisations; True: checkpoint and stop
        #: (default: :func:`stop_requested`)
        self.should_stop = should_stop or stop_requested
        self.final = layout.run_file(self.directory, run.run_id)
        self.ckpt = layout.checkpoint_file(self.directory, run.run_id)
        self.sim = None

    def execute(self) -> RunRecord:
        done = self.finished()
        if done is not None:
            return done
        if self.should_stop():  # stopping before the run began: leave it (and its checkpoint) alone
            return self.pending_record()
        self.start_or_resume()
        reason = self.sample()
        if reason == INTERRUPTED:
            return self.pending_record()
        return self.finish(reason)

    # -- steps --
    def finished(self) -> RunRecord | None:
        """The record of the run's finished file, if there is one (the run is not done again)."""
        rec = study_io.read_run_record(self.final, self.directory) if self.final.exists() else None
        if rec is None:
            return None
        self.ckpt.unlink(missing_ok=True)
        return rec.replace(label=self.run.label, expected_cost=self.run.expected_cost(), skipped=True)

    def start_or_resume(self) -> None:
        """Set the run up; continue from its checkpoint if it has a usable one, else equilibrate."""
        from solver.probes import make_probes

        start_unix = time.time()
        self.t_start = time.perf_counter()
        run = self.run
        self.scene = run.scene()
        self.tau = run.tau_grid()
        self.t_grid = self.scene.t_of(self.tau)
        self.probes = make_probes(run.probes, self.scene, run.probe_options)
        self.series = _Series(len(self.tau), self.probes)
        self.bk = Bookkeeping(run.run_id, start_time=start_unix)
        if not (self.ckpt.exists() and self.resume()):
            self.equilibrate()
            self.history = [self.session_line(start_unix, None)]
        else:
            self.history = self.earlier_sessions() + [self.session_line(start_unix, self.bk.k)]
            self.report(self.bk.k, "cooling")  # the catalogue shows the progress resumed from

    def resume(self) -> bool:
        """Restore the engine, series, probe states and bookkeeping from the checkpoint; False (and
        a fresh start) if it is unusable."""
        from solver import Simulation
        from solver.probes import make_probes

        run = self.run
        try:
            sim = Simulation.from_checkpoint(self.ckpt)
            extra = sim.checkpoint_extra
            bk = Bookkeeping.from_extra(extra)
            if bk.run_id != run.run_id:
                raise ValueError("checkpoint belongs to another run")
            for name, arr in self.series.data.items():
                saved = np.asarray(extra[f"series:{name}"])
                if saved.shape != arr.shape:
                    raise ValueError(f"series {name!r} has shape {saved.shape}, expected {arr.shape}")
                arr[...] = saved
            for p in self.probes:
                prefix = f"state:{p.name}:"
                p.set_state({k[len(prefix) :]: v for k, v in extra.items() if k.startswith(prefix)})
        except Exception as exc:  # noqa: BLE001 - any unreadable checkpoint: start over
            print(
                f"study: run {run.run_id[:12]}: checkpoint {self.ckpt.name} unusable ({exc}); starting over",
                file=sys.stderr,
            )
            self.probes = make_probes(run.probes, self.scene, run.probe_options)
            self.series = _Series(len(self.tau), self.probes)
            return False
        self.sim = sim
        self.bk = dataclasses.replace(bk, resumed=bk.resumed + 1)
        self.collisions_at_start = self.total_collisions()
        return True

    def equilibrate(self) -> None:
        """A fresh start: the scene, ``run.equilibrate`` elastic collisions per particle, sample 0."""
        from solver import Simulation

        self.collisions_at_start = 0
        self.report(-1, "equilibrating")
        bookkeeping = frozenset().union(*(p.bookkeeping for p in self.probes)) if self.probes else frozenset()
        self.sim = Simulation(self.scene, bookkeeping=bookkeeping)
        t0 = time.perf_counter()
        self.bk.equilibration_collisions = self.sim.equilibrate(self.run.equilibrate)
        self.bk.equilibration_wall_time = time.perf_counter() - t0
        self.bk.k = 0
        self.take_sample(0)
        self.report(0, "cooling")

    def sample(self) -> str:
        """Cool and sample on the tau grid up to tau_max or a budget; return the stop reason."""
        run, sim, bk = self.run, self.sim, self.bk
        n_samples = len(self.tau)
        last_ckpt = self.t_start
        if bk.k == 0 and n_samples > 1 and time.perf_counter() - last_ckpt >= run.checkpoint_interval:
            self.checkpoint()  # a long equilibration is worth keeping
            last_ckpt = time.perf_counter()
        self.last_checkpoint = self.last_chance = last_ckpt
        self.chance_gap = 0.0
        self.stopped_inside = False
        # resumed from a checkpoint inside sample interval bk.k + 1: the budgets were checked at
        # sample bk.k, before that interval began, as in the uninterrupted run
        inside = float(sim.t) != float(self.t_grid[bk.k])
        for k in range(bk.k + 1, n_samples):
            if self.should_stop():  # after the equilibration, a resume or the sample just taken
                self.checkpoint()
                return INTERRUPTED
            if not inside and run.stop.wall_time is not None and self.wall_now() >= run.stop.wall_time:
                return "wall_time"
            if not inside and run.stop.collisions is not None and sim.collisions >= run.stop.collisions:
                return "collisions"
            inside = False
            t0 = time.perf_counter()
            # a long sample interval is checkpointed inside, at the engine's periodic synchronisations
            # (bit for bit neutral), also on the way to a probe's window; not once a window is open
            # (resume could not tell)
            on_sync = lambda _sim, t0=t0: self.at_sync(t0)  # noqa: E731
            windows = _open_windows(self.probes, sim, float(self.t_grid[k]), on_sync)
            if not self.stopped_inside:
                sim.advance_to(float(self.t_grid[k]), on_sync=None if windows else on_sync)
            if self.stopped_inside:  # at_sync stopped the engine and checkpointed
                return INTERRUPTED
            bk.advance_wall_time += time.perf_counter() - t0
            self.take_sample(k)
            bk.k = k
            self.report(k, "cooling")
            if k < n_samples - 1 and self.checkpoint_due():
                self.checkpoint()
                self.last_checkpoint = time.perf_counter()
        return "tau_max"

    def checkpoint_due(self) -> bool:
        """At a chance to checkpoint (a sample, or a synchronisation inside a sample interval): due if
        waiting for the next chance, taken to be as far off as the last one, would leave more than
        ``checkpoint_interval`` since the last checkpoint; so a kill loses at most about that."""
        now = time.perf_counter()
        self.chance_gap, self.last_chance = now - self.last_chance, now
        return now - self.last_checkpoint + self.chance_gap >= self.run.checkpoint_interval

    def at_sync(self, advance_start: float) -> bool:
        """Inside a sample interval (the engine synchronised; *advance_start* is when this interval's
        advance began, its wall time so far is kept): if :attr:`should_stop`, checkpoint here and
        return True, which stops the engine (the run is resumed from this point, bit for bit); else
        checkpoint if :meth:`checkpoint_due`."""
        if self.should_stop():
            self.checkpoint(advancing=time.perf_counter() - advance_start)
            self.stopped_inside = True
            return True
        if self.checkpoint_due():
            self.checkpoint(advancing=time.perf_counter() - advance_start)
            self.last_checkpoint = time.perf_counter()
        return False

    def checkpoint(self, advancing: float = 0.0) -> None:
        """Save the engine state, the series so far, the probe states and the bookkeeping
        (*advancing*: wall time of the sample interval in progress, s)."""
        extra = {f"series:{name}": arr for name, arr in self.series.data.items()}
        for p in self.probes:
            for key, value in p.get_state().items():
                extra[f"state:{p.name}:{key}"] = np.asarray(value)
        bk = dataclasses.replace(
            self.bk,
            wall_before=self.wall_now(),
            advance_wall_time=self.bk.advance_wall_time + advancing,
            history="\n".join(self.history),
        )
        extra.update(bk.to_extra())
        self.sim.save_checkpoint(self.ckpt, extra=extra)

    def finish(self, stop_reason: str) -> RunRecord:
        """Write the run file (atomically), remove the checkpoint; return the record."""
        variables = {
            name: (self.series.specs[name][0], arr, self.series.specs[name][2])
            for name, arr in self.series.data.items()
        }
        for p in self.probes:
            for name, (dims, arr, attrs) in p.extra().items():
                if name in variables:
                    raise ValueError(f"probe {p.name!r}: extra variable {name!r} clashes")
                variables[name] = (dims, arr, attrs)
        coords = {"tau": (self.tau, _TAU_ATTRS), **self.series.coords}
        record = self.record(stop_reason, wall=self.wall_now(), end_time=time.time())
        attrs = {
            **study_io.scene_attrs(self.scene),
            **self.description(),
            **record.file_attrs(),
            "history": "\n".join(self.history),
        }
        study_io.write_run(self.final, coords=coords, variables=variables, attrs=attrs)
        self.ckpt.unlink(missing_ok=True)
        layout.failure_file(self.directory, self.run.run_id).unlink(missing_ok=True)
        # the catalogue's wall time includes writing the file
        return record.replace(wall_time=self.wall_now(), end_time=time.time())

    def pending_record(self) -> RunRecord:
        """The record of a session stopped by :attr:`should_stop`: ``status = "pending"``,
        ``stop_reason = "interrupted"``; the run's checkpoint (if any) holds everything done."""
        run = self.run
        rec = interrupted_record(
            run, attempt=self.attempt, host=self.host, rank=self.rank, end_time=time.time()
        )
        if self.sim is None:  # not started
            return rec
        bk = self.bk
        total = self.total_collisions()
        return rec.replace(
            start_time=bk.start_time,
            wall_time=self.wall_now(),
            collisions=int(self.sim.collisions),
            final_tau=float(self.tau[bk.k]),
            progress=_fraction(run, float(self.tau[bk.k]), "cooling"),
            samples_done=bk.k + 1,
            resumed=bk.resumed,
            equilibration_collisions=bk.equilibration_collisions,
            attempt_collisions=total - self.collisions_at_start,
        )

    # -- parts --
    def session_line(self, start: float, resumed_after: int | None) -> str:
        """The ``history`` line of this session: when it began (UTC), the code (coolgas version and
        commit), the host and rank, the attempt, and where it began: from the start, or from the
        checkpoint taken after sample *resumed_after* (k of the tau grid; a checkpoint inside the
        interval that follows it continues there)."""
        prov = study_io.provenance()
        where = (
            "from the start"
            if resumed_after is None
            else f"resumed after sample {resumed_after} of {len(self.tau) - 1} "
            f"(tau = {float(self.tau[resumed_after]):.6g})"
        )
        return (
            f"{study_io.utc_time(start)}: coolgas {prov['coolgas_version']} (commit {prov['git_commit']}) "
            f"`study run` on {self.host} (rank {self.rank}), attempt {self.attempt}, {where}"
        )

    def earlier_sessions(self) -> list[str]:
        """The ``history`` lines of the sessions before this one, from the checkpoint's bookkeeping;
        a checkpoint written before sessions were recorded gives one line for them all."""
        lines = [ln for ln in self.bk.history.splitlines() if ln.strip()]
        if lines:
            return lines
        n = max(self.bk.resumed, 1)  # resumed counts this session: the sessions before it
        return [
            f"{study_io.utc_time(self.bk.start_time)}: coolgas `study run`: {n} earlier session(s) "
            "(not recorded: their checkpoint predates the session lines)"
        ]

    def wall_now(self) -> float:
        return self.bk.wall_before + (time.perf_counter() - self.t_start)

    def total_collisions(self) -> int:
        return self.bk.equilibration_collisions + (self.sim.collisions if self.sim is not None else 0)

    def take_sample(self, k: int) -> None:
        sim, d = self.sim, self.series.data
        d["t"][k] = sim.t
        d["collisions"][k] = sim.collisions
        if k > 0:
            dt = d["t"][k] - d["t"][k - 1]
            dc = d["collisions"][k] - d["collisions"][k - 1]
            d["collision_rate"][k] = 2.0 * dc / (self.scene.n_particles * dt) if dt > 0 else np.nan
        t0 = time.perf_counter()
        for p in self.probes:
            for name, value in p.sample(sim, k, float(self.tau[k])).items():
                d[name][k] = value
        self.bk.probe_wall_time += time.perf_counter() - t0

    def report(self, k: int, phase: str) -> None:
        if self.progress is None:
            return
        tau = float(self.tau[k]) if k >= 0 else None
        total = self.total_collisions()
        self.progress(
            RunProgress(
                run_id=self.run.run_id,
                phase=phase,
                k=k,
                samples=len(self.tau),
                tau=tau if tau is not None else 0.0,
                fraction=_fraction(self.run, tau, phase),
                collisions=total,
                attempt_collisions=total - self.collisions_at_start,
                wall_time=self.wall_now(),
            )
        )

    def record(self, stop_reason: str, *, wall: float, end_time: float) -> RunRecord:
        """The record of the finished run (its summary, also written into the run file)."""
        run, sim, bk = self.run, self.sim, self.bk
        total = self.total_collisions()
        return RunRecord(
            run_id=run.run_id,
            label=run.label,
            params=canonical_json(run.identity()),
            status="done",
            attempts=self.attempt,
            host=self.host,
            rank=self.rank,
            start_time=bk.start_time,
            end_time=end_time,
            wall_time=wall,
            collisions=int(sim.collisions),
            final_tau=float(self.tau[bk.k]),
            final_energy=float(sim.energy()),
            collisions_per_second=total / wall if wall > 0 else None,
            stop_reason=stop_reason,
            expected_cost=run.expected_cost(),
            progress=1.0,
            path=layout.relative(self.directory, self.final),
            samples_done=bk.k + 1,
            resumed=bk.resumed,
            equilibration_collisions=bk.equilibration_collisions,
            equilibration_wall_time=bk.equilibration_wall_time,
            probe_wall_time=bk.probe_wall_time,
            advance_wall_time=bk.advance_wall_time,
            cooling_collisions_per_second=(
                sim.collisions / bk.advance_wall_time if bk.advance_wall_time > 0 else None
            ),
            attempt_collisions=total - self.collisions_at_start,
        )

    def description(self) -> dict[str, Any]:
        """The run-file attributes that describe the run (its spec), beside the scene's and the record's."""
        run, scene = self.run, self.scene
        return {
            "schema_version": runid.SCHEMA_VERSION,
            "t_E0": scene.t_E0,
            "box_length": scene.box_length,
            "equilibrate": run.equilibrate,
            "tau_min": run.sampling.tau_min,
            "tau_max": run.sampling.tau_max,
            "samples": run.sampling.samples,
            "probes": " ".join(run.probes),
            "probe_options": json.dumps(run.probe_options, sort_keys=True, default=list),
            "stop_wall_time": run.stop.wall_time,
            "stop_collisions": run.stop.collisions,
        }


def execute_run(
    run: RunSpec,
    directory: str | Path,
    *,
    rank: int = 0,
    host: str | None = None,
    attempt: int = 1,
    progress: ProgressFn | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RunRecord:
    """Run *run* to completion (or resume it) and write ``<directory>/runs/<id>.nc``.

    Returns the run's record (``status = "done"``; ``skipped = True`` if the file already
    existed; ``status = "pending"`` if *should_stop* (default :func:`stop_requested`) stopped it at
    a checkpoint). Exceptions propagate: :func:`run_safely` turns them into failure records.
    """
    session = RunSession(
        run, directory, rank=rank, host=host, attempt=attempt, progress=progress, should_stop=should_stop
    )
    return session.execute()


def _open_windows(probes: list, sim, t_next: float, on_sync=None) -> int:
    """Stop the simulation where a probe's counting window of fixed length opens before the sample
    at ``t_next`` (:meth:`solver.probes.Probe.window_start`); no stop for the other probes. Returns
    the number of windows opened. ``on_sync`` is passed to the advance to the first window: if it
    stops the engine there, no window is opened (0); a resumed run finds the same window start,
    which lies after the stop."""
    t_prev = float(sim.t)
    stops = sorted((t, i) for i, p in enumerate(probes) if (t := p.window_start(t_prev, t_next)) is not None)
    for j, (t_open, i) in enumerate(stops):
        sim.advance_to(t_open, on_sync=on_sync if j == 0 else None)
        if sim.t < t_open:  # stopped by on_sync on the way
            return 0
        probes[i].open_window(sim)
    return len(stops)


def _fraction(run: RunSpec, tau: float | None, phase: str) -> float:
    total = run.expected_cost()
    if phase == "equilibrating" or tau is None:
        return 0.0
    return min(1.0, run.expected_cost(tau) / total) if total > 0 else 1.0


def interrupted_record(
    run: RunSpec, *, attempt: int, host: str, rank: int, end_time: float | None = None
) -> RunRecord:
    """The record of a run stopped before it began (``status = "pending"``, ``stop_reason =
    "interrupted"``): its checkpoint, if any, is left as it was."""
    return RunRecord(
        run_id=run.run_id,
        label=run.label,
        params=canonical_json(run.identity()),
        status="pending",
        attempts=attempt,
        host=host,
        rank=rank,
        end_time=end_time,
        stop_reason=INTERRUPTED,
        expected_cost=run.expected_cost(),
    )


def failure_record(
    run: RunSpec,
    *,
    error: str,
    host: str,
    rank: int,
    attempt: int,
    start_time: float,
    wall_time: float,
) -> RunRecord:
    return RunRecord(
        run_id=run.run_id,
        label=run.label,
        params=canonical_json(run.identity()),
        status="failed",
        host=host,
        rank=rank,
        start_time=start_time,
        end_time=time.time(),
        wall_time=wall_time,
        expected_cost=run.expected_cost(),
        error=error,
        attempts=attempt,
    )


def record_failure(directory: str | Path, run: RunSpec, record: RunRecord) -> None:
    """Leave ``runs/<id>.failed.json`` (so ``study reindex`` knows the failure)."""
    cat.write_failure(directory, record.replace(params=canonical_json(run.identity())))


def run_safely(
    run: RunSpec,
    directory: str | Path,
    *,
    rank: int = 0,
    host: str | None = None,
    attempt: int = 1,
    progress: ProgressFn | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RunRecord:
    """:func:`execute_run` (the same arguments), with any exception turned into a failure record
    (traceback as error) and ``runs/<id>.failed.json`` (:func:`record_failure`)."""
    host = host or study_io.host_name()
    start, t0 = time.time(), time.perf_counter()
    try:
        return execute_run(
            run, directory, rank=rank, host=host, attempt=attempt, progress=progress, should_stop=should_stop
        )
    except Exception:
        rec = failure_record(
            run,
            error=traceback.format_exc(),
            host=host,
            rank=rank,
            attempt=attempt,
            start_time=start,
            wall_time=time.perf_counter() - t0,
        )
        try:
            record_failure(directory, run, rec)
        except OSError as exc:
            rec = rec.replace(error=rec.error + f"\n(could not write the failure file: {exc})")
        return rec


# ---- the helper process -----------------------------------------------------------------------
def _die_with_parent(parent_pid: int) -> None:
    """Make the kernel kill this process when its parent dies (Linux); else poll in run()."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def warm_up() -> None:
    """Import the engine and writers and load the usual numba kernels (from the on-disk cache)
    before the first run arrives: it overlaps with the MPI set-up, and run wall times then
    measure runs, not compilation. A failure (e.g. a solver tree without
    ``solver.probes.warm_up``) is left to show up in the first run."""
    try:
        import netCDF4  # noqa: F401

        import solver.probes  # noqa: F401
        from solver import Scene, Simulation

        scene = Scene(16, packing_fraction=0.1, restitution=0.9, tc=1e-5)
        sim = Simulation(scene, bookkeeping={"counts"})
        sim.equilibrate(1)
        sim.advance_to(float(scene.t_of(0.01)))
        solver.probes.warm_up()  # the 2D probes' kernels too: no run pays their first call
    except Exception:  # noqa: BLE001 - a warm-up failure shows up in the first run instead
        pass


def child_main(conn, directory: str, rank: int, host: str, parent_pid: int) -> None:
    """Loop of the helper process: receive ``(run, attempt)``, send progress and the record.

    Messages to the parent: ``("progress", dict)``, ``("result", record)``. ``None`` or a closed
    pipe ends the loop. The process dies with its parent (a killed coordinator leaves no orphan
    writing files) and ignores SIGINT (Ctrl-C ends the coordinator, which ends it). SIGTERM (from
    the coordinator, or from a batch system that signals every process of the job) makes the run
    in flight checkpoint at its next chance and come back as a pending record (:func:`request_stop`).
    """
    signal.signal(signal.SIGTERM, request_stop)  # first: the coordinator may forward it at any time
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warm_up()
    last = [0.0]

    def progress(d: RunProgress) -> None:
        now = time.monotonic()
        if now - last[0] >= 0.2 or d.phase == "equilibrating":
            last[0] = now
            conn.send(("progress", d))

    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        run, attempt = msg
        if (
            os.environ.get("COOLGAS_TEST_CRASH_LABEL") == run.label
        ):  # test hook: a run that crashes its process
            os._exit(17)
        record = run_safely(run, directory, rank=rank, host=host, attempt=attempt, progress=progress)
        try:
            conn.send(("result", record))
        except (BrokenPipeError, OSError):
            return
