"""Twist joints (forearm, lower leg) of a skinned asset: detection by name or limb chain, bone axes.

A twist joint ``c`` is a skin joint whose bone can turn about its own axis below a parent
joint ``p`` (SPEC §1.2). Arrays: rest global matrices ``(N, 4, 4)`` over all nodes; the bone
axis is a unit ``(3,)`` in the joint's local frame.

Detection order (:func:`find_twist_joints`):

1. ``names`` given (the CLI's ``--joint``): exactly those joints, matched by exact name, else
   case-insensitively; anything else is an :class:`~dwskin.errors.OptionError`.
2. Otherwise every *limb chain* is looked at. A chain starts at a child joint of a joint with
   two or more child joints and runs on through joints with exactly one child joint (the last
   joint of a chain is the first with zero or several child joints). Only skin joints count.

   * If any joint of the chain has a **lower-limb name**, those joints are the chain's twist
     joints (names win over position: a Mixamo arm ``Shoulder → Arm → ForeArm → Hand`` has its
     forearm third, not second).
   * Else, if the chain has at least three joints and neither of its first two joints (the
     candidate's parent bone and the candidate) has a name word marking a body part that is not
     a limb (tail, spine, neck, head, finger, thumb, index, middle, ring, pinky, little,
     metacarpal, toe, ear, hair, jaw, tongue, eye), its second joint is the twist joint
     (the elbow or knee). Without that exclusion Fox's tail chain
     ``b_Tail01 > b_Tail02 > b_Tail03`` would give ``b_Tail02_013``.

   A name-matched joint outside every chain is taken as well. A joint whose parent is not a
   joint is never a twist joint, and a name-matched joint whose parent joint is also
   name-matched (``DEF-forearm.L.001``, ``forearm.L_end``) is a segment of the same bone, not
   a second twist joint.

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

_STRONG = ("forearm", "lowerarm", "elbow", "knee", "calf", "lowerleg", "shin")
_HELPER = ("twist", "roll", "helper")
_WEAK_LEG = re.compile(r"(left|right)[ _.:\-]?leg(?![a-z0-9])")
_THIGH = ("upleg", "upperleg", "thigh")
_NOT_LIMB = {"tail", "spine", "neck", "head", "finger", "thumb", "index", "middle", "ring",
             "pinky", "little", "metacarpal", "toe", "ear", "hair", "jaw", "tongue", "eye"}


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


def _detect(asset: Asset, joints: set[int]) -> list[tuple[int, str]]:
    """(node, reason) per detected twist joint, by names and limb chains."""
    parent_of = {j: asset.nodes[j].parent for j in joints}
    chains = limb_chains(asset, joints)
    chain_pick = {c[1] for c in chains if len(c) >= 3}
    named: dict[int, str] = {}
    for j in sorted(joints):
        name = asset.nodes[j].name
        word = strong_limb_name(name)
        if word:
            named[j] = f"name: {word}"
            continue
        p = parent_of[j]
        if weak_leg_name(name) and (j in chain_pick or (p in joints and any(
                t in _compact(asset.nodes[p].name) for t in _THIGH))):
            named[j] = "name: leg"
    # a named joint below a named joint is a further segment of the same bone
    named = {j: r for j, r in named.items() if parent_of[j] not in named}
    taken: dict[int, str] = {}
    in_chain = set()
    for chain in chains:
        in_chain.update(chain)
        hits = [j for j in chain if j in named]
        if hits:
            taken.update({j: named[j] for j in hits})
        elif len(chain) >= 3 and not any(_tokens(asset.nodes[j].name) & _NOT_LIMB for j in chain[:2]):
            taken[chain[1]] = f"limb chain {_chain_label(asset, chain)}"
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
    joints = skin_joint_set(asset)
    rest_global = rest_global_matrices(asset) if rest_global is None else np.asarray(rest_global)
    if names:
        picked = [(j, "--joint") for j in _match_names(asset, names, joints)]
        for j, _ in picked:
            if asset.nodes[j].parent not in joints:
                raise OptionError(f"--joint {asset.nodes[j].name!r}: its parent is not a joint", path=asset.path,
                                  hint="a twist joint needs a parent bone; name the lower joint")
    else:
        picked = [(j, r) for j, r in _detect(asset, joints) if asset.nodes[j].parent in joints]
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
