"""numba kernels behind dwskin.skinning: float32 arrays in, float32 (frames, vertices, 3) out.

Importing this module needs numba; dwskin.skinning falls back to numpy when it cannot.

Layout (why it is fast):

- Per-joint per-frame data is pre-arranged by ``arrange_frames`` as ``(blocks, J, R, FB)``
  float32: frames last, in blocks of ``FB``. Every inner loop runs over the frames of one
  block with unit stride, so LLVM vectorises it (SIMD across frames), and one block of the
  joints' matrices stays in L1 while a tile of vertices is skinned. A block computes ``nl``
  lanes, its frames rounded up to 32 (``_lanes``): a large mesh's chunk holds fewer than FB.
- Vertices are processed in tiles of ``TILE`` (512 for the LBS kernels: longer contiguous
  output runs per frame; ``TILE_DQS`` = 256 for dqs). A tile's result is
  built in a ``(3 * TILE, FB)`` buffer and written to ``out[f, v, :]`` with 8×8 in-register
  transposes (``_transpose8``, LLVM shuffles), so the output is written in contiguous runs.
  Plain stores, not non-temporal ones: the runs are too short for write-combining.
- The buffers are allocated with ``np.empty`` inside the kernel. LLVM cannot tell that they
  do not overlap the input arrays, so the LBS rows are read with ``_ld`` (alias scope
  "inputs") and written with ``_st`` (declared not to alias it): no runtime overlap checks.
- The [A|t] rows are read with ``_ld`` at flat offsets (joint base + constant row offset):
  numba's 3-D indexing multiplies by runtime strides, which costs one spilled pointer per
  matrix entry in the LBS loop.
- Influences are taken four at a time (callers pad k to a multiple of 4 with zero weights)
  and summed in registers.
- Every kernel is serial over a range of tiles ``[t0, t1)`` and releases the GIL; the caller
  runs ranges on threads (cheaper to compile than ``parallel=True``).

Fast-math flags leave out ``reassoc``: sums are evaluated in the order written, so the LBS
expression shared by ``lbs`` (also ``dw_twist`` at θ = 0) and ``lbs_blend`` (at s = 0:
blended weights equal A's exactly, or two LBS sums mixed as 1·p_A + 0·p_B) gives the same bits.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from dwskin.kernel_layout import FB, TILE, TILE_DQS  # noqa: F401 - compiled into the loops as constants
from dwskin.kernel_switch import listen_for_compiles

listen_for_compiles()  # one line on stderr if a kernel misses the cache and compiles

_JROW = 12 * FB  # floats per joint in one block of [A|t] rows
_FLAGS = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"}
_JIT = dict(nogil=True, fastmath=_FLAGS, cache=True, error_model="numpy", boundscheck=False)

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_HALF = np.float32(0.5)
_TINY = np.float32(1e-30)
_PI = np.float32(math.pi)
_INV_PI = np.float32(1.0 / math.pi)


@nb.njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def prepare_influences(joints, weights, n_joints, kp):
    """(n, k) joints and weights -> (n, kp) int32 joints, float32 weights (kp ≥ k, zero-padded) and a status.

    One pass, strict IEEE (no fast-math: the finiteness test must stay). A joint outside
    [0, n_joints) with zero weight becomes joint 0; status 0 when all is well, 1 when such a
    joint has a nonzero weight or a weight is NaN / infinite (the caller then reports it).
    """
    n, k = joints.shape
    j32 = np.zeros((n, kp), np.int32)
    w32 = np.zeros((n, kp), np.float32)
    status = 0
    for v in range(n):
        for i in range(k):
            j = joints[v, i]
            w = weights[v, i]
            if not math.isfinite(w):
                status = 1
            if j < 0 or j >= n_joints:
                if w != 0:
                    status = 1
                j = 0
            j32[v, i] = j
            w32[v, i] = w
    return j32, w32, status


@nb.njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def influences_status(joints, weights, n_joints):
    """:func:`prepare_influences`'s status of influences already in its output form (int32 /
    float32, padded), without the copy: 0 when usable as they are, 1 when a weight is NaN or
    infinite or a weighted joint lies outside [0, n_joints), 2 when only an unweighted joint
    does (the conversion then points it at joint 0)."""
    n, k = joints.shape
    status = 0
    for v in range(n):
        for i in range(k):
            j = joints[v, i]
            w = weights[v, i]
            if not math.isfinite(w):
                return 1
            if j < 0 or j >= n_joints:
                if w != 0:
                    return 1
                status = 2
    return status


def _mask(*m):
    return ir.Constant(ir.VectorType(ir.IntType(32), 8), list(m))


@intrinsic
def _transpose8(typingctx, src, s0, ss, dst, d0, ds):
    """dst[d0 + i*ds + j] = src[s0 + j*ss + i] for i, j < 8 (flat float32 arrays): an 8×8 transpose in ymm registers."""
    sig = types.void(src, s0, ss, dst, d0, ds)

    def codegen(context, builder, signature, args):
        src_v, s0_v, ss_v, dst_v, d0_v, ds_v = args
        ints = [context.cast(builder, args[i], signature.args[i], types.intp) for i in (1, 2, 4, 5)]
        s0_v, ss_v, d0_v, ds_v = ints
        sarr = context.make_array(signature.args[0])(context, builder, src_v)
        darr = context.make_array(signature.args[3])(context, builder, dst_v)
        vpty = ir.VectorType(ir.FloatType(), 8).as_pointer()
        i64 = ir.IntType(64)
        rows = []
        for i in range(8):
            idx = builder.add(s0_v, builder.mul(ss_v, ir.Constant(i64, i)))
            rows.append(builder.load(builder.bitcast(builder.gep(sarr.data, [idx]), vpty), align=4))
        sh = builder.shuffle_vector
        lo, hi = _mask(0, 8, 1, 9, 4, 12, 5, 13), _mask(2, 10, 3, 11, 6, 14, 7, 15)
        t = []
        for i in range(0, 8, 2):
            t += [sh(rows[i], rows[i + 1], lo), sh(rows[i], rows[i + 1], hi)]
        a, b = _mask(0, 1, 8, 9, 4, 5, 12, 13), _mask(2, 3, 10, 11, 6, 7, 14, 15)
        u = [sh(t[0], t[2], a), sh(t[0], t[2], b), sh(t[1], t[3], a), sh(t[1], t[3], b),
             sh(t[4], t[6], a), sh(t[4], t[6], b), sh(t[5], t[7], a), sh(t[5], t[7], b)]
        lo4, hi4 = _mask(0, 1, 2, 3, 8, 9, 10, 11), _mask(4, 5, 6, 7, 12, 13, 14, 15)
        cols = [sh(u[0], u[4], lo4), sh(u[1], u[5], lo4), sh(u[2], u[6], lo4), sh(u[3], u[7], lo4),
                sh(u[0], u[4], hi4), sh(u[1], u[5], hi4), sh(u[2], u[6], hi4), sh(u[3], u[7], hi4)]
        for i in range(8):
            idx = builder.add(d0_v, builder.mul(ds_v, ir.Constant(i64, i)))
            builder.store(cols[i], builder.bitcast(builder.gep(darr.data, [idx]), vpty), align=4)
        return context.get_dummy_value()

    return sig, codegen


def _scope_md(module):
    """(scope list, domain) metadata: the kernels' per-frame input rows (``_ld``) vs their buffers (``_st``)."""
    domain = module.add_metadata([ir.MetaDataString(module, "dwskin.kernels")])
    scope = module.add_metadata([ir.MetaDataString(module, "dwskin.inputs"), domain])
    return module.add_metadata([scope])


@intrinsic
def _ld(typingctx, arr, idx):
    """arr.flat[idx] for a C-contiguous float32 array, unchecked: no wraparound select, so
    ``_ld(a, o + f)`` with loop-invariant o is an affine address LLVM vectorises over f. The
    load is in the kernels' "inputs" alias scope, which ``_st`` stores are declared not to touch."""
    sig = arr.dtype(arr, idx)

    def codegen(context, builder, signature, args):
        a = context.make_array(signature.args[0])(context, builder, args[0])
        i = context.cast(builder, args[1], signature.args[1], types.intp)
        ld = builder.load(builder.gep(a.data, [i]))
        ld.set_metadata("alias.scope", _scope_md(builder.module))
        return ld

    return sig, codegen


@intrinsic
def _st(typingctx, arr, idx, val):
    """arr.flat[idx] = val, unchecked, declared not to alias any ``_ld`` load (buffers the kernel
    allocates itself): LLVM then vectorises without runtime overlap checks."""
    sig = types.void(arr, idx, val)

    def codegen(context, builder, signature, args):
        a = context.make_array(signature.args[0])(context, builder, args[0])
        i = context.cast(builder, args[1], signature.args[1], types.intp)
        v = context.cast(builder, args[2], signature.args[2], signature.args[0].dtype)
        st = builder.store(v, builder.gep(a.data, [i]))
        st.set_metadata("noalias", _scope_md(builder.module))
        return context.get_dummy_value()

    return sig, codegen


@nb.njit(inline="always", **_JIT)
def _transpose(src, s0, ss, dst, d0, ds, nrows, ncols):
    """dst[d0 + c*ds + r] = src[s0 + r*ss + c] for r < nrows, c < ncols: 8×8 blocks, scalar edges."""
    r8 = nrows - nrows % 8
    c8 = ncols - ncols % 8
    for cb in range(0, c8, 8):
        for rb in range(0, r8, 8):
            _transpose8(src, s0 + rb * ss + cb, ss, dst, d0 + cb * ds + rb, ds)
    for c in range(ncols):
        lo = r8 if c < c8 else 0
        for r in range(lo, nrows):
            dst[d0 + c * ds + r] = src[s0 + r * ss + c]


@nb.njit(inline="always", **_JIT)
def _store_tile(buf, out, n, v0, nv, f0, nf):
    """out (F*n*3 flat)[f0+f, v0+vi, c] = buf (3*tile*FB flat)[3*vi + c, f]."""
    _transpose(buf, 0, FB, out, f0 * 3 * n + 3 * v0, 3 * n, 3 * nv, nf)



@nb.njit(inline="always", **_JIT)
def _lanes(nf):
    """Frame lanes a block computes: its nf frames rounded up to 32 (FB = 64: 32 or 64).

    A chunk of a large mesh holds fewer than FB frames (its last block, or its only one): the
    lanes past its frames would be computed from the zero padding and thrown away. Each lane
    is computed on its own (no sums across frames), so computing fewer changes no bits of the
    ones computed. Why 32, not 8: LLVM vectorises a loop of runtime length 8 lanes wide and
    interleaved up to 4 times, and leaves a remainder under 32 to scalar code (measured: 24
    lanes cost about what 48 vectorised lanes do).
    """
    return min(FB, (nf + 31) // 32 * 32)


@nb.njit(inline="always", **_JIT)
def _row(mf, o, wx, wy, wz, w, f):
    """Row of [A|t] at flat offset o (row start), frame f, dotted with (wx, wy, wz, w)."""
    return _ld(mf, o + f) * wx + _ld(mf, o + FB + f) * wy + _ld(mf, o + 2 * FB + f) * wz + _ld(mf, o + 3 * FB + f) * w


@nb.njit(inline="always", **_JIT)
def _lbs_rows(buf, r, mf, mb, jr, wr, x, y, z, nl):
    """buf[(r+c)*FB + f] = sum_i w_i J_i (x, y, z, 1), c < 3, buf flat (rows*FB,).

    mf: the flat mats, this block at mf[mb:] as (J, 12, FB) rows of [A|t].

    k = len(jr) a multiple of 4. Four influences at a time, their joints and weights hoisted
    out of the frame loop by hand. The matrices are indexed flat with the compile-time row
    length: numba's 3-D indexing multiplies by runtime strides, so LLVM keeps one pointer per
    entry (48, spilled); flat, each joint needs one base register and constant displacements.
    """
    for i0 in range(0, jr.shape[0], 4):
        if i0 > 0 and wr[i0] == _F0 and wr[i0 + 1] == _F0 and wr[i0 + 2] == _F0 and wr[i0 + 3] == _F0:
            continue  # padding: adds nothing
        o0 = mb + jr[i0] * _JROW
        o1 = mb + jr[i0 + 1] * _JROW
        o2 = mb + jr[i0 + 2] * _JROW
        o3 = mb + jr[i0 + 3] * _JROW
        w0 = wr[i0]
        w1 = wr[i0 + 1]
        w2 = wr[i0 + 2]
        w3 = wr[i0 + 3]
        x0, y0, z0 = w0 * x, w0 * y, w0 * z
        x1, y1, z1 = w1 * x, w1 * y, w1 * z
        x2, y2, z2 = w2 * x, w2 * y, w2 * z
        x3, y3, z3 = w3 * x, w3 * y, w3 * z
        if i0 == 0 and w2 == _F0 and w3 == _F0:
            # one or two influences (most vertices of a character): the zero terms of the full
            # sum below add exactly 0, so leaving them out gives the same bits at half the work
            if w1 == _F0:
                for f in range(nl):
                    for c in range(3):
                        _st(buf, (r + c) * FB + f, _row(mf, o0 + 4 * FB * c, x0, y0, z0, w0, f))
            else:
                for f in range(nl):
                    for c in range(3):
                        q = 4 * FB * c
                        _st(buf, (r + c) * FB + f,
                            _row(mf, o0 + q, x0, y0, z0, w0, f) + _row(mf, o1 + q, x1, y1, z1, w1, f))
        elif i0 == 0:
            for f in range(nl):
                for c in range(3):
                    q = 4 * FB * c
                    p = (((_row(mf, o0 + q, x0, y0, z0, w0, f) + _row(mf, o1 + q, x1, y1, z1, w1, f))
                          + _row(mf, o2 + q, x2, y2, z2, w2, f)) + _row(mf, o3 + q, x3, y3, z3, w3, f))
                    _st(buf, (r + c) * FB + f, p)
        else:
            for f in range(nl):
                for c in range(3):
                    q = 4 * FB * c
                    _st(buf, (r + c) * FB + f, buf[(r + c) * FB + f] + (
                        ((_row(mf, o0 + q, x0, y0, z0, w0, f) + _row(mf, o1 + q, x1, y1, z1, w1, f))
                         + _row(mf, o2 + q, x2, y2, z2, w2, f)) + _row(mf, o3 + q, x3, y3, z3, w3, f)))


@nb.njit(inline="always", **_JIT)
def _lbs_rows_mixed(buf, r, mf, mb, jr, wa, wb, s2, vi, x, y, z, nl):
    """_lbs_rows with the per-frame weights w_i = (1 − s) wa_i + s wb_i, s = s2[vi, f], on one joint list jr.

    Per frame the weights are blended, then the very expression of ``_lbs_rows`` is
    evaluated, so s = 0 gives lbs's bits on set A (and s = 1 on set B): one LBS instead of two.
    """
    for i0 in range(0, jr.shape[0], 4):
        if i0 > 0 and (wa[i0] == _F0 and wa[i0 + 1] == _F0 and wa[i0 + 2] == _F0 and wa[i0 + 3] == _F0
                       and wb[i0] == _F0 and wb[i0 + 1] == _F0 and wb[i0 + 2] == _F0 and wb[i0 + 3] == _F0):
            continue
        o0 = mb + jr[i0] * _JROW
        o1 = mb + jr[i0 + 1] * _JROW
        o2 = mb + jr[i0 + 2] * _JROW
        o3 = mb + jr[i0 + 3] * _JROW
        a0 = wa[i0]
        a1 = wa[i0 + 1]
        a2 = wa[i0 + 2]
        a3 = wa[i0 + 3]
        b0 = wb[i0]
        b1 = wb[i0 + 1]
        b2 = wb[i0 + 2]
        b3 = wb[i0 + 3]
        for f in range(nl):
            s = s2[vi, f]
            t = _F1 - s
            w0 = t * a0 + s * b0
            w1 = t * a1 + s * b1
            w2 = t * a2 + s * b2
            w3 = t * a3 + s * b3
            x0, y0, z0 = w0 * x, w0 * y, w0 * z
            x1, y1, z1 = w1 * x, w1 * y, w1 * z
            x2, y2, z2 = w2 * x, w2 * y, w2 * z
            x3, y3, z3 = w3 * x, w3 * y, w3 * z
            for c in range(3):
                q = 4 * FB * c
                p = (((_row(mf, o0 + q, x0, y0, z0, w0, f) + _row(mf, o1 + q, x1, y1, z1, w1, f))
                      + _row(mf, o2 + q, x2, y2, z2, w2, f)) + _row(mf, o3 + q, x3, y3, z3, w3, f))
                if i0 > 0:
                    p = buf[r + c, f] + p
                buf[r + c, f] = p


@nb.njit(inline="always", **_JIT)
def _set_relation(ja, wa, jb, wb, v):
    """0: vertex v has the same joints and weights in sets A and B; 1: same joints, other weights; 2: other joints."""
    if ja.shape[1] != jb.shape[1]:
        return 2
    rel = 0
    for i in range(ja.shape[1]):
        if ja[v, i] != jb[v, i]:
            return 2
        if wa[v, i] != wb[v, i]:
            rel = 1
    return rel


@nb.njit(inline="always", **_JIT)
def _blend3(a, m, jr, wr, row_step, nl):
    """a[3c+d, f] = sum_i w_i m[j_i, row_step*c + d, f]: the blended 3×3 (row_step 4 for [A|t] rows, 3 for 3×3 rows)."""
    for rr in range(9):
        for f in range(nl):
            a[rr, f] = _F0
    for i in range(jr.shape[0]):
        w = wr[i]
        if w == _F0:
            continue
        j = jr[i]
        for c in range(3):
            for d in range(3):
                src = row_step * c + d
                for f in range(nl):
                    a[3 * c + d, f] += w * m[j, src, f]


@nb.njit(inline="always", **_JIT)
def _dq_blend(b, q, jr, wr, jref, nl):
    """b[0:8, f] = sum_i ±w_i q̂_i[f], the sign making q_i's real part point into the hemisphere of q_ref's.

    q (J, 8, FB) one block of unit dual quaternions; four influences at a time, in registers.
    """
    for i0 in range(0, jr.shape[0], 4):
        if i0 > 0 and wr[i0] == _F0 and wr[i0 + 1] == _F0 and wr[i0 + 2] == _F0 and wr[i0 + 3] == _F0:
            continue
        j0 = jr[i0]
        j1 = jr[i0 + 1]
        j2 = jr[i0 + 2]
        j3 = jr[i0 + 3]
        w0 = wr[i0]
        w1 = wr[i0 + 1]
        w2 = wr[i0 + 2]
        w3 = wr[i0 + 3]
        for f in range(nl):
            rx = q[jref, 0, f]
            ry = q[jref, 1, f]
            rz = q[jref, 2, f]
            rw = q[jref, 3, f]
            s0 = -w0 if q[j0, 0, f] * rx + q[j0, 1, f] * ry + q[j0, 2, f] * rz + q[j0, 3, f] * rw < _F0 else w0
            s1 = -w1 if q[j1, 0, f] * rx + q[j1, 1, f] * ry + q[j1, 2, f] * rz + q[j1, 3, f] * rw < _F0 else w1
            s2 = -w2 if q[j2, 0, f] * rx + q[j2, 1, f] * ry + q[j2, 2, f] * rz + q[j2, 3, f] * rw < _F0 else w2
            s3 = -w3 if q[j3, 0, f] * rx + q[j3, 1, f] * ry + q[j3, 2, f] * rz + q[j3, 3, f] * rw < _F0 else w3
            # written out: a loop over the 8 components here keeps LLVM from vectorising over f well
            a0 = ((s0 * q[j0, 0, f] + s1 * q[j1, 0, f]) + s2 * q[j2, 0, f]) + s3 * q[j3, 0, f]
            a1 = ((s0 * q[j0, 1, f] + s1 * q[j1, 1, f]) + s2 * q[j2, 1, f]) + s3 * q[j3, 1, f]
            a2 = ((s0 * q[j0, 2, f] + s1 * q[j1, 2, f]) + s2 * q[j2, 2, f]) + s3 * q[j3, 2, f]
            a3 = ((s0 * q[j0, 3, f] + s1 * q[j1, 3, f]) + s2 * q[j2, 3, f]) + s3 * q[j3, 3, f]
            a4 = ((s0 * q[j0, 4, f] + s1 * q[j1, 4, f]) + s2 * q[j2, 4, f]) + s3 * q[j3, 4, f]
            a5 = ((s0 * q[j0, 5, f] + s1 * q[j1, 5, f]) + s2 * q[j2, 5, f]) + s3 * q[j3, 5, f]
            a6 = ((s0 * q[j0, 6, f] + s1 * q[j1, 6, f]) + s2 * q[j2, 6, f]) + s3 * q[j3, 6, f]
            a7 = ((s0 * q[j0, 7, f] + s1 * q[j1, 7, f]) + s2 * q[j2, 7, f]) + s3 * q[j3, 7, f]
            if i0 > 0:
                b[0, f] += a0
                b[1, f] += a1
                b[2, f] += a2
                b[3, f] += a3
                b[4, f] += a4
                b[5, f] += a5
                b[6, f] += a6
                b[7, f] += a7
            else:
                b[0, f] = a0
                b[1, f] = a1
                b[2, f] = a2
                b[3, f] = a3
                b[4, f] = a4
                b[5, f] = a5
                b[6, f] = a6
                b[7, f] = a7


@nb.njit(inline="always", **_JIT)
def _cofactor_normals(a, nx, ny, nz, nbuf, r, nl):
    """nbuf[r:r+3, f] = normalize(sign(det A) cof(A) n) = normalize(A⁻ᵀ n) for the 3×3 A = a[0:9, f] (row-major)."""
    for f in range(nl):
        a0 = a[0, f]
        a1 = a[1, f]
        a2 = a[2, f]
        a3 = a[3, f]
        a4 = a[4, f]
        a5 = a[5, f]
        a6 = a[6, f]
        a7 = a[7, f]
        a8 = a[8, f]
        c0 = a4 * a8 - a5 * a7
        c1 = a5 * a6 - a3 * a8
        c2 = a3 * a7 - a4 * a6
        rx = c0 * nx + c1 * ny + c2 * nz
        ry = (a2 * a7 - a1 * a8) * nx + (a0 * a8 - a2 * a6) * ny + (a1 * a6 - a0 * a7) * nz
        rz = (a1 * a5 - a2 * a4) * nx + (a2 * a3 - a0 * a5) * ny + (a0 * a4 - a1 * a3) * nz
        s = _F1 / math.sqrt(max(rx * rx + ry * ry + rz * rz, _TINY))
        s = -s if a0 * c0 + a1 * c1 + a2 * c2 < _F0 else s
        nbuf[r, f] = rx * s
        nbuf[r + 1, f] = ry * s
        nbuf[r + 2, f] = rz * s


@nb.njit(inline="always", **_JIT)
def _rotate_rows(buf, r, sa, va, dx, dy, dz, ox, oy, oz, f):
    """buf[r:r+3, f] += sin a (d × q) + (1 − cos a) d × (d × q), q = buf − o: Rodrigues in displacement form."""
    rx = buf[r, f] - ox
    ry = buf[r + 1, f] - oy
    rz = buf[r + 2, f] - oz
    cx = dy * rz - dz * ry
    cy = dz * rx - dx * rz
    cz = dx * ry - dy * rx
    buf[r, f] += sa * cx + va * (dy * cz - dz * cy)
    buf[r + 1, f] += sa * cy + va * (dz * cx - dx * cz)
    buf[r + 2, f] += sa * cz + va * (dx * cy - dy * cx)


@nb.njit(inline="always", **_JIT)
def _sin_versin(a):
    """(sin a, 1 − cos a) for float32 a, as 2 s c and 2 s² with s, c the sine and cosine of a/2.

    a/2 is reduced to [−π/2, π/2] by a multiple of π (which flips both s and c, leaving 2sc and
    2s² unchanged); Taylor series to degree 11 / 12 are good to ~1e-7 there. Exactly (0, 0) at
    a = 0, so a zero angle moves nothing.
    """
    h = _HALF * a
    h = h - _PI * np.floor(h * _INV_PI + _HALF)  # np.floor stays float32 (math.floor would go through int64)
    h2 = h * h
    s = h * (_F1 + h2 * (np.float32(-1.0 / 6) + h2 * (np.float32(1.0 / 120) + h2 * (
        np.float32(-1.0 / 5040) + h2 * (np.float32(1.0 / 362880) + h2 * np.float32(-1.0 / 39916800))))))
    c = _F1 + h2 * (np.float32(-0.5) + h2 * (np.float32(1.0 / 24) + h2 * (np.float32(-1.0 / 720) + h2 * (
        np.float32(1.0 / 40320) + h2 * (np.float32(-1.0 / 3628800) + h2 * np.float32(1.0 / 479001600))))))
    return _F2 * s * c, _F2 * s * s



@nb.njit(**_JIT)
def lbs(t0, t1, pos, nrm, joints, weights, mats, tau, twist, nframes, with_normals, out, out_n):
    """LBS ``v' = sum_i w_i J_i v`` for vertex tiles [t0, t1), then (dw-twist) the twists.

    pos (n, 3), nrm (n, 3) or dummy, joints (n, k) int32 and weights (n, k) with k a multiple
    of 4, mats = arrange_frames((F, J, 12) rows of [A|t]), tau (n, T) float32 (T = 0 for plain
    LBS), twist = arrange_frames((F, T, 7)) rows (ox, oy, oz, dx, dy, dz, θ) with unit d,
    out / out_n flat (F*n*3,) float32. Twist t = 0..T−1 in order rotates the vertex about the
    line (o, d) by τ[v, t]·θ[f, t]; a zero angle moves nothing, bit for bit.
    """
    n = pos.shape[0]
    b2 = np.empty((3 * TILE, FB), np.float32)
    n2 = np.empty((3 * TILE, FB), np.float32)
    a = np.empty((9, FB), np.float32)
    buf = b2.reshape(-1)
    nbuf = n2.reshape(-1)
    mf = mats.reshape(-1)
    for t in range(t0, t1):
        v0 = t * TILE
        nv = min(n, v0 + TILE) - v0
        for blk in range(mats.shape[0]):
            m = mats[blk]
            mb = blk * mats.shape[1] * _JROW
            tw = twist[blk]
            f0 = blk * FB
            nf = min(FB, nframes - f0)
            nl = _lanes(nf)
            for vi in range(nv):
                v = v0 + vi
                r = 3 * vi
                _lbs_rows(buf, r, mf, mb, joints[v], weights[v], pos[v, 0], pos[v, 1], pos[v, 2], nl)
                if with_normals:
                    _blend3(a, m, joints[v], weights[v], 4, nl)
                    _cofactor_normals(a, nrm[v, 0], nrm[v, 1], nrm[v, 2], n2, r, nl)
                for ti in range(tau.shape[1]):
                    tv = tau[v, ti]
                    if tv == _F0:
                        continue
                    for f in range(nl):
                        sa, va = _sin_versin(tv * tw[ti, 6, f])
                        _rotate_rows(b2, r, sa, va, tw[ti, 3, f], tw[ti, 4, f], tw[ti, 5, f],
                                     tw[ti, 0, f], tw[ti, 1, f], tw[ti, 2, f], f)
                        if with_normals:
                            _rotate_rows(n2, r, sa, va, tw[ti, 3, f], tw[ti, 4, f], tw[ti, 5, f], _F0, _F0, _F0, f)
            _store_tile(buf, out, n, v0, nv, f0, nf)
            if with_normals:
                _store_tile(nbuf, out_n, n, v0, nv, f0, nf)


@nb.njit(**_JIT)
def lbs_blend(t0, t1, pos, nrm, ja, wa, jb, wb, factors, group, mats, nframes, with_normals, out, out_n):
    """LBS with per-frame weights (1 − s) A + s B, tiles [t0, t1); ja/wa (n, ka), jb/wb (n, kb), k multiples of 4.

    Per vertex (``_set_relation``), each path keeping s = 0 bit for bit equal to ``lbs`` on A:

    - sets equal: plain LBS on A (s is not read);
    - same joints, other weights: the weights are blended per frame, ``(1 − s) wa + s wb``, then
      one LBS (``_lbs_rows_mixed``);
    - other joints: by linearity in the weights, ``Σ_i ((1 − s) wa_i + s wb_i) J_i v =
      (1 − s) p_A + s p_B``, both sums computed as ``lbs`` does.

    Normals blend the two 3×3 sums, ``(1 − s) Σ wa A + s Σ wb A``, before the inverse transpose.

    factors: flat (G*F,) float32, group by group, and ``group`` (n,) int32 the vertex's group (−1:
    none, s = 0): ``s[f, v] = factors[group[v] * F + f]``. A group's frames are contiguous, so
    they are copied at unit stride (vectorised) into a (TILE, FB) buffer and the inner loops
    still run over frames; the (F, n) array of s is never built or read. The caller checks the
    factors.
    """
    n = pos.shape[0]
    b2 = np.empty((3 * TILE, FB), np.float32)
    n2 = np.empty((3 * TILE, FB), np.float32)
    s2 = np.empty((TILE, FB), np.float32)
    pb = np.empty((3, FB), np.float32)
    varies = np.empty(TILE, np.int64)
    a = np.empty((9, FB), np.float32)
    ab = np.empty((9, FB), np.float32)
    buf = b2.reshape(-1)
    nbuf = n2.reshape(-1)
    mf = mats.reshape(-1)
    for vi in range(TILE):
        for f in range(FB):
            s2[vi, f] = _F0  # frames / vertices past the ends stay 0
    for t in range(t0, t1):
        v0 = t * TILE
        nv = min(n, v0 + TILE) - v0
        tile_varies = False
        for vi in range(nv):
            varies[vi] = _set_relation(ja, wa, jb, wb, v0 + vi)
            tile_varies = tile_varies or varies[vi] != 0
        for blk in range(mats.shape[0]):
            m = mats[blk]
            mb = blk * mats.shape[1] * _JROW
            f0 = blk * FB
            nf = min(FB, nframes - f0)
            nl = _lanes(nf)
            if tile_varies:  # a tile whose vertices' sets all agree never reads s
                for vi in range(nv):
                    if varies[vi] == 0:
                        continue  # s is not read for it
                    g = group[v0 + vi]
                    if g >= 0:
                        o = g * nframes + f0
                        for f in range(nf):
                            s2[vi, f] = _ld(factors, o + f)
                    else:
                        for f in range(nf):
                            s2[vi, f] = _F0
            if not with_normals:
                # plain LBS for the vertices whose sets agree, in a loop of their own (the
                # branches of the general loop below cost ~1.4× on them), then the others
                for vi in range(nv):
                    if varies[vi] == 0:
                        v = v0 + vi
                        _lbs_rows(buf, 3 * vi, mf, mb, ja[v], wa[v], pos[v, 0], pos[v, 1], pos[v, 2], nl)
            for vi in range(nv):
                if not with_normals and varies[vi] == 0:
                    continue
                v = v0 + vi
                r = 3 * vi
                if varies[vi] == 1:
                    _lbs_rows_mixed(b2, r, mf, mb, ja[v], wa[v], wb[v], s2, vi, pos[v, 0], pos[v, 1], pos[v, 2], nl)
                else:
                    _lbs_rows(buf, r, mf, mb, ja[v], wa[v], pos[v, 0], pos[v, 1], pos[v, 2], nl)
                if with_normals:
                    _blend3(a, m, ja[v], wa[v], 4, nl)
                if varies[vi] == 2:
                    _lbs_rows(pb.reshape(-1), 0, mf, mb, jb[v], wb[v], pos[v, 0], pos[v, 1], pos[v, 2], nl)
                    for f in range(nl):
                        s = s2[vi, f]
                        b2[r, f] = (_F1 - s) * b2[r, f] + s * pb[0, f]
                        b2[r + 1, f] = (_F1 - s) * b2[r + 1, f] + s * pb[1, f]
                        b2[r + 2, f] = (_F1 - s) * b2[r + 2, f] + s * pb[2, f]
                if varies[vi] != 0 and with_normals:
                        _blend3(ab, m, jb[v], wb[v], 4, nl)
                        for rr in range(9):
                            for f in range(nl):
                                s = s2[vi, f]
                                a[rr, f] = (_F1 - s) * a[rr, f] + s * ab[rr, f]
                if with_normals:
                    _cofactor_normals(a, nrm[v, 0], nrm[v, 1], nrm[v, 2], n2, r, nl)
            _store_tile(buf, out, n, v0, nv, f0, nf)
            if with_normals:
                _store_tile(nbuf, out_n, n, v0, nv, f0, nf)


@nb.njit(**_JIT)
def dqs(t0, t1, pos, nrm, joints, weights, ref, dq, scale, nframes, with_scale, with_normals, out, out_n):
    """Dual quaternion skinning with the two-phase scale split, tiles [t0, t1).

    dq = arrange_frames((F, J, 8)): unit dual quaternion of each joint's rigid part, real
    (x, y, z, w) then dual (x, y, z, w). scale = arrange_frames((F, J, 9)): the row-major
    S_i of phase 1 (read only when with_scale). ref (n,) int32: the joint whose quaternion
    sets the vertex's hemisphere.
    """
    n = pos.shape[0]
    b2 = np.empty((3 * TILE_DQS, FB), np.float32)
    n2 = np.empty((3 * TILE_DQS, FB), np.float32)
    b = np.empty((8, FB), np.float32)
    a = np.empty((9, FB), np.float32)
    p1 = np.empty((3, FB), np.float32)
    n1 = np.empty((3, FB), np.float32)
    buf = b2.reshape(-1)
    nbuf = n2.reshape(-1)
    for t in range(t0, t1):
        v0 = t * TILE_DQS
        nv = min(n, v0 + TILE_DQS) - v0
        for blk in range(dq.shape[0]):
            q = dq[blk]
            f0 = blk * FB
            nf = min(FB, nframes - f0)
            nl = _lanes(nf)
            for vi in range(nv):
                v = v0 + vi
                r = 3 * vi
                jr = joints[v]
                wr = weights[v]
                if with_scale:
                    # phase 1: p1 = (sum_i w_i S_i) p, normals by its inverse transpose
                    _blend3(a, scale[blk], jr, wr, 3, nl)
                    for c in range(3):
                        for f in range(nl):
                            p1[c, f] = a[3 * c, f] * pos[v, 0] + a[3 * c + 1, f] * pos[v, 1] + a[3 * c + 2, f] * pos[v, 2]
                    if with_normals:
                        _cofactor_normals(a, nrm[v, 0], nrm[v, 1], nrm[v, 2], n1, 0, nl)
                else:
                    for c in range(3):
                        for f in range(nl):
                            p1[c, f] = pos[v, c]
                            n1[c, f] = nrm[v, c] if with_normals else _F0
                _dq_blend(b, q, jr, wr, ref[v], nl)
                for f in range(nl):
                    s = _F1 / math.sqrt(max(b[0, f] * b[0, f] + b[1, f] * b[1, f] + b[2, f] * b[2, f] + b[3, f] * b[3, f], _TINY))
                    qx = b[0, f] * s
                    qy = b[1, f] * s
                    qz = b[2, f] * s
                    qw = b[3, f] * s
                    ex = b[4, f] * s
                    ey = b[5, f] * s
                    ez = b[6, f] * s
                    ew = b[7, f] * s
                    px = p1[0, f]
                    py = p1[1, f]
                    pz = p1[2, f]
                    # p' = p + 2 q×(q×p + w p) + 2 (w e − e_w q + q×e)
                    cx = qy * pz - qz * py + qw * px
                    cy = qz * px - qx * pz + qw * py
                    cz = qx * py - qy * px + qw * pz
                    b2[r, f] = px + _F2 * ((qy * cz - qz * cy) + (qw * ex - ew * qx + (qy * ez - qz * ey)))
                    b2[r + 1, f] = py + _F2 * ((qz * cx - qx * cz) + (qw * ey - ew * qy + (qz * ex - qx * ez)))
                    b2[r + 2, f] = pz + _F2 * ((qx * cy - qy * cx) + (qw * ez - ew * qz + (qx * ey - qy * ex)))
                    if not with_normals:
                        continue
                    nx = n1[0, f]
                    ny = n1[1, f]
                    nz = n1[2, f]
                    cx = qy * nz - qz * ny + qw * nx
                    cy = qz * nx - qx * nz + qw * ny
                    cz = qx * ny - qy * nx + qw * nz
                    n2[r, f] = nx + _F2 * (qy * cz - qz * cy)
                    n2[r + 1, f] = ny + _F2 * (qz * cx - qx * cz)
                    n2[r + 2, f] = nz + _F2 * (qx * cy - qy * cx)
            _store_tile(buf, out, n, v0, nv, f0, nf)
            if with_normals:
                _store_tile(nbuf, out_n, n, v0, nv, f0, nf)


@nb.njit(nogil=True, cache=True, error_model="numpy", boundscheck=False, parallel=True)
def lbs_frames_f64(pos, nrm, joints, weights, mats, with_normals):
    """LBS of a few frames in float64, vertex by vertex: ``lbs_float64``'s path under numba.

    pos, nrm (n, 3) float64, joints (n, k) int64, weights (n, k) float64, mats (F, J, 3, 4)
    float64. Positions, and normals by the blended 3×3's inverse transpose (sign(det)·cof,
    renormalised): (F, n, 3) float64 each (normals zero unless with_normals).
    """
    n, k = joints.shape
    nf = mats.shape[0]
    out = np.zeros((nf, n, 3))
    out_n = np.zeros((nf, n, 3) if with_normals else (0, n, 3))
    for f in range(nf):
        m = mats[f]
        for v in nb.prange(n):
            # the blended [A|t] in twelve scalars, written out: a (3, 4) array per vertex would be
            # allocated inside the parallel loop
            b00 = b01 = b02 = b03 = b10 = b11 = b12 = b13 = b20 = b21 = b22 = b23 = 0.0
            for i in range(k):
                w = weights[v, i]
                if w != 0.0:
                    j = joints[v, i]
                    b00 += w * m[j, 0, 0]
                    b01 += w * m[j, 0, 1]
                    b02 += w * m[j, 0, 2]
                    b03 += w * m[j, 0, 3]
                    b10 += w * m[j, 1, 0]
                    b11 += w * m[j, 1, 1]
                    b12 += w * m[j, 1, 2]
                    b13 += w * m[j, 1, 3]
                    b20 += w * m[j, 2, 0]
                    b21 += w * m[j, 2, 1]
                    b22 += w * m[j, 2, 2]
                    b23 += w * m[j, 2, 3]
            x, y, z = pos[v, 0], pos[v, 1], pos[v, 2]
            out[f, v, 0] = b00 * x + b01 * y + b02 * z + b03
            out[f, v, 1] = b10 * x + b11 * y + b12 * z + b13
            out[f, v, 2] = b20 * x + b21 * y + b22 * z + b23
            if with_normals:
                c0 = b11 * b22 - b12 * b21
                c1 = b12 * b20 - b10 * b22
                c2 = b10 * b21 - b11 * b20
                nx, ny, nz = nrm[v, 0], nrm[v, 1], nrm[v, 2]
                rx = c0 * nx + c1 * ny + c2 * nz
                ry = (b02 * b21 - b01 * b22) * nx + (b00 * b22 - b02 * b20) * ny + (b01 * b20 - b00 * b21) * nz
                rz = (b01 * b12 - b02 * b11) * nx + (b02 * b10 - b00 * b12) * ny + (b00 * b11 - b01 * b10) * nz
                s = 1.0 / math.sqrt(max(rx * rx + ry * ry + rz * rz, 1e-300))
                if b00 * c0 + b01 * c1 + b02 * c2 < 0:
                    s = -s
                out_n[f, v, 0] = rx * s
                out_n[f, v, 1] = ry * s
                out_n[f, v, 2] = rz * s
    return out, out_n


@nb.njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def checked_influences(joints, weights, n_joints):
    """The loader's influence checks and normalisation in one pass (strict IEEE).

    joints (n, k) integers, weights (n, k) float64 → (n, k) int64 joints with unused slots
    past the skin set to 0, weights divided by their row sum ``((w0 + w1) + w2) + …``, and a
    status: 0 when every weight is finite and ≥ 0, every row sums above 0 and no weighted
    joint lies outside [0, n_joints); else 1 (the caller's numpy checks then say which).
    """
    n, k = joints.shape
    out_j = np.empty((n, k), np.int64)
    out_w = np.empty((n, k), np.float64)
    for v in range(n):
        total = 0.0
        for i in range(k):
            w = weights[v, i]
            if not (w >= 0.0 and w < np.inf):  # NaN, negative or infinite
                return out_j, out_w, 1
            total += w
        if not total > 0.0:
            return out_j, out_w, 1
        for i in range(k):
            j = np.int64(joints[v, i])
            if j < 0 or j >= n_joints:
                if weights[v, i] > 0.0:
                    return out_j, out_w, 1
                j = 0
            out_j[v, i] = j
            out_w[v, i] = weights[v, i] / total
    return out_j, out_w, 0
