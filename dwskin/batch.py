"""Run one task over many inputs: in worker processes of our own, or on a Dask cluster.

Every input gets an :class:`Outcome`, and each outcome stands alone: a failing input never
stops the others, and neither does one that kills its worker process (an OOM kill, a crash in
native code): that input fails with one line, the dead worker's temporaries are removed, and
the other inputs run on. A task is a top-level (picklable) function of one item, a dict of
plain arguments with at least ``"input"`` (and usually ``"output"``), that returns a JSON-able
dict. A :class:`~dwskin.errors.DwskinError` becomes the outcome's one error line; any other
exception becomes ``internal error: TYPE: message``, so no failure is lost and none escapes
as a traceback.

Worker processes are started with the ``spawn`` method (the renderer's GL context belongs to
one process, and forking a process that has one is unsafe) and each takes one item at a time
over its own pipe, so this process always knows which input a worker is running: when one
dies, only that input fails. Ctrl-C (or SIGTERM / SIGHUP) stops the batch at once: no input
starts after it, running ones clean up and stop, and :class:`BatchInterrupted` says which
inputs had finished.

Example
-------
>>> outcomes = run_batch(weights_task, [{"input": "arm.glb", ...}], jobs=2)  # doctest: +SKIP
>>> [o.ok for o in outcomes]                                                   # doctest: +SKIP
[True]
"""

from __future__ import annotations

import glob
import os
import re
import signal
import sys
import time
import traceback
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from dwskin.errors import DwskinError, OptionError

#: seconds to wait for a Dask scheduler to answer before giving up
CONNECT_TIMEOUT = 15
#: seconds a Dask scheduler may be without workers (at the start, or while work waits) before
#: the work still waiting fails
NO_WORKERS_TIMEOUT = 10
#: seconds running workers get to clean up and stop after an interrupt, before SIGKILL
STOP_GRACE = 4
START_METHOD = "spawn"
#: the signals that stop a batch (Ctrl-C, ``timeout``/``docker stop``, a closed terminal)
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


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


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM / SIGHUP) stopped a batch; raised once every worker has stopped.

    Attributes
    ----------
    finished : list of Outcome
        The inputs that had finished (done or failed) before the interrupt, in item order.
    leftovers : list of Path
        Temporaries of the stopped work that could not be removed (normally empty).
    """

    def __init__(self, finished: list[Outcome], leftovers: list[Path] | None = None):
        super().__init__()
        self.finished = finished
        self.leftovers = leftovers or []


def run_batch(task: Callable[[dict], dict], items: list[dict], jobs: int = 1, scheduler: str | None = None,
              on_done: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Run ``task`` on every item; one Outcome per item, in the order of ``items``.

    Parameters
    ----------
    task : top-level function ``item -> dict`` (picklable by reference)
    items : dicts of plain arguments, each with ``"input"``; ``"output"`` (a path, when
        present) is where the task writes, whose temporaries are removed if its worker dies
    jobs : at most this many items at once, each in a worker process of its own (with 1, the
        items run one after another in one worker process, so an input that kills its process
        cannot take the batch with it)
    scheduler : address of a Dask distributed scheduler (``tcp://host:8786``, see
        :func:`check_scheduler_address`); each item is one task there. Paths in the items must
        mean the same file on every worker.
    on_done : called with each Outcome as it arrives (any order), e.g. to advance a progress bar

    Raises
    ------
    OptionError
        ``scheduler`` is not an address, dask.distributed is missing, the scheduler cannot be
        reached, or it has no workers.
    BatchInterrupted
        A KeyboardInterrupt (here, or raised by a task), once the work not yet started is
        dropped and the running work has stopped and cleaned up.
    """
    if jobs < 1:
        raise OptionError(f"--jobs {jobs}: must be at least 1")
    on_done = on_done or (lambda outcome: None)
    if scheduler:
        return _run_dask(task, items, check_scheduler_address(scheduler), on_done)
    if not items:
        return []
    return _run_workers(task, items, jobs, on_done)


def died_line(exitcode: int | None) -> str:
    """Why a worker process ended, for the outcome of the input it was running."""
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        why = f"killed by {name}; out of memory?" if -exitcode == signal.SIGKILL else f"killed by {name}"
    elif exitcode is None:
        why = "lost"
    else:
        why = f"exit status {exitcode}"
    return f"worker process died ({why}) while working on it"


def _died(item: dict, why: str) -> Outcome:
    label = str(item["input"])
    return Outcome(label, False, error=error_line(label, f"{why} (the other inputs ran on)"))


def _output_of(item: dict) -> Path | None:
    output = item.get("output")
    return Path(os.path.abspath(output)) if isinstance(output, (str, os.PathLike)) and str(output) else None


def remove_temporaries(items: list[dict]) -> list[Path]:
    """Remove the temporaries of the items' outputs that no live process owns (a dead worker's);
    returns those that are still there (a live process's, or one that could not be removed).

    Call it only once the process that wrote them has been reaped: a zombie's PID still counts
    as a live process.
    """
    from dwskin.atomic import remove_stale_temporaries  # lazily: this module stays light

    left = []
    for item in items:
        target = _output_of(item)
        if target is None:
            continue
        remove_stale_temporaries(target.parent, target.name)
        prefix = f".{target.name}."
        try:
            left += [Path(e.path) for e in os.scandir(target.parent)
                     if e.name.startswith(prefix) and re.match(r"(tmp|old)-[0-9]", e.name[len(prefix):])]
        except OSError:
            pass
    return left


# --------------------------------------------------------------------------- worker processes


#: the thread-count variables of numba (dwskin's kernels) and the BLAS / OpenMP libraries
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads(threads: int) -> None:
    """Worker start-up: ``threads`` per library unless the user set it, so ``jobs`` processes
    share the cores instead of each starting one thread per core. Runs before the worker
    imports numba (which reads NUMBA_NUM_THREADS once, on import)."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, str(threads))


class _StopSignals:
    """A worker's handlers of :data:`STOP_SIGNALS`: while a task runs the first one raises
    KeyboardInterrupt (the task removes its temporaries on the way out); between tasks it is
    only noted, so the next item is never started. Any later one is ignored, so a second Ctrl-C
    (or the parent's SIGINT after the terminal's) cannot cut the clean-up short."""

    def __init__(self):
        self.caught = 0
        self.raising = False
        for signum in STOP_SIGNALS:
            # one the user's shell ignores (nohup, a background job's SIGINT) stays ignored
            if signal.getsignal(signum) is not signal.SIG_IGN:
                signal.signal(signum, self._handle)
        # the parent starts workers with these blocked (see _Worker): one that came during
        # start-up is delivered now, to the handler above
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)

    def _handle(self, signum, frame):
        if self.caught:
            return
        self.caught = signum
        # what an interrupted task prints on its way out (a KeyboardInterrupt raised inside
        # numba's compiler surfaces as SystemError, or in a __del__ as "Exception ignored")
        # is noise on the user's terminal: the parent reports the interrupt
        try:
            quiet = os.open(os.devnull, os.O_WRONLY)
            os.dup2(quiet, 1)
            os.dup2(quiet, 2)
            os.close(quiet)
        except OSError:
            pass
        if self.raising:
            raise KeyboardInterrupt


def _send(conn, message) -> bool:
    """Send ``message`` to the parent; False once the parent is gone."""
    try:
        conn.send(message)
    except (BrokenPipeError, ConnectionError, EOFError):
        return False
    except Exception as exc:  # noqa: BLE001 - a result that does not pickle is that input's failure
        kind, outcome = message
        return _send(conn, (kind, _lost({"input": outcome.input}, exc)))
    return True


def _worker_main(conn, threads: int) -> None:
    """A worker process: run ``(task, item)`` messages one at a time, answer each with
    ``("done", Outcome)``; stop at end of input (the parent closed its end), or after a stop
    signal (answering ``("interrupted", None)`` if it came during a task)."""
    limit_threads(threads)
    stop = _StopSignals()
    from dwskin.signals import exit_now, hold_native_start_up

    # a stop signal in the middle of numba's start-up (a kernel's compile or cache load) is
    # delivered after it, as in the CLI's own process: raised inside, it can leave a broken kernel
    hold_native_start_up()
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            # end of input: every outcome has been sent; end without the interpreter's teardown
            # (unloading numba's kernels and LLVM took 0.3–0.6 s of a batch's wall time,
            # which the parent waits for)
            exit_now(0)
        task, item = message
        try:
            stop.raising = True
            if stop.caught:
                raise KeyboardInterrupt
            outcome = run_one(task, item)
            stop.raising = False
            if stop.caught and not outcome.ok:
                raise KeyboardInterrupt  # its failure is the interrupt's doing, whatever it says
        except KeyboardInterrupt:
            _send(conn, ("interrupted", None))
            # the task has removed its temporaries; end now, without the interpreter's
            # teardown, which can crash while a helper thread of the stopped work still runs
            exit_now(0)
        except BaseException as exc:  # noqa: BLE001 - SystemExit from a task: its input's failure
            stop.raising = False
            outcome = _lost(item, exc)
        if not _send(conn, ("done", outcome)):
            return


@contextmanager
def _console_script_hidden() -> Iterator[None]:
    """While a worker is started from the ``dwskin`` console script: its main module without
    ``__file__``, so the spawned worker does not run that script again as ``__mp_main__``.

    Run again, the script imports the whole CLI (click and its options, ~25–40 ms of each
    worker's start) for nothing: a task is a function of :mod:`dwskin.cli.tasks`, which the
    worker imports by name. ``python -m dwskin`` is already skipped by multiprocessing (a
    ``__main__`` module), and any other program's main module (which a task may live in) is
    left alone.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if getattr(main, "__spec__", None) is not None or os.path.basename(path or "") != "dwskin":
        yield
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


class _Worker:
    """One worker process, its end of the pipe, and the item it is running (None: idle)."""

    def __init__(self, context, threads: int):
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker_main, args=(child, threads), name="dwskin-worker")
        # started with the stop signals blocked (the mask is inherited): a Ctrl-C during its
        # start-up reaches our handler once it is installed, not Python's default (a traceback)
        old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            with _console_script_hidden():
                self.process.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        child.close()
        self.index: int | None = None

    def give(self, task, item: dict, index: int) -> bool:
        """Send the item (it is then ``index``'s); False if the worker had died."""
        try:
            self.conn.send((task, item))
        except (BrokenPipeError, ConnectionError):
            return False
        self.index = index
        return True

    def receive(self):
        """``("done", Outcome)``, ``("interrupted", None)`` or ``("died", exitcode)``."""
        try:
            if self.conn.poll():
                return self.conn.recv()
        except (EOFError, OSError):
            pass
        return "died", self.reap()

    def reap(self, timeout: float = STOP_GRACE) -> int | None:
        """Wait up to ``timeout`` seconds for the process to end (SIGKILL after); its exit code."""
        self.conn.close()
        self.process.join(timeout)
        if self.process.exitcode is None:
            self.process.kill()
            self.process.join()
        return self.process.exitcode


def _wait_ready(objects, timeout=None):
    """``multiprocessing.connection.wait``: the workers' pipes and sentinels that are ready."""
    from multiprocessing.connection import wait

    return wait(objects, timeout)


def _run_workers(task, items: list[dict], jobs: int, on_done) -> list[Outcome]:
    """``items`` on at most ``jobs`` worker processes, one item per worker at a time."""
    outcomes: list[Outcome | None] = [None] * len(items)
    count = min(jobs, len(items))
    threads = max(1, (os.cpu_count() or 1) // count)
    import multiprocessing  # here: a single input runs in this process (~14 ms of every command)

    context = multiprocessing.get_context(START_METHOD)
    pending = deque(range(len(items)))
    workers: list[_Worker] = []
    try:
        while True:
            # hand out items: to an idle worker, or to a new one while there are fewer than count
            while pending:
                for worker in [w for w in workers if w.index is None and not w.process.is_alive()]:
                    worker.reap()  # died between items (killed while idle): it held no input
                    workers.remove(worker)
                idle = [w for w in workers if w.index is None]
                if not idle and len(workers) >= count:
                    break
                if idle:
                    worker = idle[0]
                else:
                    worker = _Worker(context, threads)
                    workers.append(worker)
                i = pending.popleft()
                try:
                    sent = worker.give(task, items[i], i)
                except Exception as exc:  # noqa: BLE001 - an item that does not pickle: nothing was sent
                    outcomes[i] = _lost(items[i], exc)
                    on_done(outcomes[i])
                    continue
                if not sent:  # it died before the item reached it: the item waits for another
                    worker.reap()
                    workers.remove(worker)
                    pending.appendleft(i)
            busy = [w for w in workers if w.index is not None]
            if not busy:
                break
            ready = set(_wait_ready([w.conn for w in busy] + [w.process.sentinel for w in busy]))
            for worker in busy:
                if worker.conn not in ready and worker.process.sentinel not in ready:
                    continue
                kind, value = worker.receive()
                if kind == "done":
                    i, worker.index = worker.index, None
                    outcomes[i] = value
                    on_done(value)
                elif kind == "interrupted":  # a task raised KeyboardInterrupt: the batch stops
                    raise KeyboardInterrupt
                else:
                    _worker_died(worker, workers, items, outcomes, on_done, value)
    except BaseException as exc:
        leftovers = _stop_workers(workers, items, outcomes)
        if isinstance(exc, KeyboardInterrupt):
            raise BatchInterrupted([o for o in outcomes if o is not None], leftovers) from None
        raise
    for worker in workers:
        worker.conn.close()  # end of input: the worker returns
    deadline = time.monotonic() + STOP_GRACE
    for worker in workers:
        worker.reap(max(0.0, deadline - time.monotonic()))
    return outcomes


def _worker_died(worker: _Worker, workers: list[_Worker], items, outcomes, on_done, exitcode: int | None) -> None:
    """The worker is gone (reaped, ``exitcode``): its input fails, alone, and its temporaries
    are removed."""
    workers.remove(worker)
    i = worker.index
    remove_temporaries([items[i]])
    outcomes[i] = _died(items[i], died_line(exitcode))
    on_done(outcomes[i])


def _stop_workers(workers: list[_Worker], items, outcomes) -> list[Path]:
    """Stop every worker after an interrupt (or an error here): running tasks get SIGINT and
    clean up, results that arrive meanwhile are kept, and after :data:`STOP_GRACE` seconds what
    still runs is killed. Returns the temporaries left (see :func:`remove_temporaries`)."""
    started = [w.index for w in workers if w.index is not None]
    for worker in workers:
        if worker.index is None:
            worker.conn.close()
        elif worker.process.is_alive():
            try:
                os.kill(worker.process.pid, signal.SIGINT)  # a second one (the terminal's) is ignored
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + STOP_GRACE
    busy = [w for w in workers if w.index is not None]
    while busy and time.monotonic() < deadline:
        ready = set(_wait_ready([w.conn for w in busy] + [w.process.sentinel for w in busy],
                               max(0.0, deadline - time.monotonic())))
        for worker in [w for w in busy if w.conn in ready or w.process.sentinel in ready]:
            kind, value = worker.receive()
            if kind == "done":
                outcomes[worker.index] = value
            busy.remove(worker)
    for worker in workers:
        worker.reap(max(0.0, deadline - time.monotonic()))
    return remove_temporaries([items[i] for i in started if outcomes[i] is None or not outcomes[i].ok])


# --------------------------------------------------------------------------- Dask


#: ``tcp://HOST:PORT`` (or ``tls``, ``ws``, ``wss``), ``HOST:PORT``, ``inproc://…``
_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_](?:[A-Za-z0-9_.-]*"
                      r"[A-Za-z0-9_])?):(?P<port>[0-9]{1,5})/?|inproc://\S+")


def check_scheduler_address(address: str) -> str:
    """``address`` if it has the form of a Dask scheduler's address, else OptionError at once.

    Accepted: ``tcp://HOST:PORT``, ``tls://HOST:PORT``, ``ws://HOST:PORT``, ``wss://HOST:PORT``,
    ``HOST:PORT`` (tcp) and ``inproc://…``; HOST a name, an IPv4 address or ``[IPv6]``, PORT
    1–65535.
    """
    text = str(address).strip()
    match = _ADDRESS.fullmatch(text)
    if not match or (match["port"] is not None and not 1 <= int(match["port"]) <= 65535):
        raise OptionError(f"--scheduler {address}: not a Dask scheduler address",
                          hint="give tcp://HOST:PORT, tls://HOST:PORT or HOST:PORT, e.g. tcp://127.0.0.1:8786")
    return text


def _connect(address: str):
    """A distributed Client of ``address``, or OptionError within :data:`CONNECT_TIMEOUT` s.

    The Client is made on a helper thread: its own timeout does not cover a service that
    accepts the connection and then says nothing, which would hang here forever.
    """
    import threading

    from distributed import Client

    box: dict = {}

    def connect():
        try:
            box["client"] = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except BaseException as exc:  # noqa: BLE001 - OSError, TimeoutError, a garbled answer
            box["error"] = exc

    thread = threading.Thread(target=connect, name="dwskin-dask-connect", daemon=True)
    thread.start()
    thread.join(CONNECT_TIMEOUT)
    if "client" in box:
        return box["client"]
    why = (f"{type(box['error']).__name__}: {box['error']}" if "error" in box
           else f"no answer in {CONNECT_TIMEOUT} s; is it a Dask scheduler?")
    raise OptionError(f"--scheduler {address}: cannot reach the Dask scheduler ({why})",
                      hint="start one with `dask scheduler` or check the address")


def _no_workers(address: str) -> OptionError:
    return OptionError(f"the Dask scheduler at {address} has no workers",
                       hint=f"start some with `dask worker {address}`")


def _workers(client) -> int:
    try:
        return len(client.scheduler_info().get("workers", {}))
    except Exception:  # noqa: BLE001 - a scheduler that went away: no workers
        return 0


def dask_item(task: Callable[[dict], dict], item: dict) -> Outcome:
    """One item on a Dask worker: first the temporaries of an attempt whose worker died (the
    scheduler retries a task whose worker was lost), then :func:`run_one`."""
    try:
        remove_temporaries([item])
    except Exception:  # noqa: BLE001 - a folder we cannot read: the task reports it
        pass
    return run_one(task, item)


def _run_dask(task, items: list[dict], address: str, on_done) -> list[Outcome]:
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise OptionError("dask.distributed is not installed",
                          hint="install dwskin[distributed] for --scheduler") from None
    client = _connect(address)
    try:
        try:
            client.wait_for_workers(1, timeout=NO_WORKERS_TIMEOUT)
        except Exception:  # noqa: BLE001 - TimeoutError (WorkerStartTimeoutError)
            raise _no_workers(address) from None
        outcomes: list[Outcome | None] = [None] * len(items)
        lost = _dask_round(client, task, items, list(range(len(items))), outcomes, on_done, address)
        if len(lost) == 1:
            # only one input lost its workers: it is the one that killed them
            outcomes[lost[0]] = _died(items[lost[0]], DASK_DIED)
            on_done(outcomes[lost[0]])
        else:
            # a worker killed while running several tasks gets all of them blamed: run each
            # again alone, and only one that kills its worker then is the culprit
            for i in lost:
                for j in _dask_round(client, task, items, [i], outcomes, on_done, address):
                    outcomes[j] = _died(items[j], DASK_DIED)
                    on_done(outcomes[j])
        remove_temporaries([items[i] for i in lost])  # the dead attempts', where they are ours to see
        return outcomes
    finally:
        client.close()


#: the outcome of an input whose Dask workers died under it
DASK_DIED = "worker process died (its Dask worker was lost, each time it ran it; out of memory?) while working on it"


def _dask_round(client, task, items, indices: list[int], outcomes, on_done, address: str) -> list[int]:
    """Run ``items[indices]`` on the cluster; fill their outcomes (calling ``on_done``) except
    for those whose workers kept dying (KilledWorker), whose indices are returned."""
    import queue

    from distributed.scheduler import KilledWorker

    finished: queue.SimpleQueue = queue.SimpleQueue()
    futures = {}
    for i in indices:
        futures[i] = future = client.submit(dask_item, task, items[i], pure=False)
        # called on the client's thread when the task ends, whichever way
        future.add_done_callback(lambda f, i=i: finished.put(i))
    lost = []
    waiting = set(indices)
    idle_since = None
    try:
        while waiting:
            try:
                i = finished.get(timeout=1)
            except queue.Empty:
                # work waits: a cluster that lost every worker would keep it waiting forever
                if _workers(client):
                    idle_since = None
                elif idle_since is None:
                    idle_since = time.monotonic()
                elif time.monotonic() - idle_since > NO_WORKERS_TIMEOUT:
                    client.cancel([futures[i] for i in waiting])
                    for i in sorted(waiting):
                        label = str(items[i]["input"])
                        outcomes[i] = Outcome(label, False, error=error_line(label, _no_workers(address).line()))
                        on_done(outcomes[i])
                    return lost
                continue
            waiting.discard(i)
            try:
                outcomes[i] = futures[i].result()
            except KilledWorker:
                lost.append(i)
                continue
            except Exception as exc:  # noqa: BLE001 - a lost connection, a cancelled task
                outcomes[i] = _lost(items[i], exc)
            on_done(outcomes[i])
    except BaseException:
        client.cancel(list(futures.values()))
        raise
    return lost
