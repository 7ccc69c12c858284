"""Twist-joint detection (names of each convention, limb chains, --joint) and bone axes."""

from __future__ import annotations

import numpy as np
import pytest

from dwskin.asset import Asset, Node, Skin
from dwskin.errors import OptionError
from dwskin.transforms import quat_from_axis_angle, trs_to_matrix
from dwskin.twist import (bone_axis, classify_chains, find_twist_joints, limb_chains, rest_global_matrices,
                          skin_joint_set, subtree_skin_indices)

from tests import skeletons as S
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
    # equal bones down the legs: a tie, whose first joint stays the pick when turned and scaled
    spec = [(n.name, a.nodes[n.parent].name if n.parent >= 0 else None, tuple(n.translation)) for n in a.nodes]
    for turn in S.TURNS.values():
        assert sorted(found(S.asset_of(spec, 100.0, turn))) == ["aL2", "aR2", "lL2", "lR2"]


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

    from dwskin.gltf import load_asset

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


# --- the limb-chain rule on the rig shapes users bring (issue 13 item 3) ---------------------

STYLES = {"robot": S.robot, "robot_legs_on_root": lambda: S.robot(legs_on_root=True), "mixamo": S.mixamo,
          "vrm": S.vrm, "rigify": S.rigify, "blender_humanoid": S.blender_humanoid, "quadruped": S.quadruped}
#: the name each named style's elbows and knees are found by
NAME_REASON = {"robot": "name: lowerarm", "mixamo": "name: forearm", "vrm": "name: lowerarm",
               "rigify": "name: forearm"}


def _swap_side(name: str) -> str:
    """The other side's name of a semantic joint (``thigh.L`` ↔ ``thigh.R``, ``Left`` ↔ ``Right``)."""
    for a, b in ((".L", ".R"), ("Left", "Right"), ("left", "right")):
        if a in name:
            return name.replace(a, b)
        if b in name:
            return name.replace(b, a)
    raise AssertionError(name)


def _spec_chain(spec, first: str) -> list[str]:
    """The chain of ``spec`` from ``first`` down through single children (the truth, from the spec)."""
    kids: dict[str, list[str]] = {}
    for n, p, _o in spec:
        kids.setdefault(p, []).append(n)
    chain = [first]
    while len(kids.get(chain[-1], [])) == 1:
        chain.append(kids[chain[-1]][0])
    return chain


def _chain_of(spec, joint: str) -> list[str]:
    """The spec's limb chain holding ``joint``: walk up while the parent has one child."""
    parent = {n: p for n, p, _o in spec}
    kids: dict[str, int] = {}
    for _n, p, _o in spec:
        kids[p] = kids.get(p, 0) + 1
    top = joint
    while kids[parent[top]] == 1:
        top = parent[top]
    return _spec_chain(spec, top)


@pytest.mark.parametrize("style", ["robot", "robot_legs_on_root", "mixamo", "vrm", "rigify"])
def test_named_rigs_give_their_elbows_and_knees_by_name(style):
    spec = STYLES[style]()
    tjs = {t.name: t.reason for t in find_twist_joints(S.asset_of(spec))}
    truth = S.ELBOWS_KNEES[style.removesuffix("_legs_on_root")]
    assert sorted(tjs) == sorted(truth)
    arm_reason = NAME_REASON[style.removesuffix("_legs_on_root")]
    for name, reason in tjs.items():
        assert reason in (arm_reason, "name: lowerleg", "name: leg", "name: shin"), (name, reason)


def test_robot_spine_chain_is_not_a_limb():
    """RobotExpressive's shape: Root > {Hips > Abdomen > Torso, UpperLeg.L, UpperLeg.R}. The chain
    rule once took Abdomen (the second joint of Hips > Abdomen > Torso); by names the chain is the
    trunk, and by geometry (names removed) it leaves Root in the mid-plane that mirrors the legs."""
    spec = S.robot(legs_on_root=True)
    a = S.asset_of(spec)
    chains = {a.nodes[c.joints[0]].name: c for c in classify_chains(a, skin_joint_set(a), rest_global_matrices(a))}
    assert [a.nodes[j].name for j in chains["Hips"].joints] == ["Hips", "Abdomen", "Torso"]
    assert (chains["Hips"].limb, chains["Hips"].why) == (False, "name: hip")
    assert "Abdomen" not in found(a)
    anon, back = S.renamed(spec)
    b = S.asset_of(anon)
    trunk = next(c for c in classify_chains(b, skin_joint_set(b), rest_global_matrices(b))
                 if back[b.nodes[c.joints[0]].name] == "Hips")
    assert (trunk.limb, trunk.why, trunk.pick) == (False, "on the mid-plane", -1)
    assert sorted(back[n] for n in found(b)) == sorted(S.ELBOWS_KNEES["robot"])


@pytest.mark.parametrize("style", ["robot", "robot_legs_on_root", "mixamo", "vrm", "blender_humanoid", "quadruped"])
@pytest.mark.parametrize("names", ["joint", "blender"])
def test_geometry_alone_finds_the_elbows_and_knees(style, names):
    """Names replaced by ``joint1`` … or Blender's ``Bone.001`` …: the same joints, by geometry, in
    metres or centimetres, Y-up, Z-up, facing −Z or lying along −X, with or without an Armature
    node above the joints carrying the turn. Each reason names the chain and its mirror twin."""
    spec = STYLES[style]()
    anon, back = S.renamed(spec, names)
    new = {v: k for k, v in back.items()}
    truth = S.ELBOWS_KNEES[style.removesuffix("_legs_on_root")]
    for turn_name, turn in S.TURNS.items():
        for unit in (1.0, 100.0):
            for armature in (False, True):
                where = (turn_name, unit, armature)
                tjs = find_twist_joints(S.asset_of(anon, unit, turn, armature))
                assert sorted(back[t.name] for t in tjs) == sorted(truth), where
                for t in tjs:
                    chain = _chain_of(spec, back[t.name])
                    label = " > ".join(new[n] for n in chain)
                    expect = f"limb chain {label}: mirrored by {new[_swap_side(chain[0])]}"
                    if t.name != new[chain[1]]:  # a clavicle first: the pick is the third joint
                        expect += f"; {t.name} joins its two longest bones"
                    assert t.reason == expect, where


def test_quadruped_spine_neck_and_tail_lie_in_the_mid_plane():
    """joint1 … (names meaning nothing), in centimetres, Z-up, facing −Z: the four legs are mirrored
    pairs; spine, neck and tail leave their branching joint in the mid-plane, whichever way."""
    spec = S.quadruped()
    anon, back = S.renamed(spec)
    from dwskin.transforms import quat_multiply, quat_rotate

    turn = quat_multiply(S.quat([0, 0, 1], 180.0), S.TURNS["z_up"])  # Z-up, then turned to face −Z
    a = S.asset_of(anon, 100.0, turn, armature=True)
    got = {back[a.nodes[c.joints[0]].name]: (c.limb, c.why) for c in
           classify_chains(a, skin_joint_set(a), rest_global_matrices(a))}
    assert got == {"spine1": (False, "on the mid-plane"), "neck1": (False, "on the mid-plane"),
                   "tail1": (False, "on the mid-plane"),
                   "front1.L": (True, f"mirrored by {[k for k, v in back.items() if v == 'front1.R'][0]}"),
                   "front1.R": (True, f"mirrored by {[k for k, v in back.items() if v == 'front1.L'][0]}"),
                   "hind1.L": (True, f"mirrored by {[k for k, v in back.items() if v == 'hind1.R'][0]}"),
                   "hind1.R": (True, f"mirrored by {[k for k, v in back.items() if v == 'hind1.L'][0]}")}
    # the lateral axis is the animal's left–right: its +X, turned
    from dwskin.twist import lateral_axis, mirror_pairs

    chains = limb_chains(a)
    g = rest_global_matrices(a)
    _, normals, weights = mirror_pairs(chains, [a.nodes[c[0]].parent for c in chains], g[:, :3, 3], 0.0)
    left = quat_rotate(turn, np.array([1.0, 0, 0]))
    assert abs(lateral_axis(normals, weights) @ left) == pytest.approx(1.0, abs=1e-9)


def test_fingers_toes_and_eyes_are_not_limbs():
    """Below the end of a limb that holds a twist joint nothing is a limb (the hand's fingers, a
    foot's toes), even unnamed and mirrored; eyes are single joints (no chain of three)."""
    spec = S.blender_humanoid()
    anon, back = S.renamed(spec)
    a = S.asset_of(anon)
    chains = classify_chains(a, skin_joint_set(a), rest_global_matrices(a))
    fingers = [c for c in chains if back[a.nodes[c.joints[0]].name].startswith("finger")]
    assert len(fingers) == 4
    for c in fingers:
        hand = a.nodes[c.branch].name
        assert back[hand] in ("hand.L", "hand.R") and (c.limb, c.pick) == (False, -1)
        assert c.why == f"below {hand}, the end of a limb"


def test_a_skeleton_without_mirror_pairs_keeps_the_plain_chain_rule():
    """One arm (no left/right pair, so no mid-plane): geometry excludes nothing, names still do.
    An unnamed spine chain is then taken too: the limit the module docstring states."""
    spec = [("root", None, (0, 1, 0), None)]
    spec += limb(["Spine", "Spine1", "Chest"], "root", (0, 0.15, 0))
    spec += limb(["a1", "a2", "a3"], "root", (0.3, 0, 0))
    a = make_asset(spec)
    assert {t.name: t.reason for t in find_twist_joints(a)} == {
        "a2": "limb chain a1 > a2 > a3: no mirror plane in the skeleton"}
    spec[1:4] = limb(["s1", "s2", "s3"], "root", (0, 0.15, 0))
    assert found(make_asset(spec)) == ["s2", "a2"]


def test_names_win_over_geometry():
    """A forearm in a chain that geometry calls the mid-plane (an arm drawn in front of the body)
    is still taken by name."""
    p = "mixamorig:"
    spec = [(p + "Hips", None, (0, 1, 0), None)]
    spec += limb([p + "L1", p + "L2"], p + "Hips", (0.1, -0.4, 0))  # a mirrored pair: the mid-plane is x = 0
    spec += limb([p + "R1", p + "R2"], p + "Hips", (-0.1, -0.4, 0))
    spec += limb([p + "Arm", p + "ForeArm", p + "Hand"], p + "Hips", (0, 0.2, 0.3))  # in the mid-plane
    a = make_asset(spec)
    assert {t.name: t.reason for t in find_twist_joints(a)} == {p + "ForeArm": "name: forearm"}


def test_inspect_says_why_on_saved_skeletons(tmp_path):
    """The CLI on files: the robot (by names, Abdomen unmarked) and the unnamed quadruped in cm
    under a Z-up Armature (by geometry): exactly four marked joints each, with the reason."""
    from click.testing import CliRunner

    from dwskin.cli.main import cli

    def marked(path):
        """{joint name: reason} of the inspect tree's lines marked ``* twist``; the index is the node's."""
        result = CliRunner().invoke(cli, ["inspect", str(path)])
        assert result.exit_code == 0, result.output
        rows = [line.split("* twist (") for line in result.stdout.splitlines() if "* twist" in line]
        return {head.strip(" │└├─").rsplit(" [", 1)[0]: (int(head.rsplit("[", 1)[1].split("]")[0]), why[:-1])
                for head, why in rows}

    spec = S.robot(legs_on_root=True)
    index = {n: i for i, (n, _p, _o) in enumerate(spec)}
    got = marked(S.save_glb(spec, tmp_path, "robot"))
    assert got == {n: (index[n], "name: " + ("lowerarm" if "Arm" in n else "lowerleg"))
                   for n in S.ELBOWS_KNEES["robot"]}
    anon, back = S.renamed(S.quadruped())
    path = S.save_glb(anon, tmp_path, "animal", unit=100.0, turn=S.TURNS["z_up"], armature=True)
    got = marked(path)
    assert sorted(back[n] for n in got) == sorted(S.ELBOWS_KNEES["quadruped"])
    new = {v: k for k, v in back.items()}
    for n, (i, reason) in got.items():
        side, leg = back[n][-1], back[n][:-3]  # front / hind, L / R
        chain = " > ".join(new[f"{leg}{k}.{side}"] for k in (1, 2, 3, 4))
        other = new[f"{leg}1.{'R' if side == 'L' else 'L'}"]
        assert (i, reason) == (1 + anon.index(next(r for r in anon if r[0] == n)),
                               f"limb chain {chain}: mirrored by {other}")


@pytest.mark.parametrize("rel", ["RiggedFigure/RiggedFigure.glb", "CesiumMan/CesiumMan.glb", "Fox/Fox.glb"])
def test_real_assets_without_names_by_geometry(rel):
    """Every joint renamed ``joint{index}``: geometry alone gives the same four joints as the
    names do (Fox's forearms by name otherwise), each leg and arm mirrored by its twin; Fox's
    spine, neck and tail chains, and each figure's torso and neck, lie in the mid-plane."""
    a = _load(rel)
    joints = skin_joint_set(a)
    old = {j: a.nodes[j].name for j in joints}
    for j in joints:
        a.nodes[j].name = f"joint{j}"
    tjs = find_twist_joints(a)
    assert sorted(old[t.joint] for t in tjs) == sorted(EXPECTED[rel])
    for t in tjs:
        assert t.reason.startswith("limb chain ") and ": mirrored by joint" in t.reason
    for c in classify_chains(a, joints, rest_global_matrices(a)):
        first = old[c.joints[0]].lower()
        axial = any(w in first for w in ("spine", "tail", "neck", "torso"))
        assert (c.limb, c.why) == ((False, "on the mid-plane") if axial else (True, c.why)), old[c.joints[0]]
        assert axial or c.why.startswith("mirrored by joint")


def test_no_twist_joint_error_names_the_skipped_zero_length_bones(tmp_path):
    """The forearm lies on its parent (a zero-length bone): detection skips it, and the "no twist
    joint found" errors of weights and bake say so (before: only "no twist joint found")."""
    from click.testing import CliRunner

    from dwskin.cli.main import cli
    from dwskin.twist import none_found_note

    spec = [("upperarm", None, (0, 0, 0)), ("forearm", "upperarm", (0, 0, 0)), ("hand", "forearm", (0, 1, 0))]
    why = ("'forearm' (not a twist joint (name: forearm): it lies at the same position as its parent "
           "'upperarm' (a zero-length bone))")
    assert none_found_note(S.asset_of(spec)) == "; skipped: " + why
    assert none_found_note(S.asset_of(S.robot())) == ""
    path = S.save_glb(spec, tmp_path, "flat")
    for args in (["weights", path, "-o", tmp_path / "o.glb"],
                 ["bake", path, "--clip", "twist90", "--outputs", "positions", "-o", tmp_path / "o.bake"]):
        result = CliRunner().invoke(cli, [str(a) for a in args])
        assert result.exit_code != 0
        (line,) = [x for x in result.output.splitlines() if x.strip()]
        assert "no" in line and "found by name or limb chain; skipped: " + why in line, line
