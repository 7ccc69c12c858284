"""Rotation weights (the paper's "new weight", §4; SPEC §1.3): (n, k) joints/weights in, copies out.

For each twist joint ``c`` with parent joint ``p``, in the region ``R`` around the joint
(:func:`twist_region`) the vertices of large Gaussian curvature hand a share ``β(v)`` of
``p``'s weight over to ``c``::

    w'_c = w_c + β(v) · w_p,     w'_p = (1 − β(v)) · w_p,
    β(v) = strength · falloff(|s(v)| / (reach · L_p))      for |K(v)| > threshold, else 0,

then ``β`` is smoothed over mesh neighbours inside ``R`` so that no vertex stands out, and the
weights are renormalized with at most ``k`` influences per vertex. The inputs are never
modified. Li, Li, Lin, Zou, Xu, Wang 2013, §4.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp

from dwskin.asset import Asset
from dwskin.errors import OptionError
from dwskin.twist import TwistJoint, rest_global_matrices

_FALLOFFS = ("smoothstep", "linear")


@dataclass(frozen=True)
class WeightParams:
    """Options of the rotation-weight stage (the CLI's defaults come from :data:`DEFAULTS`)."""

    #: region half-length along the parent bone, as a fraction of the parent bone's length
    reach: float = 0.5
    #: share of the parent's weight handed to the twist joint at the joint itself (β at s = 0)
    strength: float = 0.8
    #: when no absolute threshold is given: threshold = this percentile (0–100) of |K| in the region
    curvature_percentile: float = 50.0
    #: absolute threshold on |K| (1/length²); overrides the percentile when not None
    curvature_threshold: float | None = None
    #: iterations of neighbour averaging of β inside the region (0 = none)
    smooth: int = 3
    #: β profile along the bone, t = |s| / (reach · L): "smoothstep" 1 − (3t² − 2t³), "linear" 1 − t
    falloff: str = "smoothstep"

    def validate(self) -> "WeightParams":
        """Self, or an OptionError naming the bad option."""
        if not np.isfinite(self.reach) or self.reach <= 0:
            raise OptionError(f"--reach {self.reach}: must be a positive number")
        if not 0.0 <= self.strength <= 1.0:
            raise OptionError(f"--strength {self.strength}: must be between 0 and 1")
        if not 0.0 <= self.curvature_percentile <= 100.0:
            raise OptionError(f"--curvature-percentile {self.curvature_percentile}: "
                              "must be between 0 and 100")
        if self.curvature_threshold is not None and not np.isfinite(self.curvature_threshold):
            raise OptionError(f"--curvature-threshold {self.curvature_threshold}: must be a finite number")
        if int(self.smooth) != self.smooth or self.smooth < 0:
            raise OptionError(f"--smooth {self.smooth}: must be a whole number >= 0")
        if self.falloff not in _FALLOFFS:
            raise OptionError(f"falloff {self.falloff!r}: must be one of {', '.join(_FALLOFFS)}")
        return self

    def to_json(self) -> dict:
        return asdict(self)


DEFAULTS = WeightParams()


def falloff(t: np.ndarray, kind: str = "smoothstep") -> np.ndarray:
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


def vertex_adjacency(faces: np.ndarray, n: int,
                     weld_inverse: np.ndarray | None = None) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Neighbour graph for smoothing: (u, u) 0/1 adjacency of welded vertices and the (n, u) map.

    ``weld_inverse`` (n,) maps each vertex to its welded vertex (seams closed); None means
    ``u = n`` and the identity map. Edges are triangle sides; self loops are dropped.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    inv = np.arange(n) if weld_inverse is None else np.asarray(weld_inverse, dtype=np.int64)
    u = int(inv.max()) + 1 if n else 0
    f = inv[faces]
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    keep = a != b
    a, b = a[keep], b[keep]
    adj = sp.coo_matrix((np.ones(2 * a.size), (np.r_[a, b], np.r_[b, a])), shape=(u, u)).tocsr()
    adj.data[:] = 1.0
    weld = sp.csr_matrix((np.ones(n), (np.arange(n), inv)), shape=(n, u))
    return adj, weld


def smooth_in_region(beta: np.ndarray, region: np.ndarray, adj: sp.csr_matrix, weld: sp.csr_matrix,
                     iterations: int) -> np.ndarray:
    """(n,) ``β`` after ``iterations`` steps of ``β ← (β + Σ_{u∈N(v)∩R} β_u) / (1 + |N(v)∩R|)``.

    The average is taken on the welded mesh (copies of a seam vertex share one value) over
    neighbours inside ``R`` only; vertices outside ``R`` keep ``β = 0``.
    """
    if iterations <= 0 or not np.any(region):
        return beta
    copies = np.asarray(weld.sum(axis=0)).ravel()
    rw = (weld.T @ region.astype(np.float64)) > 0
    bw = (weld.T @ beta) / np.maximum(copies, 1.0)
    d = sp.diags(rw.astype(np.float64))
    a_r = (d @ adj @ d).tocsr()
    deg = np.asarray(a_r.sum(axis=1)).ravel()
    for _ in range(int(iterations)):
        bw = np.where(rw, (bw + a_r @ bw) / (1.0 + deg), 0.0)
    return np.where(region, weld @ bw, 0.0)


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


def rotation_weights(positions: np.ndarray, faces: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                     curvature: np.ndarray, twist_joints: list[TwistJoint], rest_global: np.ndarray,
                     skin_joints: np.ndarray, params: WeightParams = DEFAULTS,
                     inverse_bind: np.ndarray | None = None,
                     weld_inverse: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, list[dict]]:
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
    params : WeightParams
    inverse_bind : (J, 4, 4) float or None   locates the joints in the positions' space
    weld_inverse : (n,) int or None          vertex → welded vertex, so smoothing crosses seams

    Returns
    -------
    joints2 : (n, k) same dtype as ``joints``
    weights2 : (n, k) float64, rows sum to 1 (rows that summed to 0 stay 0)
    info : list of dict per twist joint: ``joint`` (node), ``name``, ``region_vertices``,
        ``selected_vertices`` (|K| above threshold), ``changed_vertices``, ``threshold``
        (|K| value used; None for an empty region)
    """
    params.validate()
    positions = np.asarray(positions, dtype=np.float64)
    joints = np.asarray(joints)
    weights = np.asarray(weights, dtype=np.float64)
    n = len(positions)
    if joints.shape != weights.shape or joints.shape[0] != n:
        raise ValueError(f"joints {joints.shape} and weights {weights.shape} must be (n={n}, k)")
    k_abs = np.abs(np.nan_to_num(np.asarray(curvature, dtype=np.float64).reshape(-1)))
    if k_abs.shape[0] != n:
        raise ValueError(f"curvature has {k_abs.shape[0]} values for {n} vertices")
    adj, weld = vertex_adjacency(faces, n, weld_inverse)
    j2, w2 = joints.copy(), weights.copy()
    info = []
    for tj in twist_joints:
        region, axial = twist_region(positions, j2, w2, tj, rest_global, skin_joints, params.reach,
                                     inverse_bind)
        _, _, length = parent_bone(tj, rest_global, skin_joints, inverse_bind)
        entry = {"joint": int(tj.joint), "name": tj.name, "region_vertices": int(region.sum()),
                 "selected_vertices": 0, "changed_vertices": 0, "threshold": None}
        info.append(entry)
        if not region.any():
            continue
        if params.curvature_threshold is not None:
            threshold = float(params.curvature_threshold)
        else:
            # one value per welded vertex, so a seam vertex's copies do not count many times
            copies_in_r = weld.T @ region.astype(np.float64)
            kw = (weld.T @ np.where(region, k_abs, 0.0)) / np.maximum(copies_in_r, 1.0)
            in_rw = copies_in_r > 0
            threshold = float(np.percentile(kw[in_rw], params.curvature_percentile))
        selected = region & (k_abs > threshold)
        beta = np.where(selected, params.strength * falloff(axial / (params.reach * length),
                                                            params.falloff), 0.0)
        beta = smooth_in_region(beta, region, adj, weld, params.smooth)
        ip, ic = _skin_index(skin_joints, tj.parent), _skin_index(skin_joints, tj.joint)
        before_j, before_w = j2, w2
        j2, w2 = transfer_weight(j2, w2, ip, ic, beta)
        changed = np.any((j2 != before_j) | (np.abs(w2 - before_w) > 1e-12), axis=1)
        entry.update(selected_vertices=int(selected.sum()), changed_vertices=int(changed.sum()),
                     threshold=threshold)
    return j2, w2, info


def asset_rotation_weights(asset: Asset, curvatures: list[np.ndarray], twist_joints: list[TwistJoint],
                           params: WeightParams = DEFAULTS,
                           weld_inverses: list[np.ndarray | None] | None = None,
                           rest_global: np.ndarray | None = None) -> list[tuple[np.ndarray, np.ndarray, list[dict]]]:
    """:func:`rotation_weights` for every skinned primitive of ``asset``, in ``asset.primitives`` order.

    ``curvatures[i]`` (n_i,) and ``weld_inverses[i]`` (n_i,) or None belong to primitive i.
    """
    rest_global = rest_global_matrices(asset) if rest_global is None else rest_global
    weld_inverses = weld_inverses or [None] * len(asset.primitives)
    out = []
    for prim, curv, weld_inv in zip(asset.primitives, curvatures, weld_inverses, strict=True):
        skin = asset.skins[prim.skin]
        out.append(rotation_weights(prim.positions, prim.faces, prim.joints, prim.weights, curv,
                                    twist_joints, rest_global, skin.joints, params,
                                    inverse_bind=skin.inverse_bind, weld_inverse=weld_inv))
    return out


def weight_change(j0: np.ndarray, w0: np.ndarray, j1: np.ndarray, w1: np.ndarray) -> np.ndarray:
    """(n,) total variation ``½ Σ_j |w1(j) − w0(j)|`` between two weight sets, over the union of joints."""
    union = np.concatenate([j0, j1], axis=1)
    # a joint listed twice in the union counts once
    first = ~np.any(np.triu(union[:, :, None] == union[:, None, :], k=1), axis=1)
    a = np.sum(np.where(j0[:, None, :] == union[:, :, None], w0[:, None, :], 0.0), axis=2)
    b = np.sum(np.where(j1[:, None, :] == union[:, :, None], w1[:, None, :], 0.0), axis=2)
    return 0.5 * np.sum(np.abs(a - b) * first, axis=1)


def single_influence(joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(n,) int64 the joint a vertex follows alone (one influence of weight exactly 1), −1 if none."""
    weights = np.asarray(weights)
    top = np.argmax(weights, axis=1)
    alone = weights[np.arange(len(weights)), top] == 1.0
    return np.where(alone, np.asarray(joints)[np.arange(len(weights)), top], -1).astype(np.int64)
