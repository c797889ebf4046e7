"""Stopping on a signal: SIGINT (Ctrl-C) and SIGTERM (``kill``, systemd, a batch scheduler) end a
command the same way — the work stops, what is finished is kept, devices are released — with the exit
codes 130 and 143. Once one of them has arrived both are ignored until the process ends, so a second
signal (a second Ctrl-C, a SIGTERM after a SIGINT) cannot cut the clean-up short.

``gazefg``'s entry point runs every command inside :func:`stop_on_signals`.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["Terminated", "stop_on_signals", "exit_code", "worker_signals", "die_with_parent"]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread inside :func:`stop_on_signals`: stops like Ctrl-C."""


def exit_code(interrupt: KeyboardInterrupt) -> int:
    """The exit status of a command stopped by ``interrupt``: 143 for SIGTERM, 130 for Ctrl-C."""
    return 128 + (signal.SIGTERM if isinstance(interrupt, Terminated) else signal.SIGINT)


_STOPS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_on_signals() -> Iterator[None]:
    """Inside, SIGINT raises ``KeyboardInterrupt`` and SIGTERM :class:`Terminated` in the main thread,
    once: the first of either sets both to ignored for the rest of the process (the clean-up that
    follows runs to its end, and the exit status is the first signal's). If neither arrived, the
    handlers that were there before are put back. Outside the main thread it does nothing (signals
    can be neither set nor received there)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame) -> None:
        for number in _STOPS:
            signal.signal(number, signal.SIG_IGN)
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    previous = {number: signal.signal(number, handler) for number in _STOPS}
    try:
        yield
    finally:
        if all(signal.getsignal(number) is handler for number in _STOPS):  # none arrived
            for number, before in previous.items():
                signal.signal(number, before)


def worker_signals() -> None:
    """Signal dispositions for a study's worker process: Ctrl-C at the terminal (sent to the whole
    process group) is left to the parent, which stops the workers itself; SIGTERM kills."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def die_with_parent(parent_pid: int | None) -> None:
    """Make this process (a worker forked by ``parent_pid``) end when its parent does, whatever ends
    that (SIGKILL included): a worker whose parent was killed would otherwise block forever on its
    pool's queue.

    On Linux the kernel kills it when its parent exits (``PR_SET_PDEATHSIG``); elsewhere, and as a
    second guard, a thread ends it once it has been re-parented. A parent that died before this
    call took effect (this process already re-parented) ends it at once (``None``: not checked, for a
    worker not forked by the process that asked for it)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    parent = os.getppid()
    if parent_pid is not None and parent != parent_pid:
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
