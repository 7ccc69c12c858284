"""The ``weights`` stage end to end: an asset in, a copy with rotation weights out, and a report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dwskin import __version__
from dwskin.atomic import check_output, protected_files
from dwskin.gltf import load_asset, write_weights_copy
from dwskin.errors import OptionError
from dwskin.rig import build_rig
from dwskin.twist import find_twist_joints
from dwskin.weights import DEFAULTS, WeightParams, changed_counts


def default_output(input_path: str | Path) -> Path:
    """``INPUT-stem.dw.glb`` in the current folder (the input's folder may be read-only)."""
    return Path.cwd() / f"{Path(input_path).stem}.dw.glb"


def write_rotation_weights(input_path: str | Path, output_path: str | Path | None = None,
                           joints: list[str] | None = None, params: WeightParams | None = None,
                           force: bool = False, tune: bool = False) -> dict:
    """Compute curvature and rotation weights; write the annotated copy; return the report.

    Each skinned primitive gains ``_JOINTS_TWIST_0`` / ``_WEIGHTS_TWIST_0`` (same joint index
    space as ``JOINTS_0``) and ``_CURVATURE``; ``asset.extras.dwskin`` records the version, the
    twist joints, their regions' sizes and every parameter. With ``tune`` (the CLI's default
    unless a weight option is given) each twist joint's parameters are chosen by measuring
    ``dw`` (:func:`dwskin.tune.tune`, on top of ``params``); each joint's entry then carries its
    ``parameters`` and ``tuning`` (objective, baseline, defaults, best, gain, the choice and
    why), and ``tuning`` the search's objective, sweep, margin and grid.
    """
    input_path = Path(input_path)
    output_path = Path(output_path) if output_path is not None else default_output(input_path)
    # refused before any work: an output that is, holds or replaces a file the input reads, or
    # an existing file that is not a GLB
    protect = protected_files([input_path])
    check_output(output_path, force, protect=protect, kind="glb")
    asset = load_asset(input_path)
    tuning, chosen = None, params
    if tune:
        from dwskin.tune import tune as tune_joints

        twist = find_twist_joints(asset, joints)
        if twist:
            chosen, tuning = tune_joints(asset, twist, params or DEFAULTS)
    rig = build_rig(asset, joints, chosen, recompute=True)
    if not rig.twist_joints:
        names = ", ".join(asset.nodes[j].name for s in asset.skins for j in s.joints)
        from dwskin.twist import none_found_note  # why: the zero-length bones skipped, if any
        raise OptionError("no twist joint found by name or limb chain" + none_found_note(asset), path=str(input_path),
                          hint=f"name one with --joint; the joints are: {names}")
    attributes, changed = {}, {}
    for pr in rig.primitives:
        prim = pr.prim
        if not prim.skinned:  # an unskinned mesh is copied untouched: no skin, nothing to add
            continue
        k = prim.joints.shape[1]
        if k > 4:
            # the attribute is one VEC4 set: keep the four largest rotation weights, renormalized
            order = np.argsort(-pr.rot_weights, axis=1, kind="stable")[:, :4]
            j = np.take_along_axis(pr.rot_joints, order, axis=1)
            w = np.take_along_axis(pr.rot_weights, order, axis=1)
            w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-30)
        else:
            j, w = pr.rot_joints, pr.rot_weights
        j = np.where(w > 0, j, 0)  # a joint carried with zero weight is a validator warning
        attributes[(prim.mesh, prim.primitive)] = {"_JOINTS_TWIST_0": j, "_WEIGHTS_TWIST_0": w,
                                                   "_CURVATURE": pr.curvature}
        stored = as_read(w)
        if rig.info:
            for i, count in enumerate(changed_counts(prim.joints, prim.weights, j, stored, pr.regions)):
                changed[i] = changed.get(i, 0) + count
    for i, info in enumerate(rig.info):
        # counted on the weights as the file will read them, as a bake of it counts them
        info["changed_vertices"] = changed.get(i, 0)
    entries = [{**tj.to_json(), **info} for tj, info in zip(rig.twist_joints, rig.info)]
    if tuning is not None:
        for entry, own, result in zip(entries, chosen, tuning["joints"]):
            entry["parameters"] = own.to_json()
            entry["tuning"] = {k: v for k, v in result.items() if k not in ("joint", "name")}
    extras = {
        "version": __version__,
        "twist_joints": entries,
        "parameters": rig.params.to_json(),
    }
    carried = asset.extras.get("dwskin") if isinstance(asset.extras, dict) else None
    if isinstance(carried, dict) and "rig" in carried:  # a rigged file: its helpers stay recorded
        extras["rig"] = carried["rig"]
    if tuning is not None:
        extras["tuning"] = {k: v for k, v in tuning.items() if k != "joints"}
    write_weights_copy(asset, output_path, attributes, extras, force=force, protect=protect)
    return {"input": str(input_path), "output": str(output_path), **extras}


def as_read(weights: np.ndarray) -> np.ndarray:
    """(n, k) float64 weights as a reader of the written file gets them: stored as float32,
    divided by their per-vertex sum (:mod:`dwskin.gltf.read`)."""
    w = np.asarray(weights, dtype=np.float32).astype(np.float64)
    total = w.sum(axis=1, keepdims=True)
    return np.divide(w, total, out=w.copy(), where=total > 0)
