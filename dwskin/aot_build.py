"""``python -m dwskin.aot_build [SAMPLE]``: compile dwskin's kernels ahead of time (``make install``).

Runs the product on ``SAMPLE`` with numba (:func:`dwskin.kernel_switch.warm`, which also fills
numba's cache), then compiles every kernel signature that run used, with numba's AOT compiler
(``numba.pycc``), into ``dwskin/_aot/kernels*.so`` and its ``index.json`` (:mod:`dwskin.aot`).

Each kernel is compiled as its ``@njit`` decorator says (fastmath flags, error model, bounds
checks, GIL released, ``parallel=True``) and for this CPU's name and features, as numba's JIT
does: pycc alone would compile every function with the default flags for a generic CPU, which
would change the kernels' bits. A parallel kernel compiled without ``parallel`` would too (its
loop outlined or not, LLVM vectorises the fast-math sums differently: measured on
``slab_radius_sums``, 2e-15 apart), so it keeps it, and ``dwskin/aot_threading.c`` gives the
module numba's threading entry points, running each parallel region on the calling thread.

If anything fails (no C compiler, a numba without pycc) it says so in one line and leaves no
module: numba's cache serves every kernel, as without this step.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from dwskin import aot


def _type_key(t) -> list | None:
    """A numba argument type as :func:`dwskin.aot.arg_key` writes it, or None (not exported)."""
    from numba.core import types

    if isinstance(t, types.Array):
        return ["array", str(t.dtype), t.ndim, t.layout, not t.mutable, bool(t.aligned)]
    if isinstance(t, (types.Boolean, types.Integer, types.Float)):
        return [str(t)]
    return None


def signatures() -> list[tuple[str, str, object, dict, object]]:
    """(module, kernel, dispatcher, its options, signature) of every kernel compiled in this process,
    with each read-only array argument also writable (:func:`writable_variants`)."""
    from numba.core.registry import CPUDispatcher

    found, seen = [], set()
    for module in aot.KERNEL_MODULES:
        mod = sys.modules.get(module)
        if mod is None:
            continue
        for name, value in sorted(vars(mod).items()):
            if isinstance(value, CPUDispatcher) and getattr(value, "__module__", module) == module:
                for args in value.signatures:
                    for sig in writable_variants(value.overloads[args].signature):
                        if (module, name, sig.args) not in seen:
                            seen.add((module, name, sig.args))
                            found.append((module, name, value, dict(value.targetoptions), sig))
    return found


def writable_variants(sig) -> list:
    """``sig`` and each variant of it with some of its read-only array arguments writable.

    numba types a read-only array (a view of the file's buffer) apart from a writable one (an
    array computed), and which one an argument is depends on the input (normals stored or
    computed): a kernel that only reads an argument compiles for both.
    """
    from itertools import combinations

    from numba.core import types

    readonly = [i for i, t in enumerate(sig.args) if isinstance(t, types.Array) and not t.mutable]
    variants = [sig]
    for r in range(1, len(readonly) + 1):
        for chosen in combinations(readonly, r):
            args = [t.copy(readonly=False) if i in chosen else t for i, t in enumerate(sig.args)]
            variants.append(sig.return_type(*args))
    return variants


def build(sample: str | os.PathLike, out_dir: Path = aot.AOT_DIR) -> int:
    """Warm numba on ``sample``, compile the signatures it used into ``out_dir``; the export count."""
    os.environ["DWSKIN_NO_AOT"] = "1"  # the warm-up must run numba's kernels, not an older build
    from dwskin import kernel_switch

    kernel_switch.warm(sample)
    entries = []
    for module, name, dispatcher, options, sig in signatures():
        keys = [_type_key(t) for t in sig.args]
        if any(k is None for k in keys):
            continue
        entries.append({"module": module, "kernel": name, "symbol": f"k{len(entries)}", "args": keys,
                        "parallel": bool(options.get("parallel")), "py_func": dispatcher.py_func,
                        "options": options, "signature": sig})
    tmp = Path(tempfile.mkdtemp(prefix="dwskin-aot-"))
    try:
        _compile(entries, tmp / "_aot")
        (tmp / "_aot" / "__init__.py").write_text('"""Built by python -m dwskin.aot_build; not tracked."""\n')
        index = {"fingerprint": aot.fingerprint(),
                 "exports": [{k: e[k] for k in ("module", "kernel", "symbol", "args", "parallel")} for e in entries]}
        (tmp / "_aot" / "index.json").write_text(json.dumps(index, indent=1) + "\n")
        if out_dir.exists():
            shutil.rmtree(out_dir)
        shutil.move(str(tmp / "_aot"), str(out_dir))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return len(entries)


def _compile(entries: list[dict], out_dir: Path) -> None:
    """pycc, with each function's own flags and the host CPU's features (see the module's docstring)."""
    import numba.pycc.compiler as pycc_compiler
    from numba.core import codegen
    from numba.core.cpu import CPUTargetOptions
    from numba.pycc import CC

    options = {id(e["py_func"]): e["options"] for e in entries}
    plain_compile = pycc_compiler.compile_extra

    def compile_extra(typingctx, targetctx, func, args, return_type, flags, locals, library=None, **kw):
        own = options.get(id(func))
        if own is not None:
            flags = flags.copy()
            CPUTargetOptions.parse_as_flags(flags, {k: v for k, v in own.items() if k != "cache"})
            flags.no_compile = True
            flags.nrt = True
        return plain_compile(typingctx, targetctx, func, args, return_type, flags, locals, library=library, **kw)

    host_features = codegen.AOTCPUCodegen._customize_tm_features
    pycc_compiler.compile_extra = compile_extra
    codegen.AOTCPUCodegen._customize_tm_features = lambda self: self._get_host_cpu_features()
    try:
        out_dir.mkdir(parents=True)
        cc = CC("kernels")
        cc.output_dir = str(out_dir)
        cc.target_cpu = "host"
        cc._mixin_sources = [*CC._mixin_sources, str(aot.THREADING_SOURCE)]
        for e in entries:
            cc.export(e["symbol"], e["signature"])(e["py_func"])
        cc.compile()
    finally:
        pycc_compiler.compile_extra = plain_compile
        codegen.AOTCPUCodegen._customize_tm_features = host_features


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    sample = argv[0] if argv else "samples/arm.glb"
    print("compiling dwskin's kernels (numba's cache, then ahead of time; a few minutes the first time)…",
          flush=True)
    t0 = time.perf_counter()
    try:
        count = build(sample)
    except Exception as exc:  # noqa: BLE001 - any failure leaves numba's cache to serve the kernels
        shutil.rmtree(aot.AOT_DIR, ignore_errors=True)
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
        aot.AOT_DIR.mkdir(parents=True, exist_ok=True)
        aot.UNBUILT.write_text(reason + "\n")  # what tests/test_aot.py reports instead of a build
        print(f"dwskin's kernels were not compiled ahead of time ({reason}); numba's cache serves them", flush=True)
        return 0
    print(f"dwskin's kernels ready: {count} compiled ahead of time ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
