"""Twist-joint detection (names of each convention, limb chains, --joint) and bone axes."""

from __future__ import annotations

import numpy as np
import pytest

from dwskin.asset import Asset, Node, Skin
from dwskin.errors import OptionError
from dwskin.transforms import quat_from_axis_angle, trs_to_matrix
from dwskin.twist import (bone_axis, find_twist_joints, limb_chains, rest_global_matrices,
                          subtree_skin_indices)

from tests.paths import ASSETS as SHARED_ASSETS


def make_asset(spec, non_joints=()):
    """spec: list of (name, parent name or None, translation, rotation or None), in order."""
    index = {name: i for i, (name, *_rest) in enumerate(spec)}
    nodes = []
    for i, (name, parent, t, r) in enumerate(spec):
        t = np.asarray(t, dtype=float)
        r = np.array([0, 0, 0, 1.0]) if r is None else np.asarray(r, dtype=float)
        s = np.ones(3)
        nodes.append(Node(index=i, name=name, parent=-1 if parent is None else index[parent],
                          children=[], translation=t, rotation=r, scale=s,
                          matrix=trs_to_matrix(t, r, s)))
    for n in nodes:
        if n.parent >= 0:
            nodes[n.parent].children.append(n.index)
    joints = np.array([i for i, (name, *_r) in enumerate(spec) if name not in non_joints])
    skin = Skin(index=0, name="skin", joints=joints, inverse_bind=np.tile(np.eye(4), (len(joints), 1, 1)))
    return Asset(path="mem", sha256="", nodes=nodes, skins=[skin], primitives=[], animations=[],
                 scene_roots=[0])


def limb(names, root, step):
    """A chain of joints below ``root``, each offset by ``step`` from its parent."""
    out, parent = [], root
    for n in names:
        out.append((n, parent, step, None))
        parent = n
    return out


def found(asset, names=None):
    return [tj.name for tj in find_twist_joints(asset, names)]


def mixamo():
    p = "mixamorig:"
    spec = [(p + "Hips", None, (0, 1, 0), None)]
    spec += limb([p + "Spine", p + "Spine1", p + "Spine2"], p + "Hips", (0, 0.1, 0))
    spec += limb([p + "Neck", p + "Head"], p + "Spine2", (0, 0.1, 0))
    for side, sx in (("Left", 1), ("Right", -1)):
        spec += limb([p + side + n for n in ("Shoulder", "Arm", "ForeArm", "Hand")], p + "Spine2",
                     (sx * 0.15, 0, 0))
        spec += [(p + side + "ForeArmTwist", p + side + "ForeArm", (sx * 0.1, 0, 0), None)]
        spec += limb([p + side + f"HandIndex{i}" for i in (1, 2, 3)], p + side + "Hand", (sx * 0.03, 0, 0))
        spec += limb([p + side + f"HandThumb{i}" for i in (1, 2, 3)], p + side + "Hand", (sx * 0.02, 0, 0.02))
        spec += limb([p + side + n for n in ("UpLeg", "Leg", "Foot", "ToeBase", "Toe_End")], p + "Hips",
                     (sx * 0.1, -0.4, 0))
    return make_asset(spec)


def test_mixamo_forearm_and_leg_by_name():
    a = mixamo()
    tjs = find_twist_joints(a)
    assert sorted(t.name for t in tjs) == sorted(
        "mixamorig:" + n for n in ("LeftForeArm", "RightForeArm", "LeftLeg", "RightLeg"))
    reasons = {t.name.split(":")[1]: t.reason for t in tjs}
    assert reasons["LeftForeArm"] == "name: forearm"
    assert reasons["RightLeg"] == "name: leg"
    for t in tjs:
        assert a.nodes[t.parent].name == a.nodes[a.nodes[t.joint].parent].name


def test_vrm_names():
    spec = [("hips", None, (0, 1, 0), None)]
    spec += limb(["spine", "chest"], "hips", (0, 0.2, 0))
    spec += limb(["neck", "head"], "chest", (0, 0.1, 0))
    for side, sx in (("left", 1), ("right", -1)):
        spec += limb([side + "Shoulder", side + "UpperArm", side + "LowerArm", side + "Hand"], "chest", (sx * 0.2, 0, 0))
        spec += limb([side + "UpperLeg", side + "LowerLeg", side + "Foot", side + "Toes"], "hips", (sx * 0.1, -0.4, 0))
    assert found(make_asset(spec)) == ["leftLowerArm", "leftLowerLeg", "rightLowerArm", "rightLowerLeg"]


def test_rigify_names_take_the_first_segment():
    spec = [("DEF-spine", None, (0, 1, 0), None)]
    spec += limb(["DEF-spine.001", "DEF-spine.002"], "DEF-spine", (0, 0.2, 0))
    for s, sx in (("L", 1), ("R", -1)):
        spec += limb([f"DEF-upper_arm.{s}", f"DEF-forearm.{s}", f"DEF-forearm.{s}.001", f"DEF-hand.{s}"],
                     "DEF-spine.002", (sx * 0.2, 0, 0))
        spec += limb([f"DEF-thigh.{s}", f"DEF-thigh.{s}.001", f"DEF-shin.{s}", f"DEF-shin.{s}.001", f"DEF-foot.{s}"],
                     "DEF-spine", (sx * 0.1, -0.25, 0))
    assert found(make_asset(spec)) == ["DEF-forearm.L", "DEF-shin.L", "DEF-forearm.R", "DEF-shin.R"]


def test_unreal_and_other_spellings_skip_twist_helpers():
    spec = [("pelvis", None, (0, 1, 0), None)]
    spec += limb(["spine_01", "spine_02"], "pelvis", (0, 0.2, 0))
    for s, sx in (("l", 1), ("r", -1)):
        spec += limb([f"upperarm_{s}", f"lowerarm_{s}", f"hand_{s}"], "spine_02", (sx * 0.3, 0, 0))
        spec += [(f"lowerarm_twist_01_{s}", f"lowerarm_{s}", (sx * 0.1, 0, 0), None),
                 (f"upperarm_twist_01_{s}", f"upperarm_{s}", (sx * 0.1, 0, 0), None)]
        spec += limb([f"thigh_{s}", f"calf_{s}", f"foot_{s}"], "pelvis", (sx * 0.1, -0.4, 0))
        spec += [(f"calf_twist_01_{s}", f"calf_{s}", (0, -0.1, 0), None)]
    assert found(make_asset(spec)) == ["lowerarm_l", "calf_l", "lowerarm_r", "calf_r"]
    spec = [("Root", None, (0, 0, 0), None)]
    spec += limb(["L_Shoulder", "L_Elbow", "L_Wrist"], "Root", (0.3, 0, 0))
    spec += limb(["R_Hip", "R_Knee", "R_Ankle"], "Root", (-0.1, -0.4, 0))
    spec += limb(["Bip01 L Thigh", "Bip01 L Calf", "Bip01 L Foot"], "Root", (0.1, -0.4, 0))
    spec += limb(["LeftUpperLeg", "LeftLowerLeg", "LeftFoot"], "Root", (0.2, -0.4, 0))
    assert found(make_asset(spec)) == ["L_Elbow", "R_Knee", "Bip01 L Calf", "LeftLowerLeg"]


def humanoid_unnamed(prefix=""):
    """RiggedFigure's tree: torso_1 {torso_2 > torso_3 {neck_1 > neck_2, arm L/R x3}, leg L/R x4}."""
    q = prefix
    spec = [(q + "t1", None, (0, 1, 0), None), (q + "t2", q + "t1", (0, 0.2, 0), None),
            (q + "t3", q + "t2", (0, 0.2, 0), None)]
    spec += limb([q + "n1", q + "n2"], q + "t3", (0, 0.1, 0))
    for s, sx in (("L", 1), ("R", -1)):
        spec += limb([f"{q}a{s}1", f"{q}a{s}2", f"{q}a{s}3"], q + "t3", (sx * 0.3, 0, 0))
        spec += limb([f"{q}l{s}1", f"{q}l{s}2", f"{q}l{s}3", f"{q}l{s}5"], q + "t1", (sx * 0.1, -0.4, 0))
    return make_asset(spec)


def test_limb_chain_rule_on_synthetic_humanoid():
    a = humanoid_unnamed()
    names = {tj.name: tj.reason for tj in find_twist_joints(a)}
    assert sorted(names) == ["aL2", "aR2", "lL2", "lR2"]
    assert names["aL2"] == "limb chain aL1 > aL2 > aL3: mirrored by aR1"
    chains = [[a.nodes[j].name for j in c] for c in limb_chains(a)]
    # torso_2 > torso_3 ends at the branching joint: two joints, no twist joint
    assert ["t2", "t3"] in chains and ["n1", "n2"] in chains
    assert ["lL1", "lL2", "lL3", "lL5"] in chains


def test_non_joint_children_do_not_count_and_root_joint_needs_joint_parent():
    spec = [("scene", None, (0, 0, 0), None), ("j1", "scene", (0, 1, 0), None),
            ("j2", "j1", (1, 0, 0), None), ("j3", "j2", (1, 0, 0), None),
            ("prop", "j2", (0, 0, 1), None), ("j4", "j3", (1, 0, 0), None),
            ("k2", "j1", (-1, 0, 0), None), ("k3", "k2", (-1, 0, 0), None), ("k4", "k3", (-1, 0, 0), None)]
    a = make_asset(spec, non_joints=("scene", "prop"))
    # j2 has one joint child (prop is not a joint), so j2 > j3 > j4 is one chain
    assert found(a) == ["j3", "k3"]
    # a named forearm directly below a non-joint root has no parent bone
    b = make_asset([("root", None, (0, 0, 0), None), ("forearm", "root", (1, 0, 0), None),
                    ("hand", "forearm", (1, 0, 0), None)], non_joints=("root",))
    assert found(b) == []


def test_fox_like_rig_names_then_chains_and_tail_excluded():
    spec = [("root", None, (0, 0, 0), None), ("_rootJoint", "root", (0, 0, 0), None),
            ("b_Root_00", "_rootJoint", (0, 0, 0), None), ("b_Hip_01", "b_Root_00", (0, 1, 0), None)]
    spec += limb(["b_Spine01_02", "b_Spine02_03"], "b_Hip_01", (0, 0, 0.3))
    spec += limb(["b_Neck_04", "b_Head_05"], "b_Spine02_03", (0, 0.2, 0.1))
    spec += limb(["b_RightUpperArm_06", "b_RightForeArm_07", "b_RightHand_08"], "b_Spine02_03", (-0.1, -0.3, 0))
    spec += limb(["b_LeftUpperArm_09", "b_LeftForeArm_010", "b_LeftHand_011"], "b_Spine02_03", (0.1, -0.3, 0))
    spec += limb(["b_Tail01_012", "b_Tail02_013", "b_Tail03_014"], "b_Hip_01", (0, 0, -0.2))
    spec += limb(["b_LeftLeg01_015", "b_LeftLeg02_016", "b_LeftFoot01_017", "b_LeftFoot02_018"], "b_Hip_01", (0.1, -0.3, 0))
    spec += limb(["b_RightLeg01_019", "b_RightLeg02_020", "b_RightFoot01_021", "b_RightFoot02_022"], "b_Hip_01", (-0.1, -0.3, 0))
    a = make_asset(spec, non_joints=("root",))
    tjs = {t.name: t.reason for t in find_twist_joints(a)}
    assert tjs == {"b_RightForeArm_07": "name: forearm", "b_LeftForeArm_010": "name: forearm",
                   "b_LeftLeg02_016": "limb chain b_LeftLeg01_015 > b_LeftLeg02_016 > b_LeftFoot01_017 > "
                                      "b_LeftFoot02_018: mirrored by b_RightLeg01_019",
                   "b_RightLeg02_020": "limb chain b_RightLeg01_019 > b_RightLeg02_020 > b_RightFoot01_021 > "
                                       "b_RightFoot02_022: mirrored by b_LeftLeg01_015"}


def test_bare_leg_name_yields_to_the_chain():
    # "LeftLeg" here is the thigh: its parent is no thigh and the chain picks LeftLegB
    spec = [("Hips", None, (0, 1, 0), None), ("Spine", "Hips", (0, 0.2, 0), None)]
    spec += limb(["LeftLeg", "LeftLegB", "LeftFoot"], "Hips", (0.1, -0.4, 0))
    spec += limb(["Right_Leg", "RightLegB", "RightFoot"], "Hips", (-0.1, -0.4, 0))
    assert found(make_asset(spec)) == ["LeftLegB", "RightLegB"]


def test_explicit_joints_exact_then_case_insensitive_and_errors():
    a = humanoid_unnamed()
    assert found(a, ["aL2"]) == ["aL2"]
    assert [t.reason for t in find_twist_joints(a, ["al2", "LL3"])] == ["--joint", "--joint"]
    assert found(a, ["al2", "LL3"]) == ["aL2", "lL3"]
    with pytest.raises(OptionError) as e:
        find_twist_joints(a, ["elbow"])
    assert "elbow" in e.value.line() and "aR2" in e.value.line() and "t1" in e.value.line()
    with pytest.raises(OptionError, match="parent"):
        find_twist_joints(a, ["t1"])


def test_bone_axis_from_child_in_local_frame():
    rz90 = quat_from_axis_angle(np.array([0, 0, 1.0]), np.array(np.pi / 2))
    spec = [("p", None, (0, 0, 0), None), ("c", "p", (1, 0, 0), rz90),
            ("d", "c", (3, 0, 0), None)]
    a = make_asset(spec)
    g = rest_global_matrices(a)
    # world: c at (1,0,0), its x axis points along world +y, d at (1,3,0)
    np.testing.assert_allclose(g[2][:3, 3], [1, 3, 0], atol=1e-12)
    child, axis = bone_axis(a, 1, g)
    assert child == 2
    np.testing.assert_allclose(axis, [1, 0, 0], atol=1e-12)
    # leaf: local +Y
    assert bone_axis(a, 2, g)[0] == -1
    np.testing.assert_allclose(bone_axis(a, 2, g)[1], [0, 1, 0])
    tj = find_twist_joints(a, ["c"])[0]
    assert (tj.joint, tj.parent, tj.axis_child) == (1, 0, 2)


def test_bone_axis_picks_child_most_in_line():
    spec = [("p", None, (0, 0, 0), None), ("c", "p", (1, 0, 0), None),
            ("side", "c", (0, 0.5, 0), None), ("on", "c", (2, 0.2, 0), None)]
    a = make_asset(spec)
    child, axis = bone_axis(a, 1, rest_global_matrices(a))
    assert a.nodes[child].name == "on"
    np.testing.assert_allclose(axis, np.array([2, 0.2, 0]) / np.hypot(2, 0.2))


def test_subtree_skin_indices():
    a = humanoid_unnamed()
    skin = a.skins[0].joints
    c = next(i for i, n in enumerate(a.nodes) if n.name == "lL2")
    got = sorted(a.nodes[skin[i]].name for i in subtree_skin_indices(a, skin, c))
    assert got == ["lL2", "lL3", "lL5"]


# --- the real Khronos assets ------------------------------------------------------------

ASSETS = str(SHARED_ASSETS)
EXPECTED = {
    "RiggedFigure/RiggedFigure.glb": {n: "limb chain" for n in
                                      ("arm_joint_L_2", "arm_joint_R_2", "leg_joint_L_2", "leg_joint_R_2")},
    "CesiumMan/CesiumMan.glb": {n: "limb chain" for n in
                                ("Skeleton_arm_joint_L__3_", "Skeleton_arm_joint_R__2_", "leg_joint_L_2",
                                 "leg_joint_R_2")},
    "Fox/Fox.glb": {"b_LeftForeArm_010": "name: forearm", "b_RightForeArm_07": "name: forearm",
                    "b_LeftLeg02_016": "limb chain", "b_RightLeg02_020": "limb chain"},
    "RiggedSimple/RiggedSimple.glb": {},
    "SimpleSkin/SimpleSkin.gltf": {},
}


def _load(rel):
    import os

    from dwskin.gltf_io import load_asset

    path = os.path.join(ASSETS, rel)
    if not os.path.exists(path):
        pytest.skip(f"{path} not present")
    return load_asset(path)


@pytest.mark.parametrize("rel", sorted(EXPECTED))
def test_detection_on_real_assets(rel):
    a = _load(rel)
    tjs = find_twist_joints(a)
    assert sorted(t.name for t in tjs) == sorted(EXPECTED[rel])
    for t in tjs:
        assert t.reason.startswith(EXPECTED[rel][t.name])
        child = a.nodes[t.axis_child]
        assert child.parent == t.joint and t.parent == a.nodes[t.joint].parent
        # the bone axis is the child's offset in the joint's frame (all these nodes have unit scale)
        np.testing.assert_allclose(a.nodes[t.joint].scale, 1, atol=1e-5)
        np.testing.assert_allclose(t.axis_local, child.translation / np.linalg.norm(child.translation),
                                   atol=1e-6)


def test_explicit_joint_on_rigged_simple():
    a = _load("RiggedSimple/RiggedSimple.glb")
    tj = find_twist_joints(a, ["NODE3"])[0]
    assert (tj.name, a.nodes[tj.parent].name, tj.axis_child) == ("node3", "node2", -1)
    np.testing.assert_allclose(tj.axis_local, [0, 1, 0])
