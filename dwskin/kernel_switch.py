"""The one switch for dwskin's numba kernels: ``DWSKIN_NO_NUMBA=1`` (or true / yes) turns them off.

Read at each call, so a test can flip it; the numpy code paths compute the same numbers.
Importing this module imports no numba.

Why each numba / numpy pair exists (the one place that says it). numba is a dependency; a
numpy twin is kept where a test needs it as the reference its kernel is checked against, or
where it is also the product's path:

* skinning: ``dwskin._kernels`` (fused loops over tiles of vertices in float32, writing the
  output once, with no per-influence temporaries) beside the vectorised numpy in ``dwskin.skinning``, the
  reference that ``tests/test_skinning.py`` runs every skinning test against (its ``backend``
  fixture, ``test_paths_agree``);
* metrics: ``dwskin.metrics._kernels`` (one pass per frame over the faces or vertices, no
  per-face or per-vertex temporaries) beside the numpy forms in ``dwskin.metrics.measures``, the reference
  every test of ``tests/test_metrics.py`` is run with as well (its ``kernels`` fixture);
* weld: ``dwskin._weld_kernels.grid_labels`` (hash tables and union-find) beside
  ``dwskin.weld._grid_labels`` (sorts and connected components), which ``tests/test_curvature.py``
  checks it against merge for merge, and which welds the meshes below :data:`KERNEL_VERTICES`
  (a command that runs no other kernel, ``inspect``, then never starts numba) and those whose
  cells do not fit the kernel's 21-bit keys;
* loading: ``dwskin.gltf.read``'s fused check and normalisation of large meshes' influences
  (``dwskin._kernels.checked_influences``) beside the numpy checks, which read the small meshes
  and word every error (a large mesh with a bad weight goes on to them for the message);
  ``tests/test_gltf_read.py`` checks that both give the same arrays. The rig's kernel forms
  likewise (``skinning.kernel_influences``, ``tests/test_skinning.py``). Both below
  :data:`KERNEL_VERTICES` in numpy.

Every module imports its kernels through :func:`kernel_module`, when one is about to run: the
kernels compiled ahead of time where ``make install`` built them (:mod:`dwskin.aot`, the same
machine code without numba's start-up), else numba's modules.
"""

from __future__ import annotations

import importlib
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager


#: vertices from which the loader's and the rig's one-pass kernels (the weld, the influence checks
#: and conversions) run: below, their numpy twins give the same arrays in a few milliseconds
#: (50k: weld 33 ms against 7, influences 2 ms against 1), less than numba's start-up (~0.5 s) in
#: a command that runs no other kernel (inspect, weights --no-tune)
KERNEL_VERTICES = 50_000


def one_pass_kernels(vertices: int) -> bool:
    """Whether a mesh of ``vertices`` gets the loader's and the rig's one-pass kernels: from
    :data:`KERNEL_VERTICES` on, with the kernels allowed (:func:`warm` sets the size to 0)."""
    return vertices >= KERNEL_VERTICES and kernels_allowed()


def kernels_allowed() -> bool:
    """False when the environment sets ``DWSKIN_NO_NUMBA`` to 1, true or yes."""
    return os.environ.get("DWSKIN_NO_NUMBA", "").strip().lower() not in ("1", "true", "yes")


def kernel_module(name: str):
    """The kernel module ``name`` (``"dwskin._kernels"``) for a kernel about to run: its kernels
    compiled ahead of time where ``make install`` built them (:mod:`dwskin.aot`, no numba
    imported), else numba's module, imported now; None when ``DWSKIN_NO_NUMBA`` is set or numba
    is missing.

    Modules ask for their kernels here, where one is about to run, not at their own import:
    numba's import (~0.3 s) and its first kernel call in a process (~0.5 s, its typing tables;
    ~0.27 s more without :func:`_import_arraymath`) are most of a small command's time, and a
    command that runs no kernel pays neither.
    """
    if not kernels_allowed():
        return None
    from dwskin.aot import compiled_module

    compiled = compiled_module(name)
    if compiled is not None:
        return compiled
    return numba_module(name)


def numba_module(name: str):
    """numba's kernel module ``name``, imported now (None when numba is missing)."""
    try:
        if "numba.np.arraymath" not in sys.modules:
            _import_arraymath()
        # not sys.modules directly: import_module waits while another thread (the bake's
        # writer) is still executing the module, where sys.modules holds it half made
        module = importlib.import_module(name)
    except ImportError:  # pragma: no cover - numba is a declared dependency
        return None
    if getattr(_threads, "count", None) == 1:  # numba loaded inside one_kernel_thread
        sys.modules["numba"].set_num_threads(1)
    return module


def default_threads() -> int:
    """Threads the kernels' work is split over: numba's rule for NUMBA_NUM_THREADS (the variable
    if set, else the cores this process may run on), read without importing numba."""
    value = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if value:
        try:
            return max(1, int(value))
        except ValueError:
            pass
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_threads = threading.local()


def kernel_threads() -> int:
    """Threads a parallel kernel called from this thread runs on: 1 inside :func:`one_kernel_thread`,
    else :func:`default_threads` (what ``numba.get_num_threads()`` gives there)."""
    return getattr(_threads, "count", None) or default_threads()


class _Unimportable:
    """A ``sys.meta_path`` finder under which ``name`` cannot be imported, in the thread that made it."""

    def __init__(self, name: str):
        self.name = name
        self.thread = threading.get_ident()

    def find_spec(self, fullname, path=None, target=None):
        if fullname == self.name and threading.get_ident() == self.thread:
            raise ModuleNotFoundError(f"{fullname} is not imported here", name=fullname)
        return None


def _import_arraymath() -> None:
    """Import numba's numpy support (``numba.np.arraymath``, which numba's first kernel call
    loads) with ``scipy.linalg`` unimportable from this thread.

    Why: arraymath asks at its import whether BLAS is there by importing ``scipy.linalg``
    (~0.27 s of numba's ~0.8 s start-up), and the answer only decides how ``np.correlate`` and
    ``np.convolve`` compile; no dwskin kernel calls them (``tests/test_startup.py`` reads the
    kernels' sources), and the BLAS functions (``np.dot``, ``np.linalg``) check for scipy again
    when they compile. The cached machine code numba loads is the same; scipy.linalg stays
    importable by anything that needs it afterwards.
    """
    from dwskin.signals import deferred_signals

    hidden = _Unimportable("scipy.linalg")
    # with signals held, as numba's first kernel call (which imported it before) holds them
    with deferred_signals():
        sys.meta_path.insert(0, hidden)
        try:
            importlib.import_module("numba.np.arraymath")
        finally:
            sys.meta_path.remove(hidden)


@contextmanager
def one_kernel_thread() -> Iterator[None]:
    """Within the block, parallel kernels called from this thread run on one thread.

    For work beside a thread that keeps a core busy (the bake's file writer): a parallel
    region waits for its slowest thread, and one sharing its core with the writer makes the
    whole pass wait for it, several times longer than the work on one thread. numba's thread
    count is per calling thread, so other threads keep theirs; the kernels compiled ahead of
    time run on the calling thread then (:func:`kernel_threads`).
    """
    if not kernels_allowed():
        yield
        return
    outer = getattr(_threads, "count", None)
    _threads.count = 1
    numba = _numba_if_loaded()
    before = numba.get_num_threads() if numba is not None else None
    if numba is not None:
        numba.set_num_threads(1)
    try:
        yield
    finally:
        _threads.count = outer
        numba = _numba_if_loaded()
        if numba is not None and outer != 1:  # loaded before or within the block
            numba.set_num_threads(before if before is not None else default_threads())


def _numba_if_loaded():
    """numba, where this process has imported it (waiting for another thread still importing it), else None."""
    if "numba" not in sys.modules:
        return None
    return importlib.import_module("numba")  # blocks while the module is half made on another thread


#: environment switch the CLI sets for ``--quiet`` (batch workers inherit it)
_QUIET_VAR = "DWSKIN_QUIET_COMPILE"
#: what a first run compiles, measured by the warm-up of ``python -m dwskin.aot_build`` on a 2-core Xeon
COMPILE_SECONDS = 120
_listening = False
_shown = False


def set_compile_notice(enabled: bool) -> None:
    """Turn the one-line compile notice off (``--quiet``) in this process and its workers.

    Only ever off: ``DWSKIN_QUIET_COMPILE=1`` in the environment (the test suite's) stays.
    """
    if not enabled:
        os.environ[_QUIET_VAR] = "1"


def compile_notice() -> str:
    """The line printed on stderr before the first kernel compile of a process."""
    return f"compiling dwskin's kernels once (about {COMPILE_SECONDS} s)…"


def _on_compile() -> None:
    """First compile of this process: say so once (a cache hit never gets here)."""
    global _shown
    if _shown or os.environ.get(_QUIET_VAR):
        return
    _shown = True
    print(compile_notice(), file=sys.stderr, flush=True)


def listen_for_compiles() -> None:
    """Have numba tell us when a kernel misses the cache and compiles; idempotent.

    numba fires ``numba:compile`` only after its on-disk cache had no matching overload, so a
    full cache (the Makefile's install step) prints nothing. Called by the kernel modules,
    which import numba anyway.
    """
    global _listening
    if _listening:
        return
    from numba.core import event

    class _Notice(event.Listener):
        def on_start(self, ev):
            _on_compile()

        def on_end(self, ev):
            pass

    event.register("numba:compile", _Notice())
    _listening = True


def warm(sample: str | os.PathLike) -> None:
    """Compile (or load) every kernel once by running the product on ``sample``.

    ``weights`` with tuning, a bake of every method with the default outputs and a small
    comparison sheet, in this process, then the large-mesh influence check on small arrays
    of each type it is given.
    """
    global KERNEL_VERTICES
    import tempfile
    from pathlib import Path

    import numpy as np

    from dwskin import _kernels, _weld_kernels  # noqa: F401 - the notice listens from here on
    from dwskin.cli.main import main as cli

    # the sample is below KERNEL_VERTICES: it is run as a large mesh is, so the weld's and the
    # influence checks' kernels compile too (with the argument types the product gives them)
    size, KERNEL_VERTICES = KERNEL_VERTICES, 0
    try:
        with tempfile.TemporaryDirectory() as tmp:
            weighted = str(Path(tmp) / "w.glb")
            for args in (["weights", str(sample), "-o", weighted, "--quiet"],
                         ["bake", weighted, "--clip", "bend90-twist180", "--method", "lbs,dw,dw-blend,dw-twist,dqs",
                          "-o", str(Path(tmp) / "b.bake"), "--quiet"],
                         ["compare", weighted, "--clip", "twist180", "--methods", "lbs,dw,dw-blend,dw-twist,dqs",
                          "--size", "64", "-o", str(Path(tmp) / "c.png"), "--quiet"]):
                try:
                    cli(args)
                except SystemExit as exc:  # click ends every command this way
                    if exc.code:
                        raise
    finally:
        KERNEL_VERTICES = size
    # the large-mesh check of gltf.read (the sample is below its size): numba compiles one
    # overload per joint type and per read-only (a view of the buffer) or writable joints
    weights = np.full((4, 4), 0.25)
    for dtype in (np.uint8, np.uint16):
        for writeable in (False, True):
            joints = np.zeros((4, 4), dtype=dtype)
            joints.flags.writeable = writeable
            _kernels.checked_influences(joints, weights, 1)

