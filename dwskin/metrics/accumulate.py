"""Each metric of a bake (SPEC §4) as one object: its state, filled chunk by chunk as the frames
are skinned, and its manifest entry, ``--json`` form and column of the text table.

A metric (:class:`Metric`) is started once per method (:meth:`Metric.start`) with the plan and
the method's :class:`MeshMeasures`, reads every chunk of skinned frames (:meth:`Metric.add`,
one :class:`Chunk`), and gives its manifest entry (:meth:`Metric.summary`). The formulas are
:mod:`dwskin.metrics.measures` (each with its numba form in :mod:`dwskin.metrics._kernels`);
the list of metrics a bake reports is :data:`dwskin.metrics.METRICS`.

What the metrics need from the mesh and the weights alone (:class:`MeshMeasures`: the welded
faces, the vertices and faces that move with one joint, the LBS cubic volume forms) is made
beforehand, on a helper thread while the clip is planned (:func:`asset_measures`) or when the
plan is known (:func:`plan_measures`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from dwskin.asset import Asset
from dwskin.jsonio import rounded
from dwskin.methods import METHODS
from dwskin.metrics.measures import (LimbSlabs, RigidPoints, RigidSplit, collapse_ratio, enclosed_volume_frames,
                                     frame_steps, largest_differences, lbs_volume_form, pop, rest_volume_reason,
                                     rigid_faces, rigid_points, split_steps, split_volume, with_fixed_radii)
from dwskin.poses import primitive_joint_matrices
from dwskin.twist import nested_in
from dwskin.weights import single_influence
from dwskin.weld import first_copies

if TYPE_CHECKING:  # the plan is what a metric reads, never what it imports (dwskin.plan reads the measures)
    from dwskin.plan import Limb, Plan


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
    # LBS of the file's weights: the other faces have a cubic form (a fact of the skinning
    # function, not of what the method reads: dqs reads the same weights)
    if METHODS[method].volume_form == "lbs":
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
    """:func:`mesh_measures` of every primitive from the asset alone: for a method that reads no
    rotation weights (``lbs``, ``dqs``: so this runs while the clip is planned). None for an
    unskinned primitive: the metrics are over the skinned ones (SPEC §3)."""
    return [mesh_measures(p, method, single_joints(p, method)) if p.skinned else None for p in asset.primitives]


def plan_measures(plan: Plan, method: str) -> list[MeshMeasures | None]:
    """:func:`mesh_measures` of every rigged primitive under ``method`` (its weight sets from the rig)."""
    return [mesh_measures(pr.prim, method, _single_joints(plan, pr, method)) if pr.prim.skinned else None
            for pr in plan.rig.primitives]

class Chunk:
    """One chunk of a method's skinned frames, as every metric reads it.

    frames : slice                 the chunk's frame indices in the clip
    positions : (fc, V, 3) float32 all primitives side by side (the bake's buffer: read, not kept)
    lbs : (fc, V, 3) float32 or None  the ``lbs`` positions of the same frames, skinned where the
                                   method has bend fidelity and the chunk holds a bend frame
    The joint matrices of each primitive (the frame before the chunk first) are made once, by
    the first metric that asks (:meth:`joint_matrices`).
    """

    def __init__(self, plan: Plan, frames: slice, positions: np.ndarray, lbs: np.ndarray | None = None):
        self.plan, self.frames, self.positions, self.lbs = plan, frames, positions, lbs
        self._mats: dict[int, np.ndarray] = {}
        self._world: np.ndarray | None = None

    def joint_matrices(self, index: int) -> np.ndarray:
        """(fc + 1, J, 4, 4) skin matrices of rigged primitive ``index``: the frame before the chunk
        (frame 0's for the first chunk), then the chunk's frames."""
        if index not in self._mats:
            if self._world is None:
                f = self.frames
                world = self.plan.pose.world[max(f.start - 1, 0):f.stop]
                self._world = np.concatenate([world[:1], world]) if f.start == 0 else world
            self._mats[index] = primitive_joint_matrices(self._world, self.plan.asset,
                                                         self.plan.rig.primitives[index].prim)
        return self._mats[index]


class Metric:
    """One metric of a bake: how it is measured, accumulated over chunks and reported.

    name : str      its key in the manifest's ``metrics.METHOD``, in ``--json`` and the table
    header : str    its column(s) in the text table (as wide as :meth:`cell`)
    measure         the formula over arrays (:mod:`dwskin.metrics.measures`; it runs its numba
                    form when the kernels are on, the numpy reference when ``DWSKIN_NO_NUMBA=1``)
    fast : str      the name of that numba form in :mod:`dwskin.metrics._kernels` ("" for none)

    A subclass gives :meth:`start`, :meth:`add`, :meth:`summary` and :meth:`cell`; :meth:`applies`
    and :meth:`brief` have defaults.
    """

    name: str = ""
    header: str = ""
    measure: Callable | None = None
    fast: str = ""

    def applies(self, method: str) -> bool:
        """Whether the bake reports this metric for ``method`` (every method by default)."""
        return True

    def start(self, plan: Plan, method: str, measures: list[MeshMeasures | None]) -> Any:
        """The empty state of one method's bake (its per-frame rows)."""
        raise NotImplementedError

    def add(self, state: Any, chunk: Chunk) -> None:
        """Fill ``state``'s rows of the chunk's frames."""
        raise NotImplementedError

    def summary(self, state: Any) -> dict:
        """The manifest entry: JSON-able, a value that is not finite ``null`` with its ``"reason"``."""
        raise NotImplementedError

    def brief(self, entry: dict) -> dict:
        """The ``--json`` form of a manifest entry: without its per-frame rows."""
        return {k: v for k, v in entry.items() if k != "per_frame"}

    def cell(self, entry: dict) -> str:
        """The text table's cell of a :meth:`brief` entry, as wide as :attr:`header` (a method the
        metric does not apply to shows ``-``)."""
        raise NotImplementedError


def shown(value, spec: str) -> str:
    """``value`` formatted, or ``n/a`` (as wide) for a metric that is null."""
    width = "".join(c for c in spec.split(".")[0] if c.isdigit())
    return format("n/a", f">{width}") if value is None else format(value, spec)


def _nodes_alone(plan: Plan, measures: list[MeshMeasures | None]) -> np.ndarray:
    """(V,) the node each vertex follows alone (−1: none), over all primitives."""
    return np.concatenate([np.full(pr.prim.vertex_count, -1) if m is None or m.single is None else
                           np.where(m.single >= 0, plan.asset.skins[pr.prim.skin].joints[np.maximum(m.single, 0)], -1)
                           for pr, m in zip(plan.rig.primitives, measures)])


@dataclass
class CollapseState:
    limbs: list            # the plan's Limb per twist joint
    slabs: list            # per limb its LimbSlabs with the vertices at their rest radius counted once
    collapse: np.ndarray   # (T, f) ratio per twist joint and frame
    where: np.ndarray      # (T, f) the thinnest slab's position from the joint


class Collapse(Metric):
    """Collapse ratio per twist joint (SPEC §4): the thinnest slab's mean radius over its rest value."""

    name = "collapse"
    header = f"{'collapse min':>12} {'where':>8}"

    measure = staticmethod(collapse_ratio)
    fast = "slab_radius_sums"

    def start(self, plan, method, measures):
        nodes = _nodes_alone(plan, measures)
        t, f = len(plan.limbs), len(plan.times)
        return CollapseState(plan.limbs, [_fixed_radii(limb, nodes) for limb in plan.limbs],
                             np.ones((t, f)), np.zeros((t, f)))

    def add(self, state, chunk):
        for i, limb in enumerate(state.limbs):
            state.collapse[i, chunk.frames], state.where[i, chunk.frames] = collapse_ratio(
                chunk.positions, limb.chain[chunk.frames], state.slabs[i])

    def summary(self, state):
        out = {}
        for i, limb in enumerate(state.limbs):
            values = state.collapse[i]
            ok = np.isfinite(values) & np.isfinite(state.where[i])
            k = int(np.argmin(np.where(ok, values, np.inf)))
            entry = {"min": rounded(values[k]) if ok.all() else None, "frame": k if ok.all() else None,
                     "where": rounded(state.where[i, k]) if ok.all() else None,
                     "where_fraction_of_parent_bone": (rounded(state.where[i, k] / limb.parent_length)
                                                       if limb.parent_length and ok.all() else
                                                       (0.0 if ok.all() else None)),
                     "per_frame": [rounded(x) if good else None for x, good in zip(values, ok)]}
            out[limb.name] = _with_reason(entry, not_finite_reason(ok))
        return out

    def brief(self, entry):
        return {joint: super(Collapse, self).brief(c) for joint, c in entry.items()}

    def cell(self, entry):
        if not entry:
            return f"{'-':>12} {'-':>8}"
        # a metric that is not finite is null in the manifest (with its reason): n/a here
        worst = min(entry.values(), key=lambda c: -1.0 if c["min"] is None else c["min"])
        return f"{shown(worst['min'], '12.3f')} {shown(worst['where'], '8.3f')}"


@dataclass
class VolumeState:
    plan: Any
    measures: list         # per primitive MeshMeasures (None: unskinned, not measured)
    volume_faces: list     # per primitive the welded faces, or None
    offsets: np.ndarray    # (P + 1,) vertex offsets of the primitives side by side
    patterns: list         # per primitive dw's cubic forms per weight-set pattern, or None
    rest_volume: float
    rest_volume_problem: str | None
    volume: np.ndarray     # (f,) ratio per frame


class VolumeRatio(Metric):
    """Enclosed volume of the welded skinned mesh over its rest volume, per frame (SPEC §4)."""

    name = "volume_ratio"
    header = f"{'volume':>15}"

    measure = staticmethod(enclosed_volume_frames)
    fast = "enclosed_volume_frames"

    def start(self, plan, method, measures):
        skinned_rest = [r for r, m in zip(plan.rest, measures) if m is not None]
        rest_volume = float(sum(enclosed_volume_frames(r[None], m.volume_faces)[0]
                                for r, m in zip(plan.rest, measures) if m is not None))
        # dw's frames are LBS of one weight-set pattern each: a cubic form per pattern
        patterns = [pattern_volume_forms(plan, pr, m.split)
                    if METHODS[method].volume_form == "patterns" and m is not None and m.split is not None
                    else None for pr, m in zip(plan.rig.primitives, measures)]
        return VolumeState(plan, measures, [None if m is None else m.volume_faces for m in measures],
                           plan.asset.vertex_offsets(), patterns, rest_volume,
                           rest_volume_reason(rest_volume, skinned_rest), np.ones(len(plan.times)))

    def add(self, state, chunk):
        frames, positions = chunk.frames, chunk.positions
        vol = 0.0
        for i, (a, b, m, patterns) in enumerate(zip(state.offsets[:-1], state.offsets[1:], state.measures,
                                                   state.patterns)):
            if m is None:  # unskinned: not measured
                continue
            split = m.split
            if split is None:
                vol = vol + enclosed_volume_frames(positions[:, a:b], m.volume_faces)
                continue
            mats = chunk.joint_matrices(i)[1:]
            if patterns is None:
                vol = vol + split_volume(split, positions[:, a:b], mats)
            else:
                forms, pattern = patterns
                part, here = np.empty(frames.stop - frames.start), pattern[frames]
                for q in np.unique(here):
                    sel = np.flatnonzero(here == q)
                    part[sel] = split_volume(split, None, mats[sel], lbs=forms[q])
                vol = vol + part
        # no ratio of a zero rest volume (an open or flat mesh): null with its reason in the summary
        state.volume[frames] = np.nan if state.rest_volume_problem else vol / state.rest_volume

    def summary(self, state):
        ok = np.isfinite(state.volume)
        return _with_reason(
            {"min": rounded(state.volume.min()) if ok.all() else None,
             "max": rounded(state.volume.max()) if ok.all() else None,
             "per_frame": [rounded(x) for x in state.volume]},
            state.rest_volume_problem or not_finite_reason(ok))

    def cell(self, entry):
        return f"{'n/a':>15}" if entry["min"] is None else f"{entry['min']:7.3f}-{entry['max']:<7.3f}"


@dataclass
class PopState:
    measures: list
    offsets: np.ndarray
    steps: np.ndarray             # (f,) largest vertex step into each frame
    last: np.ndarray | None = None  # (V, 3) the previous chunk's last frame


class Pop(Metric):
    """Pop (SPEC §4): each frame's largest vertex step over the clip's median step."""

    name = "pop"
    header = f"{'pop':>7}"

    measure = staticmethod(pop)
    fast = "largest_steps_of"

    def start(self, plan, method, measures):
        return PopState(measures, plan.asset.vertex_offsets(), np.zeros(len(plan.times)))

    def add(self, state, chunk):
        positions = chunk.positions
        steps = np.zeros(chunk.frames.stop - chunk.frames.start)
        for i, (a, b, m) in enumerate(zip(state.offsets[:-1], state.offsets[1:], state.measures)):
            if m is None:  # unskinned: not measured
                continue
            last = None if state.last is None else state.last[a:b]
            if m.steps is None:
                steps = np.maximum(steps, frame_steps(positions[:, a:b], last))
            else:
                steps = np.maximum(steps, split_steps(m.steps, positions[:, a:b], last, chunk.joint_matrices(i)))
        state.steps[chunk.frames] = steps
        state.last = positions[-1].copy()  # the chunk's buffer is filled again before the next add

    def summary(self, state):
        ok = np.isfinite(state.steps)
        worst, ratios = pop(np.where(ok, state.steps, 0.0))
        return _with_reason(
            {"max": rounded(worst) if ok.all() else None,
             "frame": (int(np.argmax(ratios)) if ratios.size else 0) if ok.all() else None,
             "per_frame": [rounded(x) if good else None for x, good in zip(ratios, ok)]},
            not_finite_reason(ok))

    def cell(self, entry):
        return shown(entry["max"], "7.2f")


@dataclass
class BendState:
    plan: Any
    regions: list          # per twist joint its vertices (all primitives side by side)
    distance: np.ndarray   # (T, f) largest distance to lbs over the region, in bend frames


class BendFidelity(Metric):
    """Bend fidelity (SPEC §4): the largest distance to ``lbs`` over each twist joint's region in
    the frames classified as bends, for a method that promises to equal it there."""

    name = "bend_fidelity"
    header = f"{'bend fid.':>10}"

    measure = staticmethod(largest_differences)
    fast = "largest_differences"

    def applies(self, method):
        return METHODS[method].bend_fidelity

    def start(self, plan, method, measures):
        return BendState(plan, region_vertices(plan), np.zeros((len(plan.limbs), len(plan.times))))

    def add(self, state, chunk):
        if chunk.lbs is not None:
            bends = state.plan.motion.classes[chunk.frames] == "bend"
            state.distance[:, chunk.frames] = bend_distances(chunk.positions, chunk.lbs, state.regions, bends)

    def summary(self, state):
        plan = state.plan
        bends = plan.motion.classes == "bend"
        per_joint, why = {}, None
        for i, limb in enumerate(plan.limbs):
            d = state.distance[i][bends[:, i]]
            per_joint[limb.name] = rounded(float(d.max())) if np.isfinite(d).all() and d.size else (
                0.0 if not d.size else None)
            why = why or (None if np.isfinite(d).all() else not_finite_reason(np.isfinite(state.distance[i])))
        values = list(per_joint.values())
        return _with_reason({"max": None if None in values else max(values, default=0.0), "per_joint": per_joint,
                             "bend_frames": int(bends.any(axis=1).sum())}, why)

    def cell(self, entry):
        return f"{shown(entry['max'], '.2e'):>10}"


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
    a morphed primitive (its rest shape changes per frame), or a method whose record says
    ``nested_exact`` False (``dw-twist``) with one twist joint below another
    (``nested_twists``: the twists are applied one after the other about the swing pose's axes).
    """
    if prim.targets or (nested_twists and not METHODS[method].nested_exact):
        return None
    a = single_influence(prim.joints, prim.weights)
    if not METHODS[method].uses_rotation_weights or rot is None or (rot[0] is prim.joints and rot[1] is prim.weights):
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
