"""Start-up: what a command imports before it works, and the one line a kernel compile prints.

The compile notice is tested with one small cached numba function in a module of its own,
in fresh processes over an empty ``NUMBA_CACHE_DIR``: a cold cache prints the line once (two
kernels compiled, one line), a cache the first run filled prints nothing, and ``--quiet``'s
switch silences it. A full compile of dwskin's kernels takes minutes, so the warm step itself
is measured by hand (README), not here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from dwskin import kernel_switch

ROOT = Path(__file__).resolve().parent.parent

#: libraries a command needs only for some of its work, imported where used
HEAVY = ("numba", "scipy", "scipy.sparse", "trimesh", "OpenImageIO", "moderngl", "pygltflib")


def _run(code: str, env: dict | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env={**os.environ, **(env or {})}, capture_output=True,
                          text=True, timeout=120)


def _loaded_after(statement: str, env: dict | None = None) -> list[str]:
    code = f"import sys\n{statement}\nimport json; print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    out = _run(code, env)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_cli_imports_no_stage():
    """The group and every command's module load without numba, scipy or the renderers."""
    assert _loaded_after("import dwskin.cli.main, dwskin.cli.bake_cmd, dwskin.cli.weights_cmd, "
                         "dwskin.cli.compare_cmd, dwskin.cli.inspect_cmd") == []


def test_help_imports_no_stage():
    code = ("from dwskin.cli.main import main\n"
            "try:\n    main(['bake', '--help'])\nexcept SystemExit:\n    pass")
    assert _loaded_after(code) == []


def test_stages_import_no_numba_until_a_kernel_runs():
    """Importing a stage loads none of numba, scipy, pygltflib, trimesh or the renderers: each module asks
    for its kernels (``kernel_switch.kernel_module``) where one is about to run."""
    assert _loaded_after("import dwskin.bake, dwskin.compare, dwskin.annotate, dwskin.describe, dwskin.rig, "
                         "dwskin.deform, dwskin.skinning, dwskin.metrics, dwskin.weld, dwskin.gltf") == []


#: numba's own kernels, not those compiled ahead of time (tests/test_aot.py): the path of an
#: install without the build, whose start-up these tests are about
NUMBA_JIT = {"DWSKIN_NO_AOT": "1"}


def _cli_loads(args: list[str], env: dict | None = None) -> list[str]:
    code = ("from dwskin.cli.main import main\n"
            f"try:\n    main({args!r})\nexcept SystemExit as e:\n    assert not e.code, e.code")
    return _loaded_after(code, env)


def test_small_commands_that_run_no_kernel_start_no_numba(tmp_path):
    """inspect and weights --no-tune of the arm sample (4k vertices): the loader's weld and the
    rig's influence forms are numpy's below their thresholds (the same arrays), so numba's
    start-up (~0.9 s) is not paid; a bake runs kernels and, without the kernels compiled ahead
    of time, loads it."""
    arm = str(ROOT / "samples" / "arm.glb")
    assert "numba" not in _cli_loads(["inspect", arm], NUMBA_JIT)
    weights = _cli_loads(["weights", arm, "--no-tune", "-o", str(tmp_path / "w.glb"), "--quiet"], NUMBA_JIT)
    assert "numba" not in weights and "scipy" not in weights  # the smoothing's graph is numpy's (WeldGraph)
    bake = _cli_loads(["bake", arm, "--clip", "twist180", "--fps", "1", "--duration", "1", "--outputs", "positions",
                       "-o", str(tmp_path / "b.bake"), "--quiet"], NUMBA_JIT)
    # numba's BLAS check (an import of scipy.linalg) is skipped: kernel_switch._import_arraymath
    assert "numba" in bake and "scipy.sparse" not in bake and "scipy.linalg" not in sys_modules_after_bake(tmp_path)


def sys_modules_after_bake(tmp_path) -> list[str]:
    """Which of numba, scipy.linalg and scipy.sparse a fresh process holds after a small bake."""
    code = ("import sys\nfrom dwskin.cli.main import main\n"
            f"try:\n    main(['bake', {str(ROOT / 'samples' / 'arm.glb')!r}, '--clip', 'twist180', '--fps', '1', "
            f"'--duration', '1', '-o', {str(tmp_path / 'l.bake')!r}, '--quiet'])\n"
            "except SystemExit as e:\n    assert not e.code\n"
            "import json; print(json.dumps([m for m in ('numba', 'scipy.linalg', 'scipy.sparse') if m in sys.modules]))")
    out = _run(code, NUMBA_JIT)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_no_kernel_calls_what_numba_s_blas_check_decides():
    """numba's arraymath is imported without scipy.linalg, so it believes there is no BLAS; that
    decides only how np.correlate and np.convolve compile. No kernel may call them."""
    import re

    for path in (ROOT / "dwskin").rglob("_*kernels.py"):
        source = path.read_text()
        assert not re.search(r"\b(np|numpy)\.(correlate|convolve)\b", source), path


def test_inspect_below_the_kernel_size_starts_no_numba(tmp_path):
    """A mesh just under kernel_switch.KERNEL_VERTICES (the loader's weld and influence checks
    in numpy) inspects without numba; one at it loads numba for them (none with the build)."""
    from benchmarks.bench import tube_glb

    below = tube_glb(tmp_path / "below.glb", kernel_switch.KERNEL_VERTICES - 200)
    above = tube_glb(tmp_path / "above.glb", kernel_switch.KERNEL_VERTICES + 200)
    assert "numba" not in _cli_loads(["inspect", str(below)], NUMBA_JIT)
    assert "numba" in _cli_loads(["inspect", str(above)], NUMBA_JIT)


def test_kernel_switch_imports_no_numba():
    assert _loaded_after("import dwskin.kernel_switch") == []


_KERNEL = textwrap.dedent("""
    import numba

    from dwskin.kernel_switch import listen_for_compiles

    listen_for_compiles()
    listen_for_compiles()  # idempotent: still one listener


    @numba.njit(cache=True)
    def twice(x):
        return 2 * x


    @numba.njit(cache=True)
    def thrice(x):
        return 3 * x
""")


@pytest.fixture()
def kernel_dir(tmp_path):
    (tmp_path / "mod").mkdir()
    (tmp_path / "mod" / "tiny_kernel.py").write_text(_KERNEL)
    (tmp_path / "cache").mkdir()
    return tmp_path


def _call_kernels(kernel_dir: Path, **env) -> subprocess.CompletedProcess:
    code = (f"import sys; sys.path.insert(0, {str(kernel_dir / 'mod')!r}); sys.path.insert(0, {str(ROOT)!r})\n"
            "import tiny_kernel\n"
            "print(tiny_kernel.twice(21), tiny_kernel.thrice(2.0))")
    base = {k: v for k, v in os.environ.items() if k != "DWSKIN_QUIET_COMPILE"}
    full = {**base, "NUMBA_CACHE_DIR": str(kernel_dir / "cache"), **env}
    return subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, timeout=120)


def test_notice_once_on_a_cold_cache_then_silent(kernel_dir):
    first = _call_kernels(kernel_dir)
    assert first.returncode == 0, first.stderr
    assert first.stdout.split() == ["42", "6.0"]
    # two kernels compiled, one line
    assert first.stderr.splitlines().count(kernel_switch.compile_notice()) == 1
    assert list((kernel_dir / "cache").rglob("*.nbi")), "numba wrote no cache"
    second = _call_kernels(kernel_dir)
    assert second.returncode == 0, second.stderr
    assert second.stdout.split() == ["42", "6.0"]
    assert kernel_switch.compile_notice() not in second.stderr


def test_quiet_silences_the_notice(kernel_dir):
    quiet = _call_kernels(kernel_dir, DWSKIN_QUIET_COMPILE="1")
    assert quiet.returncode == 0, quiet.stderr
    assert kernel_switch.compile_notice() not in quiet.stderr


def test_set_compile_notice_only_turns_it_off(monkeypatch):
    """--quiet turns it off for this process and its workers; no flag never turns it back on."""
    monkeypatch.delenv("DWSKIN_QUIET_COMPILE", raising=False)
    kernel_switch.set_compile_notice(True)
    assert "DWSKIN_QUIET_COMPILE" not in os.environ
    kernel_switch.set_compile_notice(False)
    assert os.environ["DWSKIN_QUIET_COMPILE"] == "1"
    kernel_switch.set_compile_notice(True)
    assert os.environ["DWSKIN_QUIET_COMPILE"] == "1"


def test_notice_says_how_long():
    line = kernel_switch.compile_notice()
    assert line.startswith("compiling dwskin's kernels once (about ")
    assert f"{kernel_switch.COMPILE_SECONDS} s" in line and "\n" not in line


def test_warm_runs_its_sample_as_a_large_mesh(monkeypatch):
    """``kernel_switch.warm`` (the warm-up of ``python -m dwskin.aot_build``) lowers the size the
    product reads, so the sample's weld and influence checks take the large-mesh kernels and
    those get compiled; it puts the size back."""
    from dwskin import _kernels
    import dwskin.cli.main as cli_main

    seen = []
    monkeypatch.setattr(cli_main, "main", lambda args: seen.append((args[0], kernel_switch.KERNEL_VERTICES,
                                                                      kernel_switch.one_pass_kernels(1))))
    monkeypatch.setattr(_kernels, "checked_influences", lambda *a: None)  # its own loop, after the commands
    before = kernel_switch.KERNEL_VERTICES
    kernel_switch.warm(ROOT / "samples" / "arm.glb")
    assert [s[0] for s in seen] == ["weights", "bake", "compare"]
    assert all(size == 0 and large for _, size, large in seen), seen
    assert kernel_switch.KERNEL_VERTICES == before  # put back


def test_the_command_ends_without_teardown_but_runs_exit_handlers(tmp_path):
    """``python -m dwskin`` ends by os._exit once the command has (the interpreter's teardown
    with numba loaded is 0.2-0.35 s): the exit status, the flushed output and the exit handlers
    (here one a sitecustomize registers) are what a normal exit gives; a module's finalizer at
    teardown is what is skipped."""
    site = tmp_path / "site"
    site.mkdir()
    marker = tmp_path / "atexit-ran"
    (site / "sitecustomize.py").write_text(
        "import atexit, pathlib\n"
        f"atexit.register(pathlib.Path({str(marker)!r}).write_text, 'yes')\n")
    env = {**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{ROOT}"}
    arm = str(ROOT / "samples" / "arm.glb")
    ok = subprocess.run([sys.executable, "-m", "dwskin", "inspect", arm, "--json"], env=env, capture_output=True,
                        text=True, timeout=120)
    assert ok.returncode == 0 and json.loads(ok.stdout)["nodes"] == 4  # the whole JSON, flushed
    assert marker.read_text() == "yes"
    marker.unlink()
    bad = subprocess.run([sys.executable, "-m", "dwskin", "bake", arm, "--clip", "nope", "-o", str(tmp_path / "b")],
                         env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and bad.stderr.startswith("dwskin: error: unknown clip 'nope'")
    assert marker.read_text() == "yes"
    usage = subprocess.run([sys.executable, "-m", "dwskin", "bake", "--fps", "-1", arm], env=env,
                           capture_output=True, text=True, timeout=120)
    assert usage.returncode == 2


def test_a_batch_parent_reads_its_inputs_references_without_numpy():
    """Before a batch's workers start, the parent checks what each input reads (its JSON alone):
    that loads neither numpy nor the glTF reader and writers (0.19 s of a batch's start before)."""
    arm = str(ROOT / "samples" / "arm.glb")
    code = ("import sys\nfrom dwskin.atomic import protected_files\n"
            f"assert protected_files([{arm!r}])\n"
            "print(sorted(m for m in ('numpy', 'dwskin.gltf.read', 'dwskin.gltf.write', 'dwskin.gltf.copy') "
            "if m in sys.modules))")
    out = _run(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_batch_workers_of_the_console_script_do_not_import_the_cli(tmp_path):
    """``dwskin bake A B --jobs 2`` from the console script: the workers import the task's
    modules, not the script again (multiprocessing's spawn ran it as ``__mp_main__`` in every
    worker: click and the whole CLI, 25–40 ms of each worker's start). Counted from each
    process's own import report: only the parent imports ``dwskin.cli.main``."""
    script = Path(sys.executable).with_name("dwskin")
    if not (script.is_file() and os.access(script, os.X_OK)):
        pytest.skip(f"no dwskin console script beside {sys.executable} (the package is not installed)")
    arm = ROOT / "samples" / "arm.glb"
    inputs = []
    for name in ("a.glb", "b.glb", "c.glb"):
        (tmp_path / name).write_bytes(arm.read_bytes())
        inputs.append(name)
    proc = subprocess.run([str(script), "bake", *inputs, "--clip", "twist90", "--fps", "5", "--duration", "0.4",
                           "--method", "lbs", "--outputs", "positions", "--jobs", "2", "-o", "out", "--quiet"],
                          cwd=tmp_path, env={**os.environ, "PYTHONPROFILEIMPORTTIME": "1"}, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.bake", "b.bake", "c.bake"]
    report = proc.stderr.splitlines()
    # every process reports its own imports: the parent, the resource tracker and two workers
    assert sum(line.rstrip().endswith("| dwskin.bake") for line in report) == 2
    assert sum(line.rstrip().endswith("| dwskin.cli.main") for line in report) == 1


def test_the_console_script_is_hidden_from_spawn_only_while_a_worker_starts(monkeypatch):
    import types

    from dwskin.batch import _console_script_hidden

    for path, hidden in (("/opt/venv/bin/dwskin", True), ("/home/me/tool.py", False)):
        main = types.ModuleType("__main__")
        main.__file__, main.__spec__ = path, None
        monkeypatch.setitem(sys.modules, "__main__", main)
        with _console_script_hidden():
            assert hasattr(main, "__file__") is not hidden
        assert main.__file__ == path
    # a module run with -m (a spec) is left as it is: spawn skips a __main__ module itself
    main = types.ModuleType("__main__")
    main.__file__, main.__spec__ = "/x/dwskin", types.SimpleNamespace(name="dwskin.__main__")
    monkeypatch.setitem(sys.modules, "__main__", main)
    with _console_script_hidden():
        assert main.__file__ == "/x/dwskin"
