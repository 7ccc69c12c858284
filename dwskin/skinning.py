"""Skinning kernels: arrays in, float32 (frames, vertices, 3) positions (and normals) out.

Operations: ``lbs`` (glTF 2.0 §3.7.3), ``lbs_blend`` (two weight sets mixed by one factor per
frame and group of vertices: ``dw`` switches, a factor of 0 or 1, ``dw-blend`` blends), ``dqs``
(Kavan et al. 2007 with the two-phase scale split) and ``dw_twist`` (LBS of the swing, then the
twist as a rotation about the bone axis by τ(v)·θ). Which method uses which is
:mod:`dwskin.deform`'s.

Conventions: column vectors; ``joint_mats[f, j] = G_j(f) · IBM_j``, (frames, J, 4, 4)
float; ``joints`` (n, k) int index into J; weights are used as given (glTF says they sum to
1; nothing here renormalizes LBS weights).

Two implementations compute the same numbers: numba kernels (``dwskin._kernels``, float32,
SIMD across frames) when numba imports, pure numpy (float64, cast at the end) otherwise or
when the environment sets ``DWSKIN_NO_NUMBA=1``. They agree to ~1e-6 of the coordinates'
size.

Streaming to disk: every function takes ``out`` (and ``normals_out``), an array of the
result's shape and dtype float32 (an ``np.lib.format.open_memmap`` works). To bound memory,
skin a chunk of frames at a time: pass the chunk's ``joint_mats[s]`` (and ``factors[s]``,
``theta[s]`` ...) with ``out=memmap[s]`` for each ``s`` in ``frame_chunks(...)``.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from dwskin import kernel_layout
from dwskin import transforms as tf
from dwskin.errors import InputError, OutputError
from dwskin.kernel_switch import default_threads, kernel_module, one_pass_kernels

#: Largest |S − I| (entries) for which a joint counts as rigid and DQS skips phase 1.
RIGID_TOLERANCE = 1e-6
#: Default budget of ``frame_chunks``: bytes of float32 output per chunk.
CHUNK_BYTES = 256 * 1024 * 1024

def _kernels():
    """:mod:`dwskin._kernels`, imported when a kernel first runs; None when numba is off or missing."""
    return kernel_module("dwskin._kernels")


def numba_enabled() -> bool:
    """True when the numba kernels are used: numba imports and ``DWSKIN_NO_NUMBA`` is not set to 1."""
    return _kernels() is not None


def frame_chunks(n_frames: int, n_vertices: int, max_bytes: int = CHUNK_BYTES) -> list[slice]:
    """Slices of ``range(n_frames)`` whose (frames, n_vertices, 3) float32 output fits in ``max_bytes``."""
    per_frame = max(1, 12 * int(n_vertices))
    step = max(1, int(max_bytes) // per_frame)
    return [slice(s, min(s + step, n_frames)) for s in range(0, n_frames, step)]


# ---------------------------------------------------------------------------------------------
# input checks


def _as_points(a, name: str, n: int | None = None) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = "(n, 3)" if n is None else f"({n}, 3)"
        raise InputError(f"skinning: {name} must have shape {want}, got {a.shape}")
    if not _all_finite(a):
        raise InputError(f"skinning: {name} holds NaN or infinite values")
    return a


def _all_finite(a: np.ndarray) -> bool:
    """np.all(np.isfinite(a)) in one pass without a temporary: a finite sum has only finite terms.

    An infinite sum (a NaN / inf term, or an overflow of huge finite terms) is looked at closer.
    """
    if a.dtype.kind != "f":
        return True
    return bool(np.isfinite(np.sum(a))) or bool(np.all(np.isfinite(a)))


def kernel_influences(joints, weights, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, k) joints and weights as the kernels take them: (n, k padded to 4s) int32 / float32.

    Checked as every skinning function checks them, for ``n_joints`` joints. A caller that skins
    one mesh chunk after chunk converts and checks its influences once, here, and passes them
    back with ``checked_for=n_joints`` (the rig does: :class:`dwskin.rig.PrimitiveRig`); they are
    then neither copied nor checked again. Treat them as read-only.
    """
    j = np.asarray(joints)
    w = np.asarray(weights)
    n = j.shape[0] if j.ndim == 2 else -1
    # below kernel_switch.KERNEL_VERTICES numpy's passes (the same arrays) cost less than numba's
    # start-up in a command that may run no kernel (weights --no-tune)
    if not one_pass_kernels(n):
        j32, w32 = _pad4(*_as_influences(j, w, n, n_joints))
    else:
        j32, w32 = _influences32(j, w, n, n_joints)
    if j32 is j or w32 is w:
        j32, w32 = j32.copy(), w32.copy()  # the caller's arrays could change after the check: copies
    # not flagged read-only: numba types a read-only array apart and would compile every kernel again
    return j32, w32


def _kernel_form(j: np.ndarray, w: np.ndarray) -> bool:
    """(j, w) are laid out as the kernels read them: C-contiguous int32 / float32 with k a multiple of 4."""
    return (j.dtype == np.int32 and w.dtype == np.float32 and j.shape == w.shape and j.shape[1] % 4 == 0
            and j.shape[1] > 0 and j.flags.c_contiguous and w.flags.c_contiguous)


def kernel_points(points) -> np.ndarray:
    """(n, 3) points as the kernels read them: C-contiguous float32 (not copied when already so)."""
    return _f32(points)


def _influences32(joints, weights, n: int, n_joints: int, name: str = "joints",
                  checked_for: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``_pad4(*_as_influences(...))`` for the kernels, in one pass: int32 / float32 (n, k padded to 4s).

    The common case (integer joints, finite weights, out-of-range joints only with weight 0)
    is converted by ``_kernels.prepare_influences``; influences already in that form
    are only checked, and not even that when the caller says :func:`kernel_influences` checked
    them for these joints (``checked_for == n_joints``); anything else goes through
    ``_as_influences`` for its checks and messages.
    """
    j = np.asarray(joints)
    w = np.asarray(weights)
    kernels = _kernels()
    if (kernels is None or j.ndim != 2 or j.shape[0] != n or w.shape != j.shape
            or not np.issubdtype(j.dtype, np.integer) or w.dtype.kind != "f"):
        return _pad4(*_as_influences(joints, weights, n, n_joints, name))
    if _kernel_form(j, w) and (checked_for == n_joints or kernels.influences_status(j, w, n_joints) == 0):
        return j, w
    kp = max(4, -(-j.shape[1] // 4) * 4)
    j32, w32, status = kernels.prepare_influences(j, w, n_joints, kp)
    if status:
        return _pad4(*_as_influences(joints, weights, n, n_joints, name))
    return j32, w32


def _as_influences(joints, weights, n: int, n_joints: int, name: str = "joints") -> tuple[np.ndarray, np.ndarray]:
    """(n, k) joints and weights, checked; out-of-range joints with zero weight point at joint 0."""
    joints = np.asarray(joints)
    weights = np.asarray(weights, dtype=np.float64)
    if joints.ndim != 2 or joints.shape[0] != n:
        raise InputError(f"skinning: {name} must have shape ({n}, k), got {joints.shape}")
    if weights.shape != joints.shape:
        raise InputError(f"skinning: weights for {name} must have shape {joints.shape}, got {weights.shape}")
    if joints.size and not np.issubdtype(joints.dtype, np.integer):
        raise InputError(f"skinning: {name} must be integer joint indices, got {joints.dtype}")
    if (joints.dtype == np.int64 and one_pass_kernels(n) and numba_enabled() and joints.flags.c_contiguous
            and weights.flags.c_contiguous and _kernels().influences_status(joints, weights, n_joints) == 0):
        return joints, weights  # a large loader's influences: one pass of checks, no copies
    if not np.all(np.isfinite(weights)):
        raise InputError(f"skinning: weights for {name} hold NaN or infinite values")
    joints = joints.astype(np.int64)
    bad = (joints < 0) | (joints >= n_joints)
    if np.any(bad & (weights != 0)):
        v, i = np.argwhere(bad & (weights != 0))[0]
        raise InputError(f"skinning: vertex {v} uses joint {joints[v, i]}, but there are {n_joints} joints",
                         hint="JOINTS_n must index the skin's joints")
    joints = np.where(bad, 0, joints)
    return joints, weights


def _as_mats(m, name: str) -> np.ndarray:
    m = np.asarray(m, dtype=np.float64)
    if m.ndim != 4 or m.shape[2:] != (4, 4):
        raise InputError(f"skinning: {name} must have shape (frames, joints, 4, 4), got {m.shape}")
    if not _all_finite(m):
        raise InputError(f"skinning: {name} hold NaN or infinite values")
    return m


def _output(out, shape: tuple[int, ...], name: str) -> np.ndarray:
    if out is None:
        return np.empty(shape, dtype=np.float32)
    if not isinstance(out, np.ndarray) or out.dtype != np.float32 or out.shape != shape:
        got = (getattr(out, "shape", None), getattr(out, "dtype", None))
        raise OutputError(f"skinning: {name} must be a float32 array of shape {shape}, got {got}")
    if not out.flags.writeable:
        raise OutputError(f"skinning: {name} is read-only")
    return out


# ---------------------------------------------------------------------------------------------
# two weight sets on one influence list (the numpy path of lbs_blend)


def union_influences(joints_a, weights_a, joints_b, weights_b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both weight sets on one influence list: (joints (n, ka+kb), wa (n, ka+kb), wb (n, ka+kb)).

    Columns are A's influences in A's order, then B's. A B influence on a joint that A also
    lists (first such column) is moved into that A column and its own column gets zero
    weights, so ``(1 − s)·wa + s·wb`` is the per-vertex blend of the two sets and s = 0 gives
    A's weights exactly, column by column.
    """
    ja = np.asarray(joints_a, dtype=np.int64)
    jb = np.asarray(joints_b, dtype=np.int64)
    wa = np.asarray(weights_a, dtype=np.float64)
    wb_in = np.asarray(weights_b, dtype=np.float64)
    n, ka = ja.shape
    kb = jb.shape[1]
    joints = np.concatenate([ja, jb], axis=1)
    w_a = np.concatenate([wa, np.zeros((n, kb))], axis=1)
    w_b = np.concatenate([np.zeros((n, ka)), wb_in], axis=1)
    rows = np.arange(n)
    for c in range(kb):  # loop over influence columns (few), vectorised over vertices
        eq = ja == jb[:, c:c + 1]
        hit = np.any(eq, axis=1)
        col = np.argmax(eq, axis=1)
        w_b[rows[hit], col[hit]] += wb_in[hit, c]
        w_b[hit, ka + c] = 0.0
    return joints, w_a, w_b


# ---------------------------------------------------------------------------------------------
# rigid / scale split and dual quaternions


def rigid_scale_split(joint_mats) -> tuple[np.ndarray, np.ndarray]:
    """Split ``M = [A | t]`` into ``Rigid · Scale``: (rigid (..., 4, 4), scale (..., 3, 3)).

    Polar decomposition ``A = R S`` (R a rotation, S symmetric; from the SVD
    ``A = U Σ Vᵀ``: ``R = U D Vᵀ`` with D = diag(1, 1, det(U Vᵀ)), ``S = Rᵀ A``). Then
    ``Rigid = [R | t]`` and ``Scale = Rigid⁻¹ M = [S | 0]``: the scale/shear acts about the
    bind-space origin first and the whole translation stays in the rigid part, so a joint with
    no scale gives S = I and DQS reduces to plain DQS. A reflection (det A < 0) stays in S.
    """
    m = np.asarray(joint_mats, dtype=np.float64)
    a = m[..., :3, :3]
    u, _, vt = np.linalg.svd(a)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    r = u @ vt
    s = np.swapaxes(r, -1, -2) @ a
    s = 0.5 * (s + np.swapaxes(s, -1, -2))
    rigid = np.zeros(m.shape)
    rigid[..., :3, :3] = r
    rigid[..., :3, 3] = m[..., :3, 3]
    rigid[..., 3, 3] = 1.0
    return rigid, s


def dual_quaternions(rigid) -> np.ndarray:
    """(..., 8) unit dual quaternions (real x, y, z, w, dual x, y, z, w) of rigid (..., 4, 4): ``q_e = ½ (t, 0) q``."""
    rigid = np.asarray(rigid, dtype=np.float64)
    q = tf.matrix3_to_quat(rigid[..., :3, :3])
    t = np.concatenate([rigid[..., :3, 3], np.zeros(rigid.shape[:-2] + (1,))], axis=-1)
    return np.concatenate([q, 0.5 * tf.quat_multiply(t, q)], axis=-1)


def _dqs_prep(mats: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    rigid, scale = rigid_scale_split(mats)
    with_scale = bool(scale.size) and float(np.max(np.abs(scale - np.eye(3)))) > RIGID_TOLERANCE
    return dual_quaternions(rigid), scale, with_scale


def _reference_joint(joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(n,) the most-weighted joint of each vertex: its quaternion fixes the vertex's hemisphere."""
    if joints.shape[1] == 0:
        return np.zeros(joints.shape[0], dtype=np.int64)
    return joints[np.arange(joints.shape[0]), np.argmax(weights, axis=1)]


# ---------------------------------------------------------------------------------------------
# numpy implementation (float64)


def _chunk(n: int) -> int:
    return max(1, int(24e6 // max(1, 12 * 8 * n)))


def _inverse_transpose_apply(a: np.ndarray, nrm: np.ndarray) -> np.ndarray:
    """normalize(A⁻ᵀ n) for (..., 3, 3) A and (n, 3) normals, as sign(det A)·cof(A) n (no division)."""
    a0, a1, a2 = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    c0 = np.cross(a1, a2)
    cof = np.stack([c0, np.cross(a2, a0), np.cross(a0, a1)], axis=-2)
    det = np.sum(a0 * c0, axis=-1)
    r = np.einsum("...ij,...j->...i", cof, nrm) * np.where(det < 0, -1.0, 1.0)[..., None]
    return r / np.maximum(np.linalg.norm(r, axis=-1, keepdims=True), 1e-300)


def _lbs_numpy(pos, nrm, joints, w, mats):
    """Blend ``B = Σ_i w_i J_i`` (columns in order) then ``p' = B (p, 1)``; w (n, m) or (c, n, m). float64."""
    c = mats.shape[0]
    blended = np.zeros((c, pos.shape[0], 3, 4))
    for i in range(joints.shape[1]):  # influences, few; each vectorised over frames and vertices
        blended += w[..., i, None, None] * mats[:, joints[:, i], :3, :]
    p = np.einsum("fnij,nj->fni", blended[..., :3], pos) + blended[..., 3]
    n = None if nrm is None else _inverse_transpose_apply(blended[..., :3], nrm)
    return p, n


def _rotate_about_lines(p, nrm, tau, origin, direction, theta):
    """Rotate (c, n, 3) p (and nrm) about lines (c, T, 3) by tau (n, T)·theta (c, T), t in order; displacement form."""
    for t in range(tau.shape[1]):
        a = tau[None, :, t] * theta[:, t, None]
        sin_a = np.sin(a)[..., None]
        versin = (2.0 * np.sin(0.5 * a) ** 2)[..., None]  # 1 − cos a without cancellation, exactly 0 at 0
        d = direction[:, None, t, :]
        r = p - origin[:, None, t, :]
        cr = np.cross(d, r)
        p = p + (sin_a * cr + versin * np.cross(d, cr))
        if nrm is not None:
            cr = np.cross(d, nrm)
            nrm = nrm + (sin_a * cr + versin * np.cross(d, cr))
    return p, nrm


def _dqs_numpy(pos, nrm, joints, weights, ref, dq, scale, with_scale):
    c = dq.shape[0]
    qi = dq[:, joints]                      # (c, n, k, 8)
    qr = dq[:, ref]                         # (c, n, 8)
    dots = np.sum(qi[..., :4] * qr[:, :, None, :4], axis=-1)
    ws = weights[None] * np.where(dots < 0, -1.0, 1.0)
    b = np.einsum("fnk,fnkc->fnc", ws, qi)
    b = b / np.maximum(np.linalg.norm(b[..., :4], axis=-1, keepdims=True), 1e-300)
    q, e = b[..., :4], b[..., 4:]
    p = np.broadcast_to(pos, (c,) + pos.shape)
    n = None if nrm is None else np.broadcast_to(nrm, (c,) + nrm.shape)
    if with_scale:
        sb = np.einsum("nk,fnkij->fnij", weights, scale[:, joints])
        p = np.einsum("fnij,nj->fni", sb, pos)
        if nrm is not None:
            n = _inverse_transpose_apply(sb, nrm)
    qv, qw, ev, ew = q[..., :3], q[..., 3:], e[..., :3], e[..., 3:]
    trans = 2.0 * (qw * ev - ew * qv + np.cross(qv, ev))
    p = tf.quat_rotate(q, p) + trans
    n = None if n is None else tf.quat_rotate(q, n)
    return p, n


# ---------------------------------------------------------------------------------------------
# numba plumbing


def _pad4(joints: np.ndarray, *weights: np.ndarray):
    """Pad the influence columns to a multiple of 4 (joint 0, weight 0) for the kernels' groups of four."""
    k = joints.shape[1]
    kp = max(4, -(-k // 4) * 4)
    pad = ((0, 0), (0, kp - k))
    j = np.ascontiguousarray(np.pad(joints, pad), dtype=np.int32)
    return (j,) + tuple(np.ascontiguousarray(np.pad(w, pad), dtype=np.float32) for w in weights)


def _mats12(mats: np.ndarray) -> np.ndarray:
    f, j = mats.shape[:2]
    return kernel_layout.arrange_frames(mats[:, :, :3, :].reshape(f, j, 12))


def _f32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=default_threads(), thread_name_prefix="dwskin-skin")
    return _POOL


def _run(kernel, pos, nrm, out, nout, *args, tile: int | None = None):
    """Run a kernel over all vertex tiles, split over threads, into flat contiguous outputs.

    The kernels release the GIL; a few ranges per thread keep the threads busy when the
    machine is shared. A strided ``out`` is filled through a temporary.
    """
    o = out if out.flags.c_contiguous else np.empty(out.shape, np.float32)
    no = None if nout is None else (nout if nout.flags.c_contiguous else np.empty(nout.shape, np.float32))
    call = (_f32(pos), _f32(nrm) if nrm is not None else np.zeros((1, 3), np.float32)) + args + (
        o.reshape(-1), no.reshape(-1) if no is not None else np.zeros(1, np.float32))
    ntiles = -(-pos.shape[0] // (tile or kernel_layout.TILE))
    nthreads = min(default_threads(), ntiles)
    if nthreads <= 1:
        results = [kernel(0, ntiles, *call)]
    else:
        edges = np.linspace(0, ntiles, min(ntiles, 8 * nthreads) + 1).astype(int)
        futures = [_pool().submit(kernel, int(a), int(b), *call) for a, b in zip(edges[:-1], edges[1:]) if b > a]
        results = [fut.result() for fut in futures]
    if o is not out:
        np.copyto(out, o)
    if nout is not None and no is not nout:
        np.copyto(nout, no)
    return results


def _checked(positions, joints, weights, joint_mats, normals, out, normals_out, mats_name: str = "joint_mats",
             padded: bool = False, checked_for: int | None = None):
    """The inputs every kernel takes, checked, and its outputs allocated (or checked when given).

    padded: influences as the kernels take them (``_influences32``, ``checked_for`` as there),
    else int64 / float64 (n, k).
    """
    pos = _as_points(positions, "positions")
    n = pos.shape[0]
    mats = _as_mats(joint_mats, mats_name)
    if padded:
        jnt, w = _influences32(joints, weights, n, mats.shape[1], checked_for=checked_for)
    else:
        jnt, w = _as_influences(joints, weights, n, mats.shape[1])
    nrm = None if normals is None else _as_points(normals, "normals", n)
    shape = (mats.shape[0], n, 3)
    out = _output(out, shape, "out")
    nout = None if nrm is None else _output(normals_out, shape, "normals_out")
    return pos, jnt, w, mats, nrm, out, nout


def _numpy_frames(out, nout, n: int, frames: int, skin_frames) -> tuple:
    """The numpy path, a chunk of frames at a time: ``skin_frames(s)`` gives (positions, normals) of slice s."""
    step = _chunk(n)
    for start in range(0, frames, step):
        s = slice(start, start + step)
        p, nn = skin_frames(s)
        out[s] = p
        if nout is not None:
            nout[s] = nn
    return _finish(out, nout)


def _finish(out, nout):
    return out if nout is None else (out, nout)


# ---------------------------------------------------------------------------------------------
# public kernels


def lbs(positions, joints, weights, joint_mats, normals=None, out=None, normals_out=None, *,
        checked_for: int | None = None):
    """Linear blend skinning, glTF 2.0 §3.7.3: ``v' = Σ_i w_i J_i v``.

    Parameters
    ----------
    positions : (n, 3) float        rest (bind-space) positions
    joints : (n, k) int             joint indices (all JOINTS_i sets side by side)
    weights : (n, k) float          matching weights, used as given
    joint_mats : (f, J, 4, 4) float ``J_j = G_j · IBM_j`` per frame
    normals : (n, 3) float or None  skinned with the inverse transpose of the blended 3×3
                                    ``Σ_i w_i A_i`` and renormalized
    out, normals_out : (f, n, 3) float32 or None   preallocated results (a memmap works)
    checked_for : int or None       joints and weights are :func:`kernel_influences`' for this
                                    many joints: when ``joint_mats`` has as many, they are not
                                    checked again (the pass over them is once per rig, not per chunk)

    Returns
    -------
    (f, n, 3) float32 positions, or (positions, normals) when normals are given.
    """
    fast = numba_enabled()
    pos, jnt, w, mats, nrm, out, nout = _checked(positions, joints, weights, joint_mats, normals, out,
                                                 normals_out, padded=fast, checked_for=checked_for)
    n, shape = pos.shape[0], out.shape
    if shape[0] == 0 or n == 0:
        return _finish(out, nout)
    if fast:
        _lbs_kernel(pos, nrm, out, nout, jnt, w, mats)
        return _finish(out, nout)
    return _numpy_frames(out, nout, n, shape[0], lambda s: _lbs_numpy(pos, nrm, jnt, w, mats[s]))


def lbs_float64(positions, joints, weights, joint_mats, normals=None):
    """:func:`lbs` in float64, vertex by vertex (numba) or in numpy.

    For a frame or two (a rest pose): a call of the float32 kernel costs a whole block of
    frames. Shapes as :func:`lbs`; returns float64 positions, or (positions, normals).
    """
    pos, jnt, w, mats, nrm, _, _ = _checked(positions, joints, weights, joint_mats, normals, None, None)
    if numba_enabled():
        p, n = _kernels().lbs_frames_f64(np.ascontiguousarray(pos, dtype=np.float64),
                                         np.zeros((1, 3)) if nrm is None else np.ascontiguousarray(nrm, dtype=np.float64),
                                         np.ascontiguousarray(jnt, dtype=np.int64), np.ascontiguousarray(w, dtype=np.float64),
                                         np.ascontiguousarray(mats[:, :, :3, :], dtype=np.float64), nrm is not None)
    else:
        p, n = _lbs_numpy(pos, nrm, jnt, w, mats)
    return p if nrm is None else (p, n)


def _two_sets(positions, joints_a, weights_a, joints_b, weights_b, joint_mats, checked_for: int | None = None):
    """Checked positions and matrices and both weight sets, as the kernels take them when numba runs.

    With numba each set is padded to its groups of four on its own (set A's columns sit exactly
    as in ``lbs``, which keeps s = 0 bit for bit equal to it); else int64 / float64 (n, k).
    ``checked_for`` as in :func:`lbs`, for both sets.
    """
    pos = _as_points(positions, "positions")
    n = pos.shape[0]
    mats = _as_mats(joint_mats, "joint_mats")
    fast = numba_enabled()
    nj = mats.shape[1]
    if fast:
        ja, wa = _influences32(joints_a, weights_a, n, nj, "joints_a", checked_for)
        jb, wb = _influences32(joints_b, weights_b, n, nj, "joints_b", checked_for)
    else:
        ja, wa = _as_influences(joints_a, weights_a, n, nj, "joints_a")
        jb, wb = _as_influences(joints_b, weights_b, n, nj, "joints_b")
    return pos, mats, fast, ja, wa, jb, wb


def lbs_blend(positions, joints_a, weights_a, joints_b, weights_b, group, factors, joint_mats,
              normals=None, out=None, normals_out=None, *, checked_for: int | None = None):
    """LBS with two weight sets mixed by one factor per frame and group of vertices: ``dw`` and ``dw-blend``.

    At frame f vertex v is skinned with the weights ``(1 − s)·A + s·B``, ``s = factors[f, group[v]]``
    (s = 0 where ``group[v] = −1``), over the union of both sets' influences
    (``union_influences``: A's and B's joints may differ). A group is a set of twist regions
    (:func:`dwskin.rig.region_sets`), so a factor is a few numbers per frame, never (f, n).
    A switch is a factor of 0 or 1 (``dw``: the weight set its motion test chose), a blend any
    factor in [0, 1] (``dw-blend``).

    Factors all 0 or 1: frames with the same row of factors are one plain ``lbs`` pass with, per
    vertex, set A or set B (a dw clip has a handful of such patterns: bend, twist, rest per
    twist joint), so a switch costs what ``lbs`` costs and a vertex gets exactly ``lbs``'s
    arithmetic on its set (bend fidelity 0). Otherwise one pass that blends per frame (the numba
    kernel ``_kernels.lbs_blend``), s = 0 still ``lbs`` on set A bit for bit. The two agree to
    ~1e-6 where both apply.

    Parameters
    ----------
    positions : (n, 3) float
    joints_a, weights_a : (n, ka) int, (n, ka) float   set A (the original weights)
    joints_b, weights_b : (n, kb) int, (n, kb) float   set B (the rotation weights)
    group : (n,) int                                   the vertex's group, −1 for none
    factors : (f, G) float in [0, 1]                   the share of set B per frame and group (the
                                                       kernel reads it group by group: a float32
                                                       Fortran-ordered array is not copied)
    joint_mats : (f, J, 4, 4) float
    normals, out, normals_out, checked_for : as ``lbs`` (``checked_for`` for both sets)

    Returns
    -------
    (f, n, 3) float32 positions, or (positions, normals).
    """
    pos, mats, fast, ja, wa, jb, wb = _two_sets(positions, joints_a, weights_a, joints_b, weights_b, joint_mats,
                                                checked_for)
    n, f = pos.shape[0], mats.shape[0]
    group = np.asarray(group)
    factors = np.asarray(factors)
    if factors.dtype.kind != "f":
        factors = factors.astype(np.float64)
    if group.shape != (n,) or not np.issubdtype(group.dtype, np.integer):
        raise InputError(f"skinning: group must be ({n},) integers, got {group.shape} {group.dtype}")
    ng = factors.shape[1] if factors.ndim == 2 else -1
    if factors.shape != (f, ng) or (group.size and (group.min() < -1 or group.max() >= ng)):
        raise InputError(f"skinning: factors must be ({f}, G) and group in -1 .. G-1, "
                         f"got {factors.shape} and {group.min() if group.size else '-'} .. "
                         f"{group.max() if group.size else '-'}")
    if not _all_finite(factors):
        raise InputError("skinning: factors hold NaN or infinite values")
    nrm = None if normals is None else _as_points(normals, "normals", n)
    shape = (f, n, 3)
    out = _output(out, shape, "out")
    nout = None if nrm is None else _output(normals_out, shape, "normals_out")
    if f == 0 or n == 0:
        return _finish(out, nout)
    if _switches(factors):
        _lbs_switched(pos, nrm, out, nout, fast, ja, wa, jb, wb, group, factors == 1, mats)
    elif fast:
        _run(_kernels().lbs_blend, pos, nrm, out, nout, ja, wa, jb, wb, _f32(factors.T).reshape(-1),
               np.ascontiguousarray(group, dtype=np.int32), _mats12(mats), f, nrm is not None)
    else:
        ju, wua, wub = union_influences(ja, wa, jb, wb)
        padded = np.concatenate([np.zeros((f, 1)), factors], axis=1).astype(np.float32)

        def blended(s):
            sc = padded[s][:, group + 1].astype(np.float64)[..., None]
            return _lbs_numpy(pos, nrm, ju, (1.0 - sc) * wua + sc * wub, mats[s])

        _numpy_frames(out, nout, n, f, blended)
    return _finish(out, nout)


def _switches(factors: np.ndarray) -> bool:
    """Whether every factor is 0 or 1; the first frame's answer first (a blend's factors, which
    may be one per vertex, rarely all are)."""
    first = factors[:1]
    return bool(np.all((first == 0) | (first == 1))) and bool(np.all((factors == 0) | (factors == 1)))


def _lbs_switched(pos, nrm, out, nout, fast, ja, wa, jb, wb, group, on_b, mats) -> None:
    """``lbs_blend`` where every factor is 0 or 1 (``on_b`` (f, G) bool), into ``out`` / ``nout``.

    Frames are grouped by their row of ``on_b``; each pattern is one ``lbs`` pass, per vertex
    on set B where its group's factor is 1, else on set A, over each consecutive run of the
    pattern's frames (skinned in place).
    """
    f = mats.shape[0]
    if on_b.shape[1]:
        rows, pattern = np.unique(on_b, axis=0, return_inverse=True)
        pattern = np.asarray(pattern).reshape(-1)
    else:
        rows, pattern = np.zeros((1, 0), bool), np.zeros(f, np.int64)
    padded = np.concatenate([np.zeros((len(rows), 1), bool), rows], axis=1)  # column 0: no group
    width = max(ja.shape[1], jb.shape[1])
    if ja.shape[1] != jb.shape[1]:  # zero-weight padding on joint 0 adds nothing
        ja, wa, jb, wb = (np.ascontiguousarray(np.pad(a, ((0, 0), (0, width - a.shape[1]))))
                          for a in (ja, wa, jb, wb))
    for g in range(len(rows)):
        frames = np.flatnonzero(pattern == g)
        pick = padded[g][group + 1][:, None]  # (n, 1), contiguous: np.where reads it at unit stride
        j, w = np.where(pick, jb, ja), np.where(pick, wb, wa)
        for run in np.split(frames, np.flatnonzero(np.diff(frames) != 1) + 1):
            if not run.size:
                continue
            a, b = int(run[0]), int(run[-1]) + 1
            run_nout = None if nout is None else nout[a:b]
            if fast:
                _lbs_kernel(pos, nrm, out[a:b], run_nout, j, w, mats[a:b])
            else:
                lbs(pos, j, w, mats[a:b], normals=nrm, out=out[a:b], normals_out=run_nout)


def _lbs_kernel(pos, nrm, out, nout, j4, w4, mats) -> None:
    """The lbs kernel on prepared (padded) influences, into ``out`` / ``nout``."""
    f, n = mats.shape[0], pos.shape[0]
    _run(_kernels().lbs, pos, nrm, out, nout, j4, w4, _mats12(mats), np.zeros((n, 0), np.float32),
           kernel_layout.arrange_frames(np.zeros((f, 0, 7))), f, nrm is not None)


def dqs(positions, joints, weights, joint_mats, normals=None, out=None, normals_out=None):
    """Dual quaternion skinning (Kavan, Collins, Žára, O'Sullivan 2007) with the two-phase scale split.

    Each joint matrix is split ``M_i = Rigid_i · Scale_i`` (``rigid_scale_split``: polar
    decomposition ``A_i = R_i S_i``, ``Rigid_i = [R_i | t_i]``, ``Scale_i = [S_i | 0]``).

    - phase 1 (LBS of the scale/shear parts): ``v₁ = (Σ_i w_i S_i) v``; skipped when every
      joint is rigid (|S − I| ≤ RIGID_TOLERANCE), then v₁ = v;
    - phase 2 (DQS of the rigid parts): ``q̂_i`` the unit dual quaternion of Rigid_i, flipped
      to ``−q̂_i`` where its real part has a negative dot product with that of the vertex's
      most-weighted joint (hemisphere alignment, per vertex and frame);
      ``b̂ = Σ_i w_i q̂_i``, ``q̂ = b̂ / |b₀|``, ``v' = q̂ v₁ q̂*`` (rotation by q₀ plus the
      translation ``2 (w₀ e − e_w q₀ + q₀ × e)``).

    Normals: the inverse transpose of phase 1's ``Σ w_i S_i`` (renormalized), then rotated by
    the blended rotation q₀.

    Parameters and returns as ``lbs``. Known behaviour kept on purpose: two joints more than
    180° apart blend along the shorter arc, so the result flips between 179° and 181°.
    """
    pos, jnt, w, mats, nrm, out, nout = _checked(positions, joints, weights, joint_mats, normals, out,
                                                 normals_out)
    n, shape = pos.shape[0], out.shape
    if shape[0] == 0 or n == 0:
        return _finish(out, nout)
    dq, scale, with_scale = _dqs_prep(mats)
    ref = _reference_joint(jnt, w)
    if numba_enabled():
        j32, w32 = _pad4(jnt, w)
        f, nj = dq.shape[:2]
        dqb = kernel_layout.arrange_frames(dq)
        scb = kernel_layout.arrange_frames(scale.reshape(f, nj, 9)) if with_scale else np.zeros((1, 1, 9, kernel_layout.FB), np.float32)
        _run(_kernels().dqs, pos, nrm, out, nout, j32, w32, ref.astype(np.int32), dqb, scb, shape[0],
               with_scale, nrm is not None, tile=kernel_layout.TILE_DQS)
        return _finish(out, nout)
    return _numpy_frames(out, nout, n, shape[0],
                         lambda s: _dqs_numpy(pos, nrm, jnt, w, ref, dq[s], scale[s], with_scale))


def dw_twist(positions, joints, weights, swing_joint_mats, tau, axis_origin, axis_dir, theta,
             normals=None, out=None, normals_out=None):
    """SPEC §2 ``dw-twist``: LBS of the swing pose, then each joint's twist spread by τ.

    ``v₁ = Σ_i w_i J_i^swing v`` (``lbs`` with the original weights and the pose with every
    twist joint's twist removed), then for t = 0 … T−1 in order ``v ← Rot(o_t, d_t, τ_t(v)·θ_t) v``:
    a rotation by τ[v, t]·θ[f, t] radians about the world line through ``axis_origin[f, t]``
    along ``axis_dir[f, t]`` (Rodrigues). No two rotated copies of a vertex are ever blended,
    so nothing collapses at any angle. θ = 0 gives ``lbs`` bit for bit; a vertex with τ = 1
    moves by the full twist.

    Parameters
    ----------
    positions, joints, weights : as ``lbs``
    swing_joint_mats : (f, J, 4, 4) float
    tau : (n, T) float              rotation weight of vertex v on twist joint t (and its descendants)
    axis_origin : (f, T, 3) float   a point of twist joint t's bone axis at frame f (world)
    axis_dir : (f, T, 3) float      the axis direction (normalized here)
    theta : (f, T) float            twist angle, radians, right-handed about axis_dir
    normals, out, normals_out : as ``lbs``; normals are rotated the same way
    """
    pos = _as_points(positions, "positions")
    n = pos.shape[0]
    mats = _as_mats(swing_joint_mats, "swing_joint_mats")
    jnt, w = _as_influences(joints, weights, n, mats.shape[1])
    f = mats.shape[0]
    tau = np.asarray(tau, dtype=np.float64)
    if tau.ndim != 2 or tau.shape[0] != n:
        raise InputError(f"skinning: tau must have shape ({n}, T), got {tau.shape}")
    nt = tau.shape[1]
    origin = np.asarray(axis_origin, dtype=np.float64)
    direction = np.asarray(axis_dir, dtype=np.float64)
    theta = np.asarray(theta, dtype=np.float64)
    if origin.shape != (f, nt, 3) or direction.shape != (f, nt, 3) or theta.shape != (f, nt):
        raise InputError(f"skinning: axis_origin / axis_dir must be ({f}, {nt}, 3) and theta ({f}, {nt}), "
                         f"got {origin.shape}, {direction.shape}, {theta.shape}")
    for name, a in (("tau", tau), ("axis_origin", origin), ("axis_dir", direction), ("theta", theta)):
        if not np.all(np.isfinite(a)):
            raise InputError(f"skinning: {name} holds NaN or infinite values")
    length = np.linalg.norm(direction, axis=-1, keepdims=True)
    if np.any(length < 1e-12):
        raise InputError("skinning: axis_dir has a zero-length twist axis")
    direction = direction / length
    nrm = None if normals is None else _as_points(normals, "normals", n)
    shape = (f, n, 3)
    out = _output(out, shape, "out")
    nout = None if nrm is None else _output(normals_out, shape, "normals_out")
    if f == 0 or n == 0:
        return _finish(out, nout)
    if numba_enabled():
        j32, w32 = _pad4(jnt, w)
        twist = kernel_layout.arrange_frames(np.concatenate([origin, direction, theta[..., None]], axis=-1))
        _run(_kernels().lbs, pos, nrm, out, nout, j32, w32, _mats12(mats), _f32(tau), twist, f, nrm is not None)
        return _finish(out, nout)

    def twisted(s):
        p, nn = _lbs_numpy(pos, nrm, jnt, w, mats[s])
        return _rotate_about_lines(p, nn, tau, origin[s], direction[s], theta[s])

    return _numpy_frames(out, nout, n, f, twisted)
