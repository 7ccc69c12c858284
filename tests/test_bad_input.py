"""Bad input gives one clean line, exit status 1 and no output — in the loader and at the CLI.

The corpus (tests/make_corpus.py) is generated into a temporary folder once per session:
each file is one exact corruption of samples/arm.glb, named for its problem, with the phrase
its error line must contain. The loader must raise InputError (no other exception type)
whose ``.line()`` names the file and says what is wrong. Each CLI command must exit with
status 1, print exactly one line ``dwskin: error: FILE: …`` on stderr, no traceback (unless
``--debug``), nothing on stdout, create no output, and leave the input's bytes unchanged.
The CLI tests skip only while a command's module does not exist yet.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dwskin.errors import InputError
from dwskin.gltf import load_asset

from tests import make_corpus

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
CASES = list(make_corpus.CASES)
ARM_CLIPS = ("twist90", "twist150", "twist180", "bend45", "bend90", "bend135", "bend90-twist180", "wave")
ARM_JOINTS = ("UpperArm", "ForeArm", "Hand")


@pytest.fixture(scope="session")
def corpus(tmp_path_factory) -> dict[str, tuple[Path, str]]:
    return make_corpus.build_corpus(tmp_path_factory.mktemp("corpus"))


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --------------------------------------------------------------------------- the corpus itself


def test_corpus_script_runs_standalone(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "tests" / "make_corpus.py"), str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    written = [line.split("\t")[0] for line in out.stdout.splitlines()]
    assert [Path(p).name for p in written] == CASES
    assert all(Path(p).is_file() for p in written)


def test_corpus_is_small_and_each_case_is_a_single_edit(corpus):
    """The GLB cases keep the base's size (±header/padding) except the deliberate cuts."""
    base = ARM.stat().st_size
    total = sum(p.stat().st_size for p, _ in corpus.values())
    assert total < 40 * base
    doc, blob = make_corpus.split_glb(ARM.read_bytes())
    # the BIN-patching cases change only a few bytes of the binary chunk
    for name in ("weights_zero.glb", "weights_nan.glb", "positions_nan.glb", "keyframe_nan.glb",
                 "index_past_vertices.glb", "joint_index_out_of_range.glb", "weights_negative.glb"):
        _, patched = make_corpus.split_glb(corpus[name][0].read_bytes())
        assert len(patched) == len(blob)
        changed = sum(a != b for a, b in zip(patched, blob))
        assert 0 < changed <= 16, (name, changed)


# --------------------------------------------------------------------------- the loader


@pytest.mark.parametrize("name", CASES)
def test_loader_raises_one_clean_line(corpus, name):
    path, expected = corpus[name]
    with make_corpus.memory_cap():
        try:
            asset = load_asset(path)
        except InputError as exc:
            error = exc
        else:
            pytest.fail(f"{name} loaded without error ({len(asset.primitives)} primitives); "
                        f"expected an InputError saying {expected!r}")
    line = error.line()
    assert "\n" not in line and "\r" not in line
    assert line.startswith(f"{path}: "), line
    assert_says(line[len(f"{path}: "):], expected, name)


def assert_says(message: str, expected: str, name: str) -> None:
    """``message`` (the line after the file name) names the problem: ``expected``, loosely."""
    assert expected.lower() in message.lower(), f"{name}: {expected!r} not in {message!r}"
    # a recognised problem, not the catch-all wrapper around an unexpected exception
    assert "cannot be read as a glTF 2.0 asset" not in message, message


@pytest.mark.parametrize("name", ["truncated.glb", "not_gltf.txt", "missing_bin.gltf"])
def test_loader_leaves_the_input_unchanged(corpus, name):
    path, _ = corpus[name]
    before = sha256(path)
    with pytest.raises(InputError):
        load_asset(path)
    assert sha256(path) == before


# --------------------------------------------------------------------------- the CLI


def command_available(name: str) -> bool:
    """True once ``dwskin.cli.main.COMMANDS[name]`` names a module that exists.

    A module that exists but fails to import is a bug: the import error propagates.
    """
    if importlib.util.find_spec("dwskin.cli.main") is None:
        return False
    main = importlib.import_module("dwskin.cli.main")
    target = getattr(main, "COMMANDS", {}).get(name)
    if target is None:
        return False
    module, _, attr = target.partition(":")
    if importlib.util.find_spec(module) is None:
        return False
    assert hasattr(importlib.import_module(module), attr), f"{module} has no {attr}"
    return True


def needs(command: str):
    return pytest.mark.skipif(not command_available(command),
                              reason=f"`dwskin {command}` is not written yet")


def run_cli(args: list[str]):
    from click.testing import CliRunner

    from dwskin.cli.main import cli

    with make_corpus.memory_cap(4 << 30):
        return CliRunner().invoke(cli, args, prog_name="dwskin")


def assert_one_error_line(result, path: Path | None = None) -> str:
    assert result.exit_code == 1, (result.exit_code, result.output, result.exception)
    stderr = result.stderr
    assert "Traceback" not in stderr and "Traceback" not in result.stdout
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("dwskin: error: "), lines[0]
    if path is not None:
        assert str(path) in lines[0], lines[0]
    return lines[0]


COMMAND_LINES = {
    "inspect": lambda path, out: ["inspect", str(path)],
    "bake": lambda path, out: ["bake", str(path), "--clip", "twist180", "-o", str(out)],
    "weights": lambda path, out: ["weights", str(path), "-o", str(out)],
    "compare": lambda path, out: ["compare", str(path), "--clip", "twist180", "-o", str(out)],
}
OUTPUT_NAMES = {"inspect": "unused", "bake": "bake-out", "weights": "out.glb", "compare": "sheet.png"}


@pytest.mark.parametrize("command", [
    pytest.param(c, marks=needs(c)) for c in ("inspect", "bake", "weights", "compare")])
@pytest.mark.parametrize("name", CASES)
def test_cli_bad_input_exits_1_with_one_line_and_no_output(corpus, tmp_path, command, name):
    path, expected = corpus[name]
    out = tmp_path / OUTPUT_NAMES[command]
    before, files_before = sha256(path), listing(path.parent)
    result = run_cli(COMMAND_LINES[command](path, out))
    line = assert_one_error_line(result, path)
    assert_says(line.split(f"{path}: ", 1)[-1], expected, name)
    assert result.stdout == "", "partial output on stdout"
    assert not out.exists(), f"{out} was left behind"
    assert listing(tmp_path) == [], listing(tmp_path)
    assert listing(path.parent) == files_before, "something was written next to the input"
    assert sha256(path) == before


@needs("inspect")
def test_cli_process_has_no_traceback_unless_debug(corpus):
    """The real entry point (``python -m dwskin``), not the test runner."""
    path, _ = corpus["truncated.glb"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    plain = subprocess.run([sys.executable, "-m", "dwskin", "inspect", str(path)], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=120)
    assert plain.returncode == 1, plain.stderr
    assert plain.stdout == ""
    lines = plain.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dwskin: error: ") and str(path) in lines[0], lines
    debug = subprocess.run([sys.executable, "-m", "dwskin", "--debug", "inspect", str(path)], cwd=ROOT,
                           env=env, capture_output=True, text=True, timeout=120)
    assert debug.returncode != 0
    assert "Traceback" in debug.stderr and "InputError" in debug.stderr


@needs("bake")
def test_unknown_clip_lists_the_clips_that_exist(tmp_path):
    out = tmp_path / "bake-out"
    before = sha256(ARM)
    line = assert_one_error_line(run_cli(["bake", str(ARM), "--clip", "nosuch", "-o", str(out)]))
    assert "nosuch" in line
    for clip in ARM_CLIPS:
        assert clip in line, f"{clip} missing from {line!r}"
    assert not out.exists() and sha256(ARM) == before


@pytest.mark.parametrize("command", [pytest.param(c, marks=needs(c)) for c in ("bake", "weights")])
def test_unknown_joint_lists_the_joints_that_exist(tmp_path, command):
    out = tmp_path / OUTPUT_NAMES[command]
    before = sha256(ARM)
    args = COMMAND_LINES[command](ARM, out) + ["--joint", "nosuch"]
    line = assert_one_error_line(run_cli(args))
    assert "nosuch" in line
    for joint in ARM_JOINTS:
        assert joint in line, f"{joint} missing from {line!r}"
    assert not out.exists() and sha256(ARM) == before


@needs("compare")
def test_unwritable_image_extension_says_which_can_be_written(tmp_path):
    out = tmp_path / "sheet.xyz"
    line = assert_one_error_line(run_cli(["compare", str(ARM), "--clip", "twist180", "-o", str(out)]))
    assert ".xyz" in line or "xyz" in line.lower()
    for ext in ("png", "exr", "tif", "jp"):
        assert ext in line.lower(), f"{ext} missing from {line!r}"
    assert not out.exists() and listing(tmp_path) == []


@needs("bake")
def test_existing_output_needs_force(tmp_path):
    """Spec §3: an existing output is replaced only with --force; the refusal is one line."""
    out = tmp_path / "bake-out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert_one_error_line(run_cli(["bake", str(ARM), "--clip", "twist180", "-o", str(out)]))
    assert (out / "keep.txt").read_text() == "mine"


def test_corpus_copy_has_no_stray_bin(corpus, tmp_path):
    """Sanity: the external-buffer cases really do reference the companion files they need."""
    short, _ = corpus["short_bin.gltf"]
    assert (short.parent / "short_bin.bin").is_file()
    assert not (short.parent / "missing_bin.bin").exists()
    shutil.copy(short, tmp_path / "short_bin.gltf")  # alone, the short .bin is now missing too
    with pytest.raises(InputError, match="cannot be read"):
        load_asset(tmp_path / "short_bin.gltf")
