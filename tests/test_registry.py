"""The registry of methods (:mod:`dwskin.methods`) is the one definition of what a method is (issue 14).

Independent truths: SPEC §2 names five methods, three of which read the rotation weights and
promise to equal ``lbs`` in bends; in the first frame of a procedural clip every joint is at its
rest transform, which for the arm sample is the bind pose, so every joint matrix is
``G_j · IBM_j = I`` and every method (glTF §3.7.3 for LBS, the identity dual quaternion for DQS,
θ = 0 for dw-twist, the original weights at rest for dw and dw-blend) leaves each vertex where the
file has it; bend fidelity is reported for a method exactly when its record says so.
"""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin import methods
from dwskin.bake import bake, bake_positions
from dwskin.cli.main import cli
from dwskin.deform import skin_function, skin_lbs
from dwskin.errors import OptionError
from dwskin.gltf import load_asset

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
SPEC_METHODS = ("lbs", "dw", "dw-blend", "dw-twist", "dqs")


def test_the_registry_holds_the_spec_methods():
    assert methods.NAMES == SPEC_METHODS
    assert [m for m in methods.NAMES if methods.METHODS[m].uses_rotation_weights] == ["dw", "dw-blend", "dw-twist"]
    assert [m for m in methods.NAMES if methods.METHODS[m].bend_fidelity] == ["dw", "dw-blend", "dw-twist"]
    assert methods.uses_rotation_weights(["lbs", "dqs"]) is False
    assert methods.uses_rotation_weights(["dqs", "dw-twist"]) is True
    for name, record in methods.METHODS.items():
        assert record.name == name and record.summary and record.weights in ("original", "both")


def test_every_method_resolves_to_a_skinning_function():
    for name in methods.NAMES:
        skin = skin_function(name)
        module, function = methods.METHODS[name].skin.split(":")
        assert skin.__module__ == module and skin.__name__ == function
        assert inspect.signature(skin) == inspect.signature(skin_lbs), name
        assert skin_function(name) is skin  # resolved once
    with pytest.raises(OptionError, match="unknown method nope"):
        skin_function("nope")


def test_parse_methods_orders_and_refuses():
    assert methods.parse_methods("dqs, lbs,dw") == ["lbs", "dw", "dqs"]
    assert methods.parse_methods(["dw-twist", "dw-blend"]) == ["dw-blend", "dw-twist"]
    with pytest.raises(OptionError) as err:
        methods.parse_methods("lbs,foo")
    assert err.value.message == "unknown method foo" and err.value.hint == "methods: " + ", ".join(SPEC_METHODS)
    with pytest.raises(OptionError, match="unknown method \\(none\\)"):
        methods.parse_methods(" , ")


def test_the_registry_loads_without_numpy():
    code = "import sys, dwskin.methods; sys.exit('numpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


@pytest.mark.parametrize("command, option", [("bake", "--method"), ("compare", "--methods")])
def test_every_method_is_listed_in_the_help(command, option):
    result = CliRunner().invoke(cli, [command, "--help"], prog_name="dwskin", terminal_width=1000)
    assert result.exit_code == 0, result.output
    line = next(line for line in result.output.splitlines() if line.strip().startswith(option + " "))
    words = set(re.findall(r"[a-z][\w-]*", line))
    assert set(methods.NAMES) <= words, line


def test_every_method_skins_the_rest_pose_to_the_rest_mesh():
    rest = load_asset(ARM).primitives[0].positions
    for name in methods.NAMES:
        positions = bake_positions(ARM, "twist90", name, fps=4)
        assert positions.shape == (9, len(rest), 3) and positions.dtype == np.float32  # 2 s at 4 fps
        assert np.isfinite(positions).all(), name
        np.testing.assert_allclose(positions[0], rest, atol=1e-5, err_msg=name)
        # the twist moves the forearm under every method
        assert np.abs(positions[-1] - rest).max() > 0.1, name


@pytest.fixture
def plain_dw(monkeypatch):
    """A method that skins as ``dw`` and reads both weight sets, but makes no bend-fidelity promise."""
    record = methods.Method("dw-plain", "dw without the bend-fidelity promise", weights="both",
                            bend_fidelity=False, skin="dwskin.deform:skin_dw")
    monkeypatch.setitem(methods.METHODS, record.name, record)
    monkeypatch.setattr(methods, "NAMES", methods.NAMES + (record.name,))
    yield record
    skin_function.cache_clear()


def test_bend_fidelity_follows_the_record(plain_dw, tmp_path):
    manifest = bake(ARM, "bend135", ["lbs", "dw", plain_dw.name], fps=10, outdir=tmp_path / "b",
                    outputs=["positions"])
    metrics = manifest["metrics"]
    assert metrics["dw"]["bend_fidelity"]["max"] == 0.0  # the paper's promise, measured
    assert metrics["dw"]["bend_fidelity"]["bend_frames"] > 0
    assert "bend_fidelity" not in metrics[plain_dw.name]  # no promise: not reported (never a silent 0.0)
    assert "bend_fidelity" not in metrics["lbs"]
    # the record's skinning function is what skins it: dw's numbers
    np.testing.assert_array_equal(np.load(tmp_path / "b" / plain_dw.name / "positions.npy"),
                                  np.load(tmp_path / "b" / "dw" / "positions.npy"))
