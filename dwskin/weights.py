"""Rotation weights (the paper's "new weight", §4; SPEC §1.3): (n, k) joints/weights in, copies out.

For each twist joint ``c`` with parent joint ``p``, in the region ``R`` around the joint
(:func:`twist_region`) the vertices of large Gaussian curvature hand a share ``β(v)`` of
``p``'s weight over to ``c``::

    w'_c = w_c + β(v) · w_p,     w'_p = (1 − β(v)) · w_p,
    β(v) = strength · falloff(|s(v)| / (reach · L_p))      for |K(v)| > threshold, else 0,

then ``β`` is smoothed over mesh neighbours inside ``R`` so that no vertex stands out, and the
weights are renormalized with at most ``k`` influences per vertex. The inputs are never
modified. Li, Li, Lin, Zou, Xu, Wang 2013, §4.

When the curvature does not separate the region (a developable tube: |K| there is rounding
noise, or every vertex ties at the threshold), the selection falls back to the whole region,
so ``β`` is the falloff alone (:func:`select_vertices`); the info says so and why. Each twist
joint may have its own parameters (``dwskin weights`` tunes them, :mod:`dwskin.tune`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from dwskin.curvature import edge_reciprocal_sum, mixed_voronoi_area
from dwskin.params import WEIGHT_DEFAULTS, check_weights
from dwskin.twist import TwistJoint
from dwskin.weld import first_copies


@dataclass(frozen=True)
class WeightParams:
    """Options of the rotation-weight stage; the defaults are :data:`dwskin.params.WEIGHT_DEFAULTS`."""

    #: region half-length along the parent bone, as a fraction of the parent bone's length
    reach: float = WEIGHT_DEFAULTS["reach"]
    #: share of the parent's weight handed to the twist joint at the joint itself (β at s = 0)
    strength: float = WEIGHT_DEFAULTS["strength"]
    #: when no absolute threshold is given: threshold = this percentile (0–100) of |K| in the region
    curvature_percentile: float = WEIGHT_DEFAULTS["curvature_percentile"]
    #: absolute threshold on |K| (1/length²); overrides the percentile when not None
    curvature_threshold: float | None = WEIGHT_DEFAULTS["curvature_threshold"]
    #: iterations of neighbour averaging of β inside the region (0 = none)
    smooth: int = WEIGHT_DEFAULTS["smooth"]
    #: β profile along the bone, t = |s| / (reach · L): "smoothstep" 1 − (3t² − 2t³), "linear" 1 − t
    falloff: str = WEIGHT_DEFAULTS["falloff"]

    def validate(self) -> "WeightParams":
        """Self, or an OptionError naming the bad option (the checks of :mod:`dwskin.params`)."""
        check_weights(asdict(self))
        return self

    def to_json(self) -> dict:
        return asdict(self)


DEFAULTS = WeightParams()

#: a vertex's weights changed when their total variation (:func:`weight_change`) exceeds this:
#: far above what storing them as float32 gives (≤ 8 influences × 2^-24), far below a visible change
CHANGE_TOLERANCE = 1e-5
#: float32's machine epsilon: stored positions are exact to half of it times their magnitude
FLOAT32_EPS = float(np.finfo(np.float32).eps)


def joint_params(params: "WeightParams | Sequence[WeightParams]", count: int) -> list[WeightParams]:
    """One validated WeightParams per twist joint: ``params`` for all, or the per-joint list."""
    if isinstance(params, WeightParams):
        return [params.validate()] * count
    params = list(params)
    if len(params) != count:
        raise ValueError(f"{len(params)} parameter sets for {count} twist joints")
    return [p.validate() for p in params]


def falloff(t: np.ndarray, kind: str = WEIGHT_DEFAULTS["falloff"]) -> np.ndarray:
    """(n,) profile in [0, 1] of ``t = |s| / (reach·L)``: 1 at the joint, 0 from ``t >= 1`` on.

    ``smoothstep``: ``1 − (3t² − 2t³)`` (zero slope at both ends); ``linear``: ``1 − t``.
    """
    t = np.clip(np.abs(np.asarray(t, dtype=np.float64)), 0.0, 1.0)
    if kind == "linear":
        return 1.0 - t
    return 1.0 - t * t * (3.0 - 2.0 * t)


def _skin_index(skin_joints: np.ndarray, node: int) -> int:
    hit = np.flatnonzero(np.asarray(skin_joints) == node)
    return int(hit[0]) if hit.size else -1


def parent_bone(tj: TwistJoint, rest_global: np.ndarray, skin_joints: np.ndarray,
                inverse_bind: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Joint origin ``o_c`` (3,), unit parent-bone axis ``a = (o_c − o_p)/L`` (3,) and ``L``.

    Origins come from ``inv(inverse_bind)`` (the space of the mesh's positions, which is what
    the vertices are compared with) when given and both joints are in the skin, else from
    ``rest_global``.
    """
    ip, ic = _skin_index(skin_joints, tj.parent), _skin_index(skin_joints, tj.joint)
    if inverse_bind is not None and ip >= 0 and ic >= 0:
        op = np.linalg.inv(inverse_bind[ip])[:3, 3]
        oc = np.linalg.inv(inverse_bind[ic])[:3, 3]
    else:
        op = np.asarray(rest_global[tj.parent])[:3, 3]
        oc = np.asarray(rest_global[tj.joint])[:3, 3]
    d = oc - op
    length = float(np.linalg.norm(d))
    axis = d / length if length > 1e-12 else np.zeros(3)
    return oc, axis, length


def twist_region(positions: np.ndarray, joints: np.ndarray, weights: np.ndarray, tj: TwistJoint,
                 rest_global: np.ndarray, skin_joints: np.ndarray, reach: float = DEFAULTS.reach,
                 inverse_bind: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The region ``R`` of a twist joint and each vertex's signed axial distance from the joint.

    ``s(v) = (v − o_c) · a`` with ``o_c`` the twist joint's origin and ``a`` the unit direction
    parent → joint (:func:`parent_bone`): negative on the parent's side, in the positions' units.
    ``R = {v : (w_p(v) > 0 or w_c(v) > 0) and |s(v)| <= reach · L}``, with ``L`` the parent
    bone's length ``|o_c − o_p|``. ``R`` is empty when ``p`` or ``c`` is not a joint of this
    skin (no weight could move) or the bone has zero length.

    Parameters
    ----------
    positions : (n, 3) float        rest positions of the primitive
    joints, weights : (n, k)        skin-local joint indices and weights
    tj : TwistJoint
    rest_global : (N, 4, 4) float   rest global matrices of all nodes
    skin_joints : (J,) int          node index of each skin joint
    reach : float                   fraction of ``L``
    inverse_bind : (J, 4, 4) float or None   the skin's inverse bind matrices (recommended)

    Returns
    -------
    mask : (n,) bool
    axial : (n,) float64 ``s(v)``
    """
    positions = np.asarray(positions, dtype=np.float64)
    joints = np.asarray(joints)
    weights = np.asarray(weights, dtype=np.float64)
    oc, axis, length = parent_bone(tj, rest_global, skin_joints, inverse_bind)
    axial = (positions - oc) @ axis
    ip, ic = _skin_index(skin_joints, tj.parent), _skin_index(skin_joints, tj.joint)
    if ip < 0 or ic < 0 or length <= 1e-12:
        return np.zeros(len(positions), dtype=bool), axial
    influenced = np.any(((joints == ip) | (joints == ic)) & (weights > 0), axis=1)
    return influenced & (np.abs(axial) <= reach * length), axial


@dataclass(frozen=True)
class WeldGraph:
    """The smoothing graph of a mesh: its welded vertices' neighbours and each vertex's welded vertex.

    ``indptr`` (u + 1,) and ``indices`` (nnz,) int64 are compressed rows: welded vertex i's
    neighbours are ``indices[indptr[i]:indptr[i + 1]]``, ascending, without repeats or i itself;
    ``inv`` (n,) int64 maps each vertex to its welded vertex (seam copies share one).

    Plain arrays, not scipy.sparse: importing scipy.sparse took 0.15-0.3 s of every command
    that makes rotation weights. Every sum below adds its terms in the order scipy's CSR and CSC
    products do (rows ascending, each row's columns ascending), so the numbers are the same
    bits (``tests/test_weights.py`` checks them against scipy.sparse).
    """

    indptr: np.ndarray
    indices: np.ndarray
    inv: np.ndarray

    @property
    def size(self) -> int:
        """u, the welded vertices."""
        return len(self.indptr) - 1

    def welded_sum(self, values: np.ndarray) -> np.ndarray:
        """(u,) per welded vertex the sum of ``values`` (n,) over its copies, in vertex order."""
        return np.bincount(self.inv, weights=np.asarray(values, dtype=np.float64), minlength=self.size)

    def copies(self) -> np.ndarray:
        """(u,) float64 how many vertices each welded vertex stands for."""
        return np.bincount(self.inv, minlength=self.size).astype(np.float64)

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of every neighbour entry, in row order."""
        return np.repeat(np.arange(self.size), np.diff(self.indptr)), self.indices

    def restricted(self, vertices: np.ndarray) -> WeldGraph:
        """The graph of ``vertices`` (r,) alone: their welded vertices, renumbered in order, and
        the neighbours among those (what scipy's ``adj[cols][:, cols]`` keeps)."""
        cols = np.flatnonzero(np.bincount(self.inv[vertices], minlength=self.size))
        new = np.full(self.size, -1, dtype=np.int64)
        new[cols] = np.arange(len(cols))
        rows, nbrs = self.edges()
        keep = (new[rows] >= 0) & (new[nbrs] >= 0)
        counts = np.bincount(new[rows[keep]], minlength=len(cols))
        return WeldGraph(np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), new[nbrs[keep]],
                         new[self.inv[vertices]])


def vertex_adjacency(faces: np.ndarray, n: int, weld_inverse: np.ndarray | None = None) -> WeldGraph:
    """Neighbour graph for smoothing over the welded vertices (:class:`WeldGraph`).

    ``weld_inverse`` (n,) maps each vertex to its welded vertex (seams closed); None means
    ``u = n`` and the identity map. Edges are triangle sides; self loops are dropped.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    inv = np.arange(n, dtype=np.int64) if weld_inverse is None else np.asarray(weld_inverse, dtype=np.int64)
    u = int(inv.max()) + 1 if n else 0
    f = inv[faces]
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    keep = a != b
    a, b = a[keep], b[keep]
    key = np.sort(np.concatenate([a * u + b, b * u + a]))
    key = key[np.concatenate([[True], key[1:] != key[:-1]])] if key.size else key
    counts = np.bincount(key // max(u, 1), minlength=u)
    return WeldGraph(np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), key % max(u, 1), inv)


def smooth_in_region(beta: np.ndarray, region: np.ndarray, graph: WeldGraph, iterations: int) -> np.ndarray:
    """(n,) ``β`` after ``iterations`` steps of ``β ← (β + Σ_{u∈N(v)∩R} β_u) / (1 + |N(v)∩R|)``.

    The average is taken on the welded mesh (copies of a seam vertex share one value) over
    neighbours inside ``R`` only; vertices outside ``R`` keep ``β = 0``.
    """
    if iterations <= 0 or not np.any(region):
        return beta
    u = graph.size
    rw = graph.welded_sum(region.astype(np.float64)) > 0
    bw = graph.welded_sum(beta) / np.maximum(graph.copies(), 1.0)
    rows, cols = graph.edges()
    inside = rw[rows] & rw[cols]
    rows, cols = rows[inside], cols[inside]
    deg = np.bincount(rows, minlength=u).astype(np.float64)
    for _ in range(int(iterations)):
        bw = np.where(rw, (bw + np.bincount(rows, weights=bw[cols], minlength=u)) / (1.0 + deg), 0.0)
    # + 0.0 as a sparse product's sum starts from 0.0 (a −0.0 becomes 0.0)
    return np.where(region, bw[graph.inv] + 0.0, 0.0)


def transfer_weight(joints: np.ndarray, weights: np.ndarray, ip: int, ic: int,
                    beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Copies of (n, k) joints/weights with ``β w_p`` moved from joint ``ip`` to ``ic``, renormalized.

    ``w'_p = (1 − β) w_p`` on every slot of ``ip``; ``w'_c = w_c + β w_p`` on the first slot of
    ``ic``. A vertex without an ``ic`` slot puts ``c`` into its smallest slot when that slot's
    weight is 0 or smaller than ``β w_p``; otherwise ``β w_p`` is the smallest of the k + 1
    candidates and is dropped (SPEC: drop the smallest, renormalize). Rows with ``β = 0`` are
    returned unchanged.
    """
    j2 = np.array(joints, copy=True)
    w2 = np.array(weights, dtype=np.float64, copy=True)
    rows = np.flatnonzero(beta > 0)
    if rows.size == 0:
        return j2, w2
    j, w, b = j2[rows], w2[rows], beta[rows]
    is_p = j == ip
    wp = np.sum(np.where(is_p, w, 0.0), axis=1)
    w = np.where(is_p, w * (1.0 - b)[:, None], w)
    delta = b * wp
    is_c = j == ic
    has_c = is_c.any(axis=1)
    r = np.arange(len(rows))
    first_c = np.argmax(is_c, axis=1)
    w[r[has_c], first_c[has_c]] += delta[has_c]
    need = ~has_c & (delta > 0)
    slot = np.argmin(w, axis=1)
    put = need & (w[r, slot] < delta)  # else β w_p is itself the smallest and is dropped
    j[r[put], slot[put]] = ic
    w[r[put], slot[put]] = delta[put]
    total = w.sum(axis=1, keepdims=True)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), w)
    j2[rows], w2[rows] = j, w
    return j2, w2


def curvature_noise(positions: np.ndarray, faces: np.ndarray, weld_inverse: np.ndarray | None = None,
                    area: np.ndarray | None = None) -> np.ndarray:
    """(n,) the largest |K| (1/length²) that rounding the positions to float32 alone can give.

    A stored coordinate is off by at most ``δ = ½ ε₃₂ · max|x|`` (round to nearest). Moving
    both ends of an edge of length ``ℓ`` by δ turns it by at most ``2δ/ℓ``, so a corner angle
    at ``v`` changes by at most ``2δ (1/ℓ_a + 1/ℓ_b)`` (its two edges) and the angle defect by
    ``2δ Σ 1/ℓ`` over the corners' edges at ``v``; divided by ``A_mixed(v)`` that bounds |K|
    on a surface whose true K is 0 (to first order). Computed on the welded mesh; 0 where
    ``A_mixed`` is 0 (K is 0 there). ``area`` (n,) is ``A_mixed`` on every copy of a welded
    vertex, as ``gaussian_curvature(positions, faces, weld_inverse=weld_inverse,
    return_area=True)`` gives it (None: computed here).
    """
    v = np.asarray(positions, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    inv = np.arange(len(v)) if weld_inverse is None else np.asarray(weld_inverse, dtype=np.int64)
    if not len(v):
        return np.zeros(0)
    first = first_copies(inv)
    u = v[first]
    fw = inv[f]
    fw = fw[(fw[:, 0] != fw[:, 1]) & (fw[:, 1] != fw[:, 2]) & (fw[:, 2] != fw[:, 0])]
    area = mixed_voronoi_area(u, fw) if area is None else np.asarray(area, dtype=np.float64)[first]
    per_vertex = edge_reciprocal_sum(u, fw)
    finite = np.isfinite(v).all(axis=1)
    delta = 0.5 * FLOAT32_EPS * (float(np.abs(v[finite]).max()) if finite.any() else 0.0)
    noise = np.zeros(len(u))
    np.divide(2.0 * delta * per_vertex, area, out=noise, where=area > 0)
    return noise[inv]


def select_vertices(k_abs: np.ndarray, region: np.ndarray, graph: WeldGraph, params: WeightParams,
                    noise: np.ndarray | None = None) -> tuple[np.ndarray, float, str, str | None]:
    """The vertices of ``region`` that take part of the parent's weight: the curvature rule, or its fallback.

    ``k_abs`` (n,) |K|; ``region`` (n,) bool; ``graph`` the welded vertices (:class:`WeldGraph`);
    ``noise`` (n,) :func:`curvature_noise` (None: no noise test). With an absolute threshold
    the rule is ``|K| > threshold``, as given. With the percentile (one value per welded
    vertex, so a seam's copies count once) the rule falls back to the whole region, ``β`` the
    falloff alone, when the curvature does not separate it:

    * the spread of |K| over the region (max − min) is within twice the median rounding noise
      of a vertex there (two noisy values differ by up to both noises): a developable surface
      (a tube, a plane) whose |K| is float32 rounding, whatever a percentile of it says;
    * no vertex of the region lies above the threshold (every one ties at it, e.g. all 0),
      though the percentile (below 100) asked for some.

    Returns ``(selected (n,) bool, threshold, selection, reason)``: ``selection`` is
    ``"curvature"`` or ``"falloff"``, ``reason`` says why it fell back (None otherwise).
    """
    if params.curvature_threshold is not None:
        threshold = float(params.curvature_threshold)
        return region & (k_abs > threshold), threshold, "curvature", None
    copies_in_r = graph.welded_sum(region.astype(np.float64))
    in_rw = copies_in_r > 0
    kw = (graph.welded_sum(np.where(region, k_abs, 0.0)) / np.maximum(copies_in_r, 1.0))[in_rw]
    threshold = float(np.percentile(kw, params.curvature_percentile))
    selected = region & (k_abs > threshold)
    reason = None
    if noise is not None:
        nw = (graph.welded_sum(np.where(region, noise, 0.0)) / np.maximum(copies_in_r, 1.0))[in_rw]
        spread, level = float(kw.max() - kw.min()), 2.0 * float(np.median(nw))
        if spread <= level:
            reason = (f"|K| in the region spreads over {spread:.3g}, within the float32 rounding noise "
                      f"of its positions ({level:.3g}): the surface is developable there")
    if reason is None and not selected.any() and params.curvature_percentile < 100:
        reason = (f"no vertex of the region has |K| above the threshold {threshold:.3g} "
                  f"(the {params.curvature_percentile:g}th percentile): they all tie at it")
    if reason is not None:
        return region.copy(), threshold, "falloff", reason
    return selected, threshold, "curvature", None


def joint_beta(k_abs: np.ndarray, region: np.ndarray, axial: np.ndarray, length: float, params: WeightParams,
               graph: WeldGraph, noise: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """(n,) smoothed ``β`` of one twist joint over its region, and what was selected (module docstring).

    ``axial`` (n,) is ``s(v)`` and ``length`` the parent bone's ``L`` (:func:`twist_region`);
    the dict has ``selected_vertices``, ``threshold``, ``selection`` and ``selection_reason``.
    """
    if not region.any():
        return np.zeros(len(region)), {"selected_vertices": 0, "threshold": None, "selection": "curvature",
                                       "selection_reason": None}
    selected, threshold, selection, reason = select_vertices(k_abs, region, graph, params, noise)
    beta = np.where(selected, params.strength * falloff(axial / (params.reach * length), params.falloff), 0.0)
    beta = smooth_in_region(beta, region, graph, params.smooth)
    return beta, {"selected_vertices": int(selected.sum()), "threshold": threshold, "selection": selection,
                  "selection_reason": reason}


def rotation_weights(positions: np.ndarray, faces: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                     curvature: np.ndarray, twist_joints: list[TwistJoint], rest_global: np.ndarray,
                     skin_joints: np.ndarray, params: WeightParams = DEFAULTS,
                     inverse_bind: np.ndarray | None = None, weld_inverse: np.ndarray | None = None,
                     mixed_area: np.ndarray | None = None,
                     count_regions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Rotation weights of one skinned primitive (module docstring; SPEC §1.3).

    Parameters
    ----------
    positions : (n, 3) float    rest positions
    faces : (m, 3) int          triangles (neighbours for smoothing)
    joints, weights : (n, k)    skin-local original influences (not modified)
    curvature : (n,) float      Gaussian curvature K per vertex (1/length²)
    twist_joints : list of TwistJoint   applied in order, each on the previous result
    rest_global : (N, 4, 4) float
    skin_joints : (J,) int      node index per skin joint
    params : WeightParams, or one per twist joint (``dwskin weights`` tunes each joint's own)
    inverse_bind : (J, 4, 4) float or None   locates the joints in the positions' space
    weld_inverse : (n,) int or None          vertex → welded vertex, so smoothing crosses seams
    mixed_area : (n,) float or None          ``A_mixed`` the curvature was computed with
        (``gaussian_curvature(..., weld_inverse=weld_inverse, return_area=True)``), reused by
        :func:`curvature_noise` instead of computed again
    count_regions : (n, T) bool or None      the vertices ``changed_vertices`` counts, one
        column per twist joint (None: each joint's region as it was when the joint was applied)

    Returns
    -------
    joints2 : (n, k) same dtype as ``joints``
    weights2 : (n, k) float64, rows sum to 1 (rows that summed to 0 stay 0)
    info : list of dict per twist joint: ``joint`` (node), ``name``, ``region_vertices``,
        ``selected_vertices`` (|K| above threshold, or the whole region when the selection
        fell back to the falloff), ``changed_vertices`` (:func:`changed_vertices` of the
        final weights over the joint's region, or its column of ``count_regions``),
        ``threshold`` (|K| value used; None for an empty region), ``selection``
        (``"curvature"`` / ``"falloff"``) and ``selection_reason`` (why it fell back, or None)
    """
    per_joint = joint_params(params, len(twist_joints))
    positions = np.asarray(positions, dtype=np.float64)
    joints = np.asarray(joints)
    weights = np.asarray(weights, dtype=np.float64)
    n = len(positions)
    if joints.shape != weights.shape or joints.shape[0] != n:
        raise ValueError(f"joints {joints.shape} and weights {weights.shape} must be (n={n}, k)")
    k_abs = np.abs(np.nan_to_num(np.asarray(curvature, dtype=np.float64).reshape(-1)))
    if k_abs.shape[0] != n:
        raise ValueError(f"curvature has {k_abs.shape[0]} values for {n} vertices")
    graph = vertex_adjacency(faces, n, weld_inverse)
    noise = None
    j2, w2 = joints.copy(), weights.copy()
    info, regions = [], []
    for tj, p in zip(twist_joints, per_joint):
        region, axial = twist_region(positions, j2, w2, tj, rest_global, skin_joints, p.reach, inverse_bind)
        _, _, length = parent_bone(tj, rest_global, skin_joints, inverse_bind)
        entry = {"joint": int(tj.joint), "name": tj.name, "region_vertices": int(region.sum()),
                 "selected_vertices": 0, "changed_vertices": 0, "threshold": None, "selection": "curvature",
                 "selection_reason": None}
        info.append(entry)
        regions.append(region)
        if not region.any():
            continue
        if noise is None and p.curvature_threshold is None:
            noise = curvature_noise(positions, faces, weld_inverse, mixed_area)
        beta, selection = joint_beta(k_abs, region, axial, length, p, graph, noise)
        entry.update(selection)
        ip, ic = _skin_index(skin_joints, tj.parent), _skin_index(skin_joints, tj.joint)
        j2, w2 = transfer_weight(j2, w2, ip, ic, beta)
    if count_regions is not None:
        regions = list(np.asarray(count_regions, dtype=bool).T)
        if len(regions) != len(info) or (regions and len(regions[0]) != n):
            raise ValueError(f"count_regions {np.shape(count_regions)} must be (n={n}, {len(info)})")
    if regions:
        for entry, count in zip(info, changed_counts(joints, weights, j2, w2, np.stack(regions, axis=1))):
            entry["changed_vertices"] = count
    return j2, w2, info


def weight_change(j0: np.ndarray, w0: np.ndarray, j1: np.ndarray, w1: np.ndarray) -> np.ndarray:
    """(n,) total variation ``½ Σ_j |w1(j) − w0(j)|`` between two weight sets, over the union of joints.

    ``j0, w0`` (n, k0) and ``j1, w1`` (n, k1). Per row: ``a(u)`` and ``b(u)`` sum each set's
    weights on joint ``u`` of the union (a joint listed twice in a set sums), and a joint
    listed twice in the union counts once. Computed column by column on (n,) arrays, every sum
    added in the order numpy's ``np.sum`` over a short last axis adds (:func:`_numpy_sum`),
    so the values have the bits of the broadcast (n, k0 + k1, k) form
    (``tests/test_weights.py`` keeps it as the reference) at a fifth of its time.
    """
    j0, j1, w0, w1 = np.asarray(j0), np.asarray(j1), np.asarray(w0), np.asarray(w1)
    union = np.concatenate([j0, j1], axis=1)
    # contiguous columns: each pass below reads whole cache lines
    columns = list(np.ascontiguousarray(union.T))
    sets = [(list(np.ascontiguousarray(j.T)), list(np.ascontiguousarray(w.T))) for j, w in ((j0, w0), (j1, w1))]
    terms = []
    for u, joint in enumerate(columns):
        a, b = (_numpy_sum([np.where(js == joint, ws, 0.0) for js, ws in zip(*pair)]) for pair in sets)
        first = np.ones(len(joint), dtype=bool)
        for earlier in columns[:u]:
            first &= earlier != joint
        terms.append(np.abs(a - b) * first)
    return 0.5 * _numpy_sum(terms)


def _numpy_sum(terms: list[np.ndarray]) -> np.ndarray:
    """``Σ terms`` (each (n,)) added as ``np.sum(np.stack(terms, axis=-1), axis=-1)`` adds them.

    numpy's pairwise sum: below 8 terms one by one; up to 128, eight running sums (term j into
    sum j mod 8), folded as ``((s0+s1)+(s2+s3))+((s4+s5)+(s6+s7))``, then the terms past the
    last whole eight one by one; above 128 the two halves (the first a multiple of 8) apart.
    The same operations in the same order give the same bits (up to the sign of a zero sum).
    """
    n = len(terms)
    if n < 8:
        total = terms[0] if n else 0.0
        for term in terms[1:]:
            total = total + term
        return total
    if n > 128:
        half = n // 2
        half -= half % 8
        return _numpy_sum(terms[:half]) + _numpy_sum(terms[half:])
    sums = list(terms[:8])
    whole = n - n % 8
    for i in range(8, whole, 8):
        sums = [s + t for s, t in zip(sums, terms[i:i + 8])]
    total = ((sums[0] + sums[1]) + (sums[2] + sums[3])) + ((sums[4] + sums[5]) + (sums[6] + sums[7]))
    for term in terms[whole:]:
        total = total + term
    return total


def changed_vertices(j0: np.ndarray, w0: np.ndarray, j1: np.ndarray, w1: np.ndarray,
                     region: np.ndarray | None = None) -> int:
    """How many vertices (of ``region`` (n,) bool, or all) have weights that differ from the original.

    The one definition the ``weights`` report and a bake's manifest (``regions``) both count:
    :func:`weight_change` of the original (j0, w0) against the rotation weights (j1, w1), all
    (n, k), above :data:`CHANGE_TOLERANCE`.
    """
    regions = None if region is None else np.asarray(region, dtype=bool)[:, None]
    return changed_counts(j0, w0, j1, w1, regions)[0]


def changed_counts(j0: np.ndarray, w0: np.ndarray, j1: np.ndarray, w1: np.ndarray,
                   regions: np.ndarray | None = None) -> list[int]:
    """:func:`changed_vertices` of each column of ``regions`` (n, T) bool (None: one region, all vertices).

    :func:`weight_change` is taken once per vertex of any region (it is row by row, so a row's
    value does not depend on which others are measured with it), then counted per region: a
    character's four twist joints measure their overlapping regions once.
    """
    j0, j1 = np.asarray(j0), np.asarray(j1)
    w0, w1 = np.asarray(w0, dtype=np.float64), np.asarray(w1, dtype=np.float64)
    regions = np.ones((len(j0), 1), dtype=bool) if regions is None else np.asarray(regions, dtype=bool)
    rows = np.flatnonzero(regions.any(axis=1))
    if j0.shape == j1.shape:  # rows equal slot by slot have no change: only the others are measured
        rows = rows[np.any((j0[rows] != j1[rows]) | (w0[rows] != w1[rows]), axis=1)]
    changed = weight_change(j0[rows], w0[rows], j1[rows], w1[rows]) > CHANGE_TOLERANCE
    return [int(np.count_nonzero(changed & regions[rows, t])) for t in range(regions.shape[1])]


def single_influence(joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(n,) int64 the joint a vertex follows alone (one influence of weight exactly 1), −1 if none."""
    weights = np.asarray(weights)
    top = np.argmax(weights, axis=1)
    alone = weights[np.arange(len(weights)), top] == 1.0
    return np.where(alone, np.asarray(joints)[np.arange(len(weights)), top], -1).astype(np.int64)
