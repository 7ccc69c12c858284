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

import importlib.util
import signal
import sys
import threading
from collections.abc import Callable, Iterator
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


#: every SIGINT, SIGTERM and SIGHUP this process's handlers received (see :func:`raise_if_signalled`)
_RECEIVED: list[int] = []
#: how deep the main thread is in calls our handlers do not interrupt (numba kernels), and the
#: signals they put off
_IN_KERNEL = [0]
_PUT_OFF: list[int] = []


def _signal_exception(signum: int) -> BaseException:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


def _terminate(signum, frame) -> None:
    _RECEIVED.append(signum)
    # the cleanup that follows must finish: a second SIGTERM (docker stop, then timeout's
    # kill-after) or a SIGHUP after it does not cut it short
    for sig in TERMINATING:
        signal.signal(sig, signal.SIG_IGN)
    if _IN_KERNEL[0]:
        _PUT_OFF.append(signum)
        return
    raise Terminated(signum)


def _interrupt(signum, frame) -> None:
    _RECEIVED.append(signum)
    if _IN_KERNEL[0]:
        _PUT_OFF.append(signum)
        return
    raise KeyboardInterrupt


def install_handlers() -> None:
    """Make SIGTERM and SIGHUP raise :class:`Terminated` in the main thread, SIGINT raise
    KeyboardInterrupt as before (both recorded for :func:`raise_if_signalled`), and ignore
    SIGXFSZ.

    A signal the caller set to be ignored (``nohup``, a background job's SIGINT) stays
    ignored. With SIGXFSZ ignored, a write past ``ulimit -f`` fails with EFBIG (one error
    line, the temporary removed) instead of killing the process; ignored signals stay ignored
    in the batch's worker processes.
    """
    for sig in TERMINATING:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _terminate)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    if sys.unraisablehook is sys.__unraisablehook__:
        sys.unraisablehook = _unraisable


def _unraisable(info) -> None:
    """Python's hook for exceptions it cannot raise (in a weakref callback, a ``__del__``),
    silent for our interrupts: :func:`raise_if_signalled` raises them again where an output
    would be published, and the run ends with its one line."""
    if isinstance(info.exc_value, (KeyboardInterrupt, Terminated)):
        return
    sys.__unraisablehook__(info)


def raise_if_signalled() -> None:
    """Raise KeyboardInterrupt (or :class:`Terminated`) again if a signal was received.

    The exception a handler raises can be lost: raised inside a weakref callback or a
    ``__del__`` (importlib's module locks have one), Python prints or drops it and the run goes
    on. :mod:`dwskin.atomic` calls this before it renames an output into place, so an
    interrupted run never publishes one. Does nothing unless :func:`install_handlers` ran.
    """
    if _RECEIVED:
        raise _signal_exception(_RECEIVED[0])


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


# --------------------------------------------------------------------------- native start-up

#: packages whose start-up is native and must not be interrupted halfway: their import, and
#: (numba) each kernel's first call, which loads its machine code from the cache and, for a
#: parallel one, starts the thread pool
NATIVE_PACKAGES = ("numba", "OpenImageIO", "moderngl", "glcontext")


class _HeldLoader:
    """A package's own loader, run with signals held, then ``after(module)``.

    A loader and a finder by their methods, not importlib.abc's classes: importing that module
    pulls in importlib.resources (~3 ms of every command).
    """

    def __init__(self, loader, after: Callable | None):
        self._loader = loader
        self._after = after

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        with deferred_signals():
            self._loader.exec_module(module)
            if self._after is not None:
                self._after(module)

    def __getattr__(self, name):  # resources, get_filename, … of the real loader
        return getattr(self._loader, name)


class _HeldImports:
    """Finds :data:`NATIVE_PACKAGES` as usual and gives each a :class:`_HeldLoader`."""

    def __init__(self):
        self._finding: set[str] = set()

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in NATIVE_PACKAGES or fullname in self._finding:
            return None
        self._finding.add(fullname)
        try:
            spec = importlib.util.find_spec(fullname)
        finally:
            self._finding.discard(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _HeldLoader(spec.loader, _held_numba_start_up if fullname == "numba" else None)
        return spec


def _held_numba_start_up(numba) -> None:
    """Hold signals while a numba kernel compiles or loads from the cache, and while numba
    starts its threads: a Ctrl-C in the middle of either left a kernel that segfaulted when
    called (1 compare in 84 interrupted at start-up). Neither is on the path of a call that
    finds its kernel ready."""
    from numba.core import dispatcher
    from numba.np.ufunc import parallel

    compile_for_args = dispatcher.Dispatcher._compile_for_args
    launch_threads = parallel._launch_threads

    def _compile_for_args(self, *args, **kws):
        with deferred_signals():
            return compile_for_args(self, *args, **kws)

    def _launch_threads():
        with deferred_signals():
            return launch_threads()

    dispatcher.Dispatcher._compile_for_args = _compile_for_args
    parallel._launch_threads = _launch_threads
    _uninterrupted_kernel_calls(dispatcher.Dispatcher)


def _uninterrupted_kernel_calls(cls) -> None:
    """Every call of a numba kernel from the main thread runs to its end before our handlers
    raise: an exception raised while numba boxes a kernel's result (a tuple of arrays) left a
    NULL in the tuple, and unpacking it segfaulted (1 compare in 80 interrupted at start-up).
    A counter, not a change of handlers, so a call costs about a microsecond more."""
    call = cls.__call__  # the C dispatcher's
    main = threading.main_thread().ident

    def __call__(self, *args, **kws):
        if threading.get_ident() != main:
            return call(self, *args, **kws)
        _IN_KERNEL[0] += 1
        try:
            return call(self, *args, **kws)
        finally:
            _IN_KERNEL[0] -= 1
            if not _IN_KERNEL[0] and _PUT_OFF:
                signum = _PUT_OFF[0]
                _PUT_OFF.clear()
                raise _signal_exception(signum)

    cls.__call__ = __call__


def hold_native_start_up() -> None:
    """From now on in this process, :data:`NATIVE_PACKAGES` load, and numba's kernels start,
    with SIGINT, SIGTERM and SIGHUP held (:func:`deferred_signals`). For the CLI's process
    only: a library user's program keeps Python's import system as it was."""
    if not any(isinstance(f, _HeldImports) for f in sys.meta_path):
        sys.meta_path.insert(0, _HeldImports())
        if "numba" in sys.modules:  # imported before us: hold its kernels' start-up anyway
            _held_numba_start_up(sys.modules["numba"])


def exit_now(code: int) -> None:
    """End the process now with ``code``: standard streams flushed, no interpreter teardown
    (0.2–0.35 s once numba's LLVM is loaded). The caller runs what must run first (exit handlers)."""
    import os

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    os._exit(code)
