"""An asset made ready for skinning: twist joints, curvature, rotation weights, regions, τ.

``build_rig`` is the one place where the stages curvature → twist joints → rotation weights
meet. Rotation weights (and curvature) come from the file when it carries them (the output
of ``dwskin weights``), else they are computed here with the given parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dwskin.asset import Asset, SkinnedPrimitive
from dwskin.curvature import gaussian_curvature
from dwskin.motion import twist_fraction
from dwskin.skinning import kernel_influences, kernel_points
from dwskin.twist_helpers import recorded_helpers
from dwskin.twist import TwistJoint, find_twist_joints, rest_global_matrices, skin_joint_set, subtree_skin_indices
from dwskin.weights import DEFAULTS, WeightParams, changed_counts, joint_params, rotation_weights, twist_region


@dataclass
class PrimitiveRig:
    """One primitive with what every method needs, made once by :func:`primitive_rig` (the
    rig build) and only read after: no field is computed on first use.

    prim : SkinnedPrimitive
    curvature : (n,) float64 or None  Gaussian curvature K (1/length²); None when not needed
    rot_joints : (n, k) int64         rotation-weight influences (skin-local), same k as the original
    rot_weights : (n, k) float64      (the very arrays ``prim.joints`` / ``prim.weights`` when unchanged)
    regions : (n, T) bool             vertex in twist joint t's region
    n_joints : int                    joints in the primitive's skin (1 when unskinned)
    twist_below : list                per twist joint t, (TwistJoint, skin indices of t and its
                                      descendants): what τ sums over
    region_sets : (n,) int, (S, T) bool   the set of regions each vertex lies in, and the sets
                                      (:func:`region_sets`; ``dw-blend`` reads it every chunk)
    tau : (n, T) float64              rotation weight on twist joint t and its descendants
                                      (:func:`dwskin.motion.twist_fraction`; ``dw-twist`` reads it)
    kernel_positions : (n, 3) float32, kernel_normals : (n, 3) float32 or None,
    kernel_influences, kernel_rot_influences : (n, k4) int32, (n, k4) float32
                                      the rest positions, normals and both weight sets as the
                                      skinning kernels take them (:func:`dwskin.skinning.kernel_points`,
                                      :func:`dwskin.skinning.kernel_influences`): converted and
                                      checked for ``n_joints`` joints once per rig, not once per
                                      chunk (the skinning calls say so: ``checked_for=n_joints``);
                                      the same tuple twice when the rotation weights are the
                                      original ones
    weld_inverse : (n,) int64, welded_faces : (m, 3) int64   the loader's weld (``prim``'s)
    """

    prim: SkinnedPrimitive
    curvature: np.ndarray | None
    rot_joints: np.ndarray
    rot_weights: np.ndarray
    regions: np.ndarray
    n_joints: int
    twist_below: list = field(repr=False)
    region_sets: tuple[np.ndarray, np.ndarray] = field(repr=False)
    tau: np.ndarray = field(repr=False)
    kernel_positions: np.ndarray = field(repr=False)
    kernel_normals: np.ndarray | None = field(repr=False)
    kernel_influences: tuple[np.ndarray, np.ndarray] = field(repr=False)
    kernel_rot_influences: tuple[np.ndarray, np.ndarray] = field(repr=False)
    weld_inverse: np.ndarray = field(repr=False)
    welded_faces: np.ndarray = field(repr=False)


def primitive_rig(prim: SkinnedPrimitive, curvature: np.ndarray | None, rot_joints: np.ndarray,
                  rot_weights: np.ndarray, regions: np.ndarray, n_joints: int,
                  twist_below: list) -> PrimitiveRig:
    """The :class:`PrimitiveRig` of ``prim``: the given fields and every form derived from them.

    ``rot_joints`` / ``rot_weights`` (n, k) are kept as given (the identity with ``prim.joints`` /
    ``prim.weights`` says "unchanged"); ``regions`` (n, T) bool; ``twist_below`` as in the class.
    """
    influences = kernel_influences(prim.joints, prim.weights, n_joints)
    same = rot_joints is prim.joints and rot_weights is prim.weights
    tau = np.zeros((prim.vertex_count, len(twist_below)))
    for i, (tj, below) in enumerate(twist_below):
        tau[:, i] = twist_fraction(rot_joints, rot_weights, tj, below)
    return PrimitiveRig(
        prim, curvature, rot_joints, rot_weights, regions, n_joints, twist_below,
        region_sets=region_sets(regions), tau=tau,
        kernel_positions=kernel_points(prim.positions),
        kernel_normals=None if prim.normals is None else kernel_points(prim.normals),
        kernel_influences=influences,
        kernel_rot_influences=influences if same else kernel_influences(rot_joints, rot_weights, n_joints),
        weld_inverse=prim.weld_inverse, welded_faces=prim.welded_faces)


def region_sets(regions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sets of twist regions vertices lie in: ``region`` (n,) int, the index of each vertex's
    set (−1 for none), and ``sets`` (S, T) bool, the sets with at least one region.

    Rows are packed into integers (one bit per region) and the integers made unique: one sort
    of (n,) integers, where ``np.unique(axis=0)`` would sort (n, T) rows as structured rows.
    """
    regions = np.asarray(regions, dtype=bool)
    t = regions.shape[1]
    if t == 0:
        return np.full(regions.shape[0], -1), np.zeros((0, 0), bool)
    if t <= 62:
        codes, which = np.unique(regions @ (np.int64(1) << np.arange(t, dtype=np.int64)), return_inverse=True)
        sets = ((codes[:, None] >> np.arange(t)) & 1).astype(bool)
    else:
        sets, which = np.unique(regions, axis=0, return_inverse=True)
    which = np.asarray(which).reshape(-1)
    used = sets.any(axis=1)
    number = np.cumsum(used) - 1  # the sets with at least one region, in order
    return np.where(used[which], number[which], -1), sets[used]


@dataclass
class Rig:
    """asset; twist_joints (T); params used; primitives in ``asset.primitives`` order;
    source of the rotation weights: ``"file"`` or ``"computed"``; info per twist joint."""

    asset: Asset
    twist_joints: list[TwistJoint]
    params: WeightParams
    primitives: list[PrimitiveRig]
    source: str
    rest_global: np.ndarray
    info: list[dict] = field(default_factory=list)


def unskinned_rig(asset: Asset, prim: SkinnedPrimitive, twist_joints: list[TwistJoint]) -> PrimitiveRig:
    """The rig of a primitive without a skin: it follows its node rigidly under every method.

    No curvature, rotation weights = the original ones (its one pseudo-influence on the node),
    in no twist region; for ``dw-twist`` τ_t = 1 when the node is twist joint t or lies below
    it (through any nodes), else 0: it turns by the full twist, as its node does.
    """
    n, t = prim.vertex_count, len(twist_joints)
    below = [(tj, np.array([0] if is_below(asset, prim.node, tj.joint) else [], dtype=np.int64))
             for tj in twist_joints]
    return primitive_rig(prim, None, prim.joints, prim.weights, np.zeros((n, t), dtype=bool), 1, below)


def is_below(asset: Asset, node: int, ancestor: int) -> bool:
    """Whether ``node`` is ``ancestor`` or lies below it (walking up the parents)."""
    j = node
    for _ in range(len(asset.nodes)):  # why: bounded; the loader refuses cycles
        if j == ancestor:
            return True
        if j < 0:
            return False
        j = asset.nodes[j].parent
    return False


def params_from_file(asset: Asset) -> WeightParams | None:
    """The WeightParams recorded in ``asset.extras.dwskin`` by ``dwskin weights``, if any."""
    extras = asset.extras
    recorded = extras.get("dwskin", {}).get("parameters") if isinstance(extras, dict) else None
    if not isinstance(recorded, dict):
        return None
    known = {k: recorded[k] for k in WeightParams.__dataclass_fields__ if k in recorded}
    try:
        return replace(DEFAULTS, **known).validate()
    except Exception:  # a hand-edited record: fall back to the defaults
        return None


def recorded_twist_joint_names(asset: Asset) -> list[str] | None:
    """Names of the twist joints ``dwskin weights`` recorded, if the file carries the record."""
    extras = asset.extras
    record = extras.get("dwskin", {}) if isinstance(extras, dict) else {}
    joints = record.get("twist_joints") if isinstance(record, dict) else None
    if not isinstance(joints, list):
        return None
    names = [j.get("name") for j in joints if isinstance(j, dict) and isinstance(j.get("name"), str)]
    return names or None


def recorded_joint_params(asset: Asset) -> dict[str, WeightParams]:
    """Each twist joint's own WeightParams (``dwskin weights`` tuned them), by joint name, from
    ``asset.extras.dwskin.twist_joints[i].parameters`` on top of the recorded global ones."""
    extras = asset.extras
    record = extras.get("dwskin", {}) if isinstance(extras, dict) else {}
    joints = record.get("twist_joints") if isinstance(record, dict) else None
    base = params_from_file(asset) or DEFAULTS
    out = {}
    for entry in joints if isinstance(joints, list) else []:
        own = entry.get("parameters") if isinstance(entry, dict) else None
        if isinstance(own, dict) and isinstance(entry.get("name"), str):
            known = {k: own[k] for k in WeightParams.__dataclass_fields__ if k in own}
            try:
                out[entry["name"]] = replace(base, **known).validate()
            except Exception:  # a hand-edited record: the global parameters
                continue
    return out


def build_rig(asset: Asset, joint_names: list[str] | None = None,
              params: WeightParams | list[WeightParams] | None = None,
              recompute: bool = False, rotation: bool = True) -> Rig:
    """Twist joints, curvature and rotation weights of every skinned primitive.

    Parameters
    ----------
    asset : Asset
    joint_names : list of str or None
        ``--joint`` values; None detects twist joints (or takes the ones the file recorded).
    params : WeightParams, one per twist joint (``dwskin weights``'s tuned ones), or None
        None: the parameters the file recorded (each joint's own where the file carries its
        rotation weights), else :data:`dwskin.weights.DEFAULTS`.
    recompute : bool
        Ignore rotation weights the file carries and compute them anew (``dwskin weights``).
    rotation : bool
        False when no method will use rotation weights (``lbs``, ``dqs``): curvature and the
        weights are skipped (the rotation weights are then the original ones).
    """
    file_params = params_from_file(asset)
    carried = all(p.twist_weights is not None for p in asset.skinned_primitives) and not recompute
    recorded = recorded_twist_joint_names(asset) if carried else None
    if not joint_names and recorded:
        joint_names = recorded
    given = params if isinstance(params, list) else None
    params = ((params if isinstance(params, WeightParams) else None) or file_params or DEFAULTS).validate()
    rest_global = rest_global_matrices(asset)
    twist_joints = find_twist_joints(asset, joint_names, rest_global=rest_global)
    if recorded and joint_names == recorded:
        for tj in twist_joints:
            tj.reason = "recorded by dwskin weights"
    own = recorded_joint_params(asset) if carried else {}
    per_joint = joint_params(given if given is not None else [own.get(tj.name, params) for tj in twist_joints],
                             len(twist_joints))

    prims: list[PrimitiveRig] = []
    info: dict[int, dict] = {}
    all_joints = skin_joint_set(asset)
    for prim in asset.primitives:
        if not prim.skinned:
            prims.append(unskinned_rig(asset, prim, twist_joints))
            continue
        skin = asset.skins[prim.skin]
        n, t = prim.vertex_count, len(twist_joints)
        regions = np.zeros((n, t), dtype=bool)
        for i, tj in enumerate(twist_joints):
            regions[:, i], _ = twist_region(prim.positions, prim.joints, prim.weights, tj, rest_global,
                                            skin.joints, per_joint[i].reach, inverse_bind=skin.inverse_bind)
        area = None
        if prim.curvature is not None and not recompute:
            curvature = prim.curvature
        elif rotation:
            curvature, area = gaussian_curvature(prim.positions, prim.faces, weld_inverse=prim.weld_inverse,
                                                 return_area=True)
            if prim.weld_inverse is None:  # welded there by tolerance, not as the noise bound welds
                area = None
        else:
            curvature = None
        changed = [0] * t
        if carried and prim.twist_joints is not None and prim.twist_joints.shape == prim.joints.shape:
            rot_j, rot_w, entries = prim.twist_joints, prim.twist_weights, []
            # the one definition of "changed", whether the weights were computed or read
            if t:
                changed = changed_counts(prim.joints, prim.weights, rot_j, rot_w, regions)
        elif twist_joints and rotation:
            rot_j, rot_w, entries = rotation_weights(
                prim.positions, prim.faces, prim.joints, prim.weights, curvature, twist_joints,
                rest_global, skin.joints, per_joint, inverse_bind=skin.inverse_bind, weld_inverse=prim.weld_inverse,
                mixed_area=area, count_regions=regions)
            changed = [entry["changed_vertices"] for entry in entries]
        else:
            rot_j, rot_w, entries = prim.joints, prim.weights, []
        for i, tj in enumerate(twist_joints):
            total = info.setdefault(i, {"joint": int(tj.joint), "name": tj.name, "region_vertices": 0,
                                        "changed_vertices": 0})
            if per_joint[i] != params:  # a tuned joint's own parameters
                total["parameters"] = per_joint[i].to_json()
            total["region_vertices"] += int(regions[:, i].sum())
            total["changed_vertices"] += changed[i]
            if i < len(entries) and entries[i].get("selection") == "falloff":
                total.update(selection="falloff", selection_reason=entries[i]["selection_reason"])
        prims.append(primitive_rig(prim, None if curvature is None else np.asarray(curvature, dtype=np.float64),
                                  np.asarray(rot_j, dtype=np.int64), np.asarray(rot_w, dtype=np.float64),
                                  regions, int(skin.joints.size),
                                  [(tj, subtree_skin_indices(asset, skin.joints, tj.joint, all_joints))
                                   for tj in twist_joints]))
    source = "file" if carried else ("computed" if rotation and twist_joints else "none")
    return Rig(asset, twist_joints, params, prims, source, rest_global,
               [info[i] for i in sorted(info)])


def limb_masks(asset: Asset, primitives: list[SkinnedPrimitive], tj: TwistJoint,
               rigid_parts: bool = False) -> list[np.ndarray]:
    """Per primitive (``asset.primitives`` order), (n,) bool: the limb of twist joint ``tj``.

    A skinned vertex with more than half its weight on the parent joint, the twist joint or a
    joint below it (the upper arm, the forearm and the hand): what the collapse metric's slabs
    measure. ``rigid_parts``: an unskinned mesh whose node is the parent joint or lies below the
    twist joint (a robot's forearm part, a prop in the hand) belongs to the limb too (the sheet
    frames it); else unskinned meshes are never in it (the metrics read skinned vertices only).
    """
    masks = []
    for prim in primitives:
        if not prim.skinned:
            inside = rigid_parts and (prim.node == tj.parent or is_below(asset, prim.node, tj.joint))
            masks.append(np.full(prim.vertex_count, inside))
            continue
        skin = asset.skins[prim.skin]
        member = np.zeros(len(skin.joints), dtype=bool)
        member[subtree_skin_indices(asset, skin.joints, tj.joint)] = True
        member[skin.joints == tj.parent] = True
        # a rigged file's helpers of this joint (``dwskin rig``): the parent side's hang on p
        member[np.isin(skin.joints, [h.node for h in recorded_helpers(asset.extras) if h.twist_joint == tj.joint])] = True
        masks.append(np.sum(np.where(member[prim.joints], prim.weights, 0.0), axis=1) > 0.5)
    return masks
