"""Tuning (SPEC §4 "Tuning") and the flat-limb fallback (issue 13, items 4, 5 and 7).

Fixtures are tube limbs built here (tests/gltf_builder.py) with known weights:

* a plain cylinder in centimetres lying along −X with two influences per vertex: its
  discrete Gaussian curvature is 0 (every vertex's triangles are rectangles' halves), so the
  curvature cannot separate its region and the selection must fall back to the falloff;
* the same tube with a real bump at the elbow: curvature separates it, no fallback;
* a rigid limb (upper-arm vertices 100 % on the upper arm, forearm ones 100 % on the forearm,
  a bulge for curvature): LBS keeps every vertex on its bone's circle under a pure twist, so
  its collapse ratio is 1, and the default rotation weights introduce a blend that collapses:
  tuning must keep the original weights.

The bake (through the CLI) measures the written files independently of the tuner.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.annotate import write_rotation_weights
from dwskin.cli.main import cli
from dwskin.gltf import load_asset
from dwskin.rig import build_rig, recorded_joint_params
from dwskin.tune import MARGIN, SWEEP_DEG
from dwskin.weights import DEFAULTS

from tests.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_BYTE, UNSIGNED_INT, GltfBuilder

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def tube_limb(folder: Path, name: str, *, length: float = 60.0, radius: float = 4.0, direction: float = -1.0,
              rings: int = 121, segments: int = 36, bump: float = 0.0, rigid: bool = False) -> Path:
    """A two-bone limb: ``UpperArm`` at the origin, ``ForeArm`` (the elbow) at ``length / 2``
    and ``Hand`` at ``length`` along ``direction`` · X, an open tube of ``rings`` rings around
    that axis, radius ``radius · (1 + bump · exp(−(d / (0.06 · length))²))`` with ``d`` the
    distance from the elbow. Two influences per vertex: the forearm's weight rises by a
    smoothstep over ±10 % of the length around the elbow, or jumps there (``rigid``)."""
    t = np.linspace(0.0, length, rings)
    d = t - length / 2
    r = radius * (1.0 + bump * np.exp(-(d / (0.06 * length)) ** 2))
    phi = 2 * np.pi * np.arange(segments) / segments
    T, P = np.meshgrid(t, phi, indexing="ij")
    R = np.repeat(r[:, None], segments, axis=1)
    pos = np.stack([direction * T, R * np.cos(P), R * np.sin(P)], axis=-1).reshape(-1, 3).astype(np.float32)
    ring = np.arange(rings - 1)[:, None] * segments
    s = np.arange(segments)[None, :]
    a, b = ring + s, ring + (s + 1) % segments
    c, e = a + segments, b + segments
    faces = np.concatenate([np.stack([a, c, e], -1).reshape(-1, 3), np.stack([a, e, b], -1).reshape(-1, 3)])
    if direction < 0:
        faces = faces[:, ::-1]  # outward winding either way
    u = np.clip((np.repeat(d, segments) + 0.1 * length) / (0.2 * length), 0.0, 1.0)
    w_fore = (np.repeat(d, segments) > 0).astype(np.float64) if rigid else u * u * (3 - 2 * u)
    joints = np.zeros((len(pos), 4), np.uint8)
    joints[:, 1] = 1
    weights = np.zeros((len(pos), 4), np.float32)
    weights[:, 0], weights[:, 1] = 1.0 - w_fore, w_fore
    joints[weights[:, 0] == 0, 0] = 1  # no joint carried with zero weight only
    joints[weights[:, 1] == 0, 1] = 0
    origins = np.array([[0, 0, 0], [direction * length / 2, 0, 0], [direction * length, 0, 0]], np.float32)
    ibm = np.tile(np.eye(4, dtype=np.float32), (3, 1, 1))
    ibm[:, :3, 3] = -origins
    gb = GltfBuilder()
    attrs = {"POSITION": gb.add_accessor(pos, FLOAT, min_max=True, target=ARRAY_BUFFER),
             "JOINTS_0": gb.add_accessor(joints, UNSIGNED_BYTE, target=ARRAY_BUFFER),
             "WEIGHTS_0": gb.add_accessor(weights, FLOAT, target=ARRAY_BUFFER)}
    indices = gb.add_accessor(faces.astype(np.uint32).reshape(-1), UNSIGNED_INT, target=ELEMENT_ARRAY_BUFFER)
    gb.add("meshes", {"primitives": [{"attributes": attrs, "indices": indices}]})
    gb.add("nodes", {"name": "UpperArm", "children": [1]})
    gb.add("nodes", {"name": "ForeArm", "translation": [direction * length / 2, 0.0, 0.0], "children": [2]})
    gb.add("nodes", {"name": "Hand", "translation": [direction * length / 2, 0.0, 0.0]})
    gb.add("nodes", {"name": "limb", "mesh": 0, "skin": 0})
    gb.add("skins", {"joints": [0, 1, 2],
                     "inverseBindMatrices": gb.add_accessor(ibm, FLOAT)})
    gb.gltf["scenes"] = [{"nodes": [0, 3]}]
    gb.gltf["scene"] = 0
    return gb.save(folder, name)


def weights_json(*args) -> dict:
    result = run("weights", *args, "--json", "--force")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def bake_dw(path: Path, out: Path) -> dict:
    """The manifest of a CLI bake of ``twist180`` with lbs and dw (positions only)."""
    result = run("bake", path, "--clip", "twist180", "--method", "lbs,dw", "--outputs", "positions", "-o", out,
                 "--force", "--json")
    assert result.exit_code == 0, result.output
    return json.loads((out / "manifest.json").read_text())


# --------------------------------------------------------------------------------------------
# item 4: flat limbs


def test_flat_cm_tube_falls_back_to_the_falloff(tmp_path):
    path = tube_limb(tmp_path, "flat")
    # the truth: K = 0 at every side vertex of a tube whose quads are rectangles (to rounding)
    report = weights_json(path, "-o", tmp_path / "flat.dw.glb", "--no-tune")
    entry = report["twist_joints"][0]
    assert entry["selection"] == "falloff" and "rounding noise" in entry["selection_reason"]
    # every vertex of the region that has upper-arm weight and falloff > 0 takes some of it
    asset = load_asset(path)
    prim = asset.primitives[0]
    s = -prim.positions[:, 0] - 30.0  # axial distance from the elbow along the upper arm's direction
    region = np.abs(s) <= DEFAULTS.reach * 30.0
    assert entry["region_vertices"] == int(region.sum())
    movable = region & (np.abs(s) < DEFAULTS.reach * 30.0 - 1.0) & (prim.weights[:, 0] > 1e-3)
    dw = load_asset(tmp_path / "flat.dw.glb").primitives[0]
    fore = np.sum(np.where(dw.twist_joints == 1, dw.twist_weights, 0.0), axis=1)
    assert np.all(fore[movable] > np.sum(np.where(prim.joints == 1, prim.weights, 0.0), axis=1)[movable] + 1e-4)
    assert entry["changed_vertices"] >= int(movable.sum()) > 0
    # the text report and the record say so too
    text = run("weights", path, "-o", tmp_path / "flat2.dw.glb", "--no-tune", "--force")
    assert "selection: the falloff alone over the region" in text.output
    extras = load_asset(tmp_path / "flat.dw.glb").extras["dwskin"]
    assert extras["twist_joints"][0]["selection"] == "falloff"


def test_bumped_tube_is_separated_by_curvature(tmp_path):
    path = tube_limb(tmp_path, "bump", bump=0.15)
    entry = weights_json(path, "-o", tmp_path / "bump.dw.glb", "--no-tune")["twist_joints"][0]
    assert "selection" not in entry
    # the percentile rule as SPEC §1.3 says: vertices above the median |K| of the region
    assert 0 < entry["changed_vertices"] < entry["region_vertices"]


# --------------------------------------------------------------------------------------------
# item 5: tuning


def test_rigid_limb_keeps_the_original_weights(tmp_path):
    path = tube_limb(tmp_path, "rigid", length=2.0, radius=0.12, direction=1.0, bump=0.12, rigid=True)
    untuned = bake_dw(_weights(path, tmp_path / "default.dw.glb", "--no-tune"), tmp_path / "default.bake")
    collapse = {m: untuned["metrics"][m]["collapse"]["ForeArm"]["min"] for m in ("lbs", "dw")}
    # the fixture's premise: rigid weights do not collapse, the default rotation weights do
    assert collapse["lbs"] == pytest.approx(1.0, abs=1e-3) and collapse["dw"] < collapse["lbs"] - 0.05
    report = weights_json(path, "-o", tmp_path / "tuned.dw.glb")
    entry = report["twist_joints"][0]
    assert entry["tuning"]["chosen"] == "original" and entry["changed_vertices"] == 0
    assert "kept the original weights" in entry["tuning"]["reason"]
    assert entry["tuning"]["defaults"]["objective"] == pytest.approx(collapse["dw"], abs=1e-6)
    text = run("weights", path, "-o", tmp_path / "tuned2.dw.glb", "--force")
    assert "kept the original weights" in text.output
    tuned = bake_dw(tmp_path / "tuned.dw.glb", tmp_path / "tuned.bake")
    assert tuned["metrics"]["dw"]["collapse"]["ForeArm"]["min"] == collapse["lbs"]


def _weights(path: Path, out: Path, *args) -> Path:
    result = run("weights", path, "-o", out, "--force", *args)
    assert result.exit_code == 0, result.output
    return out


def test_tuning_beats_the_defaults_on_the_arm_as_the_bake_measures(tmp_path):
    tuned_path = _weights(ARM, tmp_path / "tuned.dw.glb")
    default_path = _weights(ARM, tmp_path / "default.dw.glb", "--no-tune")
    tuned, default = bake_dw(tuned_path, tmp_path / "tuned.bake"), bake_dw(default_path, tmp_path / "default.bake")
    got = tuned["metrics"]["dw"]["collapse"]["ForeArm"]["min"]
    before = default["metrics"]["dw"]["collapse"]["ForeArm"]["min"]
    assert got >= before + MARGIN
    extras = load_asset(tuned_path).extras["dwskin"]
    entry = extras["twist_joints"][0]
    record = entry["tuning"]
    assert record["chosen"] == "tuned"
    # the tuner's own prediction is what the bake measures: the same kernels and metrics
    assert record["best"]["objective"] == pytest.approx(got, abs=1e-5)
    assert record["defaults"]["objective"] == pytest.approx(before, abs=1e-5)
    assert record["baseline"]["objective"] == pytest.approx(tuned["metrics"]["lbs"]["collapse"]["ForeArm"]["min"],
                                                            abs=1e-5)
    assert record["gain"] == pytest.approx(record["best"]["objective"] - record["baseline"]["objective"], abs=1e-6)
    assert extras["tuning"]["sweep_deg"] == list(SWEEP_DEG) and extras["tuning"]["margin"] == MARGIN
    # item 7: one definition of "changed vertices" for the weights report and the bake's manifest
    for path, manifest in ((tuned_path, tuned), (default_path, default)):
        recorded = load_asset(path).extras["dwskin"]["twist_joints"][0]
        assert manifest["regions"][0]["changed_vertices"] == recorded["changed_vertices"] > 0
        assert manifest["regions"][0]["region_vertices"] == recorded["region_vertices"]


def test_tuned_record_round_trips(tmp_path):
    out = _weights(ARM, tmp_path / "tuned.dw.glb")
    asset = load_asset(out)
    entry = asset.extras["dwskin"]["twist_joints"][0]
    own = recorded_joint_params(asset)["ForeArm"]
    assert own.to_json() == entry["parameters"]
    assert own != DEFAULTS  # the arm's tuned parameters differ from the defaults
    rig = build_rig(asset)
    assert rig.source == "file"
    assert rig.info[0]["parameters"] == entry["parameters"]
    assert rig.info[0]["region_vertices"] == entry["region_vertices"]
    # re-computing with the recorded per-joint parameters gives the file's weights
    again = build_rig(load_asset(ARM), params=[own], recompute=True).primitives[0]
    np.testing.assert_allclose(asset.primitives[0].twist_weights.sum(axis=1), 1.0, atol=1e-6)
    carried = asset.primitives[0]
    np.testing.assert_allclose(np.sum(np.where(carried.twist_joints == 1, carried.twist_weights, 0.0), axis=1),
                               np.sum(np.where(again.rot_joints == 1, again.rot_weights, 0.0), axis=1), atol=1e-6)


def test_no_tune_and_explicit_options_are_the_untuned_code_path(tmp_path):
    library = tmp_path / "library.dw.glb"
    write_rotation_weights(ARM, library)  # the library's default: no tuning, the defaults
    assert _weights(ARM, tmp_path / "no-tune.dw.glb", "--no-tune").read_bytes() == library.read_bytes()
    # an explicit option (here the default value itself) turns tuning off
    assert _weights(ARM, tmp_path / "reach.dw.glb", "--reach", "0.5").read_bytes() == library.read_bytes()
    other = tmp_path / "other.dw.glb"
    write_rotation_weights(ARM, other, params=replace(DEFAULTS, strength=0.6))
    assert _weights(ARM, tmp_path / "strength.dw.glb", "--strength", "0.6").read_bytes() == other.read_bytes()
    extras = load_asset(library).extras["dwskin"]
    assert "tuning" not in extras and "tuning" not in extras["twist_joints"][0]


def test_a_character_with_two_skins_and_rigid_parts_tunes_every_joint(tmp_path):
    from tests.characters import humanoid

    c = humanoid(tmp_path, "robot", style="robot")  # primitives with no rows in a joint's region
    report = weights_json(c.path, "-o", tmp_path / "robot.dw.glb")
    assert sorted(t["name"] for t in report["twist_joints"]) == sorted(c.twist_joints)
    for entry in report["twist_joints"]:
        assert entry["tuning"]["chosen"] in ("tuned", "original")
        assert entry["tuning"]["best"]["objective"] >= entry["tuning"]["defaults"]["objective"]
