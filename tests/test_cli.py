"""The command line as a pipeline sees it: exit codes, one-line errors, --json against the
documented schema (docs/cli-json.md), --quiet, --version, completion, and byte-identical reruns.

Truths: SPEC §3 (exit codes 0/1/2, no traceback without --debug), the examples in
docs/cli-json.md (parsed here, so the document and the program cannot drift apart), the
samples' sizes from samples/README.md (arm: 3,986 vertices), and frame counts from SPEC §3's
sampling rule (k = 0 … ⌊duration·fps⌋).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import dwskin
from dwskin.cli.main import cli

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
DOC = ROOT / "docs" / "cli-json.md"
DWSKIN = Path(sys.executable).parent / "dwskin"
FAST_CLIP = ["--clip", "twist90", "--fps", "10"]
ARM_VERTICES = 3986
FRAMES = 21  # twist90 lasts 2 s: k = 0 … ⌊2 · 10⌋


def run(args: list[str]):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def assert_one_error_line(result, path=None) -> str:
    assert result.exit_code == 1, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dwskin: error: "), result.stderr
    if path is not None:
        assert str(path) in lines[0]
    return lines[0]


def command_lines(out: Path) -> dict[str, list]:
    """One fast, successful command line per command, writing under ``out``."""
    return {
        "inspect": ["inspect", ARM],
        "weights": ["weights", ARM, "-o", out / "arm.dw.glb"],
        "bake": ["bake", ARM, *FAST_CLIP, "--method", "lbs,dw", "--outputs", "positions", "-o", out / "arm.bake"],
        "compare": ["compare", ARM, *FAST_CLIP, "--frames", "first,last", "--size", "64", "-o", out / "arm.png"],
    }


# --------------------------------------------------------------------------- the documented schema


def documented_examples() -> dict[str, object]:
    """``### NAME`` followed by a ```json block in docs/cli-json.md → the parsed example."""
    text = DOC.read_text()
    found = re.findall(r"^### (\w+)\n.*?```json\n(.*?)```", text, flags=re.S | re.M)
    return {name: json.loads(block.replace("…", "")) for name, block in found}


def assert_shape(actual, example, where: str = "$") -> None:
    """``actual`` has the form of the documented ``example`` (see docs/cli-json.md, Schemas).

    Every key of the example is required unless it ends in ``?``; a key ``<…>`` stands for every
    key of ``actual``; a list's first example element is the form of every element; ``null``
    in the example (or in ``actual``) stands for any value.
    """
    if example is None or actual is None:
        return
    if isinstance(example, dict):
        assert isinstance(actual, dict), f"{where}: expected an object, got {actual!r}"
        wild = [k for k in example if k.startswith("<")]
        if wild:
            for k, v in actual.items():
                assert_shape(v, example[wild[0]], f"{where}.{k}")
            return
        for key, form in example.items():
            name = key.rstrip("?")
            if key.endswith("?") and name not in actual:
                continue
            assert name in actual, f"{where}: required key {name!r} missing (has {sorted(actual)})"
            assert_shape(actual[name], form, f"{where}.{name}")
    elif isinstance(example, list):
        assert isinstance(actual, list), f"{where}: expected a list, got {actual!r}"
        if example:
            for i, item in enumerate(actual):
                assert_shape(item, example[0], f"{where}[{i}]")
    elif isinstance(example, bool):
        assert isinstance(actual, bool), f"{where}: expected true/false, got {actual!r}"
    elif isinstance(example, (int, float)):
        assert isinstance(actual, (int, float)) and not isinstance(actual, bool), f"{where}: {actual!r}"
    else:
        assert isinstance(actual, str), f"{where}: expected a string, got {actual!r}"


def test_the_document_has_an_example_per_command():
    assert set(documented_examples()) >= {"batch", "inspect", "weights", "bake", "compare"}


def test_shape_checker_rejects_a_missing_key_and_a_wrong_type():
    example = {"a": 1, "b?": "x", "m": {"<k>": [1.0]}}
    assert_shape({"a": 2, "m": {"lbs": [0.5, None]}}, example)
    with pytest.raises(AssertionError, match="'a' missing"):
        assert_shape({"m": {}}, example)
    with pytest.raises(AssertionError):
        assert_shape({"a": 1, "m": {"lbs": ["no"]}}, example)


@pytest.mark.parametrize("command", ["inspect", "weights", "bake", "compare"])
def test_json_follows_the_documented_schema(tmp_path, command):
    result = run(command_lines(tmp_path)[command] + ["--json"])
    assert result.exit_code == 0, (result.stderr, result.exception)
    data = json.loads(result.stdout)  # stdout holds the JSON document and nothing else
    assert_shape(data, documented_examples()[command])
    if command == "bake":
        assert data["frames"] == FRAMES and data["methods"] == ["lbs", "dw"]
        assert set(data["metrics"]) == {"lbs", "dw"} and "bend_fidelity" in data["metrics"]["dw"]
        assert np.load(tmp_path / "arm.bake" / "lbs" / "positions.npy").shape == (FRAMES, ARM_VERTICES, 3)
    if command == "compare":
        assert data["frames"] == [0, FRAMES - 1]
        assert set(data["collapse"]) == {"lbs", "dw", "dw-twist"}
    if command == "inspect":
        assert sum(p["vertices"] for p in data["primitives"]) == ARM_VERTICES


def test_batch_json_follows_the_documented_schema(tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_text("this is not a glb\n")
    result = run(["weights", ARM, bad, "-o", tmp_path / "out", "--json"])
    assert result.exit_code == 1
    data = json.loads(result.stdout)
    examples = documented_examples()
    assert_shape(data, examples["batch"])
    assert (data["ok"], data["failed"]) == (1, 1)
    for outcome in data["results"]:
        if outcome["ok"]:
            assert outcome["error"] is None
            assert_shape(outcome["result"], examples["weights"])
        else:
            assert outcome["result"] is None and str(bad) in outcome["error"]


# --------------------------------------------------------------------------- exit codes and messages


def test_version():
    result = run(["--version"])
    assert result.exit_code == 0 and dwskin.__version__ in result.stdout
    out = subprocess.run([DWSKIN, "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"dwskin, version {dwskin.__version__}"


@pytest.mark.parametrize("command", [None, "inspect", "weights", "bake", "compare"])
def test_help_shows_an_example(command):
    result = run(([command] if command else []) + ["--help"])
    assert result.exit_code == 0
    assert "Example" in result.stdout
    example_lines = [line for line in result.stdout.splitlines() if line.strip().startswith("dwskin ")]
    assert example_lines and all(command is None or f"dwskin {command}" in line for line in example_lines)


@pytest.mark.parametrize("args", [
    ["bake", ARM],                                   # --clip is required
    ["weights"],                                     # no input
    ["weights", ARM, "--nosuch"],                    # unknown option
    ["weights", ARM, "--jobs", "0"],                 # out of range
    ["compare", ARM, "--clip", "twist90", "--view", "upside-down"],
    ["frobnicate"],                                  # unknown command
])
def test_usage_error_exits_2(args):
    result = run(args)
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert "Traceback" not in result.output
    # one line, like the errors of status 1: the command, what is wrong, where the help is
    command = "dwskin" if args[0] == "frobnicate" else f"dwskin {args[0]}"
    assert result.stdout == "" and result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith(f"{command}: error: ") and f"(see '{command} --help')" in result.stderr


@pytest.mark.parametrize("command", ["inspect", "weights", "bake", "compare"])
def test_missing_file_is_one_line_and_exit_1(tmp_path, command):
    missing = tmp_path / "nosuch.glb"
    args = [a if a != ARM else missing for a in command_lines(tmp_path / "out")[command]]
    (tmp_path / "out").mkdir()
    line = assert_one_error_line(run(args), missing)
    assert result_has_no_outputs(tmp_path / "out")
    assert line.count("\n") == 0


def result_has_no_outputs(folder: Path) -> bool:
    return not any(folder.iterdir())


def test_real_process_has_no_traceback_unless_debug(tmp_path):
    missing = tmp_path / "nosuch.glb"
    plain = subprocess.run([DWSKIN, "weights", missing, "-o", tmp_path / "x.glb"], capture_output=True, text=True,
                           timeout=120)
    assert plain.returncode == 1 and plain.stdout == ""
    assert plain.stderr.count("\n") == 1 and plain.stderr.startswith(f"dwskin: error: {missing}")
    debug = subprocess.run([DWSKIN, "--debug", "weights", missing, "-o", tmp_path / "x.glb"], capture_output=True,
                           text=True, timeout=120)
    assert debug.returncode != 0 and "Traceback" in debug.stderr


def test_a_folder_as_the_output_of_one_input_is_a_usage_error(tmp_path):
    result = run(["weights", ARM, "-o", tmp_path])
    assert result.exit_code == 2 and "folder" in result.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["weights", "rig"])
@pytest.mark.parametrize("name", ["out.gltf", "OUT.GLTF"])
def test_a_gltf_name_for_a_glb_output_is_a_usage_error(tmp_path, command, name):
    # the bytes are GLB: a .gltf name would have every other tool parse them as JSON
    result = run([command, ARM, "-o", tmp_path / name])
    assert result.exit_code == 2 and ".glb" in result.stderr and len(result.stderr.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
    # any other name is the user's choice; the file holds GLB (magic "glTF", version 2)
    assert run([command, ARM, "-o", tmp_path / "out.model", "--quiet"]).exit_code == 0
    assert (tmp_path / "out.model").read_bytes()[:8] == b"glTF\x02\x00\x00\x00"


# --------------------------------------------------------------------------- quiet, progress, completion


@pytest.mark.parametrize("command", ["inspect", "weights", "bake", "compare"])
def test_quiet_prints_nothing_on_success(tmp_path, command):
    result = run(command_lines(tmp_path)[command] + ["--quiet"])
    assert result.exit_code == 0, (result.stderr, result.exception)
    assert result.stderr == "" and result.stdout == ""
    assert command == "inspect" or any(tmp_path.iterdir())


def test_no_progress_bar_when_stderr_is_not_a_terminal(tmp_path):
    result = run(command_lines(tmp_path)["bake"])
    assert result.exit_code == 0
    # the report, and no bar: a click bar redraws with carriage returns and shows a percentage
    assert "\r" not in result.stderr and "%" not in result.stderr
    assert result.stderr.startswith(f"baked {FRAMES} frames of twist90")


def test_shell_completion_script_and_clip_names():
    env = {**os.environ, "_DWSKIN_COMPLETE": "bash_source"}
    script = subprocess.run([DWSKIN], env=env, capture_output=True, text=True, timeout=60)
    assert script.returncode == 0
    assert "_dwskin_completion()" in script.stdout and "complete -o nosort -F _dwskin_completion dwskin" in script.stdout
    env = {**os.environ, "_DWSKIN_COMPLETE": "bash_complete", "COMP_WORDS": "dwskin bake arm.glb --clip twist1",
           "COMP_CWORD": "4"}
    words = subprocess.run([DWSKIN], env=env, capture_output=True, text=True, timeout=60)
    assert words.stdout.split() == ["plain,twist150", "plain,twist180"]


# --------------------------------------------------------------------------- byte-identical reruns


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


RERUN = {
    "weights": lambda out: ["weights", ARM, "-o", out / "arm.dw.glb"],
    "bake": lambda out: ["bake", ARM, *FAST_CLIP, "--method", "lbs,dw", "--outputs", "frames,baked,positions",
                         "-o", out / "arm.bake"],
    "compare": lambda out: ["compare", ARM, *FAST_CLIP, "--size", "96", "-o", out / "arm.png"],
}


@pytest.mark.parametrize("command", sorted(RERUN))
def test_two_runs_write_byte_identical_files(tmp_path, command):
    out = tmp_path / "out"
    out.mkdir()
    first = run(RERUN[command](out))
    assert first.exit_code == 0, (first.stderr, first.exception)
    before = snapshot(out)
    assert before
    again = run(RERUN[command](out) + ["--force"])
    assert again.exit_code == 0, (again.stderr, again.exception)
    after = snapshot(out)
    assert sorted(after) == sorted(before)
    differ = [name for name in before if before[name] != after[name]]
    assert differ == [], f"changed between two runs: {differ}"
    if command == "bake":
        assert sum(name.endswith(".glb") and "/frames/" in name for name in before) == 2 * FRAMES


def test_two_runs_print_the_same_json(tmp_path):
    for command in ("inspect", "bake"):
        args = command_lines(tmp_path)[command] + ["--json", "--force"] * (command != "inspect")
        first, again = run(args), run(args)
        assert first.exit_code == again.exit_code == 0
        assert first.stdout == again.stdout


def test_a_bake_elsewhere_differs_only_in_the_manifest_outdir(tmp_path):
    """The manifest records its output folder; every other byte is the same."""
    runs = {}
    for name in ("one", "two"):
        out = tmp_path / name
        out.mkdir()
        assert run(RERUN["bake"](out)).exit_code == 0
        runs[name] = snapshot(out / "arm.bake")
    assert sorted(runs["one"]) == sorted(runs["two"])
    for file in runs["one"]:
        if file == "manifest.json":
            a, b = (json.loads(runs[n][file]) for n in ("one", "two"))
            assert a.pop("outdir") != b.pop("outdir")
            assert a == b
        else:
            assert runs["one"][file] == runs["two"][file], file
