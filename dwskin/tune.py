"""Tuning of the rotation weights (SPEC §4 "Tuning"): each twist joint's parameters by measurement.

The paper picked its new weights "through several experiments until the ideal animation
effect" (§4). ``dwskin weights`` runs those experiments: for each twist joint it tries a small
grid of parameters (:data:`GRID`: reach × strength × curvature percentile, the defaults among
them) and measures the result ``dw`` gives under a pure twist of that joint — LBS with the
rotation weights in the joint's region (bends use the original weights by construction) — at
the angles of :data:`SWEEP_DEG`, with the bake's own pieces: the procedural ``twist180`` clip
sampled where it reaches each angle, :func:`dwskin.skinning.lbs`, the bake's limb slabs and
:func:`dwskin.metrics.measures.collapse_ratio`, :func:`dwskin.metrics.measures.enclosed_volume_frames`.

Objective (higher is better): the worst collapse ratio of the joint's limb over the sweep;
ties go to the smaller worst volume change ``max |1 − volume ratio|``. The original weights
are a candidate too: a joint keeps them unless the best candidate beats their objective by
:data:`MARGIN`.

Only the joint's region changes between candidates, so each candidate skins the vertices of
the largest region alone and measures the volume of the faces that touch it; curvature, its
noise, the neighbour graph and the rest of the mesh are made once per primitive or joint.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np

from dwskin.asset import Asset
from dwskin.clips import procedural_clip
from dwskin.curvature import gaussian_curvature
from dwskin.deform import rest_frame
from dwskin.errors import DwskinError
from dwskin.kernel_switch import one_kernel_thread
from dwskin.metrics.measures import LimbSlabs, collapse_ratio, enclosed_volume_frames, rest_volume_reason
from dwskin.plan import limb_of
from dwskin.params import TUNE_GRID as GRID
from dwskin.params import TUNE_SWEEP_DEG as SWEEP_DEG
from dwskin.poses import pose, primitive_joint_matrices
from dwskin.skinning import lbs
from dwskin.twist import TwistJoint, rest_global_matrices
from dwskin.weights import (DEFAULTS, WeightParams, WeldGraph, _skin_index, curvature_noise, joint_beta,
                            parent_bone, transfer_weight, vertex_adjacency)
from dwskin.weld import first_copies

#: a candidate must beat the original weights' objective by this much (collapse ratio) to be taken
MARGIN = 0.01
OBJECTIVE = "worst collapse ratio of the joint's limb over twists of 90°, 150° and 180° (dw)"


@dataclass
class Measured:
    """One candidate's result: the objective, the worst volume change, per sweep angle both."""

    objective: float
    volume_change: float | None
    collapse: np.ndarray  # (a,) per angle of SWEEP_DEG
    volume_ratio: np.ndarray | None  # (a,)

    def key(self) -> tuple[float, float]:
        """Sort key, larger is better: the objective, then the smaller volume change."""
        return (self.objective, -(self.volume_change or 0.0))

    def to_json(self) -> dict:
        return {"objective": _r(self.objective), "collapse": [_r(x) for x in self.collapse],
                "volume_ratio": None if self.volume_ratio is None else [_r(x) for x in self.volume_ratio]}


def _r(x) -> float:
    return round(float(x), 6)


@dataclass
class JointTuning:
    """The outcome for one twist joint: its parameters (strength 0 = the original weights) and the record."""

    joint: TwistJoint
    params: WeightParams
    record: dict


@dataclass
class PrimitiveTerms:
    """What every candidate of a skinned primitive reuses: |K|, its rounding noise, the graph."""

    index: int
    offset: int
    k_abs: np.ndarray
    noise: np.ndarray
    graph: WeldGraph  # welded neighbours and vertex → welded vertex (:func:`dwskin.weights.vertex_adjacency`)
    volume_faces: np.ndarray  # (m, 3) int64, indices into the primitive's vertices


def candidates(base: WeightParams) -> list[WeightParams]:
    """The grid's parameter sets on top of ``base`` (its smoothing and falloff), ``base``'s own first."""
    grid = [replace(base, reach=r, strength=s, curvature_percentile=p, curvature_threshold=None)
            for r, s, p in itertools.product(GRID["reach"], GRID["strength"], GRID["curvature_percentile"])]
    return [base] + [g for g in grid if g != base]


def primitive_terms(asset: Asset, curvatures: list[np.ndarray | None]) -> list[PrimitiveTerms]:
    """Per skinned primitive: |K| (given, or computed here), the noise, the graph, the volume faces."""
    offsets = asset.vertex_offsets()
    out = []
    for i, prim in enumerate(asset.primitives):
        if not prim.skinned:
            continue
        k, area = curvatures[i], None
        if k is None:
            k, area = gaussian_curvature(prim.positions, prim.faces, weld_inverse=prim.weld_inverse, return_area=True)
        graph = vertex_adjacency(prim.faces, prim.vertex_count, prim.weld_inverse)
        faces = first_copies(prim.weld_inverse)[prim.welded_faces].astype(np.int64)
        out.append(PrimitiveTerms(i, int(offsets[i]), np.abs(np.nan_to_num(np.asarray(k, dtype=np.float64))),
                                  curvature_noise(prim.positions, prim.faces, prim.weld_inverse, area), graph, faces))
    return out


class JointSweep:
    """The measurement of ``dw`` under twists of one joint, for any candidate weights of its region.

    Made once per joint: the sweep's joint matrices, the limb's slabs (the bake's), the LBS of
    the whole mesh with the original weights (what every vertex outside the region shows),
    the rest volume. :meth:`measure` then skins only the vertices of the largest region.
    """

    def __init__(self, asset: Asset, tj: TwistJoint, terms: list[PrimitiveTerms], rest_global: np.ndarray,
                 max_reach: float):
        self.asset, self.terms = asset, terms
        clip = procedural_clip("twist180", asset, [tj.joint], {tj.joint: tj.axis_local})
        # the clip's angle is linear in time through its keys: the times where it reaches each angle
        times = np.interp(SWEEP_DEG, clip.twist_deg, clip.key_times)
        posed = pose(asset, clip, times)
        rest_pose = pose(asset, None, np.zeros(1))
        rest = [p for p, _ in rest_frame(asset, rest_pose)]
        limb = limb_of(asset, tj, posed.world, rest_pose.world, rest)
        self.chain = limb.chain
        self.mats = {t.index: primitive_joint_matrices(posed.world, asset, asset.primitives[t.index]) for t in terms}
        offsets = asset.vertex_offsets()
        # the vertices a candidate may change (the largest region, as the original weights give it)
        self.rows: dict[int, np.ndarray] = {}
        self.graph: dict[int, WeldGraph] = {}
        self.axial: dict[int, np.ndarray] = {}
        self.length: dict[int, float] = {}
        for t in terms:
            prim = asset.primitives[t.index]
            skin = asset.skins[prim.skin]
            oc, axis, length = parent_bone(tj, rest_global, skin.joints, skin.inverse_bind)
            ip, ic = _skin_index(skin.joints, tj.parent), _skin_index(skin.joints, tj.joint)
            axial = (prim.positions - oc) @ axis
            influenced = np.any(((prim.joints == ip) | (prim.joints == ic)) & (prim.weights > 0), axis=1)
            if ip < 0 or ic < 0 or length <= 1e-12:
                influenced[:] = False
            self.rows[t.index] = np.flatnonzero(influenced & (np.abs(axial) <= max_reach * length))
            self.axial[t.index], self.length[t.index] = axial, length
        # the compact vertex set: the changeable rows first (each primitive's in turn, so a
        # candidate's positions go in as one slice), then the rest of the limb's and the other
        # corners of the faces they touch
        touched_faces = {}
        first = [self.rows[t.index] + t.offset for t in terms]
        others = [limb.slabs.vertices]
        for t in terms:
            mark = np.zeros(asset.primitives[t.index].vertex_count, dtype=bool)
            mark[self.rows[t.index]] = True
            touched = t.volume_faces[mark[t.volume_faces].any(axis=1)]
            touched_faces[t.index] = touched
            others.append(touched.reshape(-1) + t.offset)
        first = np.concatenate(first).astype(np.int64) if first else np.zeros(0, np.int64)
        rest_of = np.setdiff1d(np.concatenate(others), first)
        compact = np.concatenate([first, rest_of]).astype(np.int64)
        self.slices, at = {}, 0
        for t in terms:
            self.slices[t.index] = slice(at, at + self.rows[t.index].size)
            at += self.rows[t.index].size
        where = np.full(int(offsets[-1]), -1, dtype=np.int64)
        where[compact] = np.arange(compact.size)
        sl = limb.slabs
        self.slabs = LimbSlabs(where[sl.vertices], sl.segment, sl.slab, sl.slab_centre, sl.rest_radius,
                               sl.fixed_count, sl.fixed_sum)
        # the original weights' LBS of every skinned vertex: the volume of the untouched faces, and
        # the compact frames every candidate starts from
        base = np.zeros((len(SWEEP_DEG), int(offsets[-1]), 3), np.float32)
        volume = np.zeros(len(SWEEP_DEG))
        rest_volume = 0.0
        all_rest = np.concatenate(rest).astype(np.float64)
        for t in terms:
            prim = asset.primitives[t.index]
            base[:, t.offset:t.offset + prim.vertex_count] = lbs(prim.positions, prim.joints, prim.weights,
                                                                 self.mats[t.index])
            frames = base[:, t.offset:t.offset + prim.vertex_count]
            volume += (enclosed_volume_frames(frames, t.volume_faces)
                       - enclosed_volume_frames(frames, touched_faces[t.index]))
            rest_volume += float(enclosed_volume_frames(all_rest[None, t.offset:t.offset + prim.vertex_count],
                                                        t.volume_faces)[0])
        self.base = np.ascontiguousarray(base[:, compact])
        self.untouched_volume = volume
        self.rest_volume = None if rest_volume_reason(rest_volume, rest) else rest_volume
        self.where = where
        self.touched = {t.index: where[touched_faces[t.index] + t.offset] for t in terms}

    def in_region(self, index: int, reach: float) -> np.ndarray:
        """Which of primitive ``index``'s :attr:`rows` lie in the region of ``reach``
        (:func:`dwskin.weights.twist_region`: within ``reach · L`` of the joint along the parent bone)."""
        return np.abs(self.axial[index][self.rows[index]]) <= reach * self.length[index]

    def unit_beta(self, t: PrimitiveTerms, params: WeightParams) -> np.ndarray:
        """(r,) :func:`dwskin.weights.joint_beta` of ``params`` with strength 1 on the rows of ``t``.

        Computed on the rows and their welded vertices alone: the smoothing reads neighbours
        inside the region only, and the region lies within the rows.
        """
        rows = self.rows[t.index]
        if not rows.size:
            return np.zeros(0)
        if t.index not in self.graph:
            self.graph[t.index] = t.graph.restricted(rows)
        beta, _ = joint_beta(t.k_abs[rows], self.in_region(t.index, params.reach), self.axial[t.index][rows],
                             self.length[t.index], replace(params, strength=1.0), self.graph[t.index], t.noise[rows])
        return beta

    def measure(self, weights: dict[int, tuple[np.ndarray, np.ndarray]]) -> list[Measured]:
        """``dw`` at the sweep for C candidates at once: ``weights[i]`` = (joints, weights), each
        (C, r, k), on the rows :attr:`rows` of primitive i; one skinning and one pass of each
        metric over the C × (sweep angles) frames."""
        a = len(SWEEP_DEG)
        count = next(iter(weights.values()))[0].shape[0] if weights else 1
        frames = np.empty((count,) + self.base.shape, np.float32)  # (C, a, m, 3)
        frames[:] = self.base[None]
        for t in self.terms:
            rows = self.rows[t.index]
            if rows.size:
                j, w = weights[t.index]
                prim = self.asset.primitives[t.index]
                skinned = lbs(np.tile(prim.positions[rows], (count, 1)), j.reshape(count * rows.size, -1),
                              w.reshape(count * rows.size, -1), self.mats[t.index])
                frames[:, :, self.slices[t.index]] = skinned.reshape(a, count, rows.size, 3).swapaxes(0, 1)
        flat = frames.reshape(count * a, -1, 3)
        collapse, _ = collapse_ratio(flat, np.tile(self.chain, (count, 1, 1)), self.slabs)
        volume = np.tile(self.untouched_volume, count)
        for t in self.terms:
            volume = volume + enclosed_volume_frames(flat, self.touched[t.index])
        collapse = collapse.reshape(count, a)
        ratio = None if self.rest_volume is None else (volume / self.rest_volume).reshape(count, a)
        return [Measured(float(np.min(collapse[c])), None if ratio is None else float(np.max(np.abs(1.0 - ratio[c]))),
                         collapse[c], None if ratio is None else ratio[c]) for c in range(count)]


def tune_joint(asset: Asset, tj: TwistJoint, terms: list[PrimitiveTerms], current: dict[int, tuple],
               base: WeightParams, rest_global: np.ndarray) -> tuple[JointTuning, dict[int, tuple]]:
    """Try every candidate on one twist joint; the chosen parameters and the weights after them.

    ``current[i]`` (joints, weights) (n, k) of primitive i: the rotation weights so far (the
    joints before this one applied, as :func:`dwskin.weights.rotation_weights` applies them).
    The first of the measured sets is the original weights (no transfer for this joint).
    """
    cands = candidates(base)
    sweep = JointSweep(asset, tj, terms, rest_global, max(c.reach for c in cands))
    # β is linear in the strength: smooth once per (reach, percentile), scale per strength
    unit: dict[tuple, dict[int, np.ndarray]] = {}
    for c in cands:
        key = (c.reach, c.curvature_percentile)
        if key not in unit:
            unit[key] = {t.index: sweep.unit_beta(t, c) for t in terms}
    weights = {}
    for t in terms:
        rows = sweep.rows[t.index]
        prim = asset.primitives[t.index]
        skin = asset.skins[prim.skin]
        ip, ic = _skin_index(skin.joints, tj.parent), _skin_index(skin.joints, tj.joint)
        j, w = (a[rows] for a in current[t.index])
        beta = np.stack([np.zeros(rows.size)] + [c.strength * unit[(c.reach, c.curvature_percentile)][t.index]
                                                 for c in cands])
        count = beta.shape[0]
        j2, w2 = transfer_weight(np.tile(j, (count, 1)), np.tile(w, (count, 1)), ip, ic, beta.reshape(-1))
        # dw under this joint's twist: the rotation weights in its region, the original elsewhere
        reach = np.array([base.reach] + [c.reach for c in cands])
        inside = (np.abs(sweep.axial[t.index][rows])[None, :] <= reach[:, None] * sweep.length[t.index])[..., None]
        shape = (count, rows.size, j.shape[1])  # explicit: a primitive may have no rows here
        weights[t.index] = (np.where(inside, j2.reshape(shape), prim.joints[rows][None]),
                            np.where(inside, w2.reshape(shape), prim.weights[rows][None]))
    measured = sweep.measure(weights)
    baseline, results = measured[0], measured[1:]
    best = max(range(len(cands)), key=lambda i: results[i].key())  # the first of equals: the defaults
    chosen = results[best].objective >= baseline.objective + MARGIN
    params = cands[best] if chosen else replace(base, strength=0.0)
    gain = results[best].objective - baseline.objective if chosen else 0.0
    record = {
        "chosen": "tuned" if chosen else "original",
        "objective": OBJECTIVE,
        "baseline": baseline.to_json(),
        "defaults": results[0].to_json(),
        "best": results[best].to_json(),
        "best_parameters": {k: getattr(cands[best], k) for k in GRID},
        "gain": _r(gain),
        "candidates": len(cands) + 1,
        "reason": (f"the best candidate's objective {results[best].objective:.3f} beats the original weights' "
                   f"{baseline.objective:.3f} by {gain:.3f}" if chosen else
                   f"kept the original weights: no candidate beat their objective {baseline.objective:.3f} by "
                   f"{MARGIN:g} (best {results[best].objective:.3f}, the defaults {results[0].objective:.3f})"),
    }
    # the weights after this joint, for the joints after it
    after = dict(current)
    if chosen:
        for t in terms:
            rows = sweep.rows[t.index]
            skin = asset.skins[asset.primitives[t.index].skin]
            beta = np.zeros(asset.primitives[t.index].vertex_count)
            beta[rows] = params.strength * unit[(params.reach, params.curvature_percentile)][t.index]
            after[t.index] = transfer_weight(*current[t.index], _skin_index(skin.joints, tj.parent),
                                             _skin_index(skin.joints, tj.joint), beta)
    return JointTuning(tj, params, record), after


def tune(asset: Asset, twist_joints: list[TwistJoint], base: WeightParams = DEFAULTS,
         curvatures: list[np.ndarray | None] | None = None) -> tuple[list[WeightParams], dict]:
    """Each twist joint's parameters, chosen by measuring ``dw`` (module docstring), in order.

    Parameters
    ----------
    asset : Asset
    twist_joints : list of TwistJoint   tuned in this order, each on the weights the ones before chose
    base : WeightParams                 smoothing and falloff of every candidate; the first candidate
    curvatures : per primitive (n,) K or None (computed here)

    Returns
    -------
    params : one WeightParams per twist joint (strength 0 where the original weights are kept)
    record : ``{"objective", "sweep_deg", "margin", "grid", "joints": [per joint]}``,
        each joint's entry ``{"joint", "name", "chosen": "tuned" | "original", "baseline",
        "defaults", "best" (objective, collapse and volume ratio per angle), "gain", "reason", ...}``
    """
    with one_kernel_thread():
        # each candidate's metrics are a few thousand vertices: a parallel region's start-up, and
        # its wait for the slowest thread on a shared machine, cost more than the work
        return _tune(asset, twist_joints, base, curvatures)


def _tune(asset: Asset, twist_joints: list[TwistJoint], base: WeightParams,
          curvatures: list[np.ndarray | None] | None) -> tuple[list[WeightParams], dict]:
    rest_global = rest_global_matrices(asset)
    terms = primitive_terms(asset, curvatures or [None] * len(asset.primitives))
    current = {t.index: (asset.primitives[t.index].joints, asset.primitives[t.index].weights) for t in terms}
    params, joints = [], []
    for tj in twist_joints:
        try:
            outcome, current = tune_joint(asset, tj, terms, current, base, rest_global)
        except DwskinError as exc:  # e.g. a joint given by a matrix: no twist clip to measure with
            params.append(base)
            joints.append({"joint": int(tj.joint), "name": tj.name, "chosen": "defaults",
                           "reason": f"not tuned: {exc}"})
            continue
        params.append(outcome.params)
        joints.append({"joint": int(tj.joint), "name": tj.name, **outcome.record})
    # no timing in the record: the written file is a pure function of the input and the options
    record = {"objective": OBJECTIVE, "sweep_deg": list(SWEEP_DEG), "margin": MARGIN,
              "grid": {k: list(v) for k, v in GRID.items()}, "joints": joints}
    return params, record
