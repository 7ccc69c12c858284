"""Twist joints (forearm, lower leg) of a skinned asset: detection by name or limb chain, bone axes.

A twist joint ``c`` is a skin joint whose bone can turn about its own axis below a parent
joint ``p`` (SPEC §1.2). Arrays: rest global matrices ``(N, 4, 4)`` over all nodes; the bone
axis is a unit ``(3,)`` in the joint's local frame.

Detection order (:func:`find_twist_joints`):

1. ``names`` given (the CLI's ``--joint``): exactly those joints, matched by exact name, else
   case-insensitively; anything else is an :class:`~dwskin.errors.OptionError`.
2. Otherwise every *limb chain* is looked at. A chain starts at a child joint of a joint with
   two or more child joints (its *branching joint*) and runs on through joints with exactly one
   child joint (the last joint of a chain is the first with zero or several child joints).
   Only skin joints count. Each chain, parents' chains first (:func:`classify_chains`):

   a. If any joint of the chain has a **lower-limb name**, those joints are the chain's twist
      joints (names win over position and geometry: a Mixamo arm ``Shoulder → Arm → ForeArm →
      Hand`` has its forearm third, not second).
   b. A chain whose branching joint ends a limb chain that holds a twist joint (a hand's
      fingers, a foot's toes), or ends a chain excluded by an *end* word of (c) (a head's jaw
      and eyes), or ends a chain excluded by this rule, is no limb.
   c. A chain whose first two joints have a name word of a body part that is no limb is none:
      the trunk (spine, chest, torso, pelvis, abdomen, belly, waist, stomach, neck; ``hip``
      without a side, as in ``Hips``) or an end (tail, head, jaw, tongue, teeth, eye, eyelid, brow,
      lip, ear, hair, hand, palm, wrist, foot, ankle, heel, ball, finger, thumb, index, middle,
      ring, pinky, little, metacarpal, toe, breast, skirt, cape, cloth). Fox's tail chain
      ``b_Tail01 > b_Tail02 > b_Tail03`` and a robot's ``Hips > Abdomen > Torso`` stop here.
   d. Geometry, in the rest pose, with nothing assumed of the world's up axis, the facing or the
      unit: the skeleton's **lateral axis** ``L`` (:func:`lateral_axis`) is the principal
      direction of the normals of its mirror pairs (:func:`mirror_pairs`: two sibling chains of
      at least two joints with the same joint count and bone lengths within 5 %, the first bone
      counted from the branching joint, whose first offsets ``d`` from it are > 11.5° apart: a
      left and a right arm or leg; at most 64 such chains per branching joint), weighted by the
      product of the two chains' lengths, when it carries ≥ 60 % of that weight. A chain
      *mirrored* by a sibling across a plane normal to ``L`` (within 30°) is a limb; else one
      whose ``d`` (the offset of its first joint not at the branching joint) lies in the
      mid-plane (``|d̂·L| ≤ 0.25``, ≈ 14.5°) is no limb (a spine, neck or tail, whichever way it
      points); else it is a limb (it leaves the mid-plane). A skeleton with no mirror pairs (one
      limb, a fan of props, a test rig of parallel chains) has no ``L``: then every chain not
      excluded by (b) or (c) is a limb, as before.
   e. A limb chain of three or more joints gives one twist joint: the joint between its two
      longest bones, the ``k ≥ 1`` maximising ``min(|o_k − o_{k−1}|, |o_{k+1} − o_k|)`` (the
      first within 1 % of the largest), neither it nor its parent joint having a name word of (c). That is the
      second joint of an ``upper > lower > end`` chain, and the third where a short clavicle
      or hip bone comes first (``clavicle > upper arm > forearm > hand``: the forearm).

   The reason names the chain and why: ``limb chain A > B > C: mirrored by D`` (D the twin
   chain's first joint), ``…: leaves the mid-plane``, ``…: no mirror plane in the skeleton``,
   plus ``; C joins its two longest bones`` when the pick is not the chain's second joint.
   A name-matched joint outside every chain is taken as well. A joint whose parent is not a
   joint is never a twist joint, and a name-matched joint whose parent joint is also
   name-matched (``DEF-forearm.L.001``, ``forearm.L_end``) is a segment of the same bone, not
   a second twist joint.

Limits of the geometry: a limb split into equal segments with no names (an unnamed rigify arm
``upper_arm > upper_arm.001 > forearm > forearm.001``) takes its first inner joint; three-joint
chains below a head that is not named (ears) are taken as limbs.

Lower-limb names (case-insensitive; separators `` _.-:`` ignored): ``forearm``, ``lowerarm``
(``lower_arm``, VRM ``leftLowerArm``), ``elbow``, ``knee``, ``calf``, ``lowerleg`` (VRM
``rightLowerLeg``), ``shin`` (rigify ``shin.R``), unless the name also says ``twist``,
``roll`` or ``helper`` (twist helper bones such as ``ForeArmTwist``, ``calf_twist_01_l``).
Mixamo's bare ``Leg`` is the lower leg (``UpLeg`` is the thigh) but the word alone is weak: it
counts only as ``Left``/``Right`` directly followed by ``Leg`` at the end of a word and not
followed by a digit (``mixamorig:LeftLeg``, ``Right_Leg``; not ``b_LeftLeg01``, where the number
says "segment 1 of the leg", nor ``LeftUpLeg``), and only when its parent joint is named as a
thigh (``UpLeg``, ``UpperLeg``, ``thigh``) or the chain rule picks the same joint. So Fox's
``b_LeftLeg01_015`` is never taken by name; its chain gives ``b_LeftLeg02_016``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from dwskin.asset import Asset
from dwskin.errors import OptionError
from dwskin.twist_helpers import recorded_helper_nodes

_STRONG = ("forearm", "lowerarm", "elbow", "knee", "calf", "lowerleg", "shin")
_HELPER = ("twist", "roll", "helper")
_WEAK_LEG = re.compile(r"(left|right)[ _.:\-]?leg(?![a-z0-9])")
_THIGH = ("upleg", "upperleg", "thigh")
#: name words of a body part that is no limb and has none below it (a head, tail, hand, digit)
_NOT_LIMB = {"tail", "head", "jaw", "tongue", "teeth", "eye", "eyelid", "brow", "lip", "ear",
             "hair", "hand", "palm", "wrist", "foot", "ankle", "heel", "ball", "finger", "thumb", "index",
             "middle", "ring", "pinky", "little", "metacarpal", "toe", "breast", "skirt", "cape", "cloth"}
#: name words of the trunk: no limb itself, the limbs hang below it (some rigs hang the clavicles
#: on the neck)
_TRUNK = {"spine", "chest", "torso", "pelvis", "abdomen", "belly", "waist", "stomach", "neck"}
#: name words of a side: ``LeftHip``, ``Hip.L`` is a thigh's top, ``Hips`` the pelvis
_SIDE = {"l", "r", "left", "right", "lt", "rt"}

#: mirror pairs (:func:`mirror_pairs`): bone lengths equal within this share of the longer
MIRROR_LENGTH = 0.05
#: … and first offsets further apart than this share of the longer (≈ 11.5° between them)
MIRROR_APART = 0.2
#: … among at most this many chains below one branching joint
MIRROR_SIBLINGS = 64
#: the lateral axis must carry this share of the pairs' weighted normals (:func:`lateral_axis`)
MIRROR_AGREE = 0.6
#: a pair mirrors across the mid-plane when its normal is within 30° of the lateral axis
MIRROR_ALIGN = float(np.cos(np.radians(30.0)))
#: chain-rule picks scoring within this share of the best are a tie, the first one taken
ELBOW_TIE = 0.01
#: a chain leaves its branching joint within the mid-plane when ``|d̂·L|`` is at most this (≈ 14.5°)
MID_PLANE = 0.25


@dataclass
class TwistJoint:
    """One twist joint.

    joint : int             node index of the twist joint ``c``
    name : str              its node name
    parent : int            node index of its parent joint ``p``
    axis_child : int        node index of the child joint the bone points to, -1 for a leaf
    axis_local : (3,) float64   unit bone axis in the joint's local frame
    reason : str            why it was taken: ``"name: forearm"``, ``"--joint"``,
                            ``"limb chain A > B > C"``
    """

    joint: int
    name: str
    parent: int
    axis_child: int
    axis_local: np.ndarray
    reason: str

    def to_json(self) -> dict:
        """The manifest's ``{"joint", "name", "parent", "axis_child"}`` plus axis and reason."""
        return {"joint": int(self.joint), "name": self.name, "parent": int(self.parent),
                "axis_child": int(self.axis_child),
                "axis_local": [float(x) for x in self.axis_local], "reason": self.reason}


def rest_global_matrices(asset: Asset) -> np.ndarray:
    """(N, 4, 4) float64 rest global transforms ``G_i = G_parent(i) · L_i`` from ``node.matrix``.

    One matrix product per level of the tree (:func:`dwskin.poses.global_matrices`), not a
    Python step per node.
    """
    from dwskin.poses import global_matrices

    local = np.asarray(asset.rest_local_matrices(), dtype=np.float64).reshape(-1, 4, 4)
    return global_matrices(asset.parents(), local[None])[0]


def skin_joint_set(asset: Asset) -> set[int]:
    """Node indices that are a joint of any skin."""
    return {int(j) for s in asset.skins for j in s.joints}


def joint_children(asset: Asset, joints: set[int] | None = None) -> dict[int, list[int]]:
    """Child joints (file order) of every joint node."""
    joints = skin_joint_set(asset) if joints is None else joints
    return {j: [c for c in asset.nodes[j].children if c in joints] for j in sorted(joints)}


def descendants(asset: Asset, node: int, joints: set[int] | np.ndarray | None = None) -> list[int]:
    """``node`` and all its descendant joints (node indices, depth-first, children in file order).

    ``joints``: the joint nodes (:func:`skin_joint_set`, or an (N,) bool mask, :func:`joint_mask`);
    made here when None. Walks down from ``node`` only (its subtree), so asking for every twist
    joint's subtree does not cost a pass over all the joints each time.
    """
    member = joint_mask(asset) if joints is None else joints
    if isinstance(member, np.ndarray):
        member = member.tolist()  # list indexing: a numpy scalar per lookup is slower than the walk
        def keep(c):
            return member[c]
    else:
        keep = member.__contains__
    out, stack = [], [node]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(reversed([c for c in asset.nodes[j].children if keep(c)]))
    return out


def joint_mask(asset: Asset) -> np.ndarray:
    """(N,) bool: the nodes that are a joint of any skin (vectorised: cheap to make per call)."""
    mask = np.zeros(len(asset.nodes), dtype=bool)
    for skin in asset.skins:
        mask[np.asarray(skin.joints, dtype=np.int64)] = True
    return mask


def subtree_skin_indices(asset: Asset, skin_joints: np.ndarray, node: int,
                         joints: set[int] | None = None) -> np.ndarray:
    """(d,) int64 skin-local indices of ``node`` and its descendant joints that are in ``skin_joints``.

    ``joints``: :func:`skin_joint_set` when the caller has it (asked once per twist joint).
    """
    skin_joints = np.asarray(skin_joints, dtype=np.int64)
    local = np.full(len(asset.nodes), -1, dtype=np.int64)
    local[skin_joints[::-1]] = np.arange(len(skin_joints), dtype=np.int64)[::-1]  # a repeated joint: its first index
    found = local[np.asarray(descendants(asset, node, joints), dtype=np.int64)]
    return found[found >= 0]


def nested_in(asset: Asset, nodes: list[int]) -> bool:
    """Whether one of ``nodes`` lies below another (through any nodes). Each path up is walked
    only until a node already seen, so O(N) in all, not one subtree per pair of nodes."""
    wanted = {int(n) for n in nodes}
    marked: dict[int, bool] = {}  # node -> it or one of its ancestors is in `wanted`
    for start in wanted:
        path, j = [], asset.nodes[start].parent
        while j >= 0 and j not in marked:
            path.append(j)
            j = asset.nodes[j].parent
        known = marked[j] if j >= 0 else False
        for k in reversed(path):
            known = known or k in wanted
            marked[k] = known
        if known:
            return True
    return False


def _compact(name: str) -> str:
    return re.sub(r"[ _.:\-]", "", name.lower())


def _tokens(name: str) -> set[str]:
    """Words of a name split at separators, camelCase and digits, lower case, plural ``s`` off."""
    words = re.findall(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])", name)
    return {w.lower().removesuffix("s") if len(w) > 3 else w.lower() for w in words}


def strong_limb_name(name: str) -> str | None:
    """The lower-limb word in ``name`` (``"forearm"``, ``"shin"`` …), None if none or a helper bone."""
    c = _compact(name)
    if any(h in c for h in _HELPER):
        return None
    return next((w for w in _STRONG if w in c), None)


def weak_leg_name(name: str) -> bool:
    """Mixamo's bare ``LeftLeg``/``RightLeg`` (the lower leg), not ``LeftUpLeg`` nor ``LeftLeg01``."""
    low = name.lower()
    return _WEAK_LEG.search(low) is not None and not any(h in _compact(name) for h in _HELPER)


def limb_chains(asset: Asset, joints: set[int] | None = None) -> list[list[int]]:
    """Limb chains (node indices, top to bottom) per the rule in the module docstring."""
    joints = skin_joint_set(asset) if joints is None else joints
    kids = joint_children(asset, joints)
    chains = []
    for j in sorted(joints):
        if len(kids[j]) < 2:
            continue
        for start in kids[j]:
            chain = [start]
            while len(kids[chain[-1]]) == 1:
                chain.append(kids[chain[-1]][0])
            chains.append(chain)
    return chains


def bone_axis(asset: Asset, joint: int, rest_global: np.ndarray,
              joints: set[int] | None = None) -> tuple[int, np.ndarray]:
    """Bone axis of ``joint``: (child node or -1, unit (3,) direction in the joint's local frame).

    The direction is ``normalize(inv(G_joint) · o_child)`` with ``o_child`` the child joint's rest
    origin; with several child joints the child most in line with the parent→joint direction
    (largest cosine) is taken; a leaf joint (or a child at the joint's own origin) gives +Y.
    """
    joints = skin_joint_set(asset) if joints is None else joints
    kids = [c for c in asset.nodes[joint].children if c in joints]
    g = rest_global[joint]
    origin = g[:3, 3]
    if not kids:
        return -1, np.array([0.0, 1.0, 0.0])
    child = kids[0]
    if len(kids) > 1:
        parent = asset.nodes[joint].parent
        incoming = origin - rest_global[parent][:3, 3] if parent >= 0 else g[:3, 1]
        out = np.stack([rest_global[c][:3, 3] - origin for c in kids])
        cos = out @ incoming / np.maximum(np.linalg.norm(out, axis=1) * np.linalg.norm(incoming), 1e-30)
        child = kids[int(np.argmax(cos))]
    # why: lstsq where solve fails: a zero-scale joint (legal glTF, it hides what it carries) has a
    # singular rest matrix; its least-norm answer is no direction, and the joint takes +Y
    target = np.append(rest_global[child][:3, 3], 1.0)
    try:
        local = np.linalg.solve(g, target)[:3]
    except np.linalg.LinAlgError:
        local = np.linalg.lstsq(g, target, rcond=None)[0][:3]
    n = np.linalg.norm(local)
    if n < 1e-12:
        return child, np.array([0.0, 1.0, 0.0])
    return child, local / n


def _match_names(asset: Asset, names: list[str], joints: set[int]) -> list[int]:
    by_name: dict[str, list[int]] = {}
    for j in sorted(joints):
        by_name.setdefault(asset.nodes[j].name, []).append(j)
    out = []
    for want in names:
        hits = by_name.get(want)
        if not hits:
            hits = [j for n, js in by_name.items() if n.lower() == want.lower() for j in js]
        if not hits:
            names = [asset.nodes[j].name for j in sorted(joints)]
            # a whole humanoid is listed; a 10^4-joint rig is not put on one line
            known = ", ".join(names[:100]) + (f", … ({len(names)} joints)" if len(names) > 100 else "")
            raise OptionError(f"--joint {want!r}: no skin joint has that name",
                              hint=f"joints: {known}")
        if len(hits) > 1:
            raise OptionError(f"--joint {want!r}: {len(hits)} joints match that name",
                              hint="give the exact, case-sensitive name")
        out.append(hits[0])
    return out


#: joints of a chain named in a reason: a longer chain is shown by its ends and its length
CHAIN_LABEL_JOINTS = 8


def _chain_label(asset: Asset, chain: list[int]) -> str:
    """``A > B > C``, or ``A > B > C > … > Z (1000 joints)`` for a long chain."""
    names = [asset.nodes[j].name for j in chain]
    if len(names) <= CHAIN_LABEL_JOINTS:
        return " > ".join(names)
    return " > ".join(names[:3]) + f" > … > {names[-1]} ({len(names)} joints)"


def _body_word(name: str) -> str | None:
    """The word of ``name`` that marks a body part other than a limb (``"tail"``, ``"spine"``),
    or None. ``hip`` counts only without a side (``Hips``, not ``LeftHip``: a thigh's top)."""
    words = _tokens(name)
    hit = sorted(words & (_NOT_LIMB | _TRUNK))
    if hit:
        return hit[0]
    return "hip" if "hip" in words and not words & _SIDE else None


@dataclass
class LimbChain:
    """One chain of :func:`limb_chains` and what detection made of it.

    joints : list of int    node indices, top to bottom
    branch : int            the branching joint above it (the parent of ``joints[0]``)
    limb : bool             whether it is a limb (arm, leg, or the like)
    why : str               the reason: ``"mirrored by b_RightLeg01_019"``, ``"on the mid-plane"``,
                            ``"name: tail"``, ``"below limb chain …"``
    pick : int              the twist joint the chain rule takes from it (-1: none)
    """

    joints: list[int]
    branch: int
    limb: bool
    why: str
    pick: int = -1


def mirror_pairs(chains: list[list[int]], branch: list[int], origins: np.ndarray,
                 tolerance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of sibling chains that are mirror images of each other (a left and a right limb).

    Two chains below the same branching joint pair up when they have the same number of joints
    (at least 2), the same bone lengths (each within :data:`MIRROR_LENGTH` of the longer,
    the first bone counted from the branching joint) and leave the branching joint in
    different directions (their first offsets ``d`` from it further apart than
    :data:`MIRROR_APART` times the longer ``|d|``). All of it is pose-invariant: bone lengths,
    and the offsets of siblings from their common parent, do not change as joints turn. A
    branching joint with more than :data:`MIRROR_SIBLINGS` such chains (a fan of props, a hair
    rig) gives no pairs.

    origins : (N, 3) float64   rest joint positions; ``tolerance``: the zero-bone length.
    Returns (P, 2) int64 chain indices, (P, 3) unit normals ``(d_i − d_j)/|d_i − d_j|`` of the
    plane that swaps them, (P,) weights (the product of the two chains' lengths).
    """
    groups: dict[tuple[int, int], list[int]] = {}
    for i, (c, b) in enumerate(zip(chains, branch)):
        if len(c) >= 2:
            groups.setdefault((b, len(c)), []).append(i)
    pairs, normals, weights = [], [], []
    for (b, m), members in groups.items():
        if not 2 <= len(members) <= MIRROR_SIBLINGS:
            continue
        idx = np.asarray(members)
        pts = origins[np.asarray([[b] + chains[i] for i in members])]            # (k, m+1, 3)
        bones = np.linalg.norm(np.diff(pts, axis=1), axis=2)                     # (k, m)
        reach = np.linalg.norm(pts[:, 1:] - pts[:, :1], axis=2)                  # (k, m) from b
        first = np.argmax(reach > tolerance, axis=1)                            # first joint off b
        d = pts[np.arange(len(idx)), first + 1] - pts[:, 0]                      # (k, 3)
        length = bones.sum(axis=1)
        same = np.all(np.abs(bones[:, None] - bones[None]) <=
                      MIRROR_LENGTH * np.maximum(bones[:, None], bones[None]) + tolerance, axis=2)
        gap = np.linalg.norm(d[:, None] - d[None], axis=2)
        size = np.linalg.norm(d, axis=1)
        apart = gap > MIRROR_APART * np.maximum(size[:, None], size[None])
        sound = np.all(np.isfinite(pts), axis=(1, 2)) & (reach.max(axis=1) > tolerance)
        i, j = np.nonzero(np.triu(same & apart & sound[:, None] & sound[None], 1))
        pairs.append(np.stack([idx[i], idx[j]], axis=1))
        normals.append((d[i] - d[j]) / gap[i, j][:, None])
        weights.append(length[i] * length[j])
    if not pairs:
        return np.zeros((0, 2), np.int64), np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(pairs), np.concatenate(normals), np.concatenate(weights)


def lateral_axis(normals: np.ndarray, weights: np.ndarray) -> np.ndarray | None:
    """(3,) unit axis across the body (left–right), or None where the skeleton has no clear one.

    The principal direction of the mirror pairs' normals (:func:`mirror_pairs`), weighted: the
    unit ``L`` maximising ``Σ w (n·L)²``. None without pairs, or where that direction carries
    less than :data:`MIRROR_AGREE` of the total (pairs that disagree: no one mirror plane).
    """
    if not len(weights) or not np.all(np.isfinite(normals)) or weights.sum() <= 0:
        return None
    m = (normals * weights[:, None]).T @ normals
    vals, vecs = np.linalg.eigh(m)
    if vals[-1] < MIRROR_AGREE * vals.sum():
        return None
    return vecs[:, -1]


def _lateral_share(points: np.ndarray, axis: np.ndarray, tolerance: float) -> float:
    """``|d̂·L|`` of a chain: ``points`` (m+1, 3) its branching joint then its joints, ``d`` the
    offset of the first joint farther than ``tolerance`` from the branching joint (1.0 if none
    is: a chain at one point has no direction to call axial)."""
    reach = np.linalg.norm(points[1:] - points[0], axis=1)
    off = np.flatnonzero(reach > tolerance)
    if not off.size or not np.isfinite(reach[off[0]]):
        return 1.0
    return abs(float((points[1 + off[0]] - points[0]) @ axis)) / float(reach[off[0]])


def _elbow(origins: np.ndarray, chain: list[int], usable: list[bool]) -> int:
    """Index in ``chain`` of the joint between its two longest bones: the ``k`` (1 ≤ k ≤ len−2)
    maximising min(|o_k − o_{k−1}|, |o_{k+1} − o_k|), the first within :data:`ELBOW_TIE` of the
    largest (equal bones: rounding must not move the pick down the chain); -1 if none is
    usable (``usable[i]``: joint ``i`` has no non-limb name; ``k`` needs it for ``k`` and ``k−1``)."""
    if len(chain) < 3:
        return -1
    bones = np.linalg.norm(np.diff(origins[np.asarray(chain)], axis=0), axis=1)  # (len-1,)
    score = np.minimum(bones[:-1], bones[1:])                                      # joints 1..len-2
    usable = np.asarray(usable, dtype=bool)
    ok = usable[1:-1] & usable[:-2]
    if not ok.any():
        return -1
    score = np.where(ok, np.nan_to_num(score, nan=-1.0, posinf=-1.0), -np.inf)
    return 1 + int(np.argmax(score >= (1.0 - ELBOW_TIE) * score.max()))


def classify_chains(asset: Asset, joints: set[int], rest_global: np.ndarray,
                    named: dict[int, str] | None = None) -> list[LimbChain]:
    """Every chain of :func:`limb_chains`, marked limb or not, with the chain rule's pick.

    Rules (a)–(e) of the module docstring, each chain after the chain its branching joint ends:
    ``named`` (node -> reason) are the name-matched twist joints of (a). ``rest_global``
    (N, 4, 4) the rest global matrices; only their origins are read, so units, the up axis and
    the facing do not matter. Returns one :class:`LimbChain` per chain, in
    :func:`limb_chains` order.
    """
    named = named or {}
    chains = limb_chains(asset, joints)
    if not chains:
        return []
    origins = np.asarray(rest_global, dtype=np.float64)[:, :3, 3]
    tolerance = zero_bone_tolerance(asset, rest_global, joints)
    branch = [asset.nodes[c[0]].parent for c in chains]
    pairs, normals, weights = mirror_pairs(chains, branch, origins, tolerance)
    axis = lateral_axis(normals, weights)
    twin: dict[int, int] = {}
    if axis is not None:
        for (i, j), n in zip(pairs.tolist(), normals):
            if abs(float(n @ axis)) >= MIRROR_ALIGN:
                twin.setdefault(i, j)
                twin.setdefault(j, i)
    from dwskin.poses import topological_order

    rank = np.empty(len(asset.nodes), dtype=np.int64)
    rank[topological_order(asset.parents())] = np.arange(len(asset.nodes))
    ending = {c[-1]: i for i, c in enumerate(chains)}
    closing: dict[int, str] = {}  # chain index -> why nothing below its last joint is a limb
    out: list[LimbChain] = [None] * len(chains)  # type: ignore[list-item]
    for i in sorted(range(len(chains)), key=lambda k: rank[chains[k][0]]):
        chain, b = chains[i], branch[i]
        words = [_body_word(asset.nodes[j].name) for j in chain]
        above = closing.get(ending.get(b, -1), "")
        hits = [j for j in chain if j in named]
        if hits:
            entry = LimbChain(chain, b, True, named[hits[0]])
        elif above:
            entry = LimbChain(chain, b, False, f"below {asset.nodes[b].name}, {above}")
        elif any(words[:2]):
            entry = LimbChain(chain, b, False, f"name: {next(w for w in words[:2] if w)}")
        elif i in twin:
            entry = LimbChain(chain, b, True, f"mirrored by {asset.nodes[chains[twin[i]][0]].name}")
        elif axis is not None:
            entry = (LimbChain(chain, b, False, "on the mid-plane")
                     if _lateral_share(origins[[b] + chain], axis, tolerance) <= MID_PLANE
                     else LimbChain(chain, b, True, "leaves the mid-plane"))
        else:
            entry = LimbChain(chain, b, True, "no mirror plane in the skeleton")
        if entry.limb and not hits:
            k = _elbow(origins, chain, [w is None for w in words])
            entry.pick = chain[k] if k >= 0 else -1
        if above:
            closing[i] = above
        elif entry.limb and (hits or entry.pick >= 0):
            closing[i] = "the end of a limb"
        elif any(w for w in words[:2] if w in _NOT_LIMB):
            closing[i] = f"a {next(w for w in words[:2] if w in _NOT_LIMB)} by name"
        out[i] = entry
    return out  # type: ignore[return-value]


def _detect(asset: Asset, joints: set[int], rest_global: np.ndarray) -> list[tuple[int, str]]:
    """(node, reason) per detected twist joint, by names and limb chains."""
    parent_of = {j: asset.nodes[j].parent for j in joints}
    named: dict[int, str] = {}
    weak = []
    for j in sorted(joints):
        name = asset.nodes[j].name
        word = strong_limb_name(name)
        if word:
            named[j] = f"name: {word}"
        elif weak_leg_name(name):
            p = parent_of[j]
            if p in joints and any(t in _compact(asset.nodes[p].name) for t in _THIGH):
                named[j] = "name: leg"
            else:
                weak.append(j)  # a bare Leg counts only if the chain rule takes the same joint
    # a named joint below a named joint is a further segment of the same bone
    named = {j: r for j, r in named.items() if parent_of[j] not in named}
    chains = classify_chains(asset, joints, rest_global, named)
    picks = {c.pick for c in chains if c.pick >= 0}
    named.update({j: "name: leg" for j in weak if j in picks and parent_of[j] not in named})
    taken: dict[int, str] = {}
    in_chain = set()
    for c in chains:
        in_chain.update(c.joints)
        hits = [j for j in c.joints if j in named]
        if hits:
            taken.update({j: named[j] for j in hits})
        elif c.pick >= 0:
            why = c.why if c.pick == c.joints[1] else f"{c.why}; {asset.nodes[c.pick].name} joins its two longest bones"
            taken[c.pick] = f"limb chain {_chain_label(asset, c.joints)}: {why}"
    taken.update({j: r for j, r in named.items() if j not in in_chain})
    return sorted(taken.items())


#: a bone shorter than this share of the skeleton's extent has no length (its two joints coincide)
ZERO_BONE = 1e-6


def bone_problem(asset: Asset, tj: TwistJoint, rest_global: np.ndarray, joints: set[int],
                 tolerance: float | None = None) -> str | None:
    """Why ``tj`` cannot be a twist joint in its rest pose, or None.

    Its parent bone (parent → joint) and its own bone (joint → the child its axis points to)
    must have a length: no longer than :data:`ZERO_BONE` times the skeleton's median bone (the
    median distance of a joint from its parent joint, over the non-zero ones; a median, so one
    joint sent to 1e38 does not make every bone "zero") counts as zero; the twist axis, the
    region along the parent bone and the collapse metric's slabs all divide by those lengths.
    Positions that are not finite (a translation of 1e38 overflowing) are a problem too.
    ``tolerance``: :func:`zero_bone_tolerance`, when asked for several joints.
    """
    origins = np.asarray(rest_global)[:, :3, 3]
    here = origins[[tj.parent, tj.joint] + ([tj.axis_child] if tj.axis_child >= 0 else [])]
    if not np.all(np.isfinite(here)):
        return "its rest position is not finite"
    if tolerance is None:
        tolerance = zero_bone_tolerance(asset, rest_global, joints)
    if np.linalg.norm(here[1] - here[0]) <= tolerance:
        return f"it lies at the same position as its parent {asset.nodes[tj.parent].name!r} (a zero-length bone)"
    if tj.axis_child >= 0 and np.linalg.norm(here[2] - here[1]) <= tolerance:
        return f"it lies at the same position as its child {asset.nodes[tj.axis_child].name!r} (a zero-length bone)"
    return None


def zero_bone_tolerance(asset: Asset, rest_global: np.ndarray, joints: set[int]) -> float:
    """:data:`ZERO_BONE` times the (lower) median non-zero finite length of a joint's bone to its
    parent joint (0 if there is none): bones no longer than this have no length."""
    origins = np.asarray(rest_global)[:, :3, 3]
    pairs = np.array([(j, asset.nodes[j].parent) for j in sorted(joints) if asset.nodes[j].parent in joints],
                     dtype=np.int64).reshape(-1, 2)
    lengths = np.linalg.norm(origins[pairs[:, 0]] - origins[pairs[:, 1]], axis=1) if len(pairs) else np.zeros(0)
    lengths = lengths[np.isfinite(lengths) & (lengths > 0)]
    return ZERO_BONE * float(np.sort(lengths)[(lengths.size - 1) // 2]) if lengths.size else 0.0  # lower median


def detect_twist_joints(asset: Asset, names: list[str] | None = None,
                        rest_global: np.ndarray | None = None) -> tuple[list[TwistJoint], list[dict]]:
    """:func:`find_twist_joints`, and the joints detection skipped: ``[{"joint", "name", "reason"}]``
    (a zero-length bone, :func:`bone_problem`); ``dwskin inspect`` shows them."""
    # the helper joints ``dwskin rig`` added are no limb's: detection sees the input's skeleton
    joints = skin_joint_set(asset) - recorded_helper_nodes(asset.extras)
    rest_global = rest_global_matrices(asset) if rest_global is None else np.asarray(rest_global)
    if names:
        picked = [(j, "--joint") for j in _match_names(asset, names, joints)]
        for j, _ in picked:
            if asset.nodes[j].parent not in joints:
                raise OptionError(f"--joint {asset.nodes[j].name!r}: its parent is not a joint", path=asset.path,
                                  hint="a twist joint needs a parent bone; name the lower joint")
    else:
        picked = [(j, r) for j, r in _detect(asset, joints, rest_global) if asset.nodes[j].parent in joints]
    out, skipped = [], []
    tolerance = zero_bone_tolerance(asset, rest_global, joints)
    for j, reason in picked:
        child, axis = bone_axis(asset, j, rest_global, joints)
        tj = TwistJoint(joint=j, name=asset.nodes[j].name, parent=asset.nodes[j].parent,
                        axis_child=child, axis_local=axis, reason=reason)
        problem = bone_problem(asset, tj, rest_global, joints, tolerance)
        if problem is None:
            out.append(tj)
        elif names:
            raise OptionError(f"--joint {tj.name!r} cannot be a twist joint: {problem}", path=asset.path,
                              hint="name a joint whose bone has a length")
        else:
            skipped.append({"joint": int(j), "name": tj.name, "reason": f"not a twist joint ({reason}): {problem}"})
    return out, skipped


def find_twist_joints(asset: Asset, names: list[str] | None = None,
                      rest_global: np.ndarray | None = None) -> list[TwistJoint]:
    """Twist joints of ``asset`` (SPEC §1.2), in node-index order (``names`` order when given).

    Parameters
    ----------
    asset : Asset
    names : list of str or None
        ``--joint`` values: use exactly these joints (exact name, else case-insensitive).
        None or empty: detect by names and limb chains (module docstring); a detected joint
        with a zero-length bone is skipped (:func:`detect_twist_joints` says which and why).
    rest_global : (N, 4, 4) float64 or None
        Rest global matrices; computed from the nodes when None.

    Raises
    ------
    OptionError
        A name matches no skin joint (the message lists the joints), or a named joint has no
        parent joint or a zero-length bone (:func:`bone_problem`).
    """
    return detect_twist_joints(asset, names, rest_global)[0]


def none_found_note(asset: Asset, rest_global: np.ndarray | None = None) -> str:
    """What to add to a "no twist joint found" error: the joints detection skipped, with why
    (:func:`detect_twist_joints`; a zero-length bone), e.g. ``"; skipped: 'forearm' (not a twist
    joint (name: forearm): it lies at the same position as its parent 'upperarm' (a zero-length
    bone))"``; ``""`` when none was."""
    skipped = detect_twist_joints(asset, None, rest_global)[1]
    if not skipped:
        return ""
    return "; skipped: " + ", ".join(f"{s['name']!r} ({s['reason']})" for s in skipped)
