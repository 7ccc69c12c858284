"""The per-frame metrics of a bake (SPEC §4), filled chunk by chunk as the frames are skinned.

:class:`MetricsAccumulator` keeps, per method, the collapse ratio per twist joint, the volume
ratio, the steps the pop is read from and the bend fidelity. What it needs from the mesh and
the weights alone (:class:`MeshMeasures`: the welded faces, the vertices and faces that move
with one joint, the LBS cubic volume forms) is made beforehand, on a helper thread while the
clip is planned (:func:`asset_measures`) or when the plan is known.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dwskin.asset import Asset
from dwskin.jsonio import rounded
from dwskin.metrics import (LimbSlabs, RigidPoints, RigidSplit, collapse_ratio, enclosed_volume_frames, frame_steps,
                            largest_differences, lbs_volume_form, pop, rigid_faces, rigid_points, split_steps,
                            split_volume, with_fixed_radii)
from dwskin.poses import primitive_joint_matrices
from dwskin.twist import nested_in
from dwskin.weights import single_influence
from dwskin.weld import first_copies

if TYPE_CHECKING:
    from dwskin.bake import Limb, Plan


@dataclass
class MeshMeasures:
    """What the volume and the steps of one primitive need, from its rest mesh and a method's weights.

    volume_faces : (m, 3) int32   the welded mesh's faces on each welded vertex's first copy
                                  (SPEC §4: closed over seams whatever the copies' weights, and
                                  indexing the skinned positions directly)
    single : (n,) int64 or None   the skin joint each vertex follows alone (:func:`single_joints`),
                                  −1 for none; None when that does not hold for the method
    split : RigidSplit or None    the faces on one joint in closed form, under ``lbs`` with the
                                  cubic form of the others (:func:`dwskin.metrics.lbs_volume_form`)
    steps : RigidPoints or None   the vertices on one joint, for :func:`dwskin.metrics.split_steps`
    """

    volume_faces: np.ndarray
    single: np.ndarray | None
    split: RigidSplit | None
    steps: RigidPoints | None


def mesh_measures(prim, method: str, single: np.ndarray | None) -> MeshMeasures:
    """:class:`MeshMeasures` of a primitive under ``method``, ``single`` from :func:`single_joints`."""
    faces = first_copies(prim.weld_inverse)[prim.welded_faces].astype(np.int32)
    if single is None:
        return MeshMeasures(faces, None, None, None)
    split = rigid_faces(prim.positions, faces, single)
    if method == "lbs":  # its positions are LBS of the file's weights: the other faces' cubic form
        split.lbs = lbs_volume_form(prim.positions, prim.joints, prim.weights, split.faces)
    return MeshMeasures(faces, single, split, rigid_points(prim.positions, single))


def pattern_volume_forms(plan: Plan, pr, split: RigidSplit) -> tuple[list, np.ndarray] | None:
    """``dw``'s volume as cubic forms: ([LbsVolume per weight-set pattern], (f,) the pattern of each frame).

    A ``dw`` frame is LBS with, per vertex, the rotation weights where a twist region that uses
    them in that frame holds it, else the file's (``motion.use_rotation``, as the skinning
    chooses them), so each pattern's non-rigid faces have the cubic form of those weights.
    None when a pattern's form is not worth building (:func:`dwskin.metrics.lbs_volume_form`).
    """
    use = plan.motion.use_rotation
    if use.shape[1] == 0:
        states, pattern = np.zeros((1, 0), bool), np.zeros(len(use), np.int64)
    else:
        states, pattern = np.unique(use, axis=0, return_inverse=True)
    forms = []
    for state in states:
        choose = (pr.regions & state[None, :]).any(axis=1)[:, None]
        form = lbs_volume_form(pr.prim.positions, np.where(choose, pr.rot_joints, pr.prim.joints),
                               np.where(choose, pr.rot_weights, pr.prim.weights), split.faces)
        if form is None:
            return None
        forms.append(form)
    return forms, np.asarray(pattern).reshape(-1)


def asset_measures(asset: Asset, method: str) -> list[MeshMeasures | None]:
    """:func:`mesh_measures` of every primitive from the asset alone: for ``lbs`` and ``dqs``, which
    read no rotation weights (so this runs while the clip is planned). None for an unskinned
    primitive: the metrics are over the skinned ones (SPEC §3)."""
    return [mesh_measures(p, method, single_joints(p, method)) if p.skinned else None for p in asset.primitives]


class MetricsAccumulator:
    """Per-frame metrics of one method, filled chunk by chunk (SPEC §4).

    ``measures`` (per primitive, :func:`asset_measures`) when made beforehand, else made here.
    Every metric is over the skinned primitives: an unskinned one (``measures`` None) moves
    rigidly with its node and is skipped, so the numbers are those of the rig without it.
    """

    def __init__(self, plan: Plan, method: str = "lbs", measures: list[MeshMeasures | None] | None = None):
        self.plan = plan
        f = len(plan.times)
        if measures is None:
            measures = [mesh_measures(pr.prim, method, _single_joints(plan, pr, method)) if pr.prim.skinned else None
                        for pr in plan.rig.primitives]
        self.measures = measures
        self.volume_faces = [None if m is None else m.volume_faces for m in measures]
        self.offsets = plan.asset.vertex_offsets()
        self.patterns = [pattern_volume_forms(plan, pr, m.split) if method == "dw" and m is not None and m.split is not None
                         else None for pr, m in zip(plan.rig.primitives, measures)]
        # the node each vertex follows alone (−1: none), over all primitives
        nodes = np.concatenate([np.full(pr.prim.vertex_count, -1) if m is None or m.single is None else
                                np.where(m.single >= 0, plan.asset.skins[pr.prim.skin].joints[np.maximum(m.single, 0)], -1)
                                for pr, m in zip(plan.rig.primitives, measures)])
        self.slabs = [_fixed_radii(limb, nodes) for limb in plan.limbs]
        skinned_rest = [r for r, m in zip(plan.rest, measures) if m is not None]
        self.rest_volume = float(sum(enclosed_volume_frames(r[None], m.volume_faces)[0]
                                     for r, m in zip(plan.rest, measures) if m is not None))
        self.rest_volume_problem = rest_volume_reason(self.rest_volume, skinned_rest)
        self.collapse = np.ones((len(plan.limbs), f))
        self.where = np.zeros((len(plan.limbs), f))
        self.volume = np.ones(f)
        self.steps = np.zeros(f)
        self.bend_distance = np.zeros((len(plan.limbs), f))
        self._last: np.ndarray | None = None

    def add(self, frames: slice, positions: np.ndarray, bend_distance: np.ndarray | None = None) -> None:
        """Metrics of the frames ``frames``: positions (fc, V, 3) of all primitives concatenated;
        ``bend_distance`` (T, fc) from :func:`bend_distances` for the methods compared with lbs."""
        for i, limb in enumerate(self.plan.limbs):
            self.collapse[i, frames], self.where[i, frames] = collapse_ratio(positions, limb.chain[frames],
                                                                            self.slabs[i])
        vol = 0.0
        steps = np.zeros(frames.stop - frames.start)
        # the joint matrices of the frame before this chunk (frame 0's for the first) and of the chunk
        world = self.plan.pose.world[max(frames.start - 1, 0):frames.stop]
        if frames.start == 0:
            world = np.concatenate([world[:1], world])
        for pr, a, b, m, patterns in zip(self.plan.rig.primitives, self.offsets[:-1], self.offsets[1:],
                                         self.measures, self.patterns):
            if m is None:  # unskinned: not measured
                continue
            last = None if self._last is None else self._last[a:b]
            split, points = m.split, m.steps
            if split is None:
                vol = vol + enclosed_volume_frames(positions[:, a:b], m.volume_faces)
                steps = np.maximum(steps, frame_steps(positions[:, a:b], last))
                continue
            mats = primitive_joint_matrices(world, self.plan.asset, pr.prim)
            if patterns is None:
                vol = vol + split_volume(split, positions[:, a:b], mats[1:])
            else:
                forms, pattern = patterns
                part, here = np.empty(len(steps)), pattern[frames]
                for q in np.unique(here):
                    sel = np.flatnonzero(here == q)
                    part[sel] = split_volume(split, None, mats[1:][sel], lbs=forms[q])
                vol = vol + part
            steps = np.maximum(steps, split_steps(points, positions[:, a:b], last, mats))
        # no ratio of a zero rest volume (an open or flat mesh): null with its reason in the summary
        self.volume[frames] = np.nan if self.rest_volume_problem else vol / self.rest_volume
        self.steps[frames] = steps
        self._last = positions[-1].copy()  # the chunk's buffer is filled again before the next add
        if bend_distance is not None:
            self.bend_distance[:, frames] = bend_distance

    def summary(self, method: str) -> dict:
        """The manifest's metrics of ``method``. A value that is not finite is ``null``, and the
        metric says why in its ``"reason"`` (``rest volume is zero …``, or the frames whose
        skinned positions were not finite); an aggregate (min, max) is null when any frame is."""
        plan = self.plan
        out: dict = {"collapse": {}, "volume_ratio": {}, "pop": {}}
        for i, limb in enumerate(plan.limbs):
            values = self.collapse[i]
            ok = np.isfinite(values) & np.isfinite(self.where[i])
            k = int(np.argmin(np.where(ok, values, np.inf)))
            entry = {"min": rounded(values[k]) if ok.all() else None, "frame": k if ok.all() else None,
                     "where": rounded(self.where[i, k]) if ok.all() else None,
                     "where_fraction_of_parent_bone": (rounded(self.where[i, k] / limb.parent_length)
                                                       if limb.parent_length and ok.all() else
                                                       (0.0 if ok.all() else None)),
                     "per_frame": [rounded(x) if good else None for x, good in zip(values, ok)]}
            out["collapse"][limb.name] = _with_reason(entry, not_finite_reason(ok))
        ok = np.isfinite(self.volume)
        out["volume_ratio"] = _with_reason(
            {"min": rounded(self.volume.min()) if ok.all() else None,
             "max": rounded(self.volume.max()) if ok.all() else None,
             "per_frame": [rounded(x) for x in self.volume]},
            self.rest_volume_problem or not_finite_reason(ok))
        ok = np.isfinite(self.steps)
        worst, ratios = pop(np.where(ok, self.steps, 0.0))
        out["pop"] = _with_reason(
            {"max": rounded(worst) if ok.all() else None,
             "frame": (int(np.argmax(ratios)) if ratios.size else 0) if ok.all() else None,
             "per_frame": [rounded(x) if good else None for x, good in zip(ratios, ok)]},
            not_finite_reason(ok))
        if method != "lbs" and method != "dqs":
            bends = plan.motion.classes == "bend"
            per_joint, why = {}, None
            for i, limb in enumerate(plan.limbs):
                d = self.bend_distance[i][bends[:, i]]
                per_joint[limb.name] = rounded(float(d.max())) if np.isfinite(d).all() and d.size else (
                    0.0 if not d.size else None)
                why = why or (None if np.isfinite(d).all() else not_finite_reason(np.isfinite(self.bend_distance[i])))
            values = list(per_joint.values())
            out["bend_fidelity"] = _with_reason(
                {"max": None if None in values else max(values, default=0.0), "per_joint": per_joint,
                 "bend_frames": int(bends.any(axis=1).sum())}, why)
        return out


#: the reason beside a volume ratio that has no meaning (see :func:`rest_volume_is_zero`)
ZERO_VOLUME_REASON = "rest volume is zero (the mesh is open or flat)"
#: |V_rest| at or below this share of the cube on the rest bounding box's diagonal is "zero"
ZERO_VOLUME = 1e-6


def rest_volume_is_zero(volume: float, rest: list[np.ndarray]) -> bool:
    """Whether a rest volume ``volume`` is zero for the rest positions ``rest`` (per primitive (n, 3)).

    Zero means ``|V_rest| <= ZERO_VOLUME · d³`` with ``d`` the diagonal of the rest mesh's bounding
    box: the cube on the diagonal, unlike the box itself, has a volume for a flat mesh too, and
    a closed mesh however thin (a 1 × 1 × 0.001 box: 1e-3 against 2.8e-6) stays above it. An
    open or flat mesh's signed volume is ~0 (or meaningless): its ratio would divide by rounding.
    """
    points = np.concatenate([np.zeros((0, 3))] + [np.asarray(r, dtype=np.float64).reshape(-1, 3) for r in rest])
    points = points[np.all(np.isfinite(points), axis=1)]
    diagonal = float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 0.0
    return bool(np.isfinite(volume) and abs(volume) <= ZERO_VOLUME * diagonal ** 3)


def rest_volume_reason(volume: float, rest: list[np.ndarray]) -> str | None:
    """Why a volume ratio over the rest volume ``volume`` has no meaning, or None."""
    if not np.isfinite(volume):
        return "rest volume is not finite (the rest positions are too large or not finite)"
    return ZERO_VOLUME_REASON if rest_volume_is_zero(volume, rest) else None


def not_finite_reason(ok: np.ndarray) -> str | None:
    """``"not finite in 3 of 61 frames (first: frame 12) …"`` for a per-frame mask ``ok`` (f,), or None."""
    ok = np.asarray(ok, dtype=bool)
    if ok.all():
        return None
    bad = np.flatnonzero(~ok)
    return (f"not finite in {bad.size} of {ok.size} frames (first: frame {int(bad[0])}): the skinned positions "
            "or the joint matrices hold NaN or infinite values")


def _with_reason(entry: dict, reason: str | None) -> dict:
    if reason is not None:
        entry["reason"] = reason
    return entry


def region_vertices(plan: Plan) -> list[np.ndarray]:
    """Per twist joint, the indices (into all primitives' vertices side by side) of its region."""
    return [np.flatnonzero(np.concatenate([pr.regions[:, i] for pr in plan.rig.primitives]))
            for i in range(len(plan.rig.twist_joints))]


def bend_distances(positions: np.ndarray, lbs_positions: np.ndarray, regions: list[np.ndarray],
                   bends: np.ndarray) -> np.ndarray:
    """(T, fc) per twist joint and frame the largest distance between ``positions`` and
    ``lbs_positions`` (fc, V, 3) over the joint's region, in the frames where ``bends`` (fc, T)
    classifies that joint's motion as a bend (bend fidelity, SPEC §4); 0 in the others."""
    out = np.zeros((len(regions), len(positions)))
    for i, region in enumerate(regions):
        frames = np.flatnonzero(bends[:, i])
        out[i, frames] = largest_differences(positions, lbs_positions, frames, region)
    return out


def single_joints(prim, method: str, rot: tuple[np.ndarray, np.ndarray] | None = None,
                  nested_twists: bool = False) -> np.ndarray | None:
    """(n,) the skin joint each vertex of a primitive follows alone under ``method``, −1 for none.

    A vertex with one influence of weight 1 in every weight set the method reads moves by
    exactly that joint's matrix under every method here: ``lbs`` and ``dqs`` read the file's
    weights alone; ``dw``, ``dw-blend`` and ``dw-twist`` also the rotation weights ``rot``
    (joints, weights), when they differ. None where that does not hold for every such vertex:
    a morphed primitive (its rest shape changes per frame), or ``dw-twist`` with one twist
    joint below another (``nested_twists``: the twists are applied one after the other about
    the swing pose's axes).
    """
    if prim.targets or (method == "dw-twist" and nested_twists):
        return None
    a = single_influence(prim.joints, prim.weights)
    if method in ("lbs", "dqs") or rot is None or (rot[0] is prim.joints and rot[1] is prim.weights):
        return a
    return np.where(a == single_influence(*rot), a, -1)


def _single_joints(plan: Plan, pr, method: str) -> np.ndarray | None:
    """:func:`single_joints` of a rigged primitive."""
    nested = nested_in(plan.asset, [tj.joint for tj in plan.rig.twist_joints])
    return single_joints(pr.prim, method, (pr.rot_joints, pr.rot_weights), nested)


def _fixed_radii(limb: Limb, single_node: np.ndarray) -> LimbSlabs:
    """The limb's slabs with the vertices that keep their rest radius counted once (see :class:`Limb`)."""
    sl = limb.slabs
    fixed = limb.rigid_segments[sl.segment] & (single_node[sl.vertices] == limb.owners[sl.segment])
    return with_fixed_radii(sl, fixed)
