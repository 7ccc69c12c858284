"""Whole characters shaped like the ones users bring, for end-to-end tests (issue 13).

A humanoid of tube limbs, built from one canonical skeleton and dressed up as the exporters
write it: Mixamo (``mixamorig:LeftForeArm``, an ``Armature`` root in centimetres), VRM
(``leftLowerArm``), rigify (``DEF-forearm.L`` with a ``.001`` segment) or a robot (``Abdomen``,
``LowerArm.L``; body parts as plain meshes on joint nodes, arms and legs in two skins). It can
face +Z (glTF) or −Z, be bound in a T-pose but rest in an A-pose (rest ≠ bind), and have two
influences per vertex. Every number is known by construction: joint positions, the weights'
blend across each elbow and knee (0.5 / 0.5 at the joint), which joints are elbows and knees.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tests.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_SHORT, GltfBuilder

#: canonical joint → (parent, T-pose position in metres, facing +Z, left = +X)
SKELETON = {
    "hips": (None, (0.0, 1.00, 0.0)),
    "spine": ("hips", (0.0, 1.12, 0.0)),
    "chest": ("spine", (0.0, 1.30, 0.0)),
    "neck": ("chest", (0.0, 1.50, 0.0)),
    "head": ("neck", (0.0, 1.60, 0.0)),
    "shoulder.L": ("chest", (0.06, 1.45, 0.0)),
    "upperarm.L": ("shoulder.L", (0.18, 1.45, 0.0)),
    "forearm.L": ("upperarm.L", (0.46, 1.45, 0.0)),
    "hand.L": ("forearm.L", (0.72, 1.45, 0.0)),
    "thigh.L": ("hips", (0.10, 0.95, 0.0)),
    "shin.L": ("thigh.L", (0.10, 0.52, 0.0)),
    "foot.L": ("shin.L", (0.10, 0.08, 0.0)),
}
for _j in [j for j in SKELETON if j.endswith(".L")]:
    _p, (_x, _y, _z) = SKELETON[_j]
    SKELETON[_j[:-2] + ".R"] = (_p[:-2] + ".R" if _p.endswith(".L") else _p, (-_x, _y, _z))

NAMES = {
    "mixamo": {"hips": "mixamorig:Hips", "spine": "mixamorig:Spine", "chest": "mixamorig:Spine1",
               "neck": "mixamorig:Neck", "head": "mixamorig:Head",
               **{f"{k}.{s}": f"mixamorig:{side}{v}" for s, side in (("L", "Left"), ("R", "Right"))
                  for k, v in (("shoulder", "Shoulder"), ("upperarm", "Arm"), ("forearm", "ForeArm"),
                               ("hand", "Hand"), ("thigh", "UpLeg"), ("shin", "Leg"), ("foot", "Foot"))}},
    "vrm": {"hips": "hips", "spine": "spine", "chest": "chest", "neck": "neck", "head": "head",
            **{f"{k}.{s}": f"{side}{v}" for s, side in (("L", "left"), ("R", "right"))
               for k, v in (("shoulder", "Shoulder"), ("upperarm", "UpperArm"), ("forearm", "LowerArm"),
                            ("hand", "Hand"), ("thigh", "UpperLeg"), ("shin", "LowerLeg"), ("foot", "Foot"))}},
    "rigify": {"hips": "DEF-spine", "spine": "DEF-spine.001", "chest": "DEF-spine.002", "neck": "DEF-spine.004",
               "head": "DEF-spine.006",
               **{f"{k}.{s}": f"DEF-{v}.{s}" for s in ("L", "R")
                  for k, v in (("shoulder", "shoulder"), ("upperarm", "upper_arm"), ("forearm", "forearm"),
                               ("hand", "hand"), ("thigh", "thigh"), ("shin", "shin"), ("foot", "foot"))}},
    "robot": {"hips": "Hips", "spine": "Abdomen", "chest": "Torso", "neck": "Neck", "head": "Head",
              **{f"{k}.{s}": f"{v}.{s}" for s in ("L", "R")
                 for k, v in (("shoulder", "Shoulder"), ("upperarm", "UpperArm"), ("forearm", "LowerArm"),
                              ("hand", "Hand"), ("thigh", "UpperLeg"), ("shin", "LowerLeg"), ("foot", "Foot"))}},
}

#: the limb tubes: (first joint, joints along it, end point, radius); weights blend at each inner joint
LIMBS = {
    f"arm.{s}": ([f"upperarm.{s}", f"forearm.{s}", f"hand.{s}"], (0.86 * (1 if s == "L" else -1), 1.45, 0.0), 0.045)
    for s in ("L", "R")
} | {
    f"leg.{s}": ([f"thigh.{s}", f"shin.{s}", f"foot.{s}"], (0.10 * (1 if s == "L" else -1), 0.0, 0.0), 0.065)
    for s in ("L", "R")
}
#: rigid body parts: (joint, from, to, radius)
BODY = {"torso": ("spine", (0.0, 0.95, 0.0), (0.0, 1.50, 0.0), 0.15),
        "head": ("head", (0.0, 1.55, 0.0), (0.0, 1.85, 0.0), 0.10)}


def tube(start, end, radius, segments=40, ring=20):
    """A closed, capped tube from ``start`` to ``end``: positions (n, 3), faces (m, 3), and the
    axial distance (n,) of each vertex from ``start``."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = np.linalg.norm(end - start)
    d = (end - start) / length
    side = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(d, side)
    s = np.linspace(0.0, length, segments + 1)
    a = np.linspace(0.0, 2 * np.pi, ring, endpoint=False)
    rings = start + s[:, None, None] * d + radius * (np.cos(a)[None, :, None] * side + np.sin(a)[None, :, None] * up)
    positions = np.concatenate([rings.reshape(-1, 3), [start, end]])
    axial = np.concatenate([np.repeat(s, ring), [0.0, length]])
    faces = []
    for k in range(segments):
        for r in range(ring):
            p, q = k * ring + r, k * ring + (r + 1) % ring
            faces += [[p, p + ring, q], [q, p + ring, q + ring]]
    b, t = len(positions) - 2, len(positions) - 1
    for r in range(ring):
        faces += [[b, (r + 1) % ring, r], [t, segments * ring + r, segments * ring + (r + 1) % ring]]
    return positions, np.asarray(faces, dtype=np.int64), axial


@dataclass
class Character:
    """What a test knows of a built character."""

    path: Path
    names: dict  # canonical joint → node name
    node: dict  # canonical joint → node index
    twist_joints: list = field(default_factory=list)  # node names of elbows and knees
    scale: float = 1.0  # metres per file unit of the joints' world positions
    meshes: list = field(default_factory=list)  # (node, skinned) per mesh node, node order


def _quat(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    h = np.radians(degrees) / 2
    return np.concatenate([axis * np.sin(h), [np.cos(h)]])


def _qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def humanoid(folder, name: str = "character", style: str = "mixamo", centimetres: bool = False,
             facing: int = +1, a_pose: bool = False, influences: int = 4, blend: float = 0.12,
             rigid_limbs: bool = False, animations: dict | None = None) -> Character:
    """Write ``folder/name.glb``, a humanoid of tube limbs; see the module docstring.

    centimetres : joint translations and vertices in cm under an ``Armature`` root scaled 0.01
    facing : +1 faces +Z (glTF), −1 faces −Z (an ``Armature`` turned 180° about +Y)
    a_pose : rest pose ≠ bind pose: the upper arms rest turned 40° down from the T-pose bind
    influences : 4, 2 (each vertex on its two nearest joints only, as game exports trim) or 8
                 (JOINTS_1 / WEIGHTS_1: 2% on the chest and 4% on the spine besides)
    blend : width (m) of the weight blend across each elbow and knee (0.5 / 0.5 at the joint)
    rigid_limbs : forearm and shin vertices 100% on their joint (no blend: lbs cannot collapse)
    animations : name → {canonical joint: (times (k,), quaternions (k, 4) *relative to rest*)}
    """
    names = NAMES[style]
    robot = style == "robot"
    skeleton = dict(SKELETON)
    if robot:
        # RobotExpressive's shape: the legs hang from a Root beside the Hips, so the spine is a
        # chain of its own, Root's child Hips > Abdomen > Torso (what the chain rule once took)
        skeleton = {"root": (None, (0.0, 0.98, 0.0)), **skeleton, "hips": ("root", SKELETON["hips"][1])}
        for side in "LR":
            skeleton[f"thigh.{side}"] = ("root", SKELETON[f"thigh.{side}"][1])
        names = {"root": "Root", **names}
    order = list(skeleton)
    SKEL = skeleton  # noqa: N806  (below: the skeleton of this character)
    unit = 100.0 if centimetres else 1.0
    turn = _quat([0, 1, 0], 180.0) if facing < 0 else np.array([0.0, 0.0, 0.0, 1.0])
    b = GltfBuilder()
    # nodes: 0 Armature, then the joints in SKELETON order, then the mesh nodes
    joint_node = {j: 1 + i for i, j in enumerate(order)}
    top = order[0]
    armature = {"name": "Armature", "children": [joint_node[top]]}
    if facing < 0:
        armature["rotation"] = turn.tolist()
    if centimetres:
        armature["scale"] = [0.01, 0.01, 0.01]
    b.add("nodes", armature)
    rest = {}
    for j in order:
        parent, pos = SKEL[j]
        here = np.asarray(pos) - (np.asarray(SKEL[parent][1]) if parent else 0.0)
        node = {"name": names[j], "translation": (here * unit).tolist()}
        q = np.array([0.0, 0.0, 0.0, 1.0])
        if a_pose and j.startswith("upperarm"):
            q = _quat([0, 0, 1], -40.0 if j.endswith(".L") else 40.0)
            node["rotation"] = q.tolist()
        rest[j] = q
        kids = [joint_node[c] for c in order if SKEL[c][0] == j]
        if kids:
            node["children"] = kids
        b.add("nodes", node)
    # the bind pose: the T-pose in the armature's space (vertices are in that space too)
    bind = {j: np.asarray(SKEL[j][1]) * unit for j in order}

    # the robot: arms and legs in two skins (each listing the whole skeleton, as exporters do)
    skins_of = {"arms": order, "legs": order} if robot else {"all": order}
    wanted = {"arms": ("arm",), "legs": ("leg",), "all": ("arm", "leg")}
    meshes = []

    def add_mesh(positions, faces, joints=None, weights=None):
        attrs = {"POSITION": b.add_accessor(positions.astype(np.float32), FLOAT, min_max=True, target=ARRAY_BUFFER)}
        if joints is not None:
            for s in range(joints.shape[1] // 4):  # JOINTS_1 / WEIGHTS_1 with 8 influences
                attrs[f"JOINTS_{s}"] = b.add_accessor(joints[:, 4 * s:4 * s + 4].astype(np.uint16), UNSIGNED_SHORT,
                                                      target=ARRAY_BUFFER)
                attrs[f"WEIGHTS_{s}"] = b.add_accessor(weights[:, 4 * s:4 * s + 4].astype(np.float32), FLOAT,
                                                       target=ARRAY_BUFFER)
        return b.add("meshes", {"primitives": [{"attributes": attrs, "indices": b.add_accessor(
            faces.reshape(-1).astype(np.uint16), UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)}]})

    mesh_nodes = []
    for skin_name, skin_joints in skins_of.items():
        parts, jj, ww = [], [], []
        offset = 0
        faces_all = []
        for limb, (chain, end, radius) in LIMBS.items():
            if not limb.startswith(wanted[skin_name]):
                continue
            start = np.asarray(SKEL[chain[0]][1]) - (0.04 if "arm" in limb else 0.0) * np.sign(
                np.asarray(end) - SKEL[chain[0]][1])
            p, f, axial = tube(start, end, radius)
            # axial position of each chain joint along the tube
            at = [np.linalg.norm(np.asarray(SKEL[c][1]) - start) for c in chain]
            share_mid = np.clip((axial - (at[1] - blend / 2)) / blend, 0, 1) if not rigid_limbs \
                else (axial >= at[1]).astype(float)
            share_end = np.clip((axial - (at[2] - 0.02)) / 0.04, 0, 1)
            local = [skin_joints.index(c) for c in chain]
            j4 = np.zeros((len(p), 4), np.int64)
            w4 = np.zeros((len(p), 4))
            j4[:, :3] = local
            w4[:, 0] = 1 - share_mid
            w4[:, 1] = share_mid - share_end * share_mid
            w4[:, 2] = share_end * share_mid
            parts.append(p * unit)
            faces_all.append(f + offset)
            offset += len(p)
            jj.append(j4)
            ww.append(w4)
        if not robot:
            for part, (joint, a, c, radius) in BODY.items():
                p, f, _ = tube(a, c, radius, segments=16, ring=16)
                j4 = np.zeros((len(p), 4), np.int64)
                w4 = np.zeros((len(p), 4))
                j4[:, 0], w4[:, 0] = skin_joints.index(joint), 1.0
                parts.append(p * unit)
                faces_all.append(f + offset)
                offset += len(p)
                jj.append(j4)
                ww.append(w4)
        joints, weights = np.concatenate(jj), np.concatenate(ww)
        if influences == 2:
            keep = np.argsort(-weights, axis=1)[:, :2]
            rows = np.arange(len(weights))[:, None]
            j2, w2 = joints[rows, keep], weights[rows, keep]
            joints, weights = np.zeros_like(joints), np.zeros_like(weights)
            joints[:, :2], weights[:, :2] = j2, w2 / w2.sum(axis=1, keepdims=True)
        if influences == 8:
            # a second set, as 8-influence exports write: 4% of every vertex on the spine and
            # 2% on the chest, the other weights scaled to keep the sum 1
            spine, chest = skin_joints.index("spine"), skin_joints.index("chest")
            on = (joints[:, :4] == spine) & (weights[:, :4] > 0)
            extra_j = np.tile([chest, spine, 0, 0], (len(joints), 1))
            extra_w = np.tile([0.02, 0.04, 0.0, 0.0], (len(joints), 1))
            extra_w[on.any(axis=1)] = 0.0  # why: no joint twice in one vertex (the body on the spine)
            weights = np.concatenate([weights * (1.0 - extra_w.sum(axis=1, keepdims=True)), extra_w], axis=1)
            joints = np.concatenate([joints, extra_j], axis=1)
        joints = np.where(weights > 0, joints, 0)  # the validator warns of a joint with no weight
        mesh = add_mesh(np.concatenate(parts), np.concatenate(faces_all), joints, weights)
        inverse_bind = np.tile(np.eye(4), (len(skin_joints), 1, 1))
        inverse_bind[:, :3, 3] = -np.array([bind[j] for j in skin_joints])
        skin = b.add("skins", {"joints": [joint_node[j] for j in skin_joints],
                               "inverseBindMatrices": b.add_accessor(inverse_bind, FLOAT)})
        mesh_nodes.append(b.add("nodes", {"name": f"{name}-{skin_name}", "mesh": mesh, "skin": skin}))
        meshes.append(mesh_nodes[-1])
    rigid = []
    if robot:
        # body parts as plain meshes on their joint nodes, in the joint's own frame
        for part, (joint, a, c, radius) in BODY.items():
            p, f, _ = tube(np.asarray(a) - SKEL[joint][1], np.asarray(c) - SKEL[joint][1], radius, 16, 16)
            mesh = add_mesh(p * unit, f)
            if part == "head":  # a mesh on the joint node itself
                b.gltf["nodes"][joint_node[joint]]["mesh"] = mesh
                rigid.append(joint_node[joint])
            else:  # a mesh on a plain node below a joint
                child = b.add("nodes", {"name": f"{part}-geo", "mesh": mesh})
                b.gltf["nodes"][joint_node[joint]].setdefault("children", []).append(child)
                rigid.append(child)
    b.gltf["scenes"] = [{"nodes": [0] + mesh_nodes}]
    b.gltf["scene"] = 0
    for anim_name, channels in (animations or {}).items():
        out = []
        for j, (times, qs) in channels.items():
            qs = np.asarray(qs, float)
            absolute = np.array([_qmul(rest[j], q) for q in qs])
            out.append({"node": joint_node[j], "path": "rotation", "times": np.asarray(times, np.float32),
                        "values": absolute.astype(np.float32)})
        b.add_animation(out, name=anim_name)
    path = b.save(Path(folder), name)
    twist = [names[j] for j in ("forearm.L", "forearm.R", "shin.L", "shin.R")]
    every = sorted([(n, True) for n in mesh_nodes] + [(n, False) for n in rigid])
    return Character(path, names, joint_node, twist, 0.01 if centimetres else 1.0, every)


def wiggle_keys(degrees: float, seconds: float = 1.0, keys: int = 11, axis=(0.0, 1.0, 0.0)):
    """(times, quaternions) of a tiny back-and-forth turn (an idle animation)."""
    times = np.linspace(0.0, seconds, keys)
    return times, np.array([_quat(axis, a) for a in degrees * np.sin(np.linspace(0.0, np.pi, keys))])
