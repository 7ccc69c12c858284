"""Where a command's time goes: one ``dwskin`` command in a fresh process, its wall time split by stage.

``python -m benchmarks.stages [--repeats N] -- bake IN.glb --clip twist180 …`` runs the command
N times (each a fresh process, as a user runs it) with timers around the functions that make
each stage, and prints the stages of the run of median wall time: seconds and share of it.

Timing is exclusive and per thread: a stage's seconds are the wall time its functions ran on
the main thread minus the stages they called (numba's start-up inside the loader's first
kernel counts as numba's, not the loader's). What the helper threads do (the bake's writers,
the metrics' preparation) overlaps the main thread; it is listed apart, under "on threads",
and not in the shares. "interpreter start and exit" is the process's wall time outside the
span this harness measures (the parent's clock against the child's: spawn, interpreter start,
and the exit, made as the command makes it: no teardown); "CLI, imports, rest" is the main
thread's time in none of the stages (click, the commands' own imports, numpy's first uses).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.abc
import importlib.util
import json
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

#: (stage, "module:attribute" of the functions whose time is the stage's); first match wins the name
STAGES = (
    ("kernel start-up (compiled module, or numba import and cache loads)", ("dwskin.kernel_switch:kernel_module",
                                              "numba.core.dispatcher:Dispatcher._compile_for_args")),
    ("load (read, weld)", ("dwskin.gltf.read:load_asset",)),
    ("plan (rig, pose, motion)", ("dwskin.plan:plan_clip",)),
    ("rig build", ("dwskin.rig:build_rig",)),
    ("tuning", ("dwskin.tune:tune",)),
    ("describe (inspect)", ("dwskin.describe:describe_asset",)),
    ("skinning", ("dwskin.deform:skin_chunk",)),
    ("metrics", ("dwskin.metrics:MetricsAccumulator.add", "dwskin.metrics:MetricsAccumulator.summary",
                 "dwskin.metrics:MetricsAccumulator.__init__", "dwskin.metrics.accumulate:asset_measures",
                 "dwskin.compare:collapse_ratio")),
    ("normals for the files", ("dwskin.gltf.write:unit_normals",)),
    ("frame files", ("dwskin.bake:_write_frames",)),
    ("baked.glb", ("dwskin.bake:_add_baked", "dwskin.gltf.write:BakedGlbWriter.close",
                   "dwskin.gltf.write:BakedGlbWriter.__init__")),
    ("positions.npy", ("dwskin.bake:PositionsWriter._append",)),
    ("waiting for the writers", ("dwskin.bake:PositionsWriter.wait", "dwskin.bake:InOrder.wait")),
    ("weights file", ("dwskin.gltf.copy:write_weights_copy", "dwskin.gltf:write_weights_copy")),
    ("render", ("dwskin.render:render",)),
    ("sheet (compose, write)", ("dwskin.sheet:compose_sheet", "dwskin.sheet:write_image")),
    ("bake folder (manifest, sync, rename)", ("dwskin.bake:_bake_planned",)),
    ("bake loop (waits for the metrics' set-up on a helper thread)", ("dwskin.bake:_bake_method",)),
)
_state = threading.local()
_totals: dict[tuple[str, bool], float] = defaultdict(float)
_lock = threading.Lock()


def _timed(stage: str, fn):
    """``fn`` timing its exclusive wall time into ``stage`` (per thread; nested stages subtracted)."""
    def wrapper(*args, **kwargs):
        stack = getattr(_state, "stack", None)
        if stack is None:
            stack = _state.stack = []
        t0 = time.perf_counter()
        stack.append(0.0)  # time of the stages this call makes
        try:
            return fn(*args, **kwargs)
        finally:
            inner = stack.pop()
            spent = time.perf_counter() - t0
            if stack:
                stack[-1] += spent
            with _lock:
                _totals[(stage, threading.current_thread() is threading.main_thread())] += spent - inner
    wrapper.__wrapped__ = fn
    return wrapper


def _wrap(module) -> None:
    """Wrap the stage functions that ``module`` defines (it has just been executed)."""
    for stage, targets in STAGES:
        for target in targets:
            module_name, attr = target.split(":")
            if module_name != module.__name__:
                continue
            owner, _, name = attr.rpartition(".")
            holder = getattr(module, owner, None) if owner else module
            original = getattr(holder, name, None)
            if original is not None and not hasattr(original, "__wrapped__"):
                setattr(holder, name, _timed(stage, original))


class _WrapOnImport(importlib.abc.MetaPathFinder):
    """Wraps a stage module's functions as soon as it is imported, so nothing is imported
    early (importing every stage module first would add imports the command may not have)
    and a ``from module import f`` elsewhere gets the wrapped ``f``."""

    modules = {target.split(":")[0] for _, targets in STAGES for target in targets}

    def find_spec(self, fullname, path, target=None):
        if fullname not in self.modules:
            return None
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec(fullname)
        finally:
            sys.meta_path.insert(0, self)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_wrap(module):
            exec_module(module)
            _wrap(module)

        spec.loader.exec_module = exec_and_wrap
        return spec


def _child(argv: list[str]) -> None:
    """Run the CLI on ``argv`` with the timers; print the stage totals as JSON on the last line."""
    start = time.perf_counter()
    for name in list(sys.modules):  # already imported (the harness's own imports)
        if name in _WrapOnImport.modules:
            _wrap(sys.modules[name])
    sys.meta_path.insert(0, _WrapOnImport())
    from dwskin.cli.main import main

    code = 0
    try:
        main(argv)
    except SystemExit as exc:
        code = exc.code or 0
    total = time.perf_counter() - start
    main_thread = {stage: s for (stage, on_main), s in _totals.items() if on_main}
    threads = {stage: s for (stage, on_main), s in _totals.items() if not on_main}
    main_thread["CLI, imports, rest"] = total - sum(main_thread.values())
    print(json.dumps({"code": code, "total": total, "main": main_thread, "threads": threads}), flush=True)
    # end as the dwskin command does (dwskin.cli.main.main): no interpreter teardown
    import atexit

    from dwskin.signals import exit_now

    atexit._run_exitfuncs()
    exit_now(0)


def measure(argv: list[str], repeats: int = 3, cwd: str | Path | None = None) -> dict:
    """Seconds per stage of the median (by wall time) of ``repeats`` fresh processes of ``dwskin ARGV``."""
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "benchmarks.stages", "--child", "--", *argv], cwd=cwd,
                              capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"dwskin {' '.join(argv[:2])} failed: {proc.stderr.strip()[-500:]}")
        run = json.loads(proc.stdout.strip().splitlines()[-1])
        if run["code"]:
            raise RuntimeError(f"dwskin {' '.join(argv[:2])} exited {run['code']}: {proc.stderr.strip()[-500:]}")
        run["wall"] = wall
        run["main"]["interpreter start and exit"] = wall - run["total"]
        runs.append(run)

    # the run of median wall time, whole: its stages add up to its wall time (medians per stage would not)
    run = sorted(runs, key=lambda r: r["wall"])[(len(runs) - 1) // 2]
    return {"argv": argv, "repeats": repeats, "wall": run["wall"], "walls": [r["wall"] for r in runs],
            "main": dict(sorted(run["main"].items(), key=lambda kv: -kv[1])),
            "threads": dict(sorted(run["threads"].items(), key=lambda kv: -kv[1]))}


def table(result: dict, min_share: float = 0.005) -> str:
    """Markdown: stage | seconds | share of the wall time; then the threads' stages."""
    wall = result["wall"]
    lines = ["| stage | seconds | share |", "| --- | ---: | ---: |"]
    small = 0.0
    for stage, s in result["main"].items():
        if s / wall < min_share:
            small += s
            continue
        lines.append(f"| {stage} | {s:.2f} | {100 * s / wall:.0f} % |")
    if small:
        lines.append(f"| (stages under {100 * min_share:.1f} % each) | {small:.2f} | {100 * small / wall:.0f} % |")
    lines.append(f"| **whole process (wall)** | **{wall:.2f}** | 100 % |")
    for stage, s in result["threads"].items():
        if s >= 0.01:
            lines.append(f"| on threads, overlapping: {stage} | {s:.2f} | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        _child(argv[2:] if argv[1:2] == ["--"] else argv[1:])
        return 0
    parser = argparse.ArgumentParser(prog="python -m benchmarks.stages", description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", help="also write the result here")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- then the dwskin command line")
    a = parser.parse_args(argv)
    command = a.command[1:] if a.command[:1] == ["--"] else a.command
    result = measure(command, a.repeats)
    walls = ", ".join(f"{w:.2f}" for w in sorted(result["walls"]))
    print(f"dwskin {' '.join(command)}: the median of {a.repeats} fresh processes (walls {walls} s)")
    print(table(result))
    if a.json:
        Path(a.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
