"""Skeletons shaped like the rigs users bring, for twist-joint detection (issue 13 item 3).

A skeleton is a list of ``(name, parent name or None, offset from the parent)`` in metres,
Y up, facing +Z, left = +X (glTF's frame), T-pose. Each builder returns the list with names
as that exporter writes them; :func:`renamed` gives the same skeleton with names that mean
nothing (``joint1`` …, or Blender's ``Bone``, ``Bone.001`` …) so geometry alone must decide;
:func:`asset_of` makes an in-memory :class:`~dwskin.asset.Asset` (a skin over every joint, no
mesh: detection reads the nodes only), in centimetres and turned if asked; :func:`save_glb`
writes it as a file with one skinned triangle, for the CLI.

Which joints are elbows and knees is known by construction: ``ELBOWS_KNEES[style]``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dwskin.asset import Asset, Node, Skin
from dwskin.transforms import trs_to_matrix
from tests.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_SHORT, GltfBuilder

SIDES = (("L", 1.0), ("R", -1.0))


def _chain(names, parent, offsets):
    out = []
    for n, off in zip(names, offsets):
        out.append((n, parent, tuple(off)))
        parent = n
    return out


def _mirror(x, off):
    return (x * off[0], off[1], off[2])


def robot(legs_on_root: bool = False):
    """Hips > Abdomen > Torso > {Neck > Head, Shoulder.L > UpperArm.L > LowerArm.L > Hand.L, .R},
    Hips > {UpperLeg.L > LowerLeg.L > Foot.L, .R}. ``legs_on_root``: RobotExpressive's shape, the
    legs on a Root beside the Hips, so ``Hips > Abdomen > Torso`` is one chain (the chain rule once
    took Abdomen)."""
    spec = [("Root", None, (0.0, 0.0, 0.0))] if legs_on_root else []
    spec += [("Hips", "Root" if legs_on_root else None, (0.0, 1.0, 0.0))]
    spec += _chain(["Abdomen", "Torso"], "Hips", [(0, 0.12, 0), (0, 0.18, 0)])
    spec += _chain(["Neck", "Head"], "Torso", [(0, 0.2, 0), (0, 0.1, 0)])
    for s, x in SIDES:
        spec += _chain([f"Shoulder.{s}", f"UpperArm.{s}", f"LowerArm.{s}", f"Hand.{s}"], "Torso",
                       [_mirror(x, o) for o in ((0.06, 0.15, 0), (0.12, 0, 0), (0.28, 0, 0), (0.26, 0, 0))])
        top = ("Root", (x * 0.1, 0.95, 0.0)) if legs_on_root else ("Hips", (x * 0.1, -0.05, 0.0))
        spec += _chain([f"UpperLeg.{s}", f"LowerLeg.{s}", f"Foot.{s}"], top[0],
                       [top[1], (0, -0.43, 0), (0, -0.44, 0)])
    return spec


def mixamo():
    """mixamorig:Hips > Spine > Spine1 > Spine2 > {Neck > Head > {HeadTop_End, LeftEye, RightEye},
    LeftShoulder > LeftArm > LeftForeArm > LeftHand > five fingers of four joints}, Hips >
    LeftUpLeg > LeftLeg > LeftFoot > LeftToeBase > LeftToe_End (and the right side)."""
    p = "mixamorig:"
    spec = [(p + "Hips", None, (0.0, 1.0, 0.0))]
    spec += _chain([p + "Spine", p + "Spine1", p + "Spine2"], p + "Hips", [(0, 0.1, 0), (0, 0.12, 0), (0, 0.14, 0)])
    spec += _chain([p + "Neck", p + "Head", p + "HeadTop_End"], p + "Spine2", [(0, 0.15, 0), (0, 0.1, 0), (0, 0.18, 0)])
    fingers = {"Thumb": (0.03, -0.01, 0.03), "Index": (0.09, 0, 0.03), "Middle": (0.09, 0, 0.01),
               "Ring": (0.09, 0, -0.01), "Pinky": (0.08, 0, -0.03)}
    for s, x in SIDES:
        side = "Left" if s == "L" else "Right"
        spec += [(f"{p}{side}Eye", p + "Head", _mirror(x, (0.03, 0.06, 0.09)))]
        spec += _chain([p + side + n for n in ("Shoulder", "Arm", "ForeArm", "Hand")], p + "Spine2",
                       [_mirror(x, o) for o in ((0.06, 0.1, 0), (0.12, 0, 0), (0.28, 0, 0), (0.26, 0, 0))])
        for finger, first in fingers.items():
            spec += _chain([f"{p}{side}Hand{finger}{k}" for k in (1, 2, 3, 4)], f"{p}{side}Hand",
                           [_mirror(x, o) for o in (first, (0.035, 0, 0), (0.025, 0, 0), (0.02, 0, 0))])
        spec += _chain([p + side + n for n in ("UpLeg", "Leg", "Foot", "ToeBase", "Toe_End")], p + "Hips",
                       [_mirror(x, o) for o in ((0.09, -0.06, 0), (0, -0.44, 0), (0, -0.42, 0),
                                                (0, -0.06, 0.12), (0, 0, 0.08))])
    return spec


def vrm():
    """VRM humanoid bones: hips > spine > chest > upperChest > {neck > head > eyes, leftShoulder >
    leftUpperArm > leftLowerArm > leftHand > thumb, index, little}, hips > leftUpperLeg >
    leftLowerLeg > leftFoot > leftToes."""
    spec = [("hips", None, (0.0, 1.0, 0.0))]
    spec += _chain(["spine", "chest", "upperChest"], "hips", [(0, 0.1, 0), (0, 0.12, 0), (0, 0.12, 0)])
    spec += _chain(["neck", "head"], "upperChest", [(0, 0.14, 0), (0, 0.1, 0)])
    for s, x in SIDES:
        side = "left" if s == "L" else "right"
        spec += [(f"{side}Eye", "head", _mirror(x, (0.03, 0.06, 0.09)))]
        spec += _chain([side + n for n in ("Shoulder", "UpperArm", "LowerArm", "Hand")], "upperChest",
                       [_mirror(x, o) for o in ((0.05, 0.1, 0), (0.1, 0, 0), (0.27, 0, 0), (0.25, 0, 0))])
        spec += _chain([side + n for n in ("ThumbMetacarpal", "ThumbProximal", "ThumbDistal")], side + "Hand",
                       [_mirror(x, o) for o in ((0.02, -0.01, 0.03), (0.03, 0, 0.01), (0.025, 0, 0))])
        for finger, z in (("Index", 0.03), ("Little", -0.03)):
            spec += _chain([side + finger + n for n in ("Proximal", "Intermediate", "Distal")], side + "Hand",
                           [_mirror(x, o) for o in ((0.09, 0, z), (0.035, 0, 0), (0.025, 0, 0))])
        spec += _chain([side + n for n in ("UpperLeg", "LowerLeg", "Foot", "Toes")], "hips",
                       [_mirror(x, o) for o in ((0.09, -0.06, 0), (0, -0.42, 0), (0, -0.41, 0), (0, -0.05, 0.1))])
    return spec


def rigify():
    """Blender rigify's deform bones: DEF-spine (the hips) > DEF-spine.001 … .003 > {DEF-spine.004 …
    .006 (neck, head), DEF-shoulder.L > DEF-upper_arm.L > DEF-upper_arm.L.001 > DEF-forearm.L >
    DEF-forearm.L.001 > DEF-hand.L > fingers}, DEF-spine > {DEF-pelvis.L, DEF-thigh.L > DEF-thigh.L.001
    > DEF-shin.L > DEF-shin.L.001 > DEF-foot.L > DEF-toe.L}."""
    spec = [("DEF-spine", None, (0.0, 1.0, 0.0))]
    spec += _chain(["DEF-spine.001", "DEF-spine.002", "DEF-spine.003"], "DEF-spine",
                   [(0, 0.1, 0), (0, 0.12, 0), (0, 0.13, 0)])
    spec += _chain(["DEF-spine.004", "DEF-spine.005", "DEF-spine.006"], "DEF-spine.003",
                   [(0, 0.15, 0), (0, 0.05, 0), (0, 0.06, 0)])
    for s, x in SIDES:
        spec += _chain([f"DEF-shoulder.{s}", f"DEF-upper_arm.{s}", f"DEF-upper_arm.{s}.001", f"DEF-forearm.{s}",
                        f"DEF-forearm.{s}.001", f"DEF-hand.{s}"], "DEF-spine.003",
                       [_mirror(x, o) for o in ((0.03, 0.1, 0.02), (0.15, 0, -0.02), (0.14, 0, 0), (0.14, 0, 0),
                                                (0.13, 0, 0), (0.13, 0, 0))])
        for finger, z in (("f_index", 0.03), ("f_pinky", -0.03), ("thumb", 0.05)):
            spec += _chain([f"DEF-{finger}.0{k}.{s}" for k in (1, 2, 3)], f"DEF-hand.{s}",
                           [_mirror(x, o) for o in ((0.09, 0, z), (0.035, 0, 0), (0.025, 0, 0))])
        spec += [(f"DEF-pelvis.{s}", "DEF-spine", _mirror(x, (0.05, 0.0, 0.05)))]
        spec += _chain([f"DEF-thigh.{s}", f"DEF-thigh.{s}.001", f"DEF-shin.{s}", f"DEF-shin.{s}.001", f"DEF-foot.{s}",
                        f"DEF-toe.{s}"], "DEF-spine",
                       [_mirror(x, o) for o in ((0.09, -0.02, 0), (0, -0.22, 0), (0, -0.22, 0), (0, -0.21, 0),
                                                (0, -0.21, 0), (0, -0.04, 0.1))])
    return spec


def blender_humanoid():
    """A humanoid as drawn in Blender, its names meaning nothing once :func:`renamed` (``Bone`` …):
    hips, a three-bone spine, neck > head > head end, clavicle > upper arm > forearm > hand > two
    fingers of three joints, thigh > shin > foot > toe."""
    spec = [("hips", None, (0.0, 1.0, 0.0))]
    spec += _chain(["spine", "chest"], "hips", [(0, 0.15, 0), (0, 0.2, 0)])
    spec += _chain(["neck", "head", "head_end"], "chest", [(0, 0.15, 0), (0, 0.1, 0), (0, 0.15, 0)])
    for s, x in SIDES:
        spec += _chain([f"clavicle.{s}", f"upperarm.{s}", f"forearm.{s}", f"hand.{s}"], "chest",
                       [_mirror(x, o) for o in ((0.05, 0.12, 0), (0.13, 0, 0), (0.27, 0, 0), (0.25, 0, 0))])
        for k, z in ((1, 0.02), (2, -0.02)):
            spec += _chain([f"finger{k}_{i}.{s}" for i in (1, 2, 3)], f"hand.{s}",
                           [_mirror(x, o) for o in ((0.08, 0, z), (0.035, 0, 0), (0.025, 0, 0))])
        spec += _chain([f"thigh.{s}", f"shin.{s}", f"foot.{s}", f"toe.{s}"], "hips",
                       [_mirror(x, o) for o in ((0.1, -0.05, 0), (0, -0.43, 0), (0, -0.43, 0), (0, -0.05, 0.12))])
    return spec


def quadruped():
    """A dog-like animal, spine along +Z (horizontal), Y up: hips > spine(3) > chest > {neck(3), front
    legs(4)}, hips > {tail(4), hind legs(4)}. Its names become ``joint1`` … with :func:`renamed`."""
    spec = [("hips", None, (0.0, 0.6, -0.4))]
    spec += _chain(["spine1", "spine2", "chest"], "hips", [(0, 0.02, 0.2), (0, 0, 0.2), (0, 0, 0.2)])
    spec += _chain(["neck1", "neck2", "head"], "chest", [(0, 0.1, 0.1), (0, 0.1, 0.08), (0, 0.05, 0.1)])
    spec += _chain(["tail1", "tail2", "tail3", "tail4"], "hips",
                   [(0, 0.02, -0.1), (0, -0.02, -0.15), (0, -0.05, -0.15), (0, -0.05, -0.12)])
    for s, x in SIDES:
        spec += _chain([f"front{k}.{s}" for k in (1, 2, 3, 4)], "chest",
                       [_mirror(x, o) for o in ((0.08, -0.05, 0), (0, -0.25, 0), (0, -0.25, 0.02), (0, -0.05, 0.03))])
        spec += _chain([f"hind{k}.{s}" for k in (1, 2, 3, 4)], "hips",
                       [_mirror(x, o) for o in ((0.08, -0.05, -0.02), (0, -0.25, 0.05), (0, -0.2, -0.08),
                                                (0, -0.1, 0.02))])
    return spec


#: the elbows and knees of each skeleton, by the names the builder gives
ELBOWS_KNEES = {
    "robot": ["LowerArm.L", "LowerArm.R", "LowerLeg.L", "LowerLeg.R"],
    "mixamo": ["mixamorig:" + n for n in ("LeftForeArm", "RightForeArm", "LeftLeg", "RightLeg")],
    "vrm": ["leftLowerArm", "rightLowerArm", "leftLowerLeg", "rightLowerLeg"],
    "rigify": ["DEF-forearm.L", "DEF-forearm.R", "DEF-shin.L", "DEF-shin.R"],
    "blender_humanoid": ["forearm.L", "forearm.R", "shin.L", "shin.R"],
    "quadruped": ["front2.L", "front2.R", "hind2.L", "hind2.R"],
}


def renamed(spec, style: str = "joint"):
    """The same skeleton with meaningless names: ``joint1``, ``joint2`` … (``style="joint"``) or
    Blender's defaults ``Bone``, ``Bone.001`` … (``"blender"``), in list order. Returns the new
    spec and the map new name -> old name."""
    new = [f"joint{i + 1}" if style == "joint" else ("Bone" if i == 0 else f"Bone.{i:03d}") for i in range(len(spec))]
    to_new = {old: n for (old, _p, _o), n in zip(spec, new)}
    return ([(to_new[n], to_new.get(p) if p else None, o) for n, p, o in spec],
            {v: k for k, v in to_new.items()})


def quat(axis, degrees):
    """(4,) unit quaternion (x, y, z, w) turning ``degrees`` about ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    h = np.radians(degrees) / 2
    return np.concatenate([axis * np.sin(h), [np.cos(h)]])


#: whole-skeleton turns: glTF's Y-up; Z-up (as a Z-up tool exports it: +Y → +Z); facing −Z;
#: lying along −X (up → −X)
TURNS = {"y_up": None, "z_up": quat([1, 0, 0], 90.0), "facing_-z": quat([0, 1, 0], 180.0),
         "up_-x": quat([0, 0, 1], 90.0)}


def _nodes(spec, unit: float, turn, armature: bool):
    """glTF-like node rows: (name, parent index, translation, rotation); an ``Armature`` root
    (not a joint) carries the turn when ``armature``, else the first root joint does."""
    rows = [("Armature", -1, np.zeros(3), turn if turn is not None else np.array([0, 0, 0, 1.0]))] if armature else []
    index = {}
    for name, parent, off in spec:
        index[name] = len(rows)
        r = np.array([0, 0, 0, 1.0])
        if parent is None and not armature and turn is not None:
            r = turn
        p = index[parent] if parent else (0 if armature else -1)
        rows.append((name, p, np.asarray(off, float) * unit, np.asarray(r, float)))
    return rows


def asset_of(spec, unit: float = 1.0, turn=None, armature: bool = False) -> Asset:
    """An in-memory Asset of ``spec``: joint translations × ``unit`` (100: centimetres), the whole
    turned by ``turn`` (a quaternion, on an ``Armature`` node that is no joint when ``armature``)."""
    rows = _nodes(spec, unit, turn, armature)
    nodes = [Node(index=i, name=n, parent=p, children=[], translation=t, rotation=r, scale=np.ones(3),
                  matrix=trs_to_matrix(t, r, np.ones(3))) for i, (n, p, t, r) in enumerate(rows)]
    for n in nodes:
        if n.parent >= 0:
            nodes[n.parent].children.append(n.index)
    joints = np.arange(1 if armature else 0, len(nodes))
    skin = Skin(index=0, name="skin", joints=joints, inverse_bind=np.tile(np.eye(4), (len(joints), 1, 1)))
    return Asset(path="mem", sha256="", nodes=nodes, skins=[skin], primitives=[], animations=[],
                 scene_roots=[0])


def save_glb(spec, folder, name: str, unit: float = 1.0, turn=None, armature: bool = False) -> Path:
    """``folder/name.glb``: the skeleton as nodes, a skin over every joint with exact inverse
    binds, and one triangle at the first joint, skinned to it."""
    from dwskin.poses import global_matrices

    rows = _nodes(spec, unit, turn, armature)
    b = GltfBuilder()
    kids: dict[int, list[int]] = {}
    for i, (_n, p, _t, _r) in enumerate(rows):
        kids.setdefault(p, []).append(i)
    for i, (n, _p, t, r) in enumerate(rows):
        node = {"name": n, "translation": t.tolist(), "rotation": r.tolist()}
        if kids.get(i):
            node["children"] = kids[i]
        b.add("nodes", node)
    local = np.stack([trs_to_matrix(t, r, np.ones(3)) for _n, _p, t, r in rows])
    world = global_matrices(np.array([p for _n, p, _t, _r in rows]), local[None])[0]
    joints = list(range(1 if armature else 0, len(rows)))
    first = joints[0]
    tri = world[first][:3, 3] + np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]]) * unit
    attrs = {"POSITION": b.add_accessor(tri, FLOAT, min_max=True, target=ARRAY_BUFFER),
             "JOINTS_0": b.add_accessor(np.zeros((3, 4), np.int64), UNSIGNED_SHORT, target=ARRAY_BUFFER),
             "WEIGHTS_0": b.add_accessor(np.tile([1.0, 0, 0, 0], (3, 1)), FLOAT, target=ARRAY_BUFFER)}
    b.add("meshes", {"primitives": [{"attributes": attrs, "indices": b.add_accessor(
        np.arange(3), UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)}]})
    mesh_node = b.add("nodes", {"name": "mesh", "mesh": 0, "skin": 0})
    b.add("skins", {"joints": joints, "inverseBindMatrices": b.add_accessor(np.linalg.inv(world[joints]), FLOAT)})
    b.gltf["scenes"] = [{"nodes": [0, mesh_node]}]
    b.gltf["scene"] = 0
    return b.save(folder, name)
