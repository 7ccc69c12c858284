"""Numbers after loading and names from the file (issue 12): a zero-length twist bone is skipped
with a reason (or refused in one line when named), a metric that is not finite is ``null`` with
its reason, a flat mesh has no volume ratio, no numpy warning reaches stderr, and control
characters in a name reach no terminal.

Truths: an open ribbon encloses no volume; a node name is the file's bytes (``--json`` keeps it
exactly); ESC, BEL and U+202E are what a terminal acts on, so none may be printed raw.
"""

from __future__ import annotations

import json
import math
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.cli.main import cli
from dwskin.errors import InputError, OptionError, printable
from dwskin.jsonio import readable_json, rounded
from tests.gltf_builder import (ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_SHORT, GltfBuilder,
                                two_joint_strip)
from tests.cli_checks import one_line

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
EVIL = "\x1b]0;pwned\x07\x1b[31mred\u202e"
EVIL_SHOWN = "\\x1b]0;pwned\\x07\\x1b[31mred\\u202e"
RAW = ("\x1b", "\x07", "\u202e")


def run(args):
    """The CLI in this process with every RuntimeWarning an error: no numpy warning may reach stderr."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def strict_json(text: str):
    """json.loads that refuses NaN and Infinity (which are not JSON)."""
    def refuse(name):
        raise AssertionError(f"{name} in the JSON")
    return json.loads(text, parse_constant=refuse)


def edited_glb(src: Path, dst: Path, edit) -> Path:
    """A copy of the GLB ``src`` with its JSON chunk changed by ``edit(doc)``."""
    data = src.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + length])
    edit(doc)
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + data[20 + length:]
    dst.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    return dst


def tube_arm(folder: Path, name: str, fore_at: float = 1.0, hand_at: float = 1.0) -> Path:
    """upperarm (at the origin) → forearm (``fore_at`` up +Y) → hand (``hand_at`` above it): a closed,
    capped tube of radius 0.1 around y ∈ [−0.2, 2.2], weights blending upper → forearm across
    0.6 about the forearm; inverse binds from the joints' positions (so the rest pose is the mesh)."""
    b = GltfBuilder()
    segments, ring = 24, 12
    ys = np.linspace(-0.2, 2.2, segments + 1)
    angle = np.linspace(0, 2 * np.pi, ring, endpoint=False)
    rings = [np.stack([0.1 * np.cos(angle), np.full(ring, y), 0.1 * np.sin(angle)], 1) for y in ys]
    positions = np.concatenate(rings + [np.array([[0.0, ys[0], 0.0], [0.0, ys[-1], 0.0]])])
    faces = []
    for s in range(segments):
        for r in range(ring):
            a, c = s * ring + r, s * ring + (r + 1) % ring
            faces += [[a, a + ring, c], [c, a + ring, c + ring]]
    bottom, top = len(positions) - 2, len(positions) - 1
    for r in range(ring):
        faces += [[bottom, r, (r + 1) % ring], [top, segments * ring + (r + 1) % ring, segments * ring + r]]
    share = np.clip((positions[:, 1] - (fore_at - 0.3)) / 0.6, 0.0, 1.0)
    joints = np.zeros((len(positions), 4), np.int64)
    joints[:, 1] = 1
    weights = np.zeros((len(positions), 4))
    weights[:, 0], weights[:, 1] = 1.0 - share, share
    attributes = {"POSITION": b.add_accessor(positions, FLOAT, min_max=True, target=ARRAY_BUFFER),
                  "JOINTS_0": b.add_accessor(joints, UNSIGNED_SHORT, target=ARRAY_BUFFER),
                  "WEIGHTS_0": b.add_accessor(weights, FLOAT, target=ARRAY_BUFFER)}
    b.add("meshes", {"primitives": [{"attributes": attributes, "indices": b.add_accessor(
        np.asarray(faces).reshape(-1), UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)}]})
    b.add("nodes", {"name": "upperarm", "children": [1]})
    b.add("nodes", {"name": "forearm", "translation": [0.0, fore_at, 0.0], "children": [2]})
    b.add("nodes", {"name": "hand", "translation": [0.0, hand_at, 0.0]})
    b.add("nodes", {"name": "mesh", "mesh": 0, "skin": 0})
    inverse_bind = np.tile(np.eye(4), (3, 1, 1))
    inverse_bind[:, 1, 3] = -np.array([0.0, fore_at, fore_at + hand_at])
    b.add("skins", {"joints": [0, 1, 2], "inverseBindMatrices": b.add_accessor(inverse_bind, FLOAT)})
    b.gltf["scenes"] = [{"nodes": [0, 3]}]
    b.gltf["scene"] = 0
    return b.save(folder, name)


# --------------------------------------------------------------------------- zero-length twist bones


@pytest.mark.parametrize("name, fore_at, hand_at, where", [
    ("at_child", 1.0, 0.0, "the same position as its child 'hand'"),
    ("at_parent", 0.0, 1.0, "the same position as its parent 'upperarm'"),
    ("coincident", 0.0, 0.0, "the same position as its parent 'upperarm'"),
])
def test_zero_length_twist_bone_is_skipped_with_a_reason_or_refused(tmp_path, name, fore_at, hand_at, where):
    path = tube_arm(tmp_path, name, fore_at, hand_at)
    result = run(["inspect", "--json", path])
    assert result.exit_code == 0, result.output
    info = strict_json(result.stdout)
    assert info["twist_joints"] == []
    (skipped,) = info["skipped_twist_joints"]
    assert skipped["name"] == "forearm" and where in skipped["reason"] and "zero-length bone" in skipped["reason"]
    result = run(["inspect", path])
    assert f"forearm [1]: not a twist joint (name: forearm): it lies at {where}" in result.stdout
    assert result.stderr == ""
    # named, it is refused in one line naming the file and the problem
    for command in (["bake", path, "--clip", "twist90", "--outputs", "positions", "-o", tmp_path / "o.bake"],
                    ["weights", path, "-o", tmp_path / "o.glb"], ["inspect", path]):
        line = one_line(run(command + ["--joint", "forearm"]))
        assert str(path) in line and "--joint 'forearm' cannot be a twist joint" in line and where in line
    assert not (tmp_path / "o.bake").exists() and not (tmp_path / "o.glb").exists()


def test_a_sound_tube_keeps_its_twist_joint(tmp_path):
    """The same rig with bones of length 1: detected, baked, no warning (the test's control)."""
    path = tube_arm(tmp_path, "sound")
    result = run(["bake", path, "--clip", "twist90", "--fps", "5", "--method", "lbs,dw,dw-twist,dqs",
                  "--outputs", "positions", "-o", tmp_path / "o.bake", "--json"])
    assert result.exit_code == 0 and result.stderr == "", result.output
    summary = strict_json(result.stdout)
    assert [tj["name"] for tj in summary["twist_joints"]] == ["forearm"]
    # a number, not a reason; a plain cylinder's rotation weights now come from the falloff alone
    # (curvature does not separate a developable tube), so dw loses volume as lbs does, a little more
    lbs = summary["metrics"]["lbs"]["volume_ratio"]["min"]
    assert 0.9 < lbs <= 1.0 + 1e-6
    for m in summary["metrics"].values():
        assert "reason" not in m["volume_ratio"] and 0.85 < m["volume_ratio"]["min"] <= 1.0 + 1e-6


def test_coincident_joints_used_by_an_animation_bake_without_warnings(tmp_path):
    """The arm sample with ForeArm and Hand moved onto UpperArm, playing its own animation (a
    twist joint detection now skips): before, a RuntimeWarning and 'internal error: ValueError'."""
    def edit(doc):
        doc["nodes"][1]["translation"] = [0.0, 0.0, 0.0]
        doc["nodes"][2]["translation"] = [0.0, 0.0, 0.0]
    path = edited_glb(ARM, tmp_path / "co.glb", edit)
    result = run(["bake", path, "--clip", "anim:0", "--fps", "5", "--method", "lbs,dw,dqs", "--outputs", "positions",
                  "-o", tmp_path / "o.bake", "--json"])
    assert result.exit_code == 0 and result.stderr == "", (result.output, result.exception)
    assert strict_json(result.stdout)["twist_joints"] == []
    line = one_line(run(["bake", path, "--clip", "twist90", "--outputs", "positions", "-o", tmp_path / "p.bake"]))
    assert str(path) in line


# --------------------------------------------------------------------------- metrics that are not finite


def test_flat_mesh_volume_ratio_is_null_with_its_reason(tmp_path):
    """A flat ribbon encloses nothing: before, its volume ratio read 1.0 in every frame."""
    b, _ = two_joint_strip(segments=6)
    path = b.save(tmp_path, "strip")
    out = tmp_path / "strip.bake"
    result = run(["bake", path, "--joint", "child", "--clip", "twist90", "--fps", "5", "--method", "lbs,dw",
                  "--outputs", "positions", "-o", out, "--json"])
    assert result.exit_code == 0 and result.stderr == "", result.output
    for source in (strict_json(result.stdout), strict_json((out / "manifest.json").read_text())):
        for m in source["metrics"].values():
            volume = m["volume_ratio"]
            assert volume["min"] is None and volume["max"] is None
            assert volume["reason"] == "rest volume is zero (the mesh is open or flat)"
            assert volume.get("per_frame", [None]) == [None] * len(volume.get("per_frame", [None]))
            assert m["pop"]["max"] is not None and "reason" not in m["pop"]
    manifest = strict_json((out / "manifest.json").read_text())
    assert len(manifest["metrics"]["lbs"]["volume_ratio"]["per_frame"]) == 11
    text = run(["bake", path, "--joint", "child", "--clip", "twist90", "--fps", "5", "--outputs", "positions",
                "-o", tmp_path / "again.bake"])
    assert text.exit_code == 0, text.output
    row = [line for line in text.stderr.splitlines() if line.strip().startswith("lbs")][0]
    assert "n/a" in row and "1.000-1.000" not in row


def test_rest_volume_is_zero_by_the_bounding_box_rule():
    from dwskin.metrics.measures import ZERO_VOLUME, rest_volume_is_zero

    box = [np.array([[0, 0, 0], [1, 1, 0.001]], dtype=float)]
    diagonal = math.sqrt(2 + 1e-6)
    assert not rest_volume_is_zero(1e-3, box)  # a thin closed box has a volume
    assert rest_volume_is_zero(0.5 * ZERO_VOLUME * diagonal ** 3, box)
    assert rest_volume_is_zero(0.0, [np.array([[0, 0, 0], [1, 1, 0]], dtype=float)])
    assert not rest_volume_is_zero(math.nan, box)  # not zero: not finite (its own reason)


def test_non_finite_positions_give_null_metrics_with_reasons(tmp_path):
    """ForeArm sent to x = 1e38: the volumes (cubes of 1e38) and steps overflow to inf and NaN.
    Before, such metrics were written as 0.0 (and NaN slipped through as invalid JSON)."""
    def edit(doc):
        doc["nodes"][1]["translation"] = [1e38, 0.0, 0.0]
    path = edited_glb(ARM, tmp_path / "far.glb", edit)
    out = tmp_path / "far.bake"
    result = run(["bake", path, "--clip", "anim:0", "--fps", "5", "--method", "lbs,dqs", "--outputs", "positions",
                  "-o", out, "--json"])
    assert result.exit_code == 0 and result.stderr == "", (result.output, result.exception)
    manifest = strict_json((out / "manifest.json").read_text())
    nulls = 0
    for m in manifest["metrics"].values():
        for metric in (m["volume_ratio"], m["pop"]):
            values = [metric.get("min"), metric.get("max")] if "min" in metric else [metric["max"]]
            if None in values or None in metric["per_frame"]:
                nulls += 1
                assert metric["reason"].startswith(("not finite in", "rest volume is")), metric["reason"]
            assert all(v is None or math.isfinite(v) for v in metric["per_frame"])
    assert nulls >= 2
    assert manifest["metrics"]["dqs"]["volume_ratio"]["min"] is None


def test_rounded_and_readable_json_never_write_nan():
    assert rounded(math.nan) is None and rounded(math.inf) is None and rounded(0.1234567) == 0.123457
    text = readable_json({"a": [1.0, math.nan], "b": {"c": -math.inf}, "d": [{"e": math.inf}]})
    assert strict_json(text) == {"a": [1.0, None], "b": {"c": None}, "d": [{"e": None}]}


# --------------------------------------------------------------------------- names printed escaped


def test_printable_escapes_controls_and_bidi_only():
    assert printable(EVIL) == EVIL_SHOWN
    assert printable("a\x00b\x7fc\x85d\x9be\u2066f\u2069g") == "a\\x00b\\x7fc\\x85d\\x9be\\u2066f\\u2069g"
    assert printable("ForeArm → hand · é 北 ☃") == "ForeArm → hand · é 北 ☃"
    assert printable("two\nlines\tx", newlines=True) == "two\nlines\\x09x"


def test_error_lines_escape_whatever_they_name():
    err = InputError(f"node {EVIL} is odd", path=f"dir/{EVIL}.glb", hint=f"rename {EVIL}")
    line = err.line()
    assert not any(c in line for c in RAW) and "\n" not in line
    assert line == f"dir/{EVIL_SHOWN}.glb: node {EVIL_SHOWN} is odd (rename {EVIL_SHOWN})"
    assert OptionError("a\nb").line() == "a\\x0ab"


def evil_strip(tmp_path) -> Path:
    b, _ = two_joint_strip()
    b.gltf["nodes"][0]["name"] = EVIL
    b.gltf["nodes"][1]["name"] = EVIL + "child"
    b.gltf["meshes"][0]["name"] = EVIL
    b.add_animation([{"node": 1, "path": "translation", "times": [0.0, 1.0], "values": [[0, 1, 0], [0, 1.5, 0]]}],
                    name=EVIL)
    return b.save(tmp_path, "evil")


def test_inspect_prints_names_escaped_and_json_keeps_them_exact(tmp_path):
    path = evil_strip(tmp_path)
    result = run(["inspect", path])
    assert result.exit_code == 0, result.output
    assert not any(c in result.stdout for c in RAW), result.stdout
    assert f"{EVIL_SHOWN} [0]" in result.stdout and f"{EVIL_SHOWN}child [1]" in result.stdout
    result = run(["inspect", "--json", path])
    info = strict_json(result.stdout)
    assert "\x1b" not in result.stdout  # JSON-escaped on the wire
    assert info["joint_tree"][0]["name"] == EVIL and info["skins"][0]["joint_names"] == [EVIL, EVIL + "child"]
    assert info["animations"][0]["name"] == EVIL


def test_error_lines_that_name_a_node_print_it_escaped(tmp_path):
    path = evil_strip(tmp_path)
    # a named joint whose parent is no joint
    line = one_line(run(["inspect", path, "--joint", EVIL]))
    assert not any(c in line for c in RAW) and EVIL_SHOWN in line
    # a procedural clip on a rig with no twist joint: the hint lists the joints' names
    line = one_line(run(["bake", path, "--clip", "twist90", "--outputs", "positions", "-o", tmp_path / "o.bake"]))
    assert not any(c in line for c in RAW) and EVIL_SHOWN in line
    # --joint of a name that does not exist: the hint lists the joints
    line = one_line(run(["weights", path, "--joint", "nobody", "-o", tmp_path / "o.glb"]))
    assert not any(c in line for c in RAW) and EVIL_SHOWN in line


def test_reports_print_twist_joint_names_escaped(tmp_path):
    """bake's and weights' text reports name the twist joints: escaped like every other line."""
    path = evil_strip(tmp_path)
    result = run(["bake", path, "--joint", EVIL + "child", "--clip", "twist90", "--fps", "2", "--outputs", "positions",
                  "-o", tmp_path / "o.bake"])
    assert result.exit_code == 0, result.output
    assert f"twist joint {EVIL_SHOWN}child [1]" in result.stderr and not any(c in result.stderr for c in RAW)
    result = run(["weights", path, "--joint", EVIL + "child", "-o", tmp_path / "o.glb"])
    assert result.exit_code == 0, result.output
    assert f"{EVIL_SHOWN}child" in result.stderr and not any(c in result.stderr for c in RAW)
