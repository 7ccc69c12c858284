"""Deformation metrics over skinned frames (SPEC §4): collapse, volume, pop, bend fidelity.

Frames are ``(f, n, 3)`` float arrays of one mesh's positions, rest is ``(n, 3)``; lengths in
the asset's units. Every function is a plain function of arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dwskin.kernel_switch import kernel_module, kernel_threads


def _kernels():
    """:mod:`dwskin.metrics._kernels` (fused kernels; the numpy below computes the same numbers),
    imported when one first runs; None when numba is off or missing."""
    return kernel_module("dwskin.metrics._kernels")


def _fast() -> bool:
    """The numba kernels run unless ``DWSKIN_NO_NUMBA=1`` (the same switch as the skinning kernels)."""
    return _kernels() is not None

#: number of slabs the limb polyline is cut into for the collapse ratio
COLLAPSE_SLABS = 64
#: a slab needs at least this many vertices to count (fewer give a noisy mean)
MIN_SLAB_VERTICES = 3
#: a vertex nearer the child segment by less than this share of the limb's length stays on the parent's
SEGMENT_TIE = 1e-6


@dataclass
class LimbSlabs:
    """Vertices of one limb assigned to slabs along its rest polyline.

    vertices : (s,) int64     vertex indices taking part
    segment : (s,) int64      0 = parent bone (p → c), 1 = child bone (c → cc)
    slab : (s,) int64         slab index of each vertex
    slab_centre : (S,) float  signed arc-length position of each slab centre from the joint c
    rest_radius : (s,) float  distance from the rest bone line of its segment
    fixed_count, fixed_sum : (S,) or None   vertices counted at their rest radius in every
                              frame, not listed above (:func:`with_fixed_radii`)

    :func:`limb_slabs` lists the vertices ordered by (segment, slab).
    """

    vertices: np.ndarray
    segment: np.ndarray
    slab: np.ndarray
    slab_centre: np.ndarray
    rest_radius: np.ndarray
    fixed_count: np.ndarray | None = None
    fixed_sum: np.ndarray | None = None


def with_fixed_radii(limb: LimbSlabs, fixed: np.ndarray) -> LimbSlabs:
    """The same slabs with the vertices ``fixed`` (s,) bool taken out and counted once, at rest.

    A vertex that moves rigidly with the bone its radius is measured from keeps its rest
    radius in every frame, so its slab's sum gets that constant (``fixed_sum``, and its count
    ``fixed_count``, both (S,)) instead of a per-frame evaluation.
    """
    fixed = np.asarray(fixed, dtype=bool)
    n_slabs = limb.slab_centre.shape[0]
    count = np.bincount(limb.slab[fixed], minlength=n_slabs)
    total = np.bincount(limb.slab[fixed], weights=limb.rest_radius[fixed], minlength=n_slabs)
    if limb.fixed_count is not None:
        count, total = count + limb.fixed_count, total + limb.fixed_sum
    keep = ~fixed
    return LimbSlabs(limb.vertices[keep], limb.segment[keep], limb.slab[keep], limb.slab_centre,
                     limb.rest_radius[keep], count, total)


def point_line_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points (..., n, 3) from the infinite line through a, b (..., 3): ``|(x−a) × d̂|``."""
    d = b - a
    d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-30)
    return np.linalg.norm(np.cross(points - a[..., None, :], d[..., None, :]), axis=-1)


def limb_slabs(rest: np.ndarray, chain: np.ndarray, mask: np.ndarray,
               slabs: int = COLLAPSE_SLABS) -> LimbSlabs:
    """Cut the limb into slabs perpendicular to its bones, the joint at a slab centre.

    Parameters
    ----------
    rest : (n, 3) float   rest positions
    chain : (3, 3) float  rest positions of the parent joint p, the twist joint c and the end cc
                          (the child's child, or the region's end)
    mask : (n,) bool      vertices of the limb (influenced by p, c or c's descendants)
    slabs : int           slab count over the polyline p → c → cc

    Each vertex takes the segment it is nearer to (its projection clamped to the segment; by
    less than ``SEGMENT_TIE`` of the limb's length counts as a tie, which stays on the parent's)
    and the arc-length coordinate ``u`` of that projection measured from c (negative towards p).
    """
    rest = np.asarray(rest, dtype=np.float64)
    p, c, cc = np.asarray(chain, dtype=np.float64)
    idx = np.flatnonzero(mask)
    l0 = np.linalg.norm(c - p)
    l1 = np.linalg.norm(cc - c)
    # the joint ring is about equally near both segments: within this it stays on the parent's,
    # so rounding in the rest positions (float32 files) cannot move it from one bone to the other
    tie = SEGMENT_TIE * (l0 + l1)
    if _fast():
        seg, u, radius = _kernels().limb_coordinates(rest, idx, p, c, cc, tie)
    else:
        x = rest[idx]
        d0 = (c - p) / max(l0, 1e-30)
        d1 = (cc - c) / max(l1, 1e-30)
        xp, xc = x - p, x - c
        a0, a1 = xp @ d0, xc @ d1
        t0 = np.clip(a0, 0.0, l0)
        t1 = np.clip(a1, 0.0, l1)
        # distances to the clamped projections
        r0 = xp - t0[:, None] * d0
        r1 = xc - t1[:, None] * d1
        seg = (np.sqrt(np.einsum("ij,ij->i", r1, r1)) < np.sqrt(np.einsum("ij,ij->i", r0, r0)) - tie).astype(np.int64)
        u = np.where(seg == 0, t0 - l0, t1)
        # distance from the infinite line of its segment: |x − a|² − ((x − a)·d)²
        q0, q1 = np.einsum("ij,ij->i", xp, xp), np.einsum("ij,ij->i", xc, xc)
        radius = np.sqrt(np.maximum(np.where(seg == 0, q0 - a0 * a0, q1 - a1 * a1), 0.0))
    width = (l0 + l1) / slabs
    # slab k covers [(k - 0.5) w, (k + 0.5) w) from c: the joint ring sits in the middle of slab 0
    k = np.floor(u / width + 0.5).astype(np.int64)
    k_min = int(np.floor(-l0 / width + 0.5))
    slab = k - k_min
    count = int(np.floor(l1 / width + 0.5)) - k_min + 1
    centres = (np.arange(count) + k_min) * width
    # ordered by (segment, slab), the runs the collapse kernel reduces (a small key: radix sort)
    key = seg * count + slab
    order = np.argsort(key.astype(np.int32 if count * 2 >= 2**15 else np.int16), kind="stable")
    return LimbSlabs(idx[order], seg[order], slab[order], centres, radius[order])


def collapse_ratio(frames: np.ndarray, chain_frames: np.ndarray, limb: LimbSlabs) -> tuple[np.ndarray, np.ndarray]:
    """Collapse ratio per frame (SPEC §4): min over slabs of mean radius in the frame / at rest.

    Parameters
    ----------
    frames : (f, n, 3) float        skinned positions
    chain_frames : (f, 3, 3) float  posed p, c, cc per frame (the bone lines the radii are measured from)
    limb : LimbSlabs                from :func:`limb_slabs` on the rest mesh

    Returns
    -------
    ratio : (f,) float    1.0 = no loss; LBS at a 180° twist of a 0.5/0.5 ring gives about 0
    where : (f,) float    signed arc-length position (from the joint c) of the minimum slab
    """
    chain_frames = np.asarray(chain_frames, dtype=np.float64)
    n_slabs = limb.slab_centre.shape[0]
    count = np.bincount(limb.slab, minlength=n_slabs)
    rest_sum = np.bincount(limb.slab, weights=limb.rest_radius, minlength=n_slabs)
    fixed = np.zeros(n_slabs) if limb.fixed_sum is None else limb.fixed_sum
    if limb.fixed_count is not None:
        count, rest_sum = count + limb.fixed_count, rest_sum + fixed
    valid = (count >= MIN_SLAB_VERTICES) & (rest_sum > 0)
    f = len(frames)
    if not len(limb.vertices):
        sums = np.zeros((f, n_slabs))
    elif _fast():
        key = limb.segment * n_slabs + limb.slab
        order = slice(None) if np.all(key[1:] >= key[:-1]) else np.argsort(key, kind="stable")
        key, vertices = key[order], limb.vertices[order]
        start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        sums = _kernels().slab_radius_sums(np.ascontiguousarray(frames, dtype=np.float32), vertices,
                                                  np.r_[start, len(key)], key[start] % n_slabs, key[start] // n_slabs,
                                                  np.ascontiguousarray(chain_frames), n_slabs)
    else:
        x = np.asarray(frames, dtype=np.float64)[:, limb.vertices]
        r0 = point_line_distance(x, chain_frames[:, 0], chain_frames[:, 1])
        r1 = point_line_distance(x, chain_frames[:, 1], chain_frames[:, 2])
        r = np.where(limb.segment[None, :] == 0, r0, r1)
        # one bincount over (frame, slab) pairs: no loop over frames
        flat = (np.arange(f)[:, None] * n_slabs + limb.slab[None, :]).ravel()
        sums = np.bincount(flat, weights=r.ravel(), minlength=f * n_slabs).reshape(f, n_slabs)
    sums = sums + fixed[None, :]
    ratio = np.where(valid[None, :], sums / np.where(valid, rest_sum, 1.0)[None, :], np.inf)
    if not np.any(valid):
        return np.ones(f), np.zeros(f)
    k = np.argmin(ratio, axis=1)
    return ratio[np.arange(f), k], limb.slab_centre[k]


def enclosed_volume(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Signed enclosed volume ``Σ v0 · (v1 × v2) / 6`` (divergence theorem) of (..., n, 3) meshes."""
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = (v[..., faces[:, i], :] for i in range(3))
    return np.sum(np.einsum("...i,...i->...", a, np.cross(b, c)), axis=-1) / 6.0


def enclosed_volume_frames(frames: np.ndarray, faces: np.ndarray, vertex_of: np.ndarray | None = None) -> np.ndarray:
    """(f,) :func:`enclosed_volume` of each frame of ``frames[:, vertex_of]`` (f, n, 3).

    ``vertex_of`` (u,) picks the welded mesh's vertices (``weld.first_copies``) when ``faces`` index
    the welded mesh; callers that run it per chunk pass faces already mapped, as int32.
    """
    faces = np.asarray(faces)
    if vertex_of is not None:
        faces = np.asarray(vertex_of)[faces]
    if _fast():
        return _kernels().enclosed_volume_frames(np.ascontiguousarray(frames, dtype=np.float32),
                                                        np.ascontiguousarray(faces, dtype=np.int32))
    return enclosed_volume(np.asarray(frames, dtype=np.float64), faces)


@dataclass
class RigidSplit:
    """A mesh's faces split for :func:`split_volume`: groups moving with one joint, and the rest.

    joints : (g,) int64        the joint (index into the joint matrices) of each rigid group
    constant : (g,) float64    ``Σ a · (b × c)`` of the group's faces at rest
    normal_sum : (g, 3) float64  ``Σ (a × b + b × c + c × a)`` of the group's faces at rest
    faces : (m', 3) int32      the faces that are not rigid, evaluated per frame
    lbs : LbsVolume or None    those faces' cubic form under the file's weights (``lbs``), when built
    """

    joints: np.ndarray
    constant: np.ndarray
    normal_sum: np.ndarray
    faces: np.ndarray
    lbs: LbsVolume | None = None


@dataclass
class LbsVolume:
    """``Σ a · (b × c)`` over faces skinned by LBS, as a cubic form in the joint matrices.

    With ``p = Σ_i w_i M_i x̂`` (x̂ = (x, y, z, 1), M_i the 3×4 [A|t]) for every corner,
    ``a · (b × c) = Σ_{i,j,l} w_ai w_bj w_cl Σ_{α,β,γ} x̂_aα x̂_bβ x̂_cγ det(M_i[:, α], M_j[:, β],
    M_l[:, γ])``. Summed over the faces first, the per-frame cost is per joint triple, not per face.

    triples : (t, 3) int64      the joint triples (i, j, l) that occur
    tensors : (t, 4, 4, 4) float64  ``Σ_faces w_ai w_bj w_cl x̂_a ⊗ x̂_b ⊗ x̂_c`` of each triple
    """

    triples: np.ndarray
    tensors: np.ndarray


#: the cubic form is used when it has fewer joint triples than this share of the faces (a
#: triple costs about as much per frame as this many faces)
LBS_FORM_FACES_PER_TRIPLE = 20
#: joints of a skin above which the form is not built (its triple table has J³ entries)
LBS_FORM_MAX_JOINTS = 128


def lbs_volume_form(positions: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                    faces: np.ndarray) -> LbsVolume | None:
    """The :class:`LbsVolume` of ``faces`` for the weights (n, k); None when evaluating the faces
    per frame is as cheap (many joint triples for few faces) or numba is off."""
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if not _fast() or len(faces) == 0:
        return None
    joints = np.ascontiguousarray(joints, dtype=np.int64)
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    n_joints = int(joints.max(initial=0)) + 1
    if n_joints > LBS_FORM_MAX_JOINTS:
        return None
    index, count = _kernels().lbs_triple_index(joints, weights, faces, n_joints)
    if count * LBS_FORM_FACES_PER_TRIPLE > len(faces):
        return None
    # summed in one part per thread the kernel runs on (the parts' sum is in that order)
    tensors = _kernels().lbs_cubic_tensors(np.ascontiguousarray(positions, dtype=np.float64), joints,
                                           weights, faces, index, n_joints, count, kernel_threads())
    keys = np.flatnonzero(index >= 0)
    keys = keys[np.argsort(index[keys])]  # in the order the tensors were numbered
    triples = np.stack([keys // (n_joints * n_joints), keys // n_joints % n_joints, keys % n_joints], 1)
    return LbsVolume(triples.astype(np.int64), tensors)


def lbs_volume(form: LbsVolume, joint_mats: np.ndarray) -> np.ndarray:
    """(f,) ``Σ a · (b × c)`` of the form's faces for joint matrices (f, J, 4, 4) (six times the volume)."""
    m = np.ascontiguousarray(np.asarray(joint_mats, dtype=np.float64)[:, :, :3, :])
    return _kernels().lbs_cubic_volume(form.tensors, form.triples, m)


def rigid_faces(rest: np.ndarray, faces: np.ndarray, single_joint: np.ndarray) -> RigidSplit:
    """Group the faces whose three corners move with the same single joint.

    ``single_joint`` (n,) int: the joint a vertex follows alone (one influence of weight 1 in every
    weight set a method may use), −1 otherwise. Such a vertex moves by exactly that joint's matrix
    under every method here (lbs, dw, dw-blend, dqs, dw-twist), so its faces' share of the volume
    has a closed form per frame (:func:`split_volume`).
    """
    rest = np.asarray(rest, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    single_joint = np.asarray(single_joint, dtype=np.int64)
    if _fast() and len(faces):
        n_joints = int(single_joint.max(initial=-1)) + 1
        constant, normal, count, rigid = _kernels().rigid_face_sums(rest, faces, single_joint, n_joints)
        groups = np.flatnonzero(count)
        return RigidSplit(groups.astype(np.int64), constant[groups], normal[groups].reshape(-1, 3),
                          np.ascontiguousarray(faces[~rigid], dtype=np.int32))
    j = single_joint[faces]
    rigid = (j[:, 0] >= 0) & (j[:, 0] == j[:, 1]) & (j[:, 0] == j[:, 2])
    a, b, c = (rest[faces[rigid, i]] for i in range(3))
    triple = np.einsum("ij,ij->i", a, np.cross(b, c))
    normal = np.cross(a, b) + np.cross(b, c) + np.cross(c, a)
    groups, which = np.unique(j[rigid, 0], return_inverse=True)
    constant = np.bincount(which, weights=triple, minlength=len(groups))
    normal_sum = np.stack([np.bincount(which, weights=normal[:, i], minlength=len(groups)) for i in range(3)], 1)
    return RigidSplit(groups.astype(np.int64), constant, normal_sum.reshape(-1, 3),
                      np.ascontiguousarray(faces[~rigid], dtype=np.int32))


def split_volume(split: RigidSplit, frames: np.ndarray | None, joint_mats: np.ndarray,
                 lbs: LbsVolume | None = None) -> np.ndarray:
    """(f,) enclosed volume: the rigid groups in closed form, plus the other faces evaluated
    (or their LBS cubic form: ``lbs``, else the one the split carries).

    For a face moved by the affine ``x ↦ A x + t``, ``(Aa + t) · ((Ab + t) × (Ac + t)) =
    det(A) a · (b × c) + t · cof(A) (a × b + b × c + c × a)`` with ``cof(A) = det(A) A⁻ᵀ``, so a
    group costs one matrix per frame however many faces it has.

    frames : (f, n, 3) float   the skinned positions the other faces index (not read, may be
                               None, with a cubic form)
    joint_mats : (f, J, 4, 4)  the joint matrices of those frames
    lbs : LbsVolume or None    the cubic form of the other faces under the weights these frames
                               were skinned with (``dw``: one per weight-set pattern)
    """
    m = np.asarray(joint_mats, dtype=np.float64)
    m, m_all = m[:, split.joints], m
    a3, t = m[..., :3, :3], m[..., :3, 3]
    col = [a3[..., :, k] for k in range(3)]
    # the cofactor matrix's columns are cross products of A's columns (no inverse: A may be singular)
    cof = np.stack([np.cross(col[1], col[2]), np.cross(col[2], col[0]), np.cross(col[0], col[1])], axis=-1)
    det = np.einsum("...i,...i->...", col[0], cof[..., :, 0])
    rigid = det @ split.constant + np.einsum("fgi,fgij,gj->f", t, cof, split.normal_sum)
    form = split.lbs if lbs is None else lbs
    if form is not None:
        rest = lbs_volume(form, m_all)
    else:
        rest = enclosed_volume_frames(frames, split.faces) * 6.0 if len(split.faces) else 0.0
    return (rigid + rest) / 6.0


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


def frame_steps(frames: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """(f,) largest per-vertex displacement from the previous frame.

    ``previous`` (n, 3) is the frame before ``frames[0]`` (a chunked caller's last frame);
    without it frame 0's step is 0.
    """
    if previous is None:
        previous = np.asarray(frames[0], dtype=np.float64)
    if _fast():
        frames = np.ascontiguousarray(frames, dtype=np.float32)
        return _kernels().largest_steps_of(frames, np.ascontiguousarray(previous, dtype=np.float32),
                                                  np.arange(frames.shape[1]))
    seq = np.concatenate([np.asarray(previous, dtype=np.float64)[None], np.asarray(frames, dtype=np.float64)])
    return np.linalg.norm(np.diff(seq, axis=0), axis=-1).max(axis=-1)


@dataclass
class RigidPoints:
    """A mesh's vertices split for :func:`split_steps`: those moving with one joint, grouped, and the rest.

    joints : (g,) int64        the joint (index into the joint matrices) of each group
    start : (g + 1,) int64     group i is ``points[start[i]:start[i + 1]]``
    points : (3, m) float32    bind-space x, y, z of the grouped vertices
    others : (q,) int64        the vertices that are not in a group, read per frame
    """

    joints: np.ndarray
    start: np.ndarray
    points: np.ndarray
    others: np.ndarray


def rigid_points(positions: np.ndarray, single_joint: np.ndarray) -> RigidPoints:
    """Group the vertices that move with one joint alone (``single_joint`` (n,) ≥ 0, as :func:`rigid_faces`)."""
    single_joint = np.asarray(single_joint, dtype=np.int64)
    moving = np.flatnonzero(single_joint >= 0)
    order = moving[np.argsort(single_joint[moving], kind="stable")]
    joints, first = np.unique(single_joint[order], return_index=True)
    points = np.ascontiguousarray(np.asarray(positions, dtype=np.float32)[order].T)
    return RigidPoints(joints.astype(np.int64), np.r_[first, len(order)].astype(np.int64), points,
                       np.flatnonzero(single_joint < 0))


def split_steps(split: RigidPoints, frames: np.ndarray, previous: np.ndarray | None,
                joint_mats: np.ndarray) -> np.ndarray:
    """(f,) :func:`frame_steps`, the grouped vertices in closed form: ``|(M_j(k) − M_j(k−1)) x|``.

    A vertex moved by joint j alone is at ``M_j(k) x`` in frame k (x in bind space), so its
    step needs the matrices only, not the skinned positions: the frames are read for the
    other vertices alone.

    frames : (f, n, 3) float   skinned positions (read at ``split.others``)
    previous : (n, 3) or None  the frame before ``frames[0]`` (None: frame 0's step is 0)
    joint_mats : (f + 1, J, 4, 4)  the joint matrices of the frame before and of ``frames``
                               (without a frame before, ``joint_mats[0]`` repeats frame 0's)
    """
    m = np.asarray(joint_mats, dtype=np.float64)
    delta = (m[1:, :, :3, :] - m[:-1, :, :3, :]).reshape(m.shape[0] - 1, m.shape[1], 12)
    if previous is None:
        previous = frames[0]
    f = len(frames)
    if _fast():
        rigid = (_kernels().rigid_steps(split.points[0], split.points[1], split.points[2], split.start,
                                               split.joints, np.ascontiguousarray(delta, dtype=np.float32))
                 if len(split.joints) else np.zeros(f))
        rest = (_kernels().largest_steps_of(np.ascontiguousarray(frames, dtype=np.float32),
                                                   np.ascontiguousarray(previous, dtype=np.float32), split.others)
                if len(split.others) else np.zeros(f))
        return np.maximum(rigid, rest)
    out = np.zeros(f)
    for g, j in enumerate(split.joints):
        x = split.points[:, split.start[g]:split.start[g + 1]].astype(np.float64)
        d = delta[:, j].reshape(f, 3, 4)
        out = np.maximum(out, np.linalg.norm(d[:, :, :3] @ x + d[:, :, 3:], axis=1).max(axis=1, initial=0.0))
    if len(split.others):
        out = np.maximum(out, frame_steps(np.asarray(frames)[:, split.others], np.asarray(previous)[split.others]))
    return out


def pop(steps: np.ndarray) -> tuple[float, np.ndarray]:
    """Pop (SPEC §4): the largest per-vertex step between consecutive frames over the mean step.

    ``steps`` is (f,) from :func:`frame_steps`; returns (max ratio, per-frame ratios (f,)). A smooth
    clip gives values near 1–2; a visible jump (a weight switch) stands far above.
    """
    steps = np.asarray(steps, dtype=np.float64)
    moving = steps[1:]
    mean = float(moving.mean()) if moving.size else 0.0
    if mean <= 0:
        return 0.0, np.zeros_like(steps)
    ratios = steps / mean
    return float(ratios.max()), ratios


def largest_differences(a: np.ndarray, b: np.ndarray, frames: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(len(frames),) per frame k of ``frames`` the largest distance ``|a[k, v] − b[k, v]|`` over
    ``vertices``, for positions a, b (f, n, 3) (the bend-fidelity distance, frame by frame)."""
    frames = np.asarray(frames, dtype=np.int64)
    vertices = np.asarray(vertices, dtype=np.int64)
    if not len(frames) or not len(vertices):
        return np.zeros(len(frames))
    if _fast():
        return _kernels().largest_differences(np.ascontiguousarray(a, dtype=np.float32),
                                                     np.ascontiguousarray(b, dtype=np.float32), frames, vertices)
    d = np.asarray(a)[frames][:, vertices].astype(np.float64) - np.asarray(b)[frames][:, vertices]
    return np.linalg.norm(d, axis=-1).max(axis=1)
