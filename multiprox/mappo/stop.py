"""Stopping training on a signal: the first SIGTERM / SIGINT asks every trainer of the process to
stop after its current update (a checkpoint, then it returns a summary with ``stopped_by``), a
second one interrupts at once. Used by ``multiprox train`` and ``multiprox sweep`` (its workers
are told too)."""

from __future__ import annotations

import contextlib
import signal
import threading


class _StopRequest:
    """A request to stop training at the end of the current update (a signal arrived)."""

    signum: int | None = None


STOP = _StopRequest()


def request_stop(signum: int) -> None:
    """Ask every trainer of this process to stop after its current update: it writes its
    checkpoint and returns an unfinished summary with ``stopped_by`` (what a handled SIGTERM or
    SIGINT does)."""
    STOP.signum = int(signum)


def stop_requested() -> int | None:
    return STOP.signum


@contextlib.contextmanager
def stop_on_signals(signals=("SIGINT", "SIGTERM")):
    """Within the block the first of ``signals`` asks the trainers to stop after their current
    update (:func:`request_stop`: a checkpoint, then they return), a second one interrupts at
    once (``KeyboardInterrupt``). Handlers are installed only in the main thread and restored
    on exit; the stop request is cleared on entry and exit."""
    STOP.signum = None
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    nums = [getattr(signal, s) if isinstance(s, str) else s for s in signals]

    def handler(signum, frame):
        if STOP.signum is not None:
            raise KeyboardInterrupt
        request_stop(signum)

    old = {n: signal.signal(n, handler) for n in nums}
    try:
        yield
    finally:
        for n, h in old.items():
            signal.signal(n, h)
        STOP.signum = None


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"
