"""Communicators of the coordinator and its polite waiting.

:func:`get_comm` is ``MPI.COMM_WORLD`` under an MPI launcher (:func:`launched_by_mpi`), else a
:class:`SerialComm` (one process). A rank waits for messages with probes and short sleeps
(:func:`backoff`, :func:`polite_recv`, :func:`polite_barrier`): MPICH's blocking receive spins a core.
Part of the campaign coordinator (:mod:`study.coordinator`).
"""

from __future__ import annotations

import os
import sys
import time

#: Environment variables that show the process was started by an MPI launcher.
_MPI_ENV = ("PMI_RANK", "PMI_SIZE", "PMIX_RANK", "OMPI_COMM_WORLD_SIZE", "MPI_LOCALNRANKS")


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


def backoff(idle: int) -> float:
    """0, 25 us, 50 us, ... up to MAX_POLL_SLEEP as *idle* (polls without news) grows."""
    return 0.0 if idle <= 0 else min(2.5e-5 * (1 << min(idle, 10)), MAX_POLL_SLEEP)


def sleep_backoff(idle: int) -> None:
    """Sleep :func:`backoff` of *idle* (nothing when *idle* <= 0)."""
    if idle > 0:
        time.sleep(backoff(idle))


def polite_recv(comm, source: int, tag: int):
    """``comm.recv`` of a message from *source* with *tag*, probing and sleeping while none is there."""
    idle = 0
    while not comm.iprobe(source=source, tag=tag):
        idle += 1
        sleep_backoff(idle)
    return comm.recv(source=source, tag=tag)


def polite_barrier(comm) -> None:
    """Barrier that sleeps while it waits (a stopped worker must not spin a core). Nothing to wait
    for without MPI: a :class:`SerialComm` (also the local workers' ``LocalComm``, whose ranks are
    helper processes of the one coordinating process)."""
    if comm.size == 1 or isinstance(comm, SerialComm):
        return
    req = comm.Ibarrier()
    idle = 0
    while not req.Test():
        idle = min(idle + 1, 200)
        time.sleep(min(1e-4 * idle, 0.02))
