"""Exit codes of a campaign and stopping on SIGTERM (a batch system's time limit).

:func:`stop_on_sigterm` turns SIGTERM into a request to stop (:func:`request_stop`): no run is
handed out any more, the runs in flight checkpoint at their next chance (:mod:`study.runner`), and
the campaign ends with :data:`EXIT_RESUBMIT`. Part of the campaign coordinator
(:mod:`study.coordinator`).
"""

from __future__ import annotations

import signal
from contextlib import contextmanager

EXIT_OK, EXIT_FAILED_RUNS, EXIT_USAGE, EXIT_LOCKED = 0, 1, 2, 3
#: Stopped by SIGTERM (a time limit): runs in flight are checkpointed, the campaign is unfinished;
#: run the same command again (resubmit the job). 75 is EX_TEMPFAIL of sysexits.h.
EXIT_RESUBMIT = 75


#: The stop flag of this process: set by :func:`request_stop` (a signal handler), polled by the
#: coordinator's loops and by a run in flight (:func:`study.runner.execute_run`, at each sample and
#: at the engine's synchronisations).
_stop = {"requested": False}


def request_stop(*_signal_args) -> None:
    """Ask the run in flight in this process to checkpoint at its next chance and stop (safe to call
    from a signal handler: it only sets a flag)."""
    _stop["requested"] = True


def stop_requested() -> bool:
    """True once a stop was requested in this process."""
    return _stop["requested"]


def clear_stop() -> None:
    _stop["requested"] = False


@contextmanager
def stop_on_sigterm():
    """While active, SIGTERM asks this process to stop the campaign (:func:`request_stop`; the loops
    poll :func:`stop_requested`) instead of killing it. The handler only sets a flag; the previous
    handler is restored afterwards. Outside the main thread (where Python cannot install handlers)
    it does nothing."""
    clear_stop()
    try:
        previous = signal.signal(signal.SIGTERM, request_stop)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
