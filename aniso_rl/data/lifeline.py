"""Worker processes that die with the process that started them (``kill -9`` of the parent included).

Why: collection workers are forked by multiprocessing's fork server, so their parent is the fork server,
not the process the user runs; and the fork server lives as long as any of its children does (each
child holds the write end of its "alive" pipe). Without these mechanisms ``kill -9`` of
``collect_data.py`` would leave both the workers and the fork server running, collecting and then
blocking forever on a queue nobody reads.

Two mechanisms, both armed by :func:`die_with_parent` at the worker's start:

* the *lifeline*: a one-way pipe whose write end only the starting process holds (children of a fork
  server or of spawn receive only the read end, passed explicitly). When that process exits, however
  it dies, the kernel closes the write end; a daemon thread of the worker, blocked reading the pipe,
  gets EOF and ends the worker with ``os._exit`` (portable: any POSIX, any start method);
* ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (Linux): the kernel kills the worker when its direct parent
  (the fork server) dies, e.g. if someone kills the fork server alone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import signal
import sys
import threading

logger = logging.getLogger(__name__)

__all__ = ["EXIT_PARENT_GONE", "die_with_parent", "make_lifeline"]

EXIT_PARENT_GONE = 75  # the worker's exit code when its parent died (EX_TEMPFAIL: rerun to resume)
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def make_lifeline(ctx):
    """``(reader, writer)`` connections of a one-way pipe from ``ctx`` (a multiprocessing context).

    Keep ``writer`` referenced in the parent for the workers' whole life (closing it, or the parent
    exiting, ends them); hand ``reader`` to each worker, which calls :func:`die_with_parent` on it.
    """
    reader, writer = ctx.Pipe(duplex=False)
    return reader, writer


def die_with_parent(reader) -> None:
    """Make this worker exit as soon as the process holding the lifeline's write end is gone."""
    _set_pdeathsig()

    def watch() -> None:
        try:
            while True:
                reader.recv_bytes()  # the parent never sends: this returns only at EOF (EOFError)
        except (EOFError, OSError):
            pass
        # os._exit: no atexit handlers or queue-feeder joins, which block an orphaned worker forever
        os._exit(EXIT_PARENT_GONE)

    threading.Thread(target=watch, name="lifeline", daemon=True).start()


def _set_pdeathsig() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            logger.debug("prctl(PR_SET_PDEATHSIG) failed: errno %d", ctypes.get_errno())
    except (OSError, AttributeError) as err:  # no libc / no prctl: the lifeline alone still works
        logger.debug("prctl unavailable (%s): relying on the lifeline pipe", err)
