"""Skinned frames per method: the motion of each twist joint per frame, then the kernels.

Data flow: a :class:`~dwskin.rig.Rig` and a :class:`~dwskin.poses.Pose` → :func:`analyse_motion`
(classes, swing/twist angles, blend factors, the swing-only pose for ``dw-twist``) →
:func:`skin_chunk` (positions and normals of every skinned primitive for a range of frames).

Methods (SPEC §2, :mod:`dwskin.methods`): one skinning function each — :func:`skin_lbs`,
:func:`skin_dw`, :func:`skin_dw_blend`, :func:`skin_dw_twist`, :func:`skin_dqs` — found through
the method's record (:func:`skin_function`), all with the same signature.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from functools import cache

import numpy as np

from dwskin import methods, skinning
from dwskin.asset import Asset
from dwskin.motion import (bind_local_rotation, blend_factor, classify_motion, joint_swing_twist,
                           parent_frame_directions, remove_twist, twist_axis_world)
from dwskin.params import BEND_TOLERANCE_DEG, TWIST_TOLERANCE_DEG
from dwskin.poses import Pose, global_matrices, local_matrices, primitive_joint_matrices
from dwskin.rig import Rig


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
    skin = skin_function(method)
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
            parts = [skin(rig, pr, motion, mats[k:k + 1], slice(start + k, start + k + 1), pos_f[k],
                          None if nrm_f is None or not with_normals else nrm_f[k])
                     for k in range(mats.shape[0])]
            p = np.concatenate([a for a, _ in parts], out=into[0])
            n = None if parts[0][1] is None else np.concatenate(
                [b for _, b in parts], out=into[1] if normals is not None else None)
            result.append((p, n))
        else:
            result.append(skin(rig, pr, motion, mats, frames, prim.positions, normals, *into))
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


@cache
def skin_function(name: str):
    """The skinning function of method ``name``: its record's ``"module:function"``, imported once.

    OptionError for a name that is no method (:func:`dwskin.methods.parse_methods`).
    """
    record = methods.method(methods.parse_methods([name])[0])
    module, _, function = record.skin.partition(":")
    if not module or not function:
        raise ValueError(f"method {name}: its record names no skinning function ({record.skin!r})")
    return getattr(importlib.import_module(module), function)


# ---------------------------------------------------------------------------------------------
# one skinning function per method; each skins one primitive ``pr`` for the frames ``fr``
# (joint matrices ``mats`` (fc, J, 4, 4) of those frames) from the rest ``positions`` (n, 3)
# and ``normals`` (n, 3) or None, into ``out`` / ``normals_out`` (fc, n, 3) float32 when given,
# and returns (positions, normals or None)


def skin_lbs(rig: Rig, pr, motion: Motion, mats: np.ndarray, fr: slice, positions: np.ndarray,
             normals: np.ndarray | None, out: np.ndarray | None = None,
             normals_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """``lbs``: linear blend skinning with the asset's weights (glTF 2.0 §3.7.3)."""
    positions, normals, (ja, wa), _ = _lbs_inputs(pr, positions, normals, rotation=False)
    return _pair(skinning.lbs(positions, ja, wa, mats, **_into(normals, out, normals_out), checked_for=pr.n_joints))


def skin_dw(rig: Rig, pr, motion: Motion, mats: np.ndarray, fr: slice, positions: np.ndarray,
            normals: np.ndarray | None, out: np.ndarray | None = None,
            normals_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """``dw`` (the paper): per frame and twist region, the weight set the motion test chose.

    A vertex takes the rotation weights in the frames where a twist region it lies in uses them
    (``motion.use_rotation``): per set of regions a factor 0 or 1, which
    :func:`dwskin.skinning.lbs_blend` skins as plain LBS passes (bit for bit ``lbs`` on set A).
    """
    if not rig.twist_joints:
        return skin_lbs(rig, pr, motion, mats, fr, positions, normals, out, normals_out)
    return _blend_sets(pr, motion.use_rotation[fr], mats, positions, normals, out, normals_out)


def skin_dw_blend(rig: Rig, pr, motion: Motion, mats: np.ndarray, fr: slice, positions: np.ndarray,
                  normals: np.ndarray | None, out: np.ndarray | None = None,
                  normals_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """``dw-blend``: the two weight sets blended by the pose's twist share (``motion.blend``).

    A vertex in several twist regions blends by the largest of their factors (:func:`set_factors`).
    """
    if not rig.twist_joints:
        return skin_lbs(rig, pr, motion, mats, fr, positions, normals, out, normals_out)
    return _blend_sets(pr, motion.blend[fr], mats, positions, normals, out, normals_out)


def skin_dw_twist(rig: Rig, pr, motion: Motion, mats: np.ndarray, fr: slice, positions: np.ndarray,
                  normals: np.ndarray | None, out: np.ndarray | None = None,
                  normals_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """``dw-twist``: LBS of the swing pose, then each twist joint's twist by τ(v)·θ (deepest first).

    ``mats`` is not read: the swing pose's matrices come from ``motion.swing_world``.
    """
    prim = pr.prim
    swing_mats = primitive_joint_matrices(motion.swing_world[fr], rig.asset, prim)
    order = motion.twist_order
    return _pair(skinning.dw_twist(positions, prim.joints, prim.weights, swing_mats, pr.tau[:, order],
                                   motion.axis_origin[fr][:, order], motion.axis_dir[fr][:, order],
                                   motion.twist[fr][:, order], **_into(normals, out, normals_out)))


def skin_dqs(rig: Rig, pr, motion: Motion, mats: np.ndarray, fr: slice, positions: np.ndarray,
             normals: np.ndarray | None, out: np.ndarray | None = None,
             normals_out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """``dqs``: dual quaternion skinning with the asset's weights (Kavan et al. 2007)."""
    prim = pr.prim
    return _pair(skinning.dqs(positions, prim.joints, prim.weights, mats, **_into(normals, out, normals_out)))


def _blend_sets(pr, share: np.ndarray, mats: np.ndarray, positions: np.ndarray, normals: np.ndarray | None,
                out: np.ndarray | None, normals_out: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """LBS of the two weight sets mixed by ``share`` (fc, T) per frame and twist region (0: the
    asset's weights, 1: the rotation weights), as one factor per frame and set of regions."""
    positions, normals, (ja, wa), (jb, wb) = _lbs_inputs(pr, positions, normals, rotation=True)
    group, sets = pr.region_sets
    return _pair(skinning.lbs_blend(positions, ja, wa, jb, wb, group, set_factors(sets, share), mats,
                                    **_into(normals, out, normals_out), checked_for=pr.n_joints))


def _lbs_inputs(pr, positions: np.ndarray, normals: np.ndarray | None, rotation: bool):
    """(positions, normals, (joints, weights), (rotation joints, weights) or None) as the LBS
    kernels take them: with numba, the forms of the rest mesh and weight sets the primitive made
    once (converting them is a pass over the mesh per chunk otherwise; they were checked for
    ``pr.n_joints`` joints then, which the callers pass on as ``checked_for``); morphed rest
    shapes as given."""
    prim = pr.prim
    if not skinning.numba_enabled():
        return positions, normals, (prim.joints, prim.weights), (pr.rot_joints, pr.rot_weights) if rotation else None
    if positions is prim.positions:
        positions = pr.kernel_positions
        if normals is not None and normals is prim.normals:
            normals = pr.kernel_normals
    return positions, normals, pr.kernel_influences, pr.kernel_rot_influences if rotation else None


def _into(normals: np.ndarray | None, out: np.ndarray | None, normals_out: np.ndarray | None) -> dict:
    """The skinning functions' normals / out / normals_out keywords (no normals: no normals_out)."""
    return dict(normals=normals, out=out, normals_out=None if normals is None else normals_out)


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
