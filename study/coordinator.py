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
  checkpoints within seconds, at the engine's next synchronisation (the rank forwards the signal to
  its helper process; rank 0 also sends ``STOP`` to the workers, so one signalled rank is enough)
  and comes back as a pending record, the catalogue is flushed, and every rank exits with
  :data:`EXIT_RESUBMIT`. The next ``study run`` continues the checkpointed runs bit for bit.

Messages are small pickled Python objects: results are :class:`study.record.RunRecord`, progress
reports :class:`study.record.RunProgress`, never arrays: workers write their own run files.

Without MPI, :func:`run_local` (``study.run_campaign``, ``study run --workers N``) is the same
coordinator in one process driving N helper processes, worker *i* recorded as rank *i*
(:class:`LocalComm`, :class:`LocalCoordinator`): same lock, catalogue, run files and resume.

The code is in the modules along these seams, and this module gives their public names (its own
since before the split, so ``from study.coordinator import run_campaign, EXIT_RESUBMIT`` works):

* :mod:`study.comm`: the communicators (``MPI.COMM_WORLD`` or :class:`SerialComm`) and the polite
  waiting (probes and short sleeps);
* :mod:`study.stopping`: the exit codes and SIGTERM;
* :mod:`study.executor`: :class:`RunExecutor`, the per-rank helper process;
* :mod:`study.coordinator_base`: the shared bookkeeping (set-up, queue, catalogue writes, display,
  the summary and :class:`CampaignResult`);
* :mod:`study.coordinator_mpi`: the MPI protocol (rank 0 and the workers), :func:`run_campaign`;
* :mod:`study.coordinator_local`: the local-worker pool, :func:`run_local`.
"""

from __future__ import annotations

from study.comm import MAX_POLL_SLEEP, SerialComm, get_comm, launched_by_mpi
from study.coordinator_base import (
    CampaignResult,
    CoordinatorBase,
    clean_stale_temporaries,
    prepare,
    with_wall_time,
)
from study.coordinator_local import LocalComm, LocalCoordinator, TqdmDisplay, run_local
from study.coordinator_mpi import (
    TAG_PROGRESS,
    TAG_REQUEST,
    TAG_RESULT,
    TAG_STOP,
    TAG_WORK,
    MpiCoordinator,
    mpiexec_path,
    run_campaign,
)
from study.executor import RunExecutor
from study.stopping import (
    EXIT_FAILED_RUNS,
    EXIT_LOCKED,
    EXIT_OK,
    EXIT_RESUBMIT,
    EXIT_USAGE,
    stop_on_sigterm,
)

__all__ = [
    "EXIT_FAILED_RUNS",
    "EXIT_LOCKED",
    "EXIT_OK",
    "EXIT_RESUBMIT",
    "EXIT_USAGE",
    "MAX_POLL_SLEEP",
    "TAG_PROGRESS",
    "TAG_REQUEST",
    "TAG_RESULT",
    "TAG_STOP",
    "TAG_WORK",
    "CampaignResult",
    "CoordinatorBase",
    "LocalComm",
    "LocalCoordinator",
    "MpiCoordinator",
    "RunExecutor",
    "SerialComm",
    "TqdmDisplay",
    "clean_stale_temporaries",
    "get_comm",
    "launched_by_mpi",
    "mpiexec_path",
    "prepare",
    "run_campaign",
    "run_local",
    "stop_on_sigterm",
    "with_wall_time",
]
