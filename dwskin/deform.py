"""Skinned frames per method: the motion of each twist joint per frame, then the kernels.

Data flow: a :class:`~dwskin.rig.Rig` and a :class:`~dwskin.poses.Pose` → :func:`analyse_motion`
(classes, swing/twist angles, blend factors, the swing-only pose for ``dw-twist``) →
:func:`skin_chunk` (positions and normals of every skinned primitive for a range of frames).

Methods (SPEC §2): ``lbs``, ``dw`` (the paper), ``dw-blend``, ``dw-twist``, ``dqs``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dwskin import skinning
from dwskin.asset import Asset
from dwskin.errors import OptionError
from dwskin.motion import (bind_local_rotation, blend_factor, classify_motion, joint_swing_twist,
                           parent_frame_directions, remove_twist, twist_axis_world)
from dwskin.poses import Pose, global_matrices, local_matrices, primitive_joint_matrices
from dwskin.rig import Rig

METHODS = ("lbs", "dw", "dw-blend", "dw-twist", "dqs")

#: a bone whose direction changes by more than this between frames BENDS (paper §4)
BEND_TOLERANCE_DEG = 0.5
#: a change of twist angle above this, with no bend, is a TWIST
TWIST_TOLERANCE_DEG = 0.5


def parse_choices(text: str | list[str], choices: tuple[str, ...], what: str) -> list[str]:
    """``"a,b"`` (or a list) → the names in ``choices`` order; an unknown one raises OptionError listing them."""
    names = [m.strip() for m in (text.split(",") if isinstance(text, str) else text) if m.strip()]
    bad = [m for m in names if m not in choices]
    if bad or not names:
        raise OptionError(f"unknown {what} {', '.join(bad) or '(none)'}", hint=f"{what}s: {', '.join(choices)}")
    return [c for c in choices if c in names]


def parse_methods(text: str | list[str]) -> list[str]:
    """``"lbs,dw"`` → ``["lbs", "dw"]`` in :data:`METHODS` order."""
    return parse_choices(text, METHODS, "method")


@dataclass
class Motion:
    """Per frame (f) and twist joint (T).

    classes : (f, T) str              "bend" / "twist" / "rest" (the paper's frame-to-frame test)
    use_rotation : (f, T) bool        ``dw``: rotation weights in that joint's region
    swing : (f, T) float              swing angle from rest, radians
    twist : (f, T) float              signed twist angle about the bone axis from rest, radians
    blend : (f, T) float              ``dw-blend``: share of rotation weights
    swing_world : (f, N, 4, 4) float  global matrices with the twist joints' twist removed
    axis_origin, axis_dir : (f, T, 3) twist axis per frame in the swing pose (world)
    twist_order : (T,) int            ``dw-twist`` applies the twists in this order (deepest
                                      joint first, :func:`twist_application_order`)
    """

    classes: np.ndarray
    use_rotation: np.ndarray
    swing: np.ndarray
    twist: np.ndarray
    blend: np.ndarray
    swing_world: np.ndarray
    axis_origin: np.ndarray
    axis_dir: np.ndarray
    twist_order: np.ndarray


def analyse_motion(rig: Rig, pose: Pose) -> Motion:
    """Classify every frame for every twist joint and build the swing-only pose."""
    asset = rig.asset
    f, t = len(pose.times), len(rig.twist_joints)
    classes = np.full((f, t), "rest", dtype="<U5")
    use = np.zeros((f, t), dtype=bool)
    swing = np.zeros((f, t))
    twist = np.zeros((f, t))
    blend = np.zeros((f, t))
    rotation = pose.rotation.copy()
    for i, tj in enumerate(rig.twist_joints):
        node = asset.nodes[tj.joint]
        q = pose.rotation[:, tj.joint]
        swing[:, i], twist[:, i] = joint_swing_twist(q, node.rotation, tj.axis_local)
        # the bone seen from its parent bone: an ancestor's turn (a twisting spine above a
        # forearm) moves it in the world but neither bends nor twists it
        classes[:, i], use[:, i] = classify_motion(
            parent_frame_directions(q, pose.scale[:, tj.joint], tj.axis_local), twist[:, i],
            rest_direction=parent_frame_directions(node.rotation[None], node.scale[None], tj.axis_local)[0],
            bend_tol_deg=BEND_TOLERANCE_DEG, twist_tol_deg=TWIST_TOLERANCE_DEG)
        blend[:, i] = blend_factor(*joint_swing_twist(q, bind_local_rotation(asset, tj), tj.axis_local))
        rotation[:, tj.joint] = remove_twist(q, node.rotation, tj.axis_local)
    if t:
        swing_world = global_matrices(asset.parents(),
                                      local_matrices(asset, pose.translation, rotation, pose.scale))
    else:
        swing_world = pose.world
    origin = np.zeros((f, t, 3))
    direction = np.zeros((f, t, 3))
    for i, tj in enumerate(rig.twist_joints):
        origin[:, i], direction[:, i] = twist_axis_world(swing_world, tj)
    return Motion(classes, use, swing, twist, blend, swing_world, origin, direction,
                  twist_application_order(asset, rig.twist_joints))


def twist_application_order(asset, twist_joints) -> np.ndarray:
    """(T,) int64 the order in which ``dw-twist`` applies the twist joints' rotations: deepest first.

    With every twist removed (the swing pose ``S``), a vertex below two nested twist joints
    ``a`` above ``b`` is ``W v = Rot_a · Rot_b · S v`` with both rotations about their axes in
    ``S``: ``b``'s twist turns it about ``b``'s axis before ``a``'s turn carries both along
    (``Rot_b`` about the axis as ``a`` leaves it is ``Rot_a Rot_b^S Rot_a⁻¹``). Applying ``a``
    first would turn it about ``b``'s axis where ``b`` no longer is. Ties (joints in different
    limbs) keep node order.
    """
    depth = np.zeros(len(twist_joints), dtype=np.int64)
    for i, tj in enumerate(twist_joints):
        j = asset.nodes[tj.joint].parent
        while j >= 0:
            depth[i] += 1
            j = asset.nodes[j].parent
    return np.argsort(-depth, kind="stable").astype(np.int64)


def morphed(prim, morph_weights: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Rest positions (f, n, 3) and normals with morph targets applied (glTF §3.7.2.2), before skinning."""
    w = np.asarray(morph_weights, dtype=np.float64)
    pos = prim.positions[None] + sum((w[:, k, None, None] * tg.positions[None]
                                      for k, tg in enumerate(prim.targets) if tg.positions is not None),
                                     np.zeros((1,) + prim.positions.shape))
    nrm = None
    if prim.normals is not None:
        nrm = prim.normals[None] + sum((w[:, k, None, None] * tg.normals[None]
                                        for k, tg in enumerate(prim.targets) if tg.normals is not None),
                                       np.zeros((w.shape[0],) + prim.normals.shape))  # (f, n, 3) without normal deltas too
    return pos, nrm


def skin_chunk(rig: Rig, pose: Pose, motion: Motion, method: str, frames: slice,
               with_normals: bool = True,
               out: list[tuple[np.ndarray, np.ndarray | None]] | None = None) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """Skin every primitive of ``rig`` for the frames ``frames`` with ``method``.

    Returns, per primitive in ``asset.primitives`` order, positions (fc, n, 3) float32 in world
    space and normals (fc, n, 3) float32 (None when the primitive has none or not asked).
    ``out`` gives those arrays to fill (a chunked caller's buffers, reused: fresh pages cost
    a page fault each); its normals entry may be None when normals are not asked.
    """
    if method not in METHODS:
        parse_methods([method])
    asset = rig.asset
    world = pose.world[frames]
    result = []
    for i, pr in enumerate(rig.primitives):
        prim = pr.prim
        mats = primitive_joint_matrices(world, asset, prim)
        normals = prim.normals if with_normals else None
        mw = pose.morph_weights[i][frames] if pose.morph_weights else None
        into = (None, None) if out is None else out[i]
        if prim.targets and mw is not None and np.any(mw != 0):
            # morph targets vary per frame: the kernel runs once per frame on the morphed rest shape
            pos_f, nrm_f = morphed(prim, mw)
            start = frames.start or 0
            parts = [_skin(rig, pr, motion, method, mats[k:k + 1], slice(start + k, start + k + 1), pos_f[k],
                           None if nrm_f is None or not with_normals else nrm_f[k])
                     for k in range(mats.shape[0])]
            p = np.concatenate([a for a, _ in parts], out=into[0])
            n = None if parts[0][1] is None else np.concatenate(
                [b for _, b in parts], out=into[1] if normals is not None else None)
            result.append((p, n))
        else:
            result.append(_skin(rig, pr, motion, method, mats, frames, prim.positions, normals, *into))
    return result


def rest_frame(asset: Asset, rest_pose: Pose) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """World-space rest positions (n, 3) float32 and normals (or None) of every primitive of ``asset``.

    ``rest_pose`` is the one-frame pose without animation (morph weights at their defaults).
    LBS in float64 numpy (:func:`dwskin.skinning.lbs_float64`): for one frame a kernel call
    would compute a whole block of frames.
    """
    out = []
    for i, prim in enumerate(asset.primitives):
        mats = primitive_joint_matrices(rest_pose.world[:1], asset, prim)
        mw = rest_pose.morph_weights[i][:1] if rest_pose.morph_weights else None
        pos, nrm = prim.positions, prim.normals
        if prim.targets and mw is not None and np.any(mw != 0):
            pos_f, nrm_f = morphed(prim, mw)
            pos, nrm = pos_f[0], None if nrm_f is None else nrm_f[0]
        p, n = _pair(skinning.lbs_float64(pos, prim.joints, prim.weights, mats, normals=nrm))
        out.append((p[0].astype(np.float32), None if n is None else n[0].astype(np.float32)))
    return out


def _skin(rig: Rig, pr, motion: Motion, method: str, mats: np.ndarray, fr: slice, positions: np.ndarray,
          normals: np.ndarray | None, out: np.ndarray | None = None,
          normals_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """One primitive, frames ``fr`` (joint matrices ``mats`` of those frames), with ``method``."""
    prim = pr.prim
    if normals is None:
        normals_out = None
    into = dict(normals=normals, out=out, normals_out=normals_out)
    if method == "dqs":
        return _pair(skinning.dqs(positions, prim.joints, prim.weights, mats, **into))
    if method == "dw-twist":
        swing_mats = primitive_joint_matrices(motion.swing_world[fr], rig.asset, prim)
        order = motion.twist_order
        return _pair(skinning.dw_twist(positions, prim.joints, prim.weights, swing_mats, pr.tau[:, order],
                                       motion.axis_origin[fr][:, order], motion.axis_dir[fr][:, order],
                                       motion.twist[fr][:, order], **into))
    (ja, wa), (jb, wb) = (prim.joints, prim.weights), (pr.rot_joints, pr.rot_weights)
    if skinning.numba_enabled():
        # the LBS kernels' forms of the rest mesh and both weight sets, made once per primitive
        (ja, wa), (jb, wb) = pr.kernel_influences, pr.kernel_rot_influences
        if positions is prim.positions:
            positions = pr.kernel_positions
            if normals is not None and normals is prim.normals:
                into["normals"] = pr.kernel_normals
    if method == "lbs" or not rig.twist_joints:
        return _pair(skinning.lbs(positions, ja, wa, mats, **into))
    blend = motion.blend[fr]
    if method == "dw" or (method == "dw-blend" and np.all((blend == 0) | (blend == 1))):
        # frames grouped by which twist regions use rotation weights: one lbs pass per group
        # (a dw-blend whose factors are all 0 or 1, as in a pure twist, is the same choice)
        use = motion.use_rotation[fr] if method == "dw" else blend == 1
        states, group = np.unique(use, axis=0, return_inverse=True)
        choose_b = (pr.regions[None, :, :] & states[:, None, :]).any(axis=2)
        return _pair(skinning.lbs_chosen(positions, ja, wa, jb, wb, choose_b, np.asarray(group).reshape(-1), mats,
                                         **into))
    if method == "dw-blend":
        # s[f, v]: the largest blend factor over the twist regions the vertex lies in, one per
        # frame and set of regions (a handful: each region, and where two overlap), never (f, n)
        region, sets = pr.region_sets
        factors = set_factors(sets, blend)
        return _pair(skinning.lbs_region_blend(positions, ja, wa, jb, wb, region, factors, mats, **into))
    raise OptionError(f"unknown method {method}", hint=f"methods: {', '.join(METHODS)}")


def set_factors(sets: np.ndarray, blend: np.ndarray) -> np.ndarray:
    """``dw-blend``'s factor as one factor per frame and set of regions: (f, S) for each set
    (``sets`` (S, T) bool, :func:`dwskin.rig.region_sets`) the largest of its regions' blend
    factors (``blend`` (f, T)); a vertex in two regions blends by the larger."""
    blend = np.asarray(blend, dtype=np.float64)
    if not len(sets):
        return np.zeros((blend.shape[0], 0))
    return np.stack([np.max(np.where(row, blend, -np.inf), axis=1) for row in sets], axis=1)


def _pair(result) -> tuple[np.ndarray, np.ndarray | None]:
    if isinstance(result, tuple):
        return result[0], result[1]
    return result, None
