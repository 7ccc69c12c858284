"""Big numbers in clips: refused before anything of the clip is made, in one line naming the
numbers and the option that raises the limit (issue 12, dwskin/limits.py, dwskin/estimate.py).

Truths: SPEC §3's sampling rule (frames = ⌊duration · fps⌋ + 1, so twist90's 2 s at 1e7 fps is
20,000,001 frames), the default limits of dwskin/limits.py, click's usage exit status 2.
"""

from __future__ import annotations

import json
import os
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.cli.main import cli
from dwskin.gltf_io import load_asset
from dwskin.clips import parse_clip
from dwskin.errors import LimitError
from dwskin.estimate import estimate_bake
from dwskin.limits import LIMIT_OPTIONS
from tests.gltf_builder import two_joint_strip

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
VARIABLES = [variable for _, variable, _ in LIMIT_OPTIONS.values()]


@pytest.fixture(autouse=True)
def restore_limits(monkeypatch):
    """The group options write the limits' environment variables: put them back after each test."""
    for variable in VARIABLES:
        monkeypatch.setenv(variable, "")
    yield


def run(args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def one_line(result) -> str:
    assert result.exit_code == 1, (result.exit_code, result.output, result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dwskin: error: "), result.stderr
    assert "internal error" not in lines[0] and "Traceback" not in result.output
    return lines[0]


def refused_quickly(args, tmp_path) -> str:
    """Run a bake that must be refused: one error line, no output, little memory, little time."""
    out = tmp_path / "out.bake"
    tracemalloc.start()
    start = time.perf_counter()
    try:
        result = run(["bake", ARM, *args, "--outputs", "positions", "-o", out])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    line = one_line(result)
    assert not out.exists() and not list(tmp_path.iterdir())
    assert peak < 200 * 2**20, f"{peak / 2**20:.0f} MiB traced before the refusal"  # numpy's arrays are traced
    assert time.perf_counter() - start < 20
    return line


# --------------------------------------------------------------------------- the clip options


@pytest.mark.parametrize("args, numbers, option", [
    (["--fps", "1e7"], "20,000,001 frames", "--max-frames"),
    (["--fps", "1e9"], "2,000,000,001 frames", "--max-frames"),
    (["--duration", "1e9"], "30,000,000,001 frames", "--max-frames"),
    (["--keys", "1e9"], "1,000,000,000 keyframes", "--max-keys"),
    (["--keys", str(2**63 - 1)], "9.22e+18 keyframes", "--max-keys"),
    (["--fps", "1e308", "--duration", "1e308"], "inf frames", "--max-frames"),
])
def test_huge_clips_are_refused_before_allocation(args, numbers, option, tmp_path):
    line = refused_quickly(["--clip", "twist90", *args], tmp_path)
    assert str(ARM) in line and numbers in line and option in line, line
    assert "over the limit of" in line


@pytest.mark.parametrize("option, value", [
    ("--fps", "nan"), ("--fps", "inf"), ("--fps", "0"), ("--fps", "-30"), ("--fps", "fast"),
    ("--duration", "nan"), ("--duration", "-inf"), ("--duration", "0"),
    ("--keys", "1"), ("--keys", "-5"), ("--keys", "2.5"), ("--keys", "inf"), ("--keys", "nan"),
])
def test_non_finite_or_non_positive_clip_numbers_are_usage_errors(option, value, tmp_path):
    result = run(["bake", ARM, "--clip", "twist90", option, value, "-o", tmp_path / "o.bake"])
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{option}'" in result.stderr
    assert not list(tmp_path.iterdir())


def test_keys_in_exponent_form_are_accepted(tmp_path):
    result = run(["bake", ARM, "--clip", "twist90", "--fps", "5", "--keys", "1e1", "--outputs", "positions",
                  "-o", tmp_path / "o.bake", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["parameters"]["keys"] == 10


# --------------------------------------------------------------------------- the group options


@pytest.mark.parametrize("option, value", [
    ("--max-memory", "lots"), ("--max-memory", "0"), ("--max-memory", "-1G"),
    ("--max-frames", "0"), ("--max-frames", "1.5"), ("--max-keys", "x"), ("--max-nodes", "-3"),
    ("--max-depth", "nan"),
])
def test_bad_limit_options_are_usage_errors(option, value):
    result = run([option, value, "inspect", ARM])
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{option}'" in result.stderr


def test_limit_options_set_the_environment_that_workers_inherit():
    result = run(["--max-memory", "1.5GiB", "--max-frames", "1e3", "--max-nodes", "20", "--max-keys", "500",
                  "--max-depth", "7", "inspect", "--quiet", ARM])
    assert result.exit_code == 0, result.output
    assert os.environ["DWSKIN_MAX_MEMORY"] == str(3 * 2**29)
    assert [os.environ[v] for v in VARIABLES[1:]] == ["1000", "20", "500", "7"]


def test_help_names_every_limit_and_its_default():
    text = run(["--help"]).stdout
    for option, variable, _ in LIMIT_OPTIONS.values():
        assert option in text and variable in text
    assert "100,000 frames" in text


def test_frame_limit_option_refuses_and_raising_it_allows(tmp_path):
    line = one_line(run(["--max-frames", "60", "bake", ARM, "--clip", "twist90", "--outputs", "positions",
                         "-o", tmp_path / "a.bake"]))
    assert "61 frames, over the limit of 60 frames" in line and "--max-frames" in line
    result = run(["--max-frames", "61", "bake", ARM, "--clip", "twist90", "--outputs", "positions",
                  "-o", tmp_path / "b.bake", "--quiet"])
    assert result.exit_code == 0, result.output


def test_memory_estimate_refuses_bake_and_compare(tmp_path):
    args = ["--clip", "twist90", "--fps", "10000"]
    line = one_line(run(["--max-memory", "100M", "bake", ARM, *args, "--method", "lbs,dw", "-o", tmp_path / "a"]))
    assert "20,001 frames needs" in line and "MiB, over the limit of 95.4 MiB" in line and "--max-memory" in line
    line = one_line(run(["--max-memory", "100M", "compare", ARM, *args, "-o", tmp_path / "a.png"]))
    assert "comparing clip twist90" in line and "--max-memory" in line
    assert not list(tmp_path.iterdir())


def test_memory_estimate_grows_with_frames_nodes_and_methods():
    asset = load_asset(ARM)
    small = estimate_bake(asset, "twist90", 30.0, ["lbs"], ["positions"])
    assert small.frames == 61 and small.keys == 5
    more_frames = estimate_bake(asset, "twist90", 3000.0, ["lbs"], ["positions"])
    more_methods = estimate_bake(asset, "twist90", 3000.0, ["lbs", "dw", "dqs"], ["frames", "positions"])
    assert small.memory < more_frames.memory < more_methods.memory
    # 6001 frames hold at least each node's global matrices (4 nodes × 128 bytes) per frame
    assert more_frames.memory > 6001 * 4 * 128
    # a chunk of at most 64 frames of float32 positions is counted whatever the clip's length
    assert small.memory > 61 * asset.vertex_count * 12


# --------------------------------------------------------------------------- keys of files


def strip_with_animation(tmp_path, keys_per_channel: int) -> Path:
    b, _ = two_joint_strip()
    t = np.linspace(0.0, 1.0, keys_per_channel)
    angle = np.linspace(0.0, np.pi / 2, keys_per_channel)
    quats = np.stack([np.zeros_like(angle), np.sin(angle / 2), np.zeros_like(angle), np.cos(angle / 2)], 1)
    b.add_animation([{"node": 1, "path": "rotation", "times": t, "values": quats},
                     {"node": 1, "path": "translation", "times": t, "values": np.tile([0.0, 1.0, 0.0], (len(t), 1))}],
                    name="spin")
    return b.save(tmp_path, "strip")


def test_asset_animation_keys_all_channels_against_the_limit(tmp_path):
    path = strip_with_animation(tmp_path, 600)  # 2 channels: 1,200 keyframes
    args = ["bake", path, "--clip", "spin", "--fps", "5", "--outputs", "positions", "--joint", "child"]
    line = one_line(run(["--max-keys", "1000", *args, "-o", tmp_path / "a.bake"]))
    assert "clip spin needs 1,200 keyframes, over the limit of 1,000" in line and "--max-keys" in line
    result = run(["--max-keys", "1200", *args, "-o", tmp_path / "b.bake", "--quiet"])
    assert result.exit_code == 0, result.output


def test_json_clip_keys_against_the_limit(tmp_path):
    clip = tmp_path / "c.json"
    clip.write_text(json.dumps({"joints": {"ForeArm": [{"time": i / 100, "euler": [0, i % 90, 0],
                                                        "translation": [0, 1, 0]} for i in range(600)]}}))
    args = ["bake", ARM, "--clip", clip, "--fps", "5", "--outputs", "positions"]
    line = one_line(run(["--max-keys", "1000", *args, "-o", tmp_path / "a.bake"]))
    assert str(ARM) in line and f"clip {clip} needs 1,200 keyframes" in line and "--max-keys" in line
    # the file's 600 keys are under the limit, its 1,200 keyframes (two paths each) are not
    asset = load_asset(ARM)
    os.environ["DWSKIN_MAX_KEYS"] = "1000"
    with pytest.raises(LimitError, match="1,200 keyframes, over the limit of 1,000"):
        parse_clip(json.loads(clip.read_text()), asset, path=str(clip))


def test_json_clip_of_many_keys_parses_in_bulk():
    """10^5 keys took ~30 s key by key (numpy calls per key); a few hundred ms in bulk."""
    asset = load_asset(ARM)
    n = 100_000
    doc = {"joints": {"ForeArm": [{"time": i * 1e-4, "euler": [0, i % 360, 0]} for i in range(n)],
                      "Hand": [{"time": i * 1e-4, "rotation": [0, 0, 0, 2], "scale": [1, 1, 1]} for i in range(n)]}}
    start = time.perf_counter()
    clip = parse_clip(doc, asset, path="big.json")
    assert time.perf_counter() - start < 8
    fore, hand_r, hand_s = clip.channels
    assert fore.values.shape == (n, 4) and hand_r.values.shape == (n, 4) and hand_s.values.shape == (n, 3)
    np.testing.assert_allclose(hand_r.values[-1], [0, 0, 0, 1])
    np.testing.assert_allclose(np.linalg.norm(fore.values, axis=1), 1.0)
