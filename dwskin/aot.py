"""dwskin's numba kernels compiled ahead of time: one extension module, loaded without numba.

Why: numba's start-up (its import, ~0.3 s, its typing tables on the first call, 0.1-0.2 s, and
10-60 ms per kernel loaded from its cache) was most of every small command. ``make install``
compiles the kernels the product calls (``python -m dwskin.aot_build``, with numba's own
compiler: the same source, flags and CPU, so the same machine code and the same bits; checked
by ``tests/test_aot.py``) into ``dwskin/_aot/``, and a command imports that in under a
millisecond.

``_aot/index.json`` lists each export: its kernel module and name, the argument types it was
compiled for, and whether the kernel is ``parallel=True`` in numba. A call goes to an export
when the index's fingerprint is current (the kernel sources, numba's and llvmlite's versions
and this CPU, :func:`fingerprint`) and the arguments have those types; any other call goes to
numba, as before. A parallel kernel's export runs its parallel regions on the calling thread
(``aot_threading.c``): it is taken where the caller's kernels run on one thread anyway
(:func:`dwskin.kernel_switch.kernel_threads`), and otherwise unless its arrays are large enough
for numba's threads to pay (:data:`SERIAL_BYTES` once numba runs, :data:`START_BYTES` before).

``DWSKIN_NO_AOT=1`` turns the exports off (numba then serves every call).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import os
import sys
from pathlib import Path

import numpy as np

#: where the build puts the extension module and its index
AOT_DIR = Path(__file__).with_name("_aot")
INDEX = AOT_DIR / "index.json"
#: written instead of the module where the build could not be made (no C compiler): why
UNBUILT = AOT_DIR / "unbuilt.txt"
MODULE = "dwskin._aot.kernels"
#: the module's stand-in for numba's threading layer (C, compiled into it)
THREADING_SOURCE = Path(__file__).with_name("aot_threading.c")

#: the kernel modules compiled, and their source files (part of the fingerprint)
KERNEL_MODULES = ("dwskin._kernels", "dwskin.metrics._kernels", "dwskin.gltf._kernels", "dwskin._weld_kernels")

#: a parallel kernel's arrays from this many bytes go to numba's thread pool when numba is
#: already running in the process (its threads are then free to take)
SERIAL_BYTES = 64 << 20
#: ... and from this many bytes even when numba would have to start for them: its start-up
#: (~0.35 s) against half the serial time (measured: lbs_frames_f64 of 1M vertices, 107 MiB,
#: 33 ms on the calling thread, 19 ms on numba's 2 threads after 0.35 s of start-up)
START_BYTES = 4 << 30


def enabled() -> bool:
    """False when the environment sets ``DWSKIN_NO_AOT`` to 1, true or yes."""
    return os.environ.get("DWSKIN_NO_AOT", "").strip().lower() not in ("1", "true", "yes")


def _source(module: str) -> Path:
    return Path(__file__).resolve().parent.parent.joinpath(*module.split(".")).with_suffix(".py")


def _package_version(name: str) -> str:
    """The version file of an installed package, read without importing it (importlib.metadata costs ~50 ms)."""
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.origin:
        return ""
    path = Path(spec.origin).with_name("_version.py")
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return ""


def _cpu() -> str:
    """What identifies this CPU to the compiler: its model and feature flags (Linux), else the platform."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            lines = []
            for line in fh:
                if line.startswith(("model name", "flags")):
                    lines.append(line.strip())
                if not line.strip() and lines:
                    break
            return "\n".join(lines)
    except OSError:
        import platform

        return platform.machine() + platform.processor()


def fingerprint() -> str:
    """sha256 of what the exports' machine code follows from: the kernel sources, the numba and
    llvmlite versions, and this CPU."""
    h = hashlib.sha256()
    for path in [*map(_source, KERNEL_MODULES), THREADING_SOURCE]:
        try:
            data = path.read_bytes()
        except OSError:  # an install without the sources: no build can match it
            data = b"missing"
        h.update(path.name.encode() + b"\0" + data + b"\0")
    for package in ("numba", "llvmlite"):
        h.update(package.encode() + _package_version(package).encode())
    h.update(_cpu().encode())
    return h.hexdigest()


def arg_key(value) -> tuple | None:
    """The type numba gives ``value`` as an argument, as the index writes it (None: not one an export takes).

    Arrays: ("array", dtype, ndim, layout, readonly, aligned) with numba's layout rule ('C' if
    C-contiguous, else 'F' if Fortran-contiguous, else 'A'); scalars: (numba's type name,).
    """
    if isinstance(value, np.ndarray):
        if not value.dtype.isnative:
            return None
        flags = value.flags
        layout = "C" if flags.c_contiguous else "F" if flags.f_contiguous else "A"
        return ("array", value.dtype.name, value.ndim, layout, not flags.writeable, bool(flags.aligned))
    if isinstance(value, (bool, np.bool_)):
        return ("bool",)
    if isinstance(value, int):
        return ("int64",) if -(1 << 63) <= value < (1 << 63) else None
    if isinstance(value, float):
        return ("float64",)
    if isinstance(value, (np.integer, np.floating)):
        return (value.dtype.name,)
    return None


class CompiledKernel:
    """One kernel: its exports by argument types, numba's dispatcher for any other call."""

    def __init__(self, module: str, name: str, parallel: bool):
        self.module = module
        self.name = name
        self.parallel = parallel
        self.exports: dict[tuple, object] = {}

    def export_for(self, args: tuple):
        """The export compiled for ``args``' types, or None (numba's then)."""
        fn = self.exports.get(tuple(arg_key(a) for a in args))
        if fn is None or not self.parallel:
            return fn
        from dwskin.kernel_switch import kernel_threads

        if kernel_threads() == 1:
            return fn
        nbytes = sum(a.nbytes for a in args if isinstance(a, np.ndarray))
        if nbytes >= START_BYTES or (nbytes >= SERIAL_BYTES and "numba" in sys.modules):
            return None
        return fn

    def __call__(self, *args):
        fn = self.export_for(args)
        if fn is not None:
            return fn(*args)
        from dwskin.kernel_switch import numba_module

        return getattr(numba_module(self.module), self.name)(*args)


class CompiledModule:
    """A kernel module as its callers see it: the compiled kernels, numba's module for anything else."""

    def __init__(self, name: str, kernels: dict[str, CompiledKernel]):
        self._name = name
        self._kernels = kernels

    def __getattr__(self, attr: str):
        kernel = self._kernels.get(attr)
        if kernel is not None:
            return kernel
        from dwskin.kernel_switch import numba_module

        return getattr(numba_module(self._name), attr)


_modules: dict[str, CompiledModule] | None = None


def _load() -> dict[str, CompiledModule]:
    """The compiled modules by kernel module name; empty when none is built, it is stale, or it fails to import."""
    try:
        index = json.loads(INDEX.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(index, dict) or index.get("fingerprint") != fingerprint():
        return {}
    try:
        ext = importlib.import_module(MODULE)
    except ImportError:
        return {}
    kernels: dict[str, dict[str, CompiledKernel]] = {}
    for entry in index.get("exports", []):
        fn = getattr(ext, entry["symbol"], None)
        if fn is None:
            continue
        by_name = kernels.setdefault(entry["module"], {})
        kernel = by_name.setdefault(entry["kernel"], CompiledKernel(entry["module"], entry["kernel"],
                                                                    bool(entry["parallel"])))
        kernel.exports[tuple(tuple(a) for a in entry["args"])] = fn
    return {name: CompiledModule(name, by_name) for name, by_name in kernels.items()}


def compiled_module(name: str) -> CompiledModule | None:
    """The compiled form of kernel module ``name``, or None (none built, stale, or turned off)."""
    global _modules
    if not enabled():
        return None
    if _modules is None:
        _modules = _load()
    return _modules.get(name)

