"""The kernels compiled ahead of time (``dwskin.aot``): numba's bits, without numba's start-up.

``make install`` builds them (``python -m dwskin.aot_build``) and rebuilds them when a kernel
source changes; a test here fails, saying so, when the build is missing or stale. The reference
every comparison is made against is numba's JIT of the same source (``DWSKIN_NO_AOT=1``), which
is what the product ran before the build existed.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dwskin import aot, kernel_switch
from tests.characters import humanoid

ROOT = Path(__file__).resolve().parent.parent
ARM = ROOT / "samples" / "arm.glb"
METHODS = "lbs,dw,dw-blend,dw-twist,dqs"


def _require_build() -> None:
    if aot.UNBUILT.exists() and not aot.INDEX.exists():
        pytest.skip(f"the kernels could not be compiled ahead of time here ({aot.UNBUILT.read_text().strip()}); "
                    "numba serves them")
    assert aot.INDEX.exists(), "no kernels compiled ahead of time: run make install"
    index = json.loads(aot.INDEX.read_text())
    assert index["fingerprint"] == aot.fingerprint(), "the kernels compiled ahead of time are stale: run make install"


def test_the_build_is_there_and_current():
    _require_build()
    module = aot.compiled_module("dwskin._kernels")
    assert module is not None and {"lbs", "lbs_blend", "dqs"} <= set(module._kernels)
    assert aot.compiled_module("dwskin.metrics._kernels") is not None


def _dwskin(args: list[str], cwd: Path, no_aot: bool) -> subprocess.CompletedProcess:
    env = {**os.environ, "DWSKIN_NO_AOT": "1" if no_aot else "0"}
    return subprocess.run([sys.executable, "-m", "dwskin", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def _tree(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _without_times(text: str) -> str:
    import re

    return re.sub(r'"(seconds|[a-z_]*_s)": [0-9.e+-]+', r'"\1": T', text)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("aot-inputs")
    mixamo = humanoid(folder, "mixamo", style="mixamo", centimetres=True, facing=-1)
    robot = humanoid(folder, "robot", style="robot", rigid_limbs=True)
    return [ARM, Path(mixamo.path), Path(robot.path)]


def test_every_output_is_numba_s_bit_for_bit(tmp_path, inputs):
    """weights, a bake of every method with the default outputs, compare and rig, on the arm, a
    Mixamo-style character in cm facing −Z and a robot with rigid limbs: every file written and
    every ``--json`` line are the same bytes with the compiled kernels as with numba's."""
    _require_build()
    runs = {}
    for no_aot in (False, True):
        out = tmp_path / ("jit" if no_aot else "aot")
        out.mkdir()
        lines = []
        for i, path in enumerate(inputs):
            w = f"w{i}.glb"
            for args in (["weights", str(path), "-o", w, "--json"],
                         ["bake", w, "--clip", "bend90-twist180", "--fps", "12", "--method", METHODS, "-o", f"b{i}.bake",
                          "--json"],
                         ["compare", w, "--clip", "twist180", "--methods", METHODS, "--size", "96", "-o", f"c{i}.png",
                          "--json"],
                         ["rig", str(path), "-o", f"r{i}.glb", "--json"]):
                done = _dwskin(args, out, no_aot)
                assert done.returncode == 0, done.stderr
                lines.append(_without_times(done.stdout))
        runs[no_aot] = (_tree(out), lines)
    (aot_files, aot_lines), (jit_files, jit_lines) = runs[False], runs[True]
    assert len(aot_files) > 30
    assert aot_files == jit_files
    assert aot_lines == jit_lines


def _numba_loaded_after(args: list[str], tmp_path: Path) -> bool:
    code = ("import sys\nfrom dwskin.cli.main import main\n"
            f"try:\n    main({args!r})\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
            "print('numba' in sys.modules or 'scipy' in sys.modules, 'dwskin._aot.kernels' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "DWSKIN_NO_AOT": "0"})
    assert done.returncode == 0, done.stderr
    numba, compiled = done.stdout.split()[-2:]
    assert compiled == "True"
    return numba == "True"


def test_commands_start_no_numba(tmp_path, inputs):
    """With the build, weights (tuned), bakes of every method and compare import neither numba nor
    scipy (the rotation weights' graph is numpy's, ``weights.WeldGraph``)."""
    _require_build()
    assert not _numba_loaded_after(["weights", str(ARM), "-o", "w.glb", "--quiet"], tmp_path)
    for path in inputs:
        assert not _numba_loaded_after(["bake", str(path), "--clip", "twist180", "--fps", "6", "--method", METHODS,
                                        "-o", "b.bake", "--force", "--quiet"], tmp_path)
    assert not _numba_loaded_after(["compare", "w.glb", "--clip", "twist90", "--size", "64", "-o", "c.png", "--quiet"],
                                   tmp_path)


ARRAYS = [np.zeros((3, 4), np.float32), np.zeros((3, 4), np.float64).T, np.zeros((6, 4), np.int32)[::2],
          np.zeros(5, np.int64), np.zeros((2, 3, 4), np.uint16), np.zeros((0, 3), np.float32), np.zeros(1, np.bool_)]


@pytest.mark.parametrize("value", ARRAYS + [True, 3, 2.5, np.float32(1.5), np.int64(7), np.bool_(False)],
                         ids=lambda v: f"{type(v).__name__}-{getattr(v, 'shape', '')}")
def test_argument_types_are_numba_s(value):
    """arg_key gives each argument the type numba's typeof does (layout, dtype, scalars)."""
    import numba

    from dwskin.aot_build import _type_key

    assert list(aot.arg_key(value)) == _type_key(numba.typeof(value))


@pytest.mark.parametrize("value", ARRAYS, ids=lambda v: f"{v.dtype}-{v.shape}")
def test_read_only_arrays_are_typed_apart(value):
    import numba

    from dwskin.aot_build import _type_key

    view = value.view()
    view.flags.writeable = False
    assert list(aot.arg_key(view)) == _type_key(numba.typeof(view))
    assert aot.arg_key(view) != aot.arg_key(value)


def test_other_argument_types_go_to_numba():
    """A call whose types no export was compiled for (float64 positions where float32 were) is numba's."""
    _require_build()
    kernel = aot.compiled_module("dwskin.gltf._kernels")._kernels["unit_normals"]
    rng = np.random.default_rng(3)
    v32 = rng.normal(size=(50, 3)).astype(np.float32)
    assert kernel.export_for((v32,)) is not None
    assert kernel.export_for((v32.astype(np.float64),)) is None
    assert kernel.export_for((rng.normal(size=(50, 6)).astype(np.float32)[:, ::2],)) is None  # layout 'A'
    numba_kernels = kernel_switch.numba_module("dwskin.gltf._kernels")
    assert kernel(v32).tobytes() == numba_kernels.unit_normals(v32).tobytes()


def test_a_stale_build_is_not_used(monkeypatch):
    """A fingerprint that does not match (a kernel edited since the build) leaves every kernel to numba."""
    _require_build()
    monkeypatch.setattr(aot, "_modules", None)
    monkeypatch.setattr(aot, "fingerprint", lambda: "0" * 64)
    assert aot.compiled_module("dwskin._kernels") is None
    assert kernel_switch.kernel_module("dwskin._kernels") is kernel_switch.numba_module("dwskin._kernels")


def test_the_switch_turns_the_build_off(monkeypatch):
    _require_build()
    monkeypatch.setenv("DWSKIN_NO_AOT", "1")
    assert aot.compiled_module("dwskin._kernels") is None
    monkeypatch.setenv("DWSKIN_NO_AOT", "0")
    assert aot.compiled_module("dwskin._kernels") is not None


def test_the_fingerprint_follows_the_kernel_sources(tmp_path, monkeypatch):
    """Editing a kernel's source (or the threading stand-in) changes the fingerprint."""
    before = aot.fingerprint()
    copy = tmp_path / "aot_threading.c"
    copy.write_bytes(aot.THREADING_SOURCE.read_bytes() + b"\n/* edited */\n")
    monkeypatch.setattr(aot, "THREADING_SOURCE", copy)
    assert aot.fingerprint() != before


def _slab_inputs(rng, frames: int, n: int, groups: int):
    pos = rng.normal(size=(frames, n, 3)).astype(np.float32)
    start = np.linspace(0, n, groups + 1).astype(np.int64)
    return (pos, rng.permutation(n).astype(np.int64), start, rng.integers(0, 5, groups).astype(np.int64),
            rng.integers(0, 2, groups).astype(np.int64), rng.normal(size=(frames, 3, 3)), 5)


@pytest.mark.parametrize("frames, n, groups", [(1, 3986, 7), (3, 4000, 30), (64, 20000, 50)])
@pytest.mark.parametrize("threads", [1, 2])
def test_a_parallel_kernel_on_the_calling_thread_gives_numba_s_threaded_bits(frames, n, groups, threads):
    """slab_radius_sums (parallel, fast-math sums): compiled without ``parallel`` it was 2e-15 off
    numba's; compiled with it, its regions run on the calling thread (aot_threading.c), the same
    bits as numba's thread pool gives on 1 or 2 threads."""
    import numba

    _require_build()
    args = _slab_inputs(np.random.default_rng(frames), frames, n, groups)
    kernel = aot.compiled_module("dwskin.metrics._kernels")._kernels["slab_radius_sums"]
    export = kernel.exports[tuple(aot.arg_key(a) for a in args)]
    jit = kernel_switch.numba_module("dwskin.metrics._kernels").slab_radius_sums
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        reference = jit(*args)
    finally:
        numba.set_num_threads(before)
    assert export(*args).tobytes() == reference.tobytes()


def test_kernel_threads_follow_one_kernel_thread(monkeypatch):
    """What lbs_cubic_tensors is split by: numba's thread count rule, 1 inside one_kernel_thread."""
    monkeypatch.setenv("NUMBA_NUM_THREADS", "3")
    assert kernel_switch.kernel_threads() == 3
    with kernel_switch.one_kernel_thread():
        assert kernel_switch.kernel_threads() == 1
    assert kernel_switch.kernel_threads() == 3
    monkeypatch.delenv("NUMBA_NUM_THREADS")
    assert kernel_switch.default_threads() == len(os.sched_getaffinity(0))


def test_a_build_that_cannot_be_made_says_so_and_leaves_numba(tmp_path, monkeypatch, capsys):
    """No C compiler (or no pycc): one line, exit 0, no module, and the reason kept for these tests."""
    from dwskin import aot_build

    folder = tmp_path / "_aot"
    folder.mkdir()
    (folder / "index.json").write_text("{}")
    monkeypatch.setattr(aot, "AOT_DIR", folder)
    monkeypatch.setattr(aot, "UNBUILT", folder / "unbuilt.txt")

    def no_compiler(sample):
        raise OSError("gcc: not found")

    monkeypatch.setattr(aot_build, "build", no_compiler)
    assert aot_build.main(["samples/arm.glb"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == "dwskin's kernels were not compiled ahead of time (OSError: gcc: not found); numba's cache serves them"
    assert sorted(p.name for p in folder.iterdir()) == ["unbuilt.txt"]


def test_a_parallel_kernel_goes_to_numba_s_threads_only_where_they_pay(monkeypatch):
    """On the calling thread inside one_kernel_thread and for small arrays; numba's pool for
    arrays past SERIAL_BYTES once numba runs, and past START_BYTES even if it must start."""
    import types

    _require_build()
    args = _slab_inputs(np.random.default_rng(5), 3, 400, 4)
    nbytes = sum(a.nbytes for a in args if isinstance(a, np.ndarray))
    kernel = aot.compiled_module("dwskin.metrics._kernels")._kernels["slab_radius_sums"]
    assert kernel.parallel
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")
    monkeypatch.setattr(aot, "SERIAL_BYTES", nbytes)
    monkeypatch.setattr(aot, "START_BYTES", 2 * nbytes)
    monkeypatch.setattr(aot, "sys", types.SimpleNamespace(modules={}))  # numba not started
    assert kernel.export_for(args) is not None
    monkeypatch.setattr(aot, "sys", types.SimpleNamespace(modules={"numba": object()}))
    assert kernel.export_for(args) is None
    with kernel_switch.one_kernel_thread():
        assert kernel.export_for(args) is not None
    monkeypatch.setattr(aot, "sys", types.SimpleNamespace(modules={}))
    monkeypatch.setattr(aot, "START_BYTES", nbytes)
    assert kernel.export_for(args) is None
    # a serial kernel is its export at any size
    unit = aot.compiled_module("dwskin.gltf._kernels")._kernels["unit_normals"]
    v = np.ones((10_000, 3), np.float32)
    assert v.nbytes > aot.START_BYTES and not unit.parallel and unit.export_for((v,)) is not None
