"""The methods side by side on the arm sample (issues: the paper's method, and beyond it).

Independent truths: the arm is built with its elbow at x = 1 and a 0.5 / 0.5 ring there, the
procedural clips' schedules are known in closed form (bend first, then twist), and the
paper's rule says a bend keeps the original weights, so ``dw`` must equal ``lbs`` bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh

from dwskin.annotate import write_rotation_weights
from dwskin.bake import bake, bake_positions
from dwskin.gltf import load_asset
from dwskin.motion import BLEND_RAMP

from tests.validator import assert_valid

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
ALL = ["lbs", "dw", "dw-blend", "dw-twist", "dqs"]


@pytest.fixture(scope="module")
def arm_dw(tmp_path_factory):
    out = tmp_path_factory.mktemp("weights") / "arm.dw.glb"
    report = write_rotation_weights(ARM, out)
    return out, report


def test_weights_change_only_the_elbow_region(arm_dw):
    out, report = arm_dw
    before = load_asset(ARM).primitives[0]
    after = load_asset(out).primitives[0]
    x = before.positions[:, 0]
    # the region: vertices of UpperArm or ForeArm within reach (0.5) × upper-arm length (1) of x = 1
    region = np.abs(x - 1.0) <= 0.5 + 1e-9
    fore_before = np.sum(np.where(before.joints == 1, before.weights, 0), axis=1)
    fore_after = np.sum(np.where(after.twist_joints == 1, after.twist_weights, 0), axis=1)
    np.testing.assert_allclose(after.twist_weights.sum(axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(fore_after[~region], fore_before[~region], atol=1e-7)
    assert np.all(fore_after[region] >= fore_before[region] - 1e-7)
    assert np.count_nonzero(fore_after[region] > fore_before[region] + 1e-3) > 100
    # the original weights and every original attribute come back unchanged
    np.testing.assert_array_equal(after.weights, before.weights)
    np.testing.assert_array_equal(after.positions, before.positions)
    np.testing.assert_array_equal(after.normals, before.normals)
    entry = report["twist_joints"][0]
    assert entry["name"] == "ForeArm" and entry["region_vertices"] == int(region.sum())
    assert 0 < entry["changed_vertices"] <= entry["region_vertices"]
    assert after.curvature is not None and np.isfinite(after.curvature).all()


def test_weights_output_is_valid_and_loads_elsewhere(arm_dw):
    out, report = arm_dw
    assert_valid(out)
    gltf = pygltflib.GLTF2().load(str(out))
    attrs = gltf.meshes[0].primitives[0].attributes
    assert getattr(attrs, "_JOINTS_TWIST_0") is not None and getattr(attrs, "_CURVATURE") is not None
    assert gltf.asset.extras["dwskin"]["parameters"]["reach"] == 0.5
    assert gltf.animations[0].name == "wave" and gltf.materials[0].name == "skin"
    scene = trimesh.load(out)
    assert sum(len(g.vertices) for g in scene.geometry.values()) == 3986


def test_bake_reads_rotation_weights_from_the_file(arm_dw, tmp_path):
    out, _ = arm_dw
    manifest = bake(out, "twist180", ["dw"], fps=10, outdir=tmp_path / "b", outputs=["positions"])
    assert manifest["parameters"]["rotation_weights"] == "file"
    from_file = np.load(tmp_path / "b" / "dw" / "positions.npy")
    np.testing.assert_array_equal(from_file, bake_positions(ARM, "twist180", "dw", fps=10))


def test_bend_keeps_the_original_weights():
    lbs = bake_positions(ARM, "bend135", "lbs", fps=15)
    for method in ("dw", "dw-twist"):
        np.testing.assert_array_equal(bake_positions(ARM, "bend135", method, fps=15), lbs)


def test_twist_changes_dw_only_inside_the_region():
    lbs = bake_positions(ARM, "twist180", "lbs", fps=10)
    dw = bake_positions(ARM, "twist180", "dw", fps=10)
    # a pure twist is all twist: dw-blend's factor is 1 wherever dw switches, once the twist passes
    # the factor's ramp from the bind pose; below it LBS, linear in the weights, puts dw-blend at
    # lbs + b·(dw − lbs)
    blended = bake_positions(ARM, "twist180", "dw-blend", fps=10)
    twist = np.radians(np.linspace(0, 180, len(dw)))  # twist180's schedule at 10 fps over 2 s
    b = np.minimum(twist / BLEND_RAMP, 1) ** 2 * (3 - 2 * np.minimum(twist / BLEND_RAMP, 1))
    assert b[-1] == 1
    np.testing.assert_allclose(blended, lbs + b[:, None, None] * (dw - lbs), atol=2e-6)
    x = load_asset(ARM).primitives[0].positions[:, 0]
    region = np.abs(x - 1.0) <= 0.5 + 1e-9
    moved = np.abs(dw - lbs).max(axis=(0, 2)) > 0
    assert moved.any()
    assert not moved[~region].any()


@pytest.fixture(scope="module")
def manifests(tmp_path_factory):
    root = tmp_path_factory.mktemp("methods")
    return {clip: bake(ARM, clip, ALL, fps=30, outdir=root / clip, outputs=["positions"])
            for clip in ("twist180", "bend135", "bend90-twist180")}


def test_classes_of_bend_then_twist(manifests):
    m = manifests["bend90-twist180"]
    half = m["clip"]["duration"] / 2
    for frame in m["frames"]:
        joint = frame["joints"][0]
        if frame["index"] == 0:
            assert joint["class"] == "rest" and joint["dw_weights"] == "original"
        elif frame["time"] <= half + 1e-9:
            assert joint["class"] == "bend", frame
            assert joint["dw_weights"] == "original"
            assert abs(joint["twist_deg"]) < 1e-6
        else:
            assert joint["class"] == "twist", frame
            assert joint["dw_weights"] == "rotation"
            assert joint["swing_deg"] == pytest.approx(90.0, abs=1e-6)
    assert m["frames"][-1]["joints"][0]["twist_deg"] == pytest.approx(180.0, abs=1e-6)


def test_collapse_ratios_at_180_degrees(manifests):
    metrics = manifests["twist180"]["metrics"]
    collapse = {method: metrics[method]["collapse"]["ForeArm"] for method in ALL}
    assert collapse["lbs"]["min"] < 0.1
    assert collapse["dw-twist"]["min"] >= 0.95
    assert collapse["dqs"]["min"] >= 0.95
    # dw keeps a collapsed ring too (a linear blend of a bone and its half-turned copy), but the
    # rotation weights move it off the joint towards the upper arm: reported, not hidden
    assert collapse["dw"]["min"] < 0.5
    assert collapse["lbs"]["where"] == pytest.approx(0.0, abs=2.0 / 64)
    assert collapse["dw"]["where"] < -2.0 / 64


def test_bend_fidelity_and_dqs_bulge(manifests):
    metrics = manifests["bend135"]["metrics"]
    assert metrics["dw"]["bend_fidelity"]["max"] == 0.0
    assert metrics["dw-twist"]["bend_fidelity"]["max"] == 0.0
    # DQS keeps more volume than LBS in a bend (its known bulge), and says how much
    assert metrics["dqs"]["volume_ratio"]["min"] > metrics["lbs"]["volume_ratio"]["min"]
    assert np.isfinite(metrics["dqs"]["volume_ratio"]["max"])


def test_dw_pops_at_the_switch_and_the_others_do_not(manifests):
    m = manifests["bend90-twist180"]
    switch = next(f["index"] for f in m["frames"] if f["joints"][0]["class"] == "twist")
    pops = {method: m["metrics"][method]["pop"] for method in ALL}
    assert pops["dw"]["frame"] == switch
    assert pops["dw"]["per_frame"][switch] > 2.0 * max(pops["dw-blend"]["max"], pops["dw-twist"]["max"])
    assert pops["dw-blend"]["max"] < 2.5 and pops["dw-twist"]["max"] < 2.5
