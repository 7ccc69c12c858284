"""The ``rig`` stage end to end: an asset in, a copy with twist helper joints out, and a report.

load → :func:`dwskin.rig.build_rig` (twist joints, regions, τ from the rotation weights) →
per twist joint :func:`dwskin.twist_helpers.plan_helpers` → per primitive
:func:`dwskin.twist_helpers.transfer_weights` → per animation and added clip
:func:`dwskin.twist_helpers.helper_channels` → :func:`dwskin.gltf.rigged.write_rigged_copy`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dwskin import __version__
from dwskin.atomic import check_output, protected_files
from dwskin.errors import InputError, OptionError
from dwskin.clips import resolve_clip
from dwskin.gltf import load_asset, primitive_attribute
from dwskin.gltf.rigged import RiggedDocument, RiggedNode, write_rigged_copy
from dwskin.params import CLIP_DEFAULTS, DEFAULT_TWIST_BONES, check_twist_bones
from dwskin.rig import build_rig
from dwskin.twist import none_found_note
from dwskin.twist_helpers import (KEY_TOLERANCE_DEG, helper_channels, helper_inverse_bind, plan_helpers,
                                  recorded_helpers, rest_rotation, transfer_weights, twist_keep_ratio)


def default_output(input_path: str | Path) -> Path:
    """``INPUT-stem.rig.glb`` in the current folder."""
    return Path.cwd() / f"{Path(input_path).stem}.rig.glb"


def _bind_local(asset, tj) -> tuple[int, np.ndarray, np.ndarray]:
    """(skin, IBM_c (4, 4), L_bind = IBM_p · IBM_c⁻¹) from the first skin holding p and c."""
    for skin in asset.skins:
        joints = np.asarray(skin.joints, dtype=np.int64)
        ic, ip = np.flatnonzero(joints == tj.joint), np.flatnonzero(joints == tj.parent)
        if ic.size and ip.size:
            ibm_c = skin.inverse_bind[ic[0]]
            try:
                local = skin.inverse_bind[ip[0]] @ np.linalg.inv(ibm_c)
            except np.linalg.LinAlgError:
                break
            if np.all(np.isfinite(local)) and abs(np.linalg.det(local[:3, :3])) > 1e-18:
                return skin.index, ibm_c, local
            break
    raise InputError(f"twist joint {tj.name!r}: no skin holds it and its parent with invertible inverse bind "
                     "matrices, so its bind pose is unknown", path=asset.path,
                     hint="re-export the skin, or name another joint with --joint")


def _half_length(tj, ibm_c: np.ndarray, bind_local: np.ndarray, reach: float) -> float:
    """Half the region along the axis in c-local units: ``reach · L_p`` (L_p the parent bone's
    bind length), divided by the length of c's local unit along the axis in the bind pose."""
    bind_c = np.linalg.inv(ibm_c)
    bind_p = bind_c @ np.linalg.inv(bind_local)
    parent_length = float(np.linalg.norm(bind_c[:3, 3] - bind_p[:3, 3]))  # in the mesh's space
    unit = float(np.linalg.norm(bind_c[:3, :3] @ np.asarray(tj.axis_local, dtype=np.float64)))
    return reach * parent_length / unit if unit > 1e-12 else 0.0


def _stored_influences(asset, prim) -> tuple[np.ndarray, np.ndarray]:
    """(n, k) joints and weights as the file stores them (all JOINTS_n / WEIGHTS_n sets side by
    side, not divided by their sum)."""
    sets = prim.joints.shape[1] // 4
    joints = [primitive_attribute(asset, prim, f"JOINTS_{s}") for s in range(sets)]
    weights = [primitive_attribute(asset, prim, f"WEIGHTS_{s}") for s in range(sets)]
    return np.concatenate(joints, axis=1).astype(np.int64), np.concatenate(weights, axis=1).astype(np.float64)


def rig_asset(input_path: str | Path, output_path: str | Path | None = None, joints: list[str] | None = None,
              params=None, twist_bones: int = DEFAULT_TWIST_BONES, clips: list[str] | None = None,
              duration: float | None = None, keys: int | None = None, force: bool = False) -> dict:
    """Write the rigged copy of ``input_path`` and return the report (docs/cli-json.md, ``rig``).

    ``clips``: ``--clip`` values (procedural names or JSON clip files) each added as a new
    animation with its helpers' channels; ``duration`` / ``keys`` as for ``bake``.
    """
    count = check_twist_bones(twist_bones)
    input_path = Path(input_path)
    output_path = Path(output_path) if output_path is not None else default_output(input_path)
    protect = protected_files([input_path])
    check_output(output_path, force, protect=protect, kind="glb")
    asset = load_asset(input_path)
    if recorded_helpers(asset.extras):
        raise OptionError("already has twist helper joints (written by dwskin rig)", path=str(input_path),
                          hint="rig the original file instead")
    rig = build_rig(asset, joints, params)
    if not rig.twist_joints:
        names = ", ".join(asset.nodes[j].name for s in asset.skins for j in s.joints)
        raise OptionError("no twist joint found by name or limb chain" + none_found_note(asset), path=str(input_path),
                          hint=f"name one with --joint; the joints are: {names}")
    for tj in rig.twist_joints:
        if asset.nodes[tj.joint].has_matrix:
            raise OptionError(f"twist joint {tj.name!r} is given by a matrix, which glTF does not animate",
                              path=str(input_path), hint="give that joint translation/rotation/scale instead")

    doc = RiggedDocument()
    next_node = len(asset.nodes)
    per_joint = []  # (tj, its helpers)
    # where the helpers sit along the axis (looks only): each joint's own reach where it has one
    own = {info["joint"]: info.get("parameters", {}).get("reach") for info in rig.info}
    reach = [float(own.get(tj.joint) or rig.params.reach) for tj in rig.twist_joints]
    for t, tj in enumerate(rig.twist_joints):
        _, ibm_c, bind_local = _bind_local(asset, tj)
        helpers, anchor = plan_helpers(tj.joint, tj.name, tj.axis_local, bind_local, count,
                                       _half_length(tj, ibm_c, bind_local, reach[t]))
        hang = tj.parent
        if anchor is not None:
            doc.nodes.append(RiggedNode(tj.parent, f"{tj.name}_twist_anchor", matrix=anchor))
            hang, next_node = next_node, next_node + 1
        c_rest = asset.nodes[tj.joint].rotation
        for h in helpers:
            h.node, next_node = next_node, next_node + 1
            doc.nodes.append(RiggedNode(hang if h.side == "parent" else tj.joint, h.name, h.translation,
                                        rest_rotation(h, c_rest), h.scale))
        per_joint.append((tj, helpers))

    # skins: every skin holding p and c gets that joint's helpers
    skin_local: dict[int, dict[int, int]] = {}  # skin -> helper node -> skin-local index
    # skin -> joint node -> its first skin-local index
    members_of = {skin.index: {int(j): i for i, j in reversed(list(enumerate(skin.joints)))} for skin in asset.skins}
    for skin in asset.skins:
        added, ibm = [], [np.asarray(skin.inverse_bind, dtype=np.float64)]
        members = members_of[skin.index]
        for tj, helpers in per_joint:
            if tj.joint in members and tj.parent in members:
                ibm_c = skin.inverse_bind[members[tj.joint]]
                for h in helpers:
                    skin_local.setdefault(skin.index, {})[h.node] = len(skin.joints) + len(added)
                    added.append(h.node)
                    ibm.append(helper_inverse_bind(h, ibm_c)[None])
        if added:
            doc.skin_joints[skin.index] = np.asarray(added, dtype=np.int64)
            doc.skin_inverse_bind[skin.index] = np.concatenate(ibm)

    entries = [{**tj.to_json(), "region_vertices": 0, "moved_vertices": 0, "nearest_vertices": 0,
                "helpers": [h.name for h in helpers]} for tj, helpers in per_joint]
    written: dict[tuple[int, int], tuple[int, np.ndarray]] = {}
    for pr in rig.primitives:
        prim = pr.prim
        if not prim.skinned or prim.skin not in skin_local:
            continue
        members = members_of[prim.skin]
        local = skin_local[prim.skin]
        k = prim.joints.shape[1]
        j, w = prim.joints, prim.weights
        for t, (tj, helpers) in enumerate(per_joint):
            if helpers[0].node not in local:
                continue
            hp = np.array([local[h.node] for h in helpers if h.side == "parent"], dtype=np.int64)
            hc = np.array([local[h.node] for h in helpers if h.side == "twist"], dtype=np.int64)
            j, w, stats = transfer_weights(j, w, pr.tau[:, t], pr.regions[:, t], members[tj.parent],
                                           members[tj.joint], hp, hc, k)
            entries[t]["region_vertices"] += int(pr.regions[:, t].sum())
            entries[t]["moved_vertices"] += stats["moved"]
            entries[t]["nearest_vertices"] += stats["nearest"]
        # a vertex no weight moved from keeps the very numbers the input stores (its LBS is the
        # input's bit for bit); the reader's are divided by their sum
        kept = ~np.any(pr.regions[:, [t for t, (_, h) in enumerate(per_joint) if h[0].node in local]], axis=1)
        if kept.any():
            raw_j, raw_w = _stored_influences(asset, prim)
            j, w = j.copy(), w.copy()
            j[kept], w[kept] = raw_j[kept], raw_w[kept]
        key = (prim.mesh, prim.primitive)
        if key in written and (written[key][0] != prim.skin or not np.array_equal(written[key][1], j)):
            raise InputError(f"mesh {asset.mesh_name(prim.mesh)!r} is drawn by two skinned nodes whose skins "
                             "differ, and one mesh holds one set of weights", path=str(input_path),
                             hint="give each skinned node its own mesh")
        written[key] = (prim.skin, j)
        doc.influences[key] = (j, w)

    helpers_all = [h for _, helpers in per_joint for h in helpers]
    for anim in asset.animations:
        channels = helper_channels(helpers_all, anim)
        if channels:
            doc.animation_channels[anim.index] = channels
    added_clips = []
    names = {a.name for a in asset.animations}
    for spec in clips or []:
        if spec in names or spec.startswith("anim:"):
            raise OptionError(f"--clip {spec}: the file's own animations are rigged already; --clip adds a "
                              "procedural clip or a clip file", path=str(input_path))
        clip = resolve_clip(asset, spec, [t.joint for t in rig.twist_joints],
                            {t.joint: t.axis_local for t in rig.twist_joints},
                            duration=CLIP_DEFAULTS["duration"] if duration is None else duration,
                            keys=CLIP_DEFAULTS["keys"] if keys is None else keys)
        channels = list(clip.channels) + helper_channels(helpers_all, clip)
        doc.clips.append((clip.name if clip.source == "procedural" else Path(spec).stem, channels))
        added_clips.append({"name": doc.clips[-1][0], "channels": len(channels)})

    record = {"twist_bones": count, "key_tolerance_deg": KEY_TOLERANCE_DEG,
              "keep_ratio_180": round(twist_keep_ratio(180.0, count), 6),
              "twist_joints": entries, "helpers": [h.to_json() for h in helpers_all], "clips": added_clips}
    extras = {"version": __version__, "parameters": rig.params.to_json(), "rig": record}
    write_rigged_copy(asset, output_path, doc, extras, force=force, protect=protect)
    return {"input": str(input_path), "output": str(output_path), "twist_bones": count,
            "helper_joints": len(helpers_all), "key_tolerance_deg": KEY_TOLERANCE_DEG,
            "twist_joints": entries, "animations": len(doc.animation_channels), "clips": added_clips}
