"""Signals that end a run: SIGTERM and SIGHUP unwind like Ctrl-C, so every temporary is removed.

``timeout``, ``docker stop`` and a closed terminal send SIGTERM or SIGHUP, whose default action
kills the process where it stands and leaves its temporaries. :func:`install_handlers` (the
CLI calls it first) turns them into :class:`Terminated`, a BaseException like
KeyboardInterrupt, so the same ``except BaseException`` cleanups of :mod:`dwskin.atomic` run,
and the CLI exits with ``128 + signum``. :func:`deferred_signals` holds SIGINT, SIGTERM and
SIGHUP while native start-up runs (OpenImageIO's nanobind module, moderngl's EGL context): an
exception raised in the middle of it crashed the process (a nanobind error, once a segfault).
numpy-free, so the CLI can import it at once.

Example
-------
>>> with deferred_signals():   # doctest: +SKIP
...     ctx = moderngl.create_standalone_context(backend="egl")
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: the signals that terminate a run the way Ctrl-C interrupts it
TERMINATING = (signal.SIGTERM, signal.SIGHUP)
#: the signals :func:`deferred_signals` holds
HELD = (signal.SIGINT, *TERMINATING)


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived: unwind through every cleanup, then exit ``128 + signum``.

    A BaseException, so ``except Exception`` handlers (a failed input in a batch) do not
    swallow it.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(self.name)

    @property
    def name(self) -> str:
        """``"SIGTERM"``, ``"SIGHUP"``."""
        return signal.Signals(self.signum).name

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


def _terminate(signum, frame) -> None:
    # the cleanup that follows must finish: a second SIGTERM (docker stop, then timeout's
    # kill-after) or a SIGHUP after it does not cut it short
    for sig in TERMINATING:
        signal.signal(sig, signal.SIG_IGN)
    raise Terminated(signum)


def install_handlers() -> None:
    """Make SIGTERM and SIGHUP raise :class:`Terminated` in the main thread, and ignore SIGXFSZ.

    A signal the caller set to be ignored (``nohup``) stays ignored. With SIGXFSZ ignored, a
    write past ``ulimit -f`` fails with EFBIG (one error line, the temporary removed) instead
    of killing the process; ignored signals stay ignored in the batch's worker processes.
    """
    for sig in TERMINATING:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _terminate)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def _hold() -> tuple[dict, list[int]]:
    """Replace each Python handler of :data:`HELD` by one that records; (previous handlers, record)."""
    caught: list[int] = []

    def hold(signum, frame):
        caught.append(signum)

    previous = {}
    for sig in HELD:
        handler = signal.getsignal(sig)
        if callable(handler) or (handler is signal.SIG_DFL and sig in TERMINATING):
            previous[sig] = handler
            signal.signal(sig, hold)
    return previous, caught


def _release(previous: dict, caught: list[int]) -> None:
    """Put the handlers back; raise the first recorded signal again, to reach its own handler."""
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    if caught:
        signal.raise_signal(caught[0])


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP during the body; deliver the first one after it.

    Each handler Python set is replaced by one that only records the signal (a handler runs
    between bytecodes of the main thread, so no exception can be raised inside the native
    code, nor in a Python callback it makes); the handlers are put back when the body ends, and
    a recorded signal is raised again then, reaching its own handler (KeyboardInterrupt,
    :class:`Terminated`, or the default action). Outside the main thread (a Dask worker's) it
    does nothing: signals are only handled there.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous, caught = _hold()
    try:
        yield
    except BaseException:
        _release(previous, [])
        raise
    _release(previous, caught)


#: the hold of :func:`hold_start_up`, until :func:`release_start_up`
_START_UP: list = []


def hold_start_up() -> None:
    """Hold SIGINT, SIGTERM and SIGHUP while the CLI's own modules load (click, dwskin's).

    A Ctrl-C in the middle of ``import click`` printed a traceback; held, it is delivered by
    :func:`release_start_up` where the CLI turns it into its one line. Called only when the
    process is the ``dwskin`` command (never on import by a library user or a test).
    """
    if not _START_UP and threading.current_thread() is threading.main_thread():
        _START_UP.append(_hold())


def release_start_up() -> int | None:
    """End :func:`hold_start_up`'s hold (the handlers put back); the signal that came during
    it, for the caller to raise once its own handlers are installed, or None."""
    if not _START_UP:
        return None
    previous, caught = _START_UP.pop()
    _release(previous, [])
    return caught[0] if caught else None
