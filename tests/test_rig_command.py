"""``dwskin rig`` end to end: the written file, what it keeps, bends, bad input, batches, inspect,
and ``bake`` / ``compare`` of the rigged file.

Truths: the Khronos glTF-Validator (tests/validator.py), trimesh and pygltflib loading the file,
the input's own JSON (what must be kept), the input's ``lbs`` bake (bends; vertices outside
every region), the glTF rules for JOINTS_n / WEIGHTS_n (unsigned byte or short, sums of 1),
and the characters of tests/characters.py (joints known by construction).
"""

from __future__ import annotations

import hashlib
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.cli.main import cli
from tests.characters import humanoid
from tests.paths import ASSETS
from tests.validator import assert_valid

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
CESIUM = ASSETS / "CesiumMan" / "CesiumMan.glb"
SIMPLE = ASSETS / "SimpleSkin" / "SimpleSkin.glb"


def run(args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def glb_json(path: Path) -> dict:
    data = Path(path).read_bytes()
    size = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + size])


def sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def bake_lbs(path: Path, clip: str, out: Path, extra=()) -> np.ndarray:
    result = run(["bake", path, "--clip", clip, "--method", "lbs", "--outputs", "positions", "--fps", "15",
                  "-o", out, "--force", "--quiet", *extra])
    assert result.exit_code == 0, result.output
    return np.load(out / "lbs" / "positions.npy").astype(np.float64)


@pytest.fixture(scope="module")
def rigged_arm(tmp_path_factory):
    out = tmp_path_factory.mktemp("rig") / "arm.rig.glb"
    before = sha(ARM)
    result = run(["rig", ARM, "-o", out, "--clip", "twist180", "--clip", "bend90", "--json"])
    assert result.exit_code == 0, result.output
    assert sha(ARM) == before  # the input is never touched
    return out, json.loads(result.stdout)


def test_the_rigged_arm_is_a_valid_plain_gltf(rigged_arm):
    out, report = rigged_arm
    assert_valid(out)
    doc, original = glb_json(out), glb_json(ARM)
    assert "extensionsRequired" not in doc
    assert doc.get("extensionsUsed", []) == original.get("extensionsUsed", [])
    # 2N = 6 helpers for the one twist joint, appended to the nodes and the skin
    assert report["helper_joints"] == 6 and report["twist_bones"] == 3
    assert len(doc["nodes"]) == len(original["nodes"]) + 6
    skin = doc["skins"][0]
    assert skin["joints"][:3] == original["skins"][0]["joints"]
    assert len(skin["joints"]) == 9
    assert doc["accessors"][skin["inverseBindMatrices"]]["count"] == 9
    # the input's animation plus the two clips, each with the helpers' six rotation channels
    names = [a["name"] for a in doc["animations"]]
    assert names == ["wave", "twist180", "bend90"]
    wave = doc["animations"][0]
    assert wave["channels"][:len(original["animations"][0]["channels"])] == original["animations"][0]["channels"]
    helper_nodes = set(range(len(original["nodes"]), len(doc["nodes"])))
    for anim in doc["animations"]:
        assert {c["target"]["node"] for c in anim["channels"] if c["target"]["node"] in helper_nodes} == helper_nodes
    # the input's influence count: JOINTS_0 / WEIGHTS_0 only
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    assert "JOINTS_1" not in attrs and "WEIGHTS_1" not in attrs
    assert doc["accessors"][attrs["JOINTS_0"]]["componentType"] in (5121, 5123)


def test_trimesh_and_pygltflib_load_it(rigged_arm):
    import pygltflib
    import trimesh

    out, _ = rigged_arm
    scene = trimesh.load(out, force="scene")
    assert sum(len(g.vertices) for g in scene.geometry.values()) == 3986
    gltf = pygltflib.GLTF2().load(str(out))
    assert len(gltf.nodes) == 10 and len(gltf.animations) == 3
    assert [n.name for n in gltf.nodes[4:]] == ["ForeArm_twist1_parent", "ForeArm_twist1", "ForeArm_twist2_parent",
                                              "ForeArm_twist2", "ForeArm_twist3_parent", "ForeArm_twist3"]


def test_weights_sum_to_one_and_only_region_vertices_move(rigged_arm):
    from dwskin.gltf import load_asset, primitive_attribute
    from dwskin.rig import build_rig

    out, report = rigged_arm
    asset, source = load_asset(out), load_asset(ARM)
    prim, original = asset.primitives[0], source.primitives[0]
    stored = primitive_attribute(asset, prim, "WEIGHTS_0")
    np.testing.assert_allclose(stored.sum(axis=1), 1.0, atol=1e-6)
    outside = ~build_rig(source).primitives[0].regions.any(axis=1)
    np.testing.assert_array_equal(stored[outside], primitive_attribute(source, original, "WEIGHTS_0")[outside])
    np.testing.assert_array_equal(prim.joints[outside], original.joints[outside])
    assert report["twist_joints"][0]["moved_vertices"] == int((~outside).sum())
    assert report["twist_joints"][0]["nearest_vertices"] == 0


@pytest.mark.parametrize("clip", ["bend45", "bend90", "bend135"])
def test_bends_change_nothing_lbs_does_not(rigged_arm, tmp_path, clip):
    out, _ = rigged_arm
    before = bake_lbs(ARM, clip, tmp_path / "in")
    after = bake_lbs(out, clip, tmp_path / "out")
    diagonal = np.linalg.norm(np.ptp(before[0], axis=0))
    # the helpers' matrices equal p's and c's to float32 rounding under a pure bend
    assert np.max(np.abs(after - before)) <= 1e-6 * diagonal


def test_vertices_outside_every_region_keep_the_input_lbs_exactly(rigged_arm, tmp_path):
    from dwskin.gltf import load_asset
    from dwskin.rig import build_rig

    out, _ = rigged_arm
    before = bake_lbs(ARM, "twist180", tmp_path / "in")
    after = bake_lbs(out, "twist180", tmp_path / "out")
    outside = ~build_rig(load_asset(ARM)).primitives[0].regions.any(axis=1)
    assert outside.sum() > 1000
    np.testing.assert_array_equal(after[:, outside], before[:, outside])
    # and where weights moved, the collapse is gone: the elbow ring (x = 1, 0.5 / 0.5) keeps
    # its radius where the input's lbs shrinks it to 0 at 180°
    rest = before[0]
    ring = np.flatnonzero(np.abs(rest[:, 0] - 1.0) < 1e-6)
    r0 = np.hypot(rest[ring, 1], rest[ring, 2])
    assert np.max(np.hypot(before[-1, ring, 1], before[-1, ring, 2])) < 1e-5
    assert np.min(np.hypot(after[-1, ring, 1], after[-1, ring, 2]) / r0) >= np.cos(np.pi / 8) - 1e-6


def test_bake_and_compare_accept_the_rigged_file(rigged_arm, tmp_path):
    out, _ = rigged_arm
    result = run(["bake", out, "--clip", "twist180", "--method", "lbs", "--outputs", "positions", "--fps", "10",
                  "-o", tmp_path / "b", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert [t["name"] for t in summary["twist_joints"]] == ["ForeArm"]  # the helpers are no twist joints
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert manifest["metrics"]["lbs"]["collapse"]["ForeArm"]["min"] >= 0.9
    png = tmp_path / "c.png"
    result = run(["compare", out, "--clip", "twist180", "--methods", "lbs", "--frames", "first,last", "--size", "64",
                  "-o", png])
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_clip_in_the_file_and_the_procedural_clip_play_alike(rigged_arm, tmp_path):
    """bake --clip twist180 on the rigged file (procedural: the helpers follow by the record)
    and --clip anim:1 (the file's own twist180 animation) give the same frames."""
    out, _ = rigged_arm
    procedural = bake_lbs(out, "twist180", tmp_path / "p")
    written = bake_lbs(out, "anim:1", tmp_path / "w")
    assert procedural.shape == written.shape
    assert np.max(np.abs(procedural - written)) < 1e-5


def test_inspect_lists_the_helpers(rigged_arm):
    out, _ = rigged_arm
    text = run(["inspect", out])
    assert text.exit_code == 0
    assert "ForeArm_twist2_parent [6]  + helper (50% of ForeArm's twist, parent side)" in text.stdout
    assert "ForeArm [1]  * twist" in text.stdout
    info = json.loads(run(["inspect", out, "--json"]).stdout)
    assert [(h["name"], h["side"], h["fraction"]) for h in info["twist_helpers"]][:2] == [
        ("ForeArm_twist1_parent", "parent", 0.25), ("ForeArm_twist1", "twist", 0.25)]
    assert [t["name"] for t in info["twist_joints"]] == ["ForeArm"]
    assert "twist_helpers" not in json.loads(run(["inspect", ARM, "--json"]).stdout)


@pytest.mark.parametrize("kind", ["mixamo-cm", "vrm-a-pose", "robot-two-skins", "eight-influences"])
def test_characters_as_exporters_write_them(tmp_path, kind):
    options = {"mixamo-cm": dict(style="mixamo", centimetres=True), "vrm-a-pose": dict(style="vrm", a_pose=True),
               "robot-two-skins": dict(style="robot"), "eight-influences": dict(style="mixamo", influences=8)}[kind]
    character = humanoid(tmp_path, kind, **options)
    out = tmp_path / "rigged.glb"
    result = run(["rig", character.path, "-o", out, "--clip", "twist180", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert_valid(out)
    assert sorted(t["name"] for t in report["twist_joints"]) == sorted(character.twist_joints)
    assert all(t["nearest_vertices"] == 0 for t in report["twist_joints"])
    doc = glb_json(out)
    sets = {k for p in doc["meshes"] for q in p["primitives"] for k in q["attributes"] if k.startswith("JOINTS_")}
    assert sets == ({"JOINTS_0", "JOINTS_1"} if kind == "eight-influences" else {"JOINTS_0"})
    if kind == "robot-two-skins":
        # each skin holds the whole skeleton: each gets all 24 helpers
        assert [len(s["joints"]) for s in doc["skins"]] == [len(s["joints"]) + 24 for s in glb_json(character.path)["skins"]]
    before = bake_lbs(character.path, "bend90", tmp_path / "in")
    after = bake_lbs(out, "bend90", tmp_path / "out")
    diagonal = np.linalg.norm(np.ptp(before[0], axis=0))
    assert np.max(np.abs(after - before)) <= 1e-5 * diagonal
    twisted = run(["bake", out, "--clip", "twist180", "--method", "lbs", "--outputs", "positions", "--fps", "10",
                   "-o", tmp_path / "t", "--json"])
    manifest = json.loads((tmp_path / "t" / "manifest.json").read_text())
    assert twisted.exit_code == 0
    # the bound cos(θ/(2(N+1))) at 180°; the 8-influence character's 6% on the spine
    # and chest do not twist (no helper carries them): 0.94 · cos(π/8) − 0.06 at the worst ring
    other = 0.06 if kind == "eight-influences" else 0.0
    for name, entry in manifest["metrics"]["lbs"]["collapse"].items():
        assert entry["min"] >= (1 - other) * np.cos(np.pi / 8) - other - 1e-3, (name, entry["min"])


def test_nested_twist_joints(tmp_path):
    character = humanoid(tmp_path, "nested", style="mixamo")
    out = tmp_path / "nested.rig.glb"
    joints = ["mixamorig:Spine1", "mixamorig:LeftForeArm"]
    result = run(["rig", character.path, "-o", out, "--joint", joints[0], "--joint", joints[1], "--json"])
    assert result.exit_code == 0, result.output
    assert_valid(out)
    assert [t["name"] for t in json.loads(result.stdout)["twist_joints"]] == joints
    args = ["--joint", joints[0], "--joint", joints[1]]
    before = bake_lbs(character.path, "bend45", tmp_path / "in", args)
    after = bake_lbs(out, "bend45", tmp_path / "out", args)
    assert np.max(np.abs(after - before)) <= 1e-5 * np.linalg.norm(np.ptp(before[0], axis=0))


def test_cesium_man_keeps_its_own_animation_and_the_influence_limit(tmp_path):
    out = tmp_path / "cm.glb"
    result = run(["rig", CESIUM, "-o", out, "--json"])
    assert result.exit_code == 0, result.output
    assert_valid(out)
    report = json.loads(result.stdout)
    assert report["animations"] == 1 and len(report["twist_joints"]) == 4
    # CesiumMan's region vertices blend up to four joints: some cannot hold four helper entries
    # and take the nearest fraction; none loses weight, so its bend is the input's
    assert all(t["nearest_vertices"] > 0 for t in report["twist_joints"])
    before = bake_lbs(CESIUM, "bend90", tmp_path / "in")
    after = bake_lbs(out, "bend90", tmp_path / "out")
    assert np.max(np.abs(after - before)) <= 1e-6 * np.linalg.norm(np.ptp(before[0], axis=0))
    doc, original = glb_json(out), glb_json(CESIUM)
    assert doc["materials"] == original["materials"] and doc["textures"] == original["textures"]
    assert len(doc["animations"]) == 1


def edge_log_stretch(positions: np.ndarray, rest: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(frames, e) |ln(L / L0)| of each edge: 0 where an edge keeps its rest length."""
    length = np.linalg.norm(positions[:, edges[:, 0]] - positions[:, edges[:, 1]], axis=2)
    rest_length = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    return np.abs(np.log(np.maximum(length, 1e-12) / rest_length))


def test_no_seam_where_moved_vertices_meet_kept_ones(tmp_path):
    # a seam is an edge stretched or crushed far more than its neighbours: measure the edges
    # between a vertex rig moved and one it kept, under twist150 (the edges of the triangles)
    from dwskin.gltf import load_asset

    out = tmp_path / "cm.glb"
    assert run(["rig", CESIUM, "-o", out, "--quiet"]).exit_code == 0
    source, rigged = load_asset(CESIUM).primitives[0], load_asset(out).primitives[0]
    faces = source.faces
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1),
                      axis=0)
    rest = source.positions.astype(np.float64)
    edges = edges[np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1) > 1e-6]  # seam duplicates
    moved = np.any((rigged.joints != source.joints) | (rigged.weights != source.weights), axis=1)
    border = moved[edges[:, 0]] != moved[edges[:, 1]]
    assert border.sum() > 50
    result = run(["bake", CESIUM, "--clip", "twist150", "--method", "lbs,dw-twist", "--outputs", "positions",
                  "--fps", "15", "-o", tmp_path / "in", "--quiet"])
    assert result.exit_code == 0, result.output
    plain = edge_log_stretch(np.load(tmp_path / "in" / "lbs" / "positions.npy"), rest, edges)
    dw_twist = edge_log_stretch(np.load(tmp_path / "in" / "dw-twist" / "positions.npy"), rest, edges)
    fixed = edge_log_stretch(bake_lbs(out, "twist150", tmp_path / "out"), rest, edges)
    # at the border: no worse than the input's own lbs or dw-twist anywhere on that border
    # (measured 0.74 against 0.81 and 1.42)
    assert fixed[:, border].max() <= min(plain[:, border].max(), dw_twist[:, border].max())
    # everywhere: less than the input's candy wrapper (1.62 against 2.43); the vertices that take
    # the nearest fraction step by θ/(N+1) from their neighbours, which dw-twist does not (its
    # worst edge is 0.67): the README's "Limits"
    assert fixed.max() < plain.max()
    assert np.percentile(fixed, 99) <= np.percentile(plain, 99)


# --------------------------------------------------------------------------- bad input, outputs, batches


def _one_line(result, code=1):
    assert result.exit_code == code, (result.exit_code, result.output)
    assert "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_bad_inputs_give_one_line_and_no_output(tmp_path, rigged_arm):
    out = tmp_path / "x.glb"
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"not a gltf at all")
    cases = [
        (["rig", tmp_path / "missing.glb", "-o", out], 1, "cannot be read"),
        (["rig", bad, "-o", out], 1, "bad.glb"),
        (["rig", SIMPLE, "-o", out], 1, "no twist joint"),
        (["rig", rigged_arm[0], "-o", out], 1, "already has twist helper joints"),
        (["rig", ARM, "-o", out, "--joint", "Nope"], 1, "Nope"),
        (["rig", ARM, "-o", out, "--twist-bones", "0"], 2, "--twist-bones"),
        (["rig", ARM, "-o", out, "--clip", "wave"], 1, "--clip wave"),
    ]
    for args, code, words in cases:
        line = _one_line(run(args), code)
        assert words in line, line
        assert not out.exists()
        assert not list(tmp_path.glob(".x.glb.tmp-*"))


def test_an_existing_output_needs_force(tmp_path):
    out = tmp_path / "arm.rig.glb"
    assert run(["rig", ARM, "-o", out, "--quiet"]).exit_code == 0
    first = out.read_bytes()
    assert "--force" in _one_line(run(["rig", ARM, "-o", out]))
    result = run(["rig", ARM, "-o", out, "--force", "--quiet"])
    assert result.exit_code == 0 and result.output == ""
    assert out.read_bytes() == first  # the same inputs and options: the same bytes
    text = tmp_path / "notes.txt"
    text.write_text("mine")
    assert _one_line(run(["rig", ARM, "-o", text, "--force"]))
    assert text.read_text() == "mine"


def test_a_batch_rigs_each_input(tmp_path):
    result = run(["rig", ARM, ROOT / "samples" / "leg.glb", SIMPLE, "-o", tmp_path / "out", "--json"])
    assert result.exit_code == 1  # SimpleSkin has no twist joint; the others are written
    summary = json.loads(result.stdout)
    assert summary["ok"] == 2 and summary["failed"] == 1
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["arm.rig.glb", "leg.rig.glb"]
    assert_valid(tmp_path / "out" / "leg.rig.glb")


def test_json_has_the_documented_form(rigged_arm, tmp_path):
    from tests.test_cli import assert_shape, documented_examples

    examples = documented_examples()
    _, report = rigged_arm
    assert_shape(report, examples["rig"])
    assert_shape(json.loads(run(["inspect", rigged_arm[0], "--json"]).stdout), examples["inspect"])


def test_weights_and_rig_compose(rigged_arm, tmp_path):
    """rig on the output of weights takes its rotation weights (τ) and drops dwskin's attributes,
    which index the old weights; weights on a rigged file keeps the helpers' record."""
    weighted = tmp_path / "arm.dw.glb"
    assert run(["weights", ARM, "-o", weighted, "--no-tune", "--quiet"]).exit_code == 0
    out = tmp_path / "arm.dw.rig.glb"
    result = run(["rig", weighted, "-o", out, "--json"])
    assert result.exit_code == 0, result.output
    assert_valid(out)
    attrs = glb_json(out)["meshes"][0]["primitives"][0]["attributes"]
    assert not {"_JOINTS_TWIST_0", "_WEIGHTS_TWIST_0", "_CURVATURE"} & set(attrs)
    again = tmp_path / "arm.rig.dw.glb"
    assert run(["weights", rigged_arm[0], "-o", again, "--no-tune", "--quiet"]).exit_code == 0
    info = json.loads(run(["inspect", again, "--json"]).stdout)
    assert len(info["twist_helpers"]) == 6 and [t["name"] for t in info["twist_joints"]] == ["ForeArm"]
    baked = bake_lbs(again, "twist180", tmp_path / "b")
    rest = baked[0]
    ring = np.flatnonzero(np.abs(rest[:, 0] - 1.0) < 1e-6)
    assert np.min(np.hypot(baked[-1, ring, 1], baked[-1, ring, 2]) / np.hypot(rest[ring, 1], rest[ring, 2])) > 0.92


def test_a_json_clip_is_added_with_step_keys_kept(tmp_path):
    clip = tmp_path / "turns.json"
    clip.write_text(json.dumps({"interpolation": "STEP", "joints": {"ForeArm": [
        {"time": 0.0, "euler": [0, 0, 0]}, {"time": 1.0, "euler": [90, 0, 0]}, {"time": 2.0, "euler": [180, 0, 0]}]}}))
    out = tmp_path / "arm.rig.glb"
    result = run(["rig", ARM, "-o", out, "--clip", clip, "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["clips"] == [{"name": "turns", "channels": 7}]
    assert_valid(out)
    doc = glb_json(out)
    added = doc["animations"][1]
    assert added["name"] == "turns"
    assert {s["interpolation"] for s in added["samplers"]} == {"STEP"}
    assert {doc["accessors"][s["input"]]["count"] for s in added["samplers"]} == {3}
    # the file's animation and the clip file played on the rigged file (helpers by the record) agree
    written = bake_lbs(out, "anim:1", tmp_path / "w")
    played = bake_lbs(out, str(clip), tmp_path / "p")
    assert np.max(np.abs(written - played)) < 1e-5
    rest = written[0]
    ring = np.flatnonzero(np.abs(rest[:, 0] - 1.0) < 1e-6)
    assert np.min(np.hypot(written[-1, ring, 1], written[-1, ring, 2]) / np.hypot(rest[ring, 1], rest[ring, 2])) > 0.92


def _with_inverse_bind(source: Path, out: Path, joint: int, matrix: np.ndarray) -> Path:
    """``source`` (a GLB) with skin 0's inverse bind matrix of ``joint`` replaced in place."""
    data = bytearray(Path(source).read_bytes())
    size = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + size])
    bin_start = 20 + size + 8
    acc = doc["accessors"][doc["skins"][0]["inverseBindMatrices"]]
    view = doc["bufferViews"][acc["bufferView"]]
    at = bin_start + view.get("byteOffset", 0) + acc.get("byteOffset", 0) + 64 * joint
    data[at:at + 64] = np.asarray(matrix, dtype="<f4").T.tobytes()  # column-major
    out.write_bytes(bytes(data))
    return out


def test_a_bind_pose_with_non_uniform_scale_hangs_the_parent_side_on_an_anchor(tmp_path):
    """ForeArm bound with a scale (1, 1.5, 1): c's bind-local matrix is no uniform TRS, so the
    parent-side helpers hang on an anchor node holding it; bends stay the input's LBS."""
    bind = np.diag([1.0, 1.5, 1.0, 1.0])
    bind[0, 3] = 1.0
    source = _with_inverse_bind(ARM, tmp_path / "scaled.glb", 1, np.linalg.inv(bind))
    out = tmp_path / "scaled.rig.glb"
    result = run(["rig", source, "-o", out, "--clip", "bend90", "--clip", "twist90"])
    assert result.exit_code == 0, result.output
    assert_valid(out)
    doc = glb_json(out)
    anchors = [n for n in doc["nodes"] if n.get("name", "").endswith("_twist_anchor")]
    assert len(anchors) == 1 and "matrix" in anchors[0]
    np.testing.assert_allclose(np.asarray(anchors[0]["matrix"]).reshape(4, 4).T, bind, atol=1e-6)
    assert len(doc["nodes"]) == 4 + 1 + 6
    for clip in ("bend45", "bend90"):
        before = bake_lbs(source, clip, tmp_path / "in")
        after = bake_lbs(out, clip, tmp_path / "out")
        assert np.max(np.abs(after - before)) <= 1e-5 * np.linalg.norm(np.ptp(before[0], axis=0))
