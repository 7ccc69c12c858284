"""Twist joints one above another, and rigs whose rest pose is not the bind pose (issue 13, items 1 and 6).

Independent truths: a vertex weighted to one joint alone moves rigidly with that joint's global
matrix (glTF §3.7.3), whatever the method; with every twist at zero ``dw-twist`` is ``lbs``; a
forearm that neither bends nor twists against its upper arm is at rest however the spine above
it turns; and ``dw-blend``'s factor is continuous, so a tiny motion moves the mesh no more than
``lbs`` moves it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dwskin.bake import bake
from dwskin.deform import skin_chunk, twist_application_order
from dwskin.gltf import load_asset
from dwskin.motion import BLEND_RAMP, blend_factor
from dwskin.plan import plan_clip
from dwskin.transforms import quat_from_axis_angle, quat_multiply
from dwskin.weights import weight_change

from tests.characters import tube as characters_tube
from tests.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_SHORT, GltfBuilder

X, Y, Z = np.eye(3)


def tube(start, direction, length, radius=0.12):
    """:func:`tests.characters.tube` from ``start`` along ``direction`` for ``length``."""
    start = np.asarray(start, float)
    return characters_tube(start, start + length * np.asarray(direction, float), radius, segments=30, ring=16)


def blend(axial, at, width=0.6):
    """Share (n,) of the lower joint across a joint at axial ``at``: 0 → 1 over ``width``."""
    return np.clip((axial - (at - width / 2)) / width, 0.0, 1.0)


def spine_and_arm(folder: Path, keys: list[dict] | None = None, name="nested") -> Path:
    """Hips (origin) → Spine1 (y 1) → Shoulder (y 2) → UpperArm → ForeArm (x 1) → Hand (x 2):
    a body tube along +Y (Hips / Spine1 blended at y 1) and an arm tube along +X from the
    shoulder (UpperArm / ForeArm blended at x 1, ForeArm / Hand at x 2). Spine1 and ForeArm are
    nested twist joints. ``keys``: per animated joint name, ``{"node": name, "times": [...],
    "rotations": [[x, y, z, w], ...]}``."""
    b = GltfBuilder()
    body, body_faces, ya = tube([0, -0.3, 0], Y, 2.3)
    arm, arm_faces, xa = tube([0.1, 2.0, 0], X, 2.4)
    xa = xa + 0.1
    joints = np.zeros((len(body) + len(arm), 4), np.int64)
    weights = np.zeros((len(body) + len(arm), 4))
    # body: Hips (0) → Spine1 (1) across y = 1 (axial 1.3), all Spine1 above
    share = blend(ya, 1.3)
    joints[:len(body), :2] = [0, 1]
    weights[:len(body), 0], weights[:len(body), 1] = 1 - share, share
    # arm: UpperArm (3) → ForeArm (4) across x = 1, ForeArm → Hand (5) across x = 2
    fore, hand = blend(xa, 1.0), blend(xa, 2.0, 0.2)
    joints[len(body):, :3] = [3, 4, 5]
    weights[len(body):, 0] = 1 - fore
    weights[len(body):, 1] = fore - hand
    weights[len(body):, 2] = hand
    positions = np.concatenate([body, arm])
    faces = np.concatenate([body_faces, arm_faces + len(body)])
    attributes = {"POSITION": b.add_accessor(positions, FLOAT, min_max=True, target=ARRAY_BUFFER),
                  "JOINTS_0": b.add_accessor(joints, UNSIGNED_SHORT, target=ARRAY_BUFFER),
                  "WEIGHTS_0": b.add_accessor(weights, FLOAT, target=ARRAY_BUFFER)}
    b.add("meshes", {"primitives": [{"attributes": attributes, "indices": b.add_accessor(
        faces.reshape(-1), UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)}]})
    origins = {"Hips": [0, 0, 0], "Spine1": [0, 1, 0], "Shoulder": [0, 2, 0], "UpperArm": [0, 2, 0],
               "ForeArm": [1, 2, 0], "Hand": [2, 2, 0]}
    parents = {"Spine1": "Hips", "Shoulder": "Spine1", "UpperArm": "Shoulder", "ForeArm": "UpperArm", "Hand": "ForeArm"}
    names = list(origins)
    for n in names:
        here = np.array(origins[n], float) - (np.array(origins[parents[n]], float) if n in parents else 0)
        node = {"name": n, "translation": here.tolist()}
        kids = [names.index(c) for c, p in parents.items() if p == n]
        if kids:
            node["children"] = kids
        b.add("nodes", node)
    b.add("nodes", {"name": "body", "mesh": 0, "skin": 0})
    inverse_bind = np.tile(np.eye(4), (len(names), 1, 1))
    inverse_bind[:, :3, 3] = -np.array([origins[n] for n in names], float)
    b.add("skins", {"joints": list(range(len(names))), "inverseBindMatrices": b.add_accessor(inverse_bind, FLOAT)})
    b.gltf["scenes"] = [{"nodes": [0, len(names)]}]
    b.gltf["scene"] = 0
    if keys:
        channels = []
        for k in keys:
            channels.append({"node": names.index(k["node"]), "path": "rotation",
                             "times": np.asarray(k["times"], np.float32),
                             "values": np.asarray(k["rotations"], np.float32)})
        b.add_animation(channels, name="twist")
    return b.save(folder, name)


def twisting(node, axis, degrees, times):
    q = quat_from_axis_angle(np.tile(axis, (len(times), 1)), np.radians(np.asarray(degrees, float)))
    return {"node": node, "times": times, "rotations": q}


def skinned(path, method, joints=None, clip="twist"):
    """asset, plan and the (f, n, 3) positions of its one primitive with ``method``."""
    asset = load_asset(path)
    plan = plan_clip(asset, clip, fps=10, joints=joints)
    (pos, _), = skin_chunk(plan.rig, plan.pose, plan.motion, method, slice(0, len(plan.times)),
                           with_normals=False)
    return asset, plan, pos


@pytest.fixture(scope="module")
def nested(tmp_path_factory):
    times = np.linspace(0, 1, 5)
    keys = [twisting("Spine1", Y, np.linspace(0, 120, 5), times),
            twisting("ForeArm", X, np.linspace(0, -150, 5), times)]
    return spine_and_arm(tmp_path_factory.mktemp("nested"), keys)


def rigid_truth(asset, pose, joint_node):
    """(f, n, 3) every rest vertex moved by one joint's matrix ``G_j · IBM_j`` (glTF §3.7.3)."""
    prim = asset.primitives[0]
    skin = asset.skins[prim.skin]
    j = int(np.flatnonzero(skin.joints == joint_node)[0])
    m = pose.world[:, joint_node] @ skin.inverse_bind[j]
    return np.einsum("fij,nj->fni", m[:, :3, :3], prim.positions) + m[:, None, :3, 3]


def test_nested_twist_joints_are_both_taken_and_applied_deepest_first(nested):
    asset, plan, pos = skinned(nested, "dw-twist", ["Spine1", "ForeArm"])
    rig = plan.rig
    assert [tj.name for tj in rig.twist_joints] == ["Spine1", "ForeArm"]
    assert list(twist_application_order(asset, rig.twist_joints)) == [1, 0]
    pr = rig.primitives[0]
    prim = pr.prim
    scale = np.ptp(prim.positions, axis=0).max()
    # a vertex on one joint alone, in both weight sets, moves rigidly with that joint
    unchanged = weight_change(prim.joints, prim.weights, pr.rot_joints, pr.rot_weights) < 1e-9
    top = prim.joints[np.arange(prim.vertex_count), np.argmax(prim.weights, axis=1)]
    for node in (0, 2, 3, 5):  # Hips, Shoulder (none), UpperArm, Hand
        alone = unchanged & (prim.weights.max(axis=1) > 1 - 1e-9) & (top == node)
        if node == 2:
            assert not alone.any()
            continue
        assert alone.sum() > 20, node
        truth = rigid_truth(asset, plan.pose, node)
        np.testing.assert_allclose(pos[:, alone], truth[:, alone], atol=2e-5 * scale)


def test_nested_dw_twist_stays_near_lbs_where_the_weights_are_rigid(nested):
    asset, _, twisted = skinned(nested, "dw-twist", ["Spine1", "ForeArm"])
    *_, lbs = skinned(nested, "lbs", ["Spine1", "ForeArm"])
    scale = np.ptp(asset.primitives[0].positions, axis=0).max()
    # before the fix the hand flew off by more than the model's size; now only the two blend
    # regions differ (that is the method), by less than a limb's width
    assert np.abs(twisted - lbs).max() < 0.15 * scale


def test_dw_twist_is_lbs_when_no_twist_joint_twists(tmp_path):
    times = np.linspace(0, 1, 4)
    # the spine bends (about Z) and the forearm bends (about Z): no twist anywhere
    keys = [twisting("Spine1", Z, np.linspace(0, 40, 4), times), twisting("ForeArm", Z, np.linspace(0, 70, 4), times)]
    path = spine_and_arm(tmp_path, keys, "bends")
    *_, twisted = skinned(path, "dw-twist", ["Spine1", "ForeArm"])
    *_, lbs = skinned(path, "lbs", ["Spine1", "ForeArm"])
    np.testing.assert_allclose(twisted, lbs, atol=1e-5)


def test_a_turning_ancestor_neither_bends_nor_twists_the_joint_below(tmp_path):
    times = np.linspace(0, 1, 5)
    path = spine_and_arm(tmp_path, [twisting("Spine1", Y, np.linspace(0, 90, 5), times)], "spine_only")
    _, plan, _ = skinned(path, "lbs", ["Spine1", "ForeArm"])
    motion = plan.motion
    fore = [tj.name for tj in plan.rig.twist_joints].index("ForeArm")
    spine = 1 - fore
    assert set(motion.classes[:, fore]) == {"rest"}
    np.testing.assert_allclose(motion.swing[:, fore], 0.0, atol=1e-9)
    assert list(motion.classes[1:, spine]) == ["twist"] * (len(plan.times) - 1)


# --------------------------------------------------------------------------- dw-blend from the bind pose


def test_blend_factor_values_and_continuity():
    np.testing.assert_allclose(blend_factor(np.array([0.5, 0.0, 0.0, 0.3]), np.array([0.0, 2.0, 0.0, -0.3])),
                               [0, 1, 0, 0.5], atol=1e-12)
    # at the bind pose 0, with a zero slope: bounded by 3 (m / ramp)²
    m = np.logspace(-9, -2, 20)
    for share in (0.0, 0.3, 1.0):
        b = blend_factor((1 - share) * m, share * m)
        assert np.all(b <= 3 * (m / BLEND_RAMP) ** 2 + 1e-15)
    # Lipschitz: |Δb| ≤ 3/ramp · (|Δswing| + |Δtwist|) everywhere, near zero and far from it
    rng = np.random.default_rng(7)
    s = rng.uniform(0, np.pi, 20000) * rng.choice([1e-6, 1e-2, 1.0], 20000)
    t = rng.uniform(-np.pi, np.pi, 20000) * rng.choice([1e-6, 1e-2, 1.0], 20000)
    ds, dt = rng.normal(0, 1e-4, (2, 20000))
    s2 = np.abs(s + ds)
    step = np.abs(blend_factor(s2, t + dt) - blend_factor(s, t))
    assert np.all(step <= 3 / BLEND_RAMP * (np.abs(s2 - s) + np.abs(dt)) + 1e-12)


def arm_rest_not_bind(folder: Path, wiggle_deg: float) -> Path:
    """UpperArm → ForeArm → Hand along +X, bound straight (inverse binds of the T-pose) but with
    the forearm's rest rotation bent 30° and twisted 20° away from the bind pose; an "idle"
    animation moves the forearm by ``wiggle_deg`` about its rest pose."""
    b = GltfBuilder()
    positions, faces, xa = tube([0, 0, 0], X, 2.2)
    share = blend(xa, 1.0)
    joints = np.zeros((len(positions), 4), np.int64)
    joints[:, 1] = 1
    weights = np.zeros((len(positions), 4))
    weights[:, 0], weights[:, 1] = 1 - share, share
    attributes = {"POSITION": b.add_accessor(positions, FLOAT, min_max=True, target=ARRAY_BUFFER),
                  "JOINTS_0": b.add_accessor(joints, UNSIGNED_SHORT, target=ARRAY_BUFFER),
                  "WEIGHTS_0": b.add_accessor(weights, FLOAT, target=ARRAY_BUFFER)}
    b.add("meshes", {"primitives": [{"attributes": attributes, "indices": b.add_accessor(
        faces.reshape(-1), UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)}]})
    rest = quat_multiply(quat_from_axis_angle(Z, np.radians(30.0)), quat_from_axis_angle(X, np.radians(20.0)))
    b.add("nodes", {"name": "UpperArm", "children": [1]})
    b.add("nodes", {"name": "ForeArm", "translation": [1.0, 0, 0], "rotation": rest.tolist(), "children": [2]})
    b.add("nodes", {"name": "Hand", "translation": [1.0, 0, 0]})
    b.add("nodes", {"name": "arm", "mesh": 0, "skin": 0})
    inverse_bind = np.tile(np.eye(4), (3, 1, 1))
    inverse_bind[:, 0, 3] = [0.0, -1.0, -2.0]
    b.add("skins", {"joints": [0, 1, 2], "inverseBindMatrices": b.add_accessor(inverse_bind, FLOAT)})
    times = np.linspace(0, 1, 11)
    wiggle = quat_from_axis_angle(np.tile(Y, (11, 1)), np.radians(wiggle_deg * np.sin(np.linspace(0, np.pi, 11))))
    b.add_animation([{"node": 1, "path": "rotation", "times": times.astype(np.float32),
                      "values": quat_multiply(np.tile(rest, (11, 1)), wiggle).astype(np.float32)}], name="idle")
    b.gltf["scenes"] = [{"nodes": [0, 3]}]
    b.gltf["scene"] = 0
    return b.save(folder, "idle")


@pytest.mark.parametrize("wiggle", [0.01, 0.05])
def test_dw_blend_does_not_pop_when_rest_is_not_bind(tmp_path, wiggle):
    path = arm_rest_not_bind(tmp_path, wiggle)
    manifest = bake(path, "idle", ["lbs", "dw-blend"], fps=30, outdir=tmp_path / "b", outputs=["positions"])
    factors = np.array([f["joints"][0]["dw_blend_factor"] for f in manifest["frames"]])
    # measured from the bind pose the forearm is turned by ~36° all along: the share barely moves
    assert np.ptp(factors) < 0.01 and factors.min() > 0.3
    pops = {m: manifest["metrics"][m]["pop"]["max"] for m in ("lbs", "dw-blend")}
    assert pops["dw-blend"] <= pops["lbs"] * 1.05 + 1e-6, pops
    lbs = np.load(tmp_path / "b" / "lbs" / "positions.npy")
    blended = np.load(tmp_path / "b" / "dw-blend" / "positions.npy")
    step = lambda p: np.linalg.norm(np.diff(p, axis=0), axis=2).max()  # noqa: E731
    assert step(blended) <= step(lbs) * 1.05 + 1e-7
