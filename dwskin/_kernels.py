"""numba kernels behind dwskin.skinning: float32 arrays in, float32 (frames, vertices, 3) out.

Importing this module needs numba; dwskin.skinning falls back to numpy when it cannot.

Layout (why it is fast):

- Per-joint per-frame data is pre-arranged by ``arrange_frames`` as ``(blocks, J, R, FB)``
  float32: frames last, in blocks of the compile-time constant ``FB``. Every inner loop runs
  over the ``FB`` frames of one block with unit stride and a constant trip count, so LLVM
  vectorises it (SIMD across frames) with few runtime alias checks, and one block of every
  joint's matrices stays in L1 while a tile of vertices is skinned.
- Vertices are processed in tiles of ``TILE`` (in parallel, ``prange``). A tile's result is
  built in a ``(3 * TILE, FB)`` buffer and written to ``out[f, v, :]`` with 8×8 in-register
  transposes (``_transpose8``, LLVM shuffles), so the output is written in contiguous runs.
- Influences are taken four at a time (callers pad k to a multiple of 4 with zero weights)
  and summed in registers.

Fast-math flags leave out ``reassoc``: sums are evaluated in the order written, so the LBS
expression shared by ``lbs``, ``lbs_switched`` (at s = 0) and ``dw_twist`` (at θ = 0) gives
the same bits in all three.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

TILE = 256
FB = 128
_FLAGS = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"}
_JIT = dict(nogil=True, fastmath=_FLAGS, cache=True, error_model="numpy", boundscheck=False)

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_HALF = np.float32(0.5)
_TINY = np.float32(1e-30)
_PI = np.float32(math.pi)
_INV_PI = np.float32(1.0 / math.pi)


def arrange_frames(data: np.ndarray) -> np.ndarray:
    """(F, J, R) per-frame per-joint rows -> (ceil(F / FB), J, R, FB) float32, zero-padded frames."""
    nframes, njoints, nrows = data.shape
    nblocks = max(1, -(-nframes // FB))
    padded = np.zeros((nblocks * FB, njoints, nrows), dtype=np.float32)
    padded[:nframes] = data
    return np.ascontiguousarray(padded.reshape(nblocks, FB, njoints, nrows).transpose(0, 2, 3, 1))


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
    """out (F*n*3 flat)[f0+f, v0+vi, c] = buf (3*TILE*FB flat)[3*vi + c, f]."""
    _transpose(buf, 0, FB, out, f0 * 3 * n + 3 * v0, 3 * n, 3 * nv, nf)


@nb.njit(inline="always", **_JIT)
def _lbs_group(buf, r, m, jr, wr, i0, x, y, z, first):
    """buf[r:r+3, :] (=, or += unless first) sum over i0..i0+3 of w_i J_i (x, y, z, 1); m (J, 12, FB) one frame block."""
    j0 = jr[i0]
    j1 = jr[i0 + 1]
    j2 = jr[i0 + 2]
    j3 = jr[i0 + 3]
    w0 = wr[i0]
    w1 = wr[i0 + 1]
    w2 = wr[i0 + 2]
    w3 = wr[i0 + 3]
    x0 = w0 * x
    y0 = w0 * y
    z0 = w0 * z
    x1 = w1 * x
    y1 = w1 * y
    z1 = w1 * z
    x2 = w2 * x
    y2 = w2 * y
    z2 = w2 * z
    x3 = w3 * x
    y3 = w3 * y
    z3 = w3 * z
    for f in range(FB):
        px = ((m[j0, 0, f] * x0 + m[j0, 1, f] * y0 + m[j0, 2, f] * z0 + m[j0, 3, f] * w0)
              + (m[j1, 0, f] * x1 + m[j1, 1, f] * y1 + m[j1, 2, f] * z1 + m[j1, 3, f] * w1)
              + (m[j2, 0, f] * x2 + m[j2, 1, f] * y2 + m[j2, 2, f] * z2 + m[j2, 3, f] * w2)
              + (m[j3, 0, f] * x3 + m[j3, 1, f] * y3 + m[j3, 2, f] * z3 + m[j3, 3, f] * w3))
        py = ((m[j0, 4, f] * x0 + m[j0, 5, f] * y0 + m[j0, 6, f] * z0 + m[j0, 7, f] * w0)
              + (m[j1, 4, f] * x1 + m[j1, 5, f] * y1 + m[j1, 6, f] * z1 + m[j1, 7, f] * w1)
              + (m[j2, 4, f] * x2 + m[j2, 5, f] * y2 + m[j2, 6, f] * z2 + m[j2, 7, f] * w2)
              + (m[j3, 4, f] * x3 + m[j3, 5, f] * y3 + m[j3, 6, f] * z3 + m[j3, 7, f] * w3))
        pz = ((m[j0, 8, f] * x0 + m[j0, 9, f] * y0 + m[j0, 10, f] * z0 + m[j0, 11, f] * w0)
              + (m[j1, 8, f] * x1 + m[j1, 9, f] * y1 + m[j1, 10, f] * z1 + m[j1, 11, f] * w1)
              + (m[j2, 8, f] * x2 + m[j2, 9, f] * y2 + m[j2, 10, f] * z2 + m[j2, 11, f] * w2)
              + (m[j3, 8, f] * x3 + m[j3, 9, f] * y3 + m[j3, 10, f] * z3 + m[j3, 11, f] * w3))
        if first:
            buf[r, f] = px
            buf[r + 1, f] = py
            buf[r + 2, f] = pz
        else:
            buf[r, f] += px
            buf[r + 1, f] += py
            buf[r + 2, f] += pz


@nb.njit(inline="always", **_JIT)
def _lbs_group_varying(buf, r, m, jr, wf, i0, x, y, z, first):
    """As _lbs_group with per-frame weights wf[i, f] (same expression, so equal weights give equal bits)."""
    j0 = jr[i0]
    j1 = jr[i0 + 1]
    j2 = jr[i0 + 2]
    j3 = jr[i0 + 3]
    for f in range(FB):
        w0 = wf[i0, f]
        w1 = wf[i0 + 1, f]
        w2 = wf[i0 + 2, f]
        w3 = wf[i0 + 3, f]
        x0 = w0 * x
        y0 = w0 * y
        z0 = w0 * z
        x1 = w1 * x
        y1 = w1 * y
        z1 = w1 * z
        x2 = w2 * x
        y2 = w2 * y
        z2 = w2 * z
        x3 = w3 * x
        y3 = w3 * y
        z3 = w3 * z
        px = ((m[j0, 0, f] * x0 + m[j0, 1, f] * y0 + m[j0, 2, f] * z0 + m[j0, 3, f] * w0)
              + (m[j1, 0, f] * x1 + m[j1, 1, f] * y1 + m[j1, 2, f] * z1 + m[j1, 3, f] * w1)
              + (m[j2, 0, f] * x2 + m[j2, 1, f] * y2 + m[j2, 2, f] * z2 + m[j2, 3, f] * w2)
              + (m[j3, 0, f] * x3 + m[j3, 1, f] * y3 + m[j3, 2, f] * z3 + m[j3, 3, f] * w3))
        py = ((m[j0, 4, f] * x0 + m[j0, 5, f] * y0 + m[j0, 6, f] * z0 + m[j0, 7, f] * w0)
              + (m[j1, 4, f] * x1 + m[j1, 5, f] * y1 + m[j1, 6, f] * z1 + m[j1, 7, f] * w1)
              + (m[j2, 4, f] * x2 + m[j2, 5, f] * y2 + m[j2, 6, f] * z2 + m[j2, 7, f] * w2)
              + (m[j3, 4, f] * x3 + m[j3, 5, f] * y3 + m[j3, 6, f] * z3 + m[j3, 7, f] * w3))
        pz = ((m[j0, 8, f] * x0 + m[j0, 9, f] * y0 + m[j0, 10, f] * z0 + m[j0, 11, f] * w0)
              + (m[j1, 8, f] * x1 + m[j1, 9, f] * y1 + m[j1, 10, f] * z1 + m[j1, 11, f] * w1)
              + (m[j2, 8, f] * x2 + m[j2, 9, f] * y2 + m[j2, 10, f] * z2 + m[j2, 11, f] * w2)
              + (m[j3, 8, f] * x3 + m[j3, 9, f] * y3 + m[j3, 10, f] * z3 + m[j3, 11, f] * w3))
        if first:
            buf[r, f] = px
            buf[r + 1, f] = py
            buf[r + 2, f] = pz
        else:
            buf[r, f] += px
            buf[r + 1, f] += py
            buf[r + 2, f] += pz


@nb.njit(inline="always", **_JIT)
def _blend3(a, m, jr, wr, k):
    """a[0:9, f] = sum_i w_i (upper 3×3 of J_i, row-major), m (J, 12, FB) rows [A|t] row-major."""
    for r in range(9):
        for f in range(FB):
            a[r, f] = _F0
    for i in range(k):
        w = wr[i]
        if w == _F0:
            continue
        j = jr[i]
        for f in range(FB):
            a[0, f] += w * m[j, 0, f]
            a[1, f] += w * m[j, 1, f]
            a[2, f] += w * m[j, 2, f]
            a[3, f] += w * m[j, 4, f]
            a[4, f] += w * m[j, 5, f]
            a[5, f] += w * m[j, 6, f]
            a[6, f] += w * m[j, 8, f]
            a[7, f] += w * m[j, 9, f]
            a[8, f] += w * m[j, 10, f]


@nb.njit(inline="always", **_JIT)
def _blend3_varying(a, m, jr, wf, k):
    """As _blend3 with per-frame weights wf[i, f]."""
    for r in range(9):
        for f in range(FB):
            a[r, f] = _F0
    for i in range(k):
        j = jr[i]
        for f in range(FB):
            w = wf[i, f]
            a[0, f] += w * m[j, 0, f]
            a[1, f] += w * m[j, 1, f]
            a[2, f] += w * m[j, 2, f]
            a[3, f] += w * m[j, 4, f]
            a[4, f] += w * m[j, 5, f]
            a[5, f] += w * m[j, 6, f]
            a[6, f] += w * m[j, 8, f]
            a[7, f] += w * m[j, 9, f]
            a[8, f] += w * m[j, 10, f]


@nb.njit(inline="always", **_JIT)
def _cofactor_normals(a, nx, ny, nz, nbuf, r):
    """nbuf[r:r+3, f] = normalize(sign(det A) cof(A) n) = normalize(A^-T n) for the 3×3 A = a[0:9, f]."""
    for f in range(FB):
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
        c3 = a2 * a7 - a1 * a8
        c4 = a0 * a8 - a2 * a6
        c5 = a1 * a6 - a0 * a7
        c6 = a1 * a5 - a2 * a4
        c7 = a2 * a3 - a0 * a5
        c8 = a0 * a4 - a1 * a3
        det = a0 * c0 + a1 * c1 + a2 * c2
        rx = c0 * nx + c1 * ny + c2 * nz
        ry = c3 * nx + c4 * ny + c5 * nz
        rz = c6 * nx + c7 * ny + c8 * nz
        s = _F1 / math.sqrt(max(rx * rx + ry * ry + rz * rz, _TINY))
        s = -s if det < _F0 else s
        nbuf[r, f] = rx * s
        nbuf[r + 1, f] = ry * s
        nbuf[r + 2, f] = rz * s


@nb.njit(inline="always", **_JIT)
def _lbs_vertex(buf, nbuf, a, m, pos, nrm, jr, wr, v, r, with_normals):
    x = pos[v, 0]
    y = pos[v, 1]
    z = pos[v, 2]
    k = jr.shape[0]
    for i0 in range(0, k, 4):
        _lbs_group(buf, r, m, jr, wr, i0, x, y, z, i0 == 0)
    if with_normals:
        _blend3(a, m, jr, wr, k)
        _cofactor_normals(a, nrm[v, 0], nrm[v, 1], nrm[v, 2], nbuf, r)


@nb.njit(parallel=True, **_JIT)
def lbs(pos, nrm, joints, weights, mats, nframes, with_normals, out, out_n):
    """v' = sum_i w_i J_i v.

    pos (n, 3), nrm (n, 3) or dummy, joints (n, k) int32 and weights (n, k) with k a multiple
    of 4, mats = arrange_frames((F, J, 12) rows of [A|t]), out / out_n flat (F*n*3,) float32.
    """
    n = pos.shape[0]
    ntiles = (n + TILE - 1) // TILE
    for t in nb.prange(ntiles):
        v0 = t * TILE
        nv = min(n, v0 + TILE) - v0
        buf = np.zeros(3 * TILE * FB, np.float32)
        nbuf = np.zeros(3 * TILE * FB, np.float32)
        b2 = buf.reshape((3 * TILE, FB))
        n2 = nbuf.reshape((3 * TILE, FB))
        a = np.empty((9, FB), np.float32)
        for blk in range(mats.shape[0]):
            m = mats[blk]
            for vi in range(nv):
                _lbs_vertex(b2, n2, a, m, pos, nrm, joints[v0 + vi], weights[v0 + vi], v0 + vi, 3 * vi, with_normals)
            f0 = blk * FB
            nf = min(FB, nframes - f0)
            _store_tile(buf, out, n, v0, nv, f0, nf)
            if with_normals:
                _store_tile(nbuf, out_n, n, v0, nv, f0, nf)


@nb.njit(parallel=True, **_JIT)
def lbs_switched(pos, nrm, joints, wa, wb, varies, select, mats, nframes, with_normals, out, out_n):
    """LBS with per-frame weights (1 − s) wa + s wb over the union influences ``joints`` (n, m).

    select: flat (F*n,) float32 blend factors s[f, v], transposed one tile at a time into a
    (TILE, FB) buffer so that the inner loops still run over frames. varies (n,) bool: the
    vertex has wa != wb somewhere; the others take the plain LBS path on wa.
    """
    n = pos.shape[0]
    m_inf = joints.shape[1]
    ntiles = (n + TILE - 1) // TILE
    for t in nb.prange(ntiles):
        v0 = t * TILE
        nv = min(n, v0 + TILE) - v0
        buf = np.zeros(3 * TILE * FB, np.float32)
        nbuf = np.zeros(3 * TILE * FB, np.float32)
        sbuf = np.zeros(TILE * FB, np.float32)
        b2 = buf.reshape((3 * TILE, FB))
        n2 = nbuf.reshape((3 * TILE, FB))
        s2 = sbuf.reshape((TILE, FB))
        wf = np.empty((m_inf, FB), np.float32)
        a = np.empty((9, FB), np.float32)
        for blk in range(mats.shape[0]):
            m = mats[blk]
            f0 = blk * FB
            nf = min(FB, nframes - f0)
            _transpose(select, f0 * n + v0, n, sbuf, 0, FB, nf, nv)
            for vi in range(nv):
                v = v0 + vi
                jr = joints[v]
                if not varies[v]:
                    _lbs_vertex(b2, n2, a, m, pos, nrm, jr, wa[v], v, 3 * vi, with_normals)
                    continue
                for i in range(m_inf):
                    w_a = wa[v, i]
                    w_b = wb[v, i]
                    for f in range(FB):
                        s = s2[vi, f]
                        wf[i, f] = (_F1 - s) * w_a + s * w_b
                for i0 in range(0, m_inf, 4):
                    _lbs_group_varying(b2, 3 * vi, m, jr, wf, i0, pos[v, 0], pos[v, 1], pos[v, 2], i0 == 0)
                if with_normals:
                    _blend3_varying(a, m, jr, wf, m_inf)
                    _cofactor_normals(a, nrm[v, 0], nrm[v, 1], nrm[v, 2], n2, 3 * vi)
            _store_tile(buf, out, n, v0, nv, f0, nf)
            if with_normals:
                _store_tile(nbuf, out_n, n, v0, nv, f0, nf)


@nb.njit(parallel=True, **_JIT)
def dqs(pos, nrm, joints, weights, ref, dq, scale, nframes, with_scale, with_normals, out, out_n):
    """Dual quaternion skinning with the two-phase scale split.

    dq = arrange_frames((F, J, 8)): unit dual quaternion of each joint's rigid part, real
    (x, y, z, w) then dual (x, y, z, w). scale = arrange_frames((F, J, 9)): the row-major
    S_i of phase 1 (read only when with_scale). ref (n,) int32: the joint whose quaternion
    sets the vertex's hemisphere.
    """
    n = pos.shape[0]
    k = joints.shape[1]
    ntiles = (n + TILE - 1) // TILE
    for t in nb.prange(ntiles):
        v0 = t * TILE
        nv = min(n, v0 + TILE) - v0
        buf = np.zeros(3 * TILE * FB, np.float32)
        nbuf = np.zeros(3 * TILE * FB, np.float32)
        b2 = buf.reshape((3 * TILE, FB))
        n2 = nbuf.reshape((3 * TILE, FB))
        b = np.empty((8, FB), np.float32)
        a = np.empty((9, FB), np.float32)
        p1 = np.empty((3, FB), np.float32)
        n1 = np.zeros((3, FB), np.float32)
        for blk in range(dq.shape[0]):
            q = dq[blk]
            sc = scale[blk]
            for vi in range(nv):
                v = v0 + vi
                r = 3 * vi
                x = pos[v, 0]
                y = pos[v, 1]
                z = pos[v, 2]
                if with_scale:
                    # phase 1: p1 = (sum_i w_i S_i) p, normals by its inverse transpose
                    for rr in range(9):
                        for f in range(FB):
                            a[rr, f] = _F0
                    for i in range(k):
                        w = weights[v, i]
                        if w == _F0:
                            continue
                        j = joints[v, i]
                        for rr in range(9):
                            for f in range(FB):
                                a[rr, f] += w * sc[j, rr, f]
                    for f in range(FB):
                        p1[0, f] = a[0, f] * x + a[1, f] * y + a[2, f] * z
                        p1[1, f] = a[3, f] * x + a[4, f] * y + a[5, f] * z
                        p1[2, f] = a[6, f] * x + a[7, f] * y + a[8, f] * z
                    if with_normals:
                        _cofactor_normals(a, nrm[v, 0], nrm[v, 1], nrm[v, 2], n1, 0)
                else:
                    for f in range(FB):
                        p1[0, f] = x
                        p1[1, f] = y
                        p1[2, f] = z
                    if with_normals:
                        for f in range(FB):
                            n1[0, f] = nrm[v, 0]
                            n1[1, f] = nrm[v, 1]
                            n1[2, f] = nrm[v, 2]
                for rr in range(8):
                    for f in range(FB):
                        b[rr, f] = _F0
                jref = ref[v]
                for i in range(k):
                    w = weights[v, i]
                    if w == _F0:
                        continue
                    j = joints[v, i]
                    for f in range(FB):
                        d = q[j, 0, f] * q[jref, 0, f] + q[j, 1, f] * q[jref, 1, f] + q[j, 2, f] * q[jref, 2, f] + q[j, 3, f] * q[jref, 3, f]
                        ws = -w if d < _F0 else w
                        b[0, f] += ws * q[j, 0, f]
                        b[1, f] += ws * q[j, 1, f]
                        b[2, f] += ws * q[j, 2, f]
                        b[3, f] += ws * q[j, 3, f]
                        b[4, f] += ws * q[j, 4, f]
                        b[5, f] += ws * q[j, 5, f]
                        b[6, f] += ws * q[j, 6, f]
                        b[7, f] += ws * q[j, 7, f]
                for f in range(FB):
                    qx = b[0, f]
                    qy = b[1, f]
                    qz = b[2, f]
                    qw = b[3, f]
                    s = _F1 / math.sqrt(max(qx * qx + qy * qy + qz * qz + qw * qw, _TINY))
                    qx *= s
                    qy *= s
                    qz *= s
                    qw *= s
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
                    tx = qw * ex - ew * qx + (qy * ez - qz * ey)
                    ty = qw * ey - ew * qy + (qz * ex - qx * ez)
                    tz = qw * ez - ew * qz + (qx * ey - qy * ex)
                    b2[r, f] = px + _F2 * ((qy * cz - qz * cy) + tx)
                    b2[r + 1, f] = py + _F2 * ((qz * cx - qx * cz) + ty)
                    b2[r + 2, f] = pz + _F2 * ((qx * cy - qy * cx) + tz)
                    nx = n1[0, f]
                    ny = n1[1, f]
                    nz = n1[2, f]
                    cx = qy * nz - qz * ny + qw * nx
                    cy = qz * nx - qx * nz + qw * ny
                    cz = qx * ny - qy * nx + qw * nz
                    n2[r, f] = nx + _F2 * (qy * cz - qz * cy)
                    n2[r + 1, f] = ny + _F2 * (qz * cx - qx * cz)
                    n2[r + 2, f] = nz + _F2 * (qx * cy - qy * cx)
            f0 = blk * FB
            nf = min(FB, nframes - f0)
            _store_tile(buf, out, n, v0, nv, f0, nf)
            if with_normals:
                _store_tile(nbuf, out_n, n, v0, nv, f0, nf)


@nb.njit(inline="always", **_JIT)
def _sin_versin(a):
    """(sin a, 1 − cos a) for float32 a, as 2 s c and 2 s² with s, c the sine and cosine of a/2.

    a/2 is reduced to [−π/2, π/2] by a multiple of π (which flips both s and c, leaving 2sc and
    2s² unchanged); Taylor series to degree 11 / 12 are good to ~1e-7 there. Exactly (0, 0) at
    a = 0, so a zero angle moves nothing.
    """
    h = _HALF * a
    h = h - _PI * np.float32(math.floor(h * _INV_PI + _HALF))
    h2 = h * h
    s = h * (_F1 + h2 * (np.float32(-1.0 / 6) + h2 * (np.float32(1.0 / 120) + h2 * (
        np.float32(-1.0 / 5040) + h2 * (np.float32(1.0 / 362880) + h2 * np.float32(-1.0 / 39916800))))))
    c = _F1 + h2 * (np.float32(-0.5) + h2 * (np.float32(1.0 / 24) + h2 * (np.float32(-1.0 / 720) + h2 * (
        np.float32(1.0 / 40320) + h2 * (np.float32(-1.0 / 3628800) + h2 * np.float32(1.0 / 479001600))))))
    return _F2 * s * c, _F2 * s * s


@nb.njit(parallel=True, **_JIT)
def dw_twist(pos, nrm, joints, weights, mats, tau, twist, nframes, with_normals, out, out_n):
    """LBS of the swing (same code as ``lbs``, so θ = 0 gives the same bits), then per twist joint t in order
    a rotation about the line (o, d) by τ[v, t]·θ[f, t].

    tau (n, T) float32; twist = arrange_frames((F, T, 7)) rows (ox, oy, oz, dx, dy, dz, θ)
    with unit d. Rodrigues in displacement form ``p' = p + sin a (d × r) + (1 − cos a) d × (d × r)``,
    ``r = p − o``; normals the same without o.
    """
    n = pos.shape[0]
    ntw = tau.shape[1]
    ntiles = (n + TILE - 1) // TILE
    for t in nb.prange(ntiles):
        v0 = t * TILE
        nv = min(n, v0 + TILE) - v0
        buf = np.zeros(3 * TILE * FB, np.float32)
        nbuf = np.zeros(3 * TILE * FB, np.float32)
        b2 = buf.reshape((3 * TILE, FB))
        n2 = nbuf.reshape((3 * TILE, FB))
        a = np.empty((9, FB), np.float32)
        for blk in range(mats.shape[0]):
            m = mats[blk]
            tw = twist[blk]
            for vi in range(nv):
                v = v0 + vi
                r = 3 * vi
                _lbs_vertex(b2, n2, a, m, pos, nrm, joints[v], weights[v], v, r, with_normals)
                for ti in range(ntw):
                    tv = tau[v, ti]
                    if tv == _F0:
                        continue
                    for f in range(FB):
                        sa, va = _sin_versin(tv * tw[ti, 6, f])
                        ox = tw[ti, 0, f]
                        oy = tw[ti, 1, f]
                        oz = tw[ti, 2, f]
                        dx = tw[ti, 3, f]
                        dy = tw[ti, 4, f]
                        dz = tw[ti, 5, f]
                        px = b2[r, f]
                        py = b2[r + 1, f]
                        pz = b2[r + 2, f]
                        rx = px - ox
                        ry = py - oy
                        rz = pz - oz
                        cx = dy * rz - dz * ry
                        cy = dz * rx - dx * rz
                        cz = dx * ry - dy * rx
                        ccx = dy * cz - dz * cy
                        ccy = dz * cx - dx * cz
                        ccz = dx * cy - dy * cx
                        b2[r, f] = px + (sa * cx + va * ccx)
                        b2[r + 1, f] = py + (sa * cy + va * ccy)
                        b2[r + 2, f] = pz + (sa * cz + va * ccz)
                        if with_normals:
                            rx = n2[r, f]
                            ry = n2[r + 1, f]
                            rz = n2[r + 2, f]
                            cx = dy * rz - dz * ry
                            cy = dz * rx - dx * rz
                            cz = dx * ry - dy * rx
                            ccx = dy * cz - dz * cy
                            ccy = dz * cx - dx * cz
                            ccz = dx * cy - dy * cx
                            n2[r, f] = rx + (sa * cx + va * ccx)
                            n2[r + 1, f] = ry + (sa * cy + va * ccy)
                            n2[r + 2, f] = rz + (sa * cz + va * ccz)
            f0 = blk * FB
            nf = min(FB, nframes - f0)
            _store_tile(buf, out, n, v0, nv, f0, nf)
            if with_normals:
                _store_tile(nbuf, out_n, n, v0, nv, f0, nf)
