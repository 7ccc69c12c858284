"""Run one task over many inputs: in this process, in a process pool, or on a Dask cluster.

Every input gets an :class:`Outcome`; a failing input never stops the others. A task is a
top-level (picklable) function of one item, a dict of plain arguments with at least
``"input"``, that returns a JSON-able dict. A :class:`~dwskin.errors.DwskinError` becomes the
outcome's one error line; any other exception becomes ``internal error: TYPE: message``, so no
failure is lost and none escapes as a traceback.

Worker processes are started with the ``spawn`` method: the renderer's GL context belongs to
one process, and forking a process that has one is unsafe.

Example
-------
>>> outcomes = run_batch(weights_task, [{"input": "arm.glb", ...}], jobs=2)  # doctest: +SKIP
>>> [o.ok for o in outcomes]                                                   # doctest: +SKIP
[True]
"""

from __future__ import annotations

import glob
import multiprocessing
import os
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Callable

from dwskin.errors import DwskinError, OptionError

#: seconds to wait for a Dask scheduler to answer before giving up
CONNECT_TIMEOUT = 15
START_METHOD = "spawn"


@dataclass
class Outcome:
    """What became of one input.

    Attributes
    ----------
    input : str
        The input as the task saw it (a path, or a glob pattern that matched nothing).
    ok : bool
        The task returned.
    result : dict or None
        What the task returned (JSON-able), when ``ok``.
    error : str or None
        One line naming the input, what is wrong and what to do, when not ``ok``.
    traceback : str or None
        The formatted traceback of the failure, for ``--debug``; not part of :meth:`to_json`.
    """

    input: str
    ok: bool
    result: dict | None = None
    error: str | None = None
    traceback: str | None = None

    def to_json(self) -> dict:
        return {"input": self.input, "ok": self.ok, "result": self.result, "error": self.error}


def is_pattern(text: str) -> bool:
    """Whether ``text`` holds glob characters (``*``, ``?``, ``[``)."""
    return any(c in str(text) for c in "*?[")


def expand_inputs(patterns: list[str]) -> tuple[list[Path], list[Outcome]]:
    """Paths named by ``patterns``, globs expanded; and a failed outcome per empty pattern.

    A pattern without glob characters, or one that names an existing file as written, is kept
    as it is (a missing file then fails in its task with the loader's own message). Globs use
    ``glob.glob(recursive=True)`` (``**`` spans folders) and keep files only. The paths are
    sorted and deduplicated (two spellings of one file count once).

    Returns
    -------
    paths : list of Path, sorted
    unmatched : list of Outcome, one per glob that matched no file, in command-line order
    """
    found: dict[str, Path] = {}
    unmatched = []
    for pattern in patterns:
        pattern = str(pattern)
        if not is_pattern(pattern) or os.path.isfile(pattern):
            matches = [pattern]
        else:
            matches = sorted(m for m in glob.glob(pattern, recursive=True) if os.path.isfile(m))
            if not matches:
                unmatched.append(Outcome(pattern, False, error=f"{pattern}: matches no file "
                                                                "(check the pattern and the current folder)"))
        for m in matches:
            found.setdefault(os.path.realpath(m), Path(m))
    return sorted(found.values(), key=str), unmatched


def error_line(label: str, line: str) -> str:
    """``line``, prefixed with the input unless it already names it."""
    return line if label in line else f"{label}: {line}"


def run_one(task: Callable[[dict], dict], item: dict) -> Outcome:
    """``task(item)`` as an Outcome; only KeyboardInterrupt and SystemExit propagate."""
    label = str(item["input"])
    try:
        return Outcome(label, True, result=task(item))
    except DwskinError as exc:
        return Outcome(label, False, error=error_line(label, exc.line()), traceback=traceback.format_exc())
    except Exception as exc:  # noqa: BLE001 - a bug in one input's work is that input's outcome
        return Outcome(label, False, error=error_line(label, _internal(exc)), traceback=traceback.format_exc())


def _internal(exc: BaseException) -> str:
    return (f"internal error: {type(exc).__name__}: {exc} "
            "(rerun with --debug for a traceback and report it)")


def _lost(item: dict, exc: BaseException) -> Outcome:
    """The outcome of an item whose worker failed outside the task (crash, lost worker)."""
    label = str(item["input"])
    return Outcome(label, False, error=error_line(label, _internal(exc)),
                   traceback="".join(traceback.format_exception(exc)))


def run_batch(task: Callable[[dict], dict], items: list[dict], jobs: int = 1, scheduler: str | None = None,
              on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Run ``task`` on every item; one Outcome per item, in the order of ``items``.

    Parameters
    ----------
    task : top-level function ``item -> dict`` (picklable by reference)
    items : dicts of plain arguments, each with ``"input"``
    jobs : at most this many items at once, each in its own process (1: in this process)
    scheduler : address of a Dask distributed scheduler (``tcp://host:8786``); each item is
        one task there. Paths in the items must mean the same file on every worker.
    on_done : called with each Outcome as it arrives (any order), e.g. to advance a progress bar

    Raises
    ------
    OptionError
        ``scheduler`` given but dask.distributed is missing, or the scheduler cannot be reached.
    KeyboardInterrupt
        After cancelling the work not yet started.
    """
    if jobs < 1:
        raise OptionError(f"--jobs {jobs}: must be at least 1")
    on_done = on_done or (lambda outcome: None)
    if scheduler:
        return _run_dask(task, items, scheduler, on_done)
    if jobs == 1 or len(items) <= 1:
        outcomes = []
        for item in items:
            outcomes.append(run_one(task, item))
            on_done(outcomes[-1])
        return outcomes
    return _run_pool(task, items, jobs, on_done)


#: the thread-count variables of numba (dwskin's kernels) and the BLAS / OpenMP libraries
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads(threads: int) -> None:
    """Worker initializer: ``threads`` per library unless the user set it, so ``jobs``
    processes share the cores instead of each starting one thread per core. Runs before the
    worker imports numba (which reads NUMBA_NUM_THREADS once, on import)."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, str(threads))


def _run_pool(task, items: list[dict], jobs: int, on_done) -> list[Outcome]:
    outcomes: list[Outcome | None] = [None] * len(items)
    workers = min(jobs, len(items))
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(START_METHOD),
                               initializer=limit_threads, initargs=(max(1, (os.cpu_count() or 1) // workers),))
    try:
        futures = {pool.submit(run_one, task, item): i for i, item in enumerate(items)}
        for future in as_completed(futures):
            i = futures[future]
            try:
                outcomes[i] = future.result()
            except KeyboardInterrupt:
                raise
            except Exception as exc:  # noqa: BLE001 - a crashed worker process, a pickling failure
                outcomes[i] = _lost(items[i], exc)
            on_done(outcomes[i])
    except BaseException:
        # work not started is dropped; running tasks end (at once on Ctrl-C, which reaches the
        # workers too) and clean up their temporaries before this returns
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return outcomes


def _run_dask(task, items: list[dict], address: str, on_done) -> list[Outcome]:
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise OptionError("dask.distributed is not installed",
                          hint="install dwskin[distributed] for --scheduler") from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, ValueError for a bad address
        raise OptionError(f"--scheduler {address}: cannot reach the Dask scheduler ({type(exc).__name__}: {exc})",
                          hint="start one with `dask scheduler` or check the address") from None
    outcomes: list[Outcome | None] = [None] * len(items)
    futures = []
    try:
        futures = client.map(partial(run_one, task), items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for future in dask_completed(futures, loop=client.loop):
            i = index[future.key]
            try:
                outcomes[i] = future.result()
            except KeyboardInterrupt:
                raise
            except Exception as exc:  # noqa: BLE001 - KilledWorker, a lost connection
                outcomes[i] = _lost(items[i], exc)
            on_done(outcomes[i])
    except BaseException:
        if futures:
            client.cancel(futures)
        raise
    finally:
        client.close()
    return outcomes
