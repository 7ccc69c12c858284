"""End to end on mutants: ``weights``, ``bake --outputs positions`` and ``compare`` either finish
with finite output or fail with one line naming the input, and touch nothing else.

Mutants: the structure edits and degenerate numbers of tests/fuzz_strategies.py and the JSON
and BIN mutations of tests/test_mutation.py, on samples/arm.glb and the small Khronos assets.

* In-process (most examples, fast): :func:`dwskin.annotate.write_rotation_weights` and
  :func:`dwskin.bake.bake` on every mutant that loads. Property: each returns — the weights
  copy loads again, every ``positions.npy`` is finite with one row per manifest frame, every
  manifest metric is finite or null beside a reason — or raises a DwskinError whose one line
  names the input; within 20 s and under a 2 GiB address-space cap; nothing is created
  outside the output path (a failure leaves nothing), and the input's bytes are unchanged.
* Through the CLI (a few named mutants, in subprocesses with a timeout, because a hang or a
  crash there must fail one test and not kill the suite): exit 0 with finite output, or exit 1
  with exactly one stderr line naming the input, no "Traceback", no "internal error".
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dwskin.errors import DwskinError
from dwskin.gltf import load_asset

from tests import fuzz_strategies as fs
from tests.test_mutation import flipped_bytes, json_edited

pytestmark = [pytest.mark.skipif(not fs.ARM.is_file(), reason="samples/arm.glb is missing"),
              # why: a failing mutant's bytes are printed whole; the reproduction is what matters
              pytest.mark.filterwarnings("ignore:Generating overly large repr")]

CLIPS = ["twist90", "bend90-twist180", "anim:0"]
METHODS = "lbs,dw,dw-blend,dw-twist,dqs"


@pytest.fixture(scope="module")
def sites(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("e2e")


def _site(parent: Path, data: bytes, name: str = "m.glb") -> tuple[Path, Path, Path]:
    """(site, input, out): a fresh folder holding ``in/NAME`` and an empty ``out/``."""
    site = Path(tempfile.mkdtemp(dir=parent))
    (site / "in").mkdir()
    (site / "out").mkdir()
    path = site / "in" / name
    path.write_bytes(data)
    return site, path, site / "out"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_positions(outdir: Path, manifest: dict) -> None:
    """Every METHOD/positions.npy of a bake: finite, (frames, vertices, 3), frames as listed."""
    for method in manifest["methods"]:
        positions = np.load(outdir / method / "positions.npy")
        assert positions.ndim == 3 and positions.shape[2] == 3, positions.shape
        assert positions.shape[0] == len(manifest["frames"]), (positions.shape, len(manifest["frames"]))
        bad = ~np.isfinite(positions)
        assert not bad.any(), f"{method}/positions.npy: {int(bad.sum())} non-finite values"


def assert_only_outputs(before: dict, after: dict, made: dict[str, bool]) -> None:
    """New entries lie under the outputs that succeeded (``made``: output -> succeeded) only."""
    new = sorted(set(after) - set(before))
    allowed = [out for out, ok in made.items() if ok]
    stray = [n for n in new if not any(n == out or n.startswith(out + "/") for out in allowed)]
    assert not stray, f"created outside the output (or left by a failure): {stray}"
    gone = sorted(set(before) - set(after))
    assert not gone, f"removed: {gone}"


def assert_no_numpy_warnings(caught: list) -> None:
    """A RuntimeWarning (numpy's invalid value, divide by zero) reaches the user's stderr as
    extra lines beside the one error line; the work must check its numbers instead."""
    runtime = [f"{w.filename}:{w.lineno}: {w.message}" for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not runtime, f"numpy warnings on stderr: {runtime[:3]}"


mutants = st.one_of(
    st.builds(lambda edits: fs.apply_edits(edits)[0], fs.structure_edits(big=False)),
    json_edited(),
    flipped_bytes("bin"),
)


def end_to_end(sites: Path, data: bytes, clip: str) -> None:
    """The in-process property (module docstring) for one mutant and clip."""
    from dwskin.annotate import write_rotation_weights
    from dwskin.bake import bake

    site, path, out = _site(sites, data)
    try:
        try:
            with fs.capped(fs.Caps(seconds=5), "load_asset"):
                load_asset(path)
        except DwskinError:
            return  # the loader's own property is tests/test_mutation.py's
        before, digest = fs.files_under(site), _sha(path)
        made = {}
        with fs.capped(fs.Caps(seconds=20), f"weights and bake --clip {clip}"), \
                warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                write_rotation_weights(path, out / "m.dw.glb")
                made["out/m.dw.glb"] = True
            except DwskinError as exc:
                fs.assert_one_line(exc.line(), path)
                made["out/m.dw.glb"] = False
            if made["out/m.dw.glb"]:
                load_asset(out / "m.dw.glb")  # the copy of a loadable input loads
            try:
                manifest = bake(path, clip, METHODS, fps=5.0, duration=1.0, outdir=out / "m.bake",
                                outputs="positions")
                made["out/m.bake"] = True
            except DwskinError as exc:
                fs.assert_one_line(exc.line(), path)
                made["out/m.bake"] = False
        assert_no_numpy_warnings(caught)
        if made["out/m.bake"]:
            check_positions(out / "m.bake", manifest)
            on_disk = json.loads((out / "m.bake" / "manifest.json").read_text())
            fs.finite_metrics(on_disk["metrics"])
        assert_only_outputs(before, fs.files_under(site), made)
        assert _sha(path) == digest, "the input's bytes changed"
    finally:
        shutil.rmtree(site, ignore_errors=True)


@fs.fuzz_settings(20)
@given(data=mutants, clip=st.sampled_from(CLIPS))
@fs.budgeted
def test_library_end_to_end(sites, data, clip):
    end_to_end(sites, data, clip)


@pytest.mark.parametrize("kind", fs.NUMBER_KINDS)
def test_numbers_end_to_end(sites, kind):
    """Each degenerate number of issue 12, through weights and a procedural twist (zero
    quaternion keys are test_zero_quaternion_is_named's)."""
    end_to_end(sites, fs.apply_edits([("numbers", kind)])[0], "twist90")


# --------------------------------------------------------------------------- the CLI, in subprocesses

FAST = ["--clip", "twist90", "--fps", "5", "--duration", "1"]


def _command(command: str, path: Path, out: Path) -> tuple[list, str]:
    """The command line and its output's name under ``out``."""
    if command == "weights":
        return ["weights", path, "-o", out / "m.dw.glb", "-q"], "m.dw.glb"
    if command == "bake":
        return ["bake", path, *FAST, "--method", "lbs,dw,dw-twist,dqs", "--outputs", "positions",
                "-o", out / "m.bake", "-q"], "m.bake"
    return ["compare", path, *FAST, "--methods", "lbs,dw-twist", "--frames", "first,last", "--size", "64",
            "-o", out / "m.png", "-q"], "m.png"


CLI_CASES = [
    ("numbers_zero_scale", "bake"),
    ("numbers_singular_matrix", "weights"),
    ("numbers_nan_normals", "bake"),
    ("numbers_tiny_mesh", "bake"),
    ("numbers_coincident_joints", "compare"),
    ("chain_600_joints", "inspect"),
]
CLI_EDITS = {f"numbers_{k}": [("numbers", k)] for k in fs.NUMBER_KINDS}
CLI_EDITS["chain_600_joints"] = [("deep_chain", 600, True)]


@pytest.mark.parametrize("name,command", CLI_CASES, ids=[f"{c}-{n}" for n, c in CLI_CASES])
def test_cli_end_to_end(sites, name, command):
    data, _, _ = fs.apply_edits(CLI_EDITS[name])
    site, path, out = _site(sites, data)
    try:
        before, digest = fs.files_under(site), _sha(path)
        if command == "inspect":
            args, output = ["inspect", path], None
        else:
            args, output = _command(command, path, out)
        ran = fs.run_cli(args, cwd=site, timeout=60, env={"DWSKIN_MAX_MEMORY": "1GiB"})
        outcome = fs.assert_cli_outcome(ran, path)
        ok = outcome == "ok"
        if ok and command == "bake":
            manifest = json.loads((out / output / "manifest.json").read_text())
            check_positions(out / output, manifest)
            fs.finite_metrics(manifest["metrics"])
        elif ok and command == "weights":
            load_asset(out / output)
        elif ok and command == "compare":
            assert (out / output).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        made = {f"out/{output}": ok} if output else {}
        assert_only_outputs(before, fs.files_under(site), made)
        assert _sha(path) == digest, "the input's bytes changed"
    finally:
        shutil.rmtree(site, ignore_errors=True)


# --------------------------------------------------------------------------- numbers named by issue 12


def _bake_or_line(path: Path, out: Path, clip: str) -> dict | None:
    """The manifest of a small bake of ``path``, or None after checking its one error line."""
    from dwskin.bake import bake

    try:
        with fs.capped(fs.Caps(seconds=20), f"bake --clip {clip}"):
            load_asset(path)
            return bake(path, clip, METHODS, fps=5.0, duration=1.0, outdir=out, outputs="positions")
    except DwskinError as exc:
        fs.assert_one_line(exc.line(), path)
        return None


@pytest.mark.parametrize("kind,clip", [("zero_quaternion_node", "twist90"), ("zero_quaternion_key", "anim:0")])
def test_zero_quaternion_is_named(sites, kind, clip):
    """A zero quaternion has no rotation: it is refused with one line, not used as identity."""
    data, _, _ = fs.apply_edits([("numbers", kind)])
    site, path, out = _site(sites, data)
    try:
        assert _bake_or_line(path, out / "m.bake", clip) is None, f"{kind}: baked as if it were the identity"
    finally:
        shutil.rmtree(site, ignore_errors=True)


def test_zero_volume_mesh_has_no_volume_ratio(sites):
    """A mesh with every vertex at one point has no volume: its ratio is null with a reason
    (or the bake is refused), never 1.0."""
    data, _, _ = fs.apply_edits([("numbers", "tiny_mesh")])
    site, path, out = _site(sites, data)
    try:
        manifest = _bake_or_line(path, out / "m.bake", "twist90")
        if manifest is not None:
            on_disk = json.loads((out / "m.bake" / "manifest.json").read_text())
            for method, metrics in on_disk["metrics"].items():
                ratio = metrics["volume_ratio"]
                assert ratio.get("min") is None and ratio.get("max") is None, f"{method}: volume ratio {ratio}"
            fs.finite_metrics(on_disk["metrics"])
    finally:
        shutil.rmtree(site, ignore_errors=True)


@pytest.mark.parametrize("command", ["weights", "bake-frames"])
def test_cli_secret_image(tmp_path, command):
    """A texture image symlinked to a file outside the folder: the outputs that embed the
    input's textures, and stderr, never hold the file's marker, and nothing reads it."""
    case = fs.write_uri_case(tmp_path, "symlink", "image")
    try:
        if command == "bake-frames":
            args = ["bake", case.path, *FAST, "--method", "lbs", "--outputs", "frames,baked",
                    "-o", case.out / "m.bake", "-q"]
        else:
            args, _ = _command(command, case.path, case.out)
        ran = fs.run_cli(args, cwd=tmp_path, timeout=60)
        fs.assert_cli_outcome(ran, case.path, case.secret)
        assert case.secret.reads() == 0, "the secret outside the folder was read"
        leaks = fs.leaks_in_tree(case.secret, case.out)
        assert not leaks, f"the secret's marker is in {leaks}"
    finally:
        case.secret.close()


@pytest.mark.parametrize("option", [["--fps", "1e9"], ["--keys", str(2**63 - 1)], ["--duration", "1e9"]],
                         ids=["fps-1e9", "keys-2^63-1", "duration-1e9"])
def test_cli_huge_clip_options(tmp_path, option):
    """A clip too big to sample is refused in seconds, under the cap, with one line (exit 1, or
    2 for a value click itself rejects), never OOM-killed or an internal error."""
    (tmp_path / "out").mkdir()
    args = ["bake", fs.ARM, "--clip", "twist90", *option, "--method", "lbs", "--outputs", "positions",
            "-o", tmp_path / "out" / "m.bake", "-q"]
    ran = fs.run_cli(args, cwd=tmp_path, timeout=60, env={"DWSKIN_MAX_MEMORY": "1GiB"})
    text = f"{option}: exit {ran.returncode}, stderr {ran.stderr[-500:]!r}"
    assert ran.returncode in (1, 2), text
    assert "Traceback" not in ran.stderr and "internal error" not in ran.stderr, text
    assert len(ran.stderr.strip().splitlines()) == 1 or ran.returncode == 2, text
    assert not any((tmp_path / "out").iterdir()), "a refused bake left files in the output's folder"
