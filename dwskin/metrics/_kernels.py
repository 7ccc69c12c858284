"""numba kernels for the per-frame metrics (``dwskin.metrics.measures`` keeps the numpy reference).

Each kernel fuses what numpy does in several passes with float64 temporaries (a gather, a
cross product, a reduction) into one pass over the frames' float32 positions, accumulating in
float64. ``parallel=True`` splits the frames over the cores.
"""

from __future__ import annotations

import numba
import numpy as np

from dwskin.kernel_switch import listen_for_compiles

listen_for_compiles()  # one line on stderr if a kernel misses the cache and compiles

#: running maxima / sums kept per SIMD lane: one accumulator is a dependency chain that stays scalar
_LANES = 16


@numba.njit(parallel=True, nogil=True, cache=True, fastmath=True)
def enclosed_volume_frames(positions, faces):  # pragma: no cover - compiled
    """(f,) ``Σ a · (b × c) / 6`` over ``faces`` (m, 3) int32 of each frame of ``positions``.

    Each frame is read flat (``3 v + c``): numba's 2-D indexing costs a multiply by a runtime
    stride per load, and this loop is all loads.
    """
    f = positions.shape[0]
    out = np.zeros(f)
    for k in numba.prange(f):
        p = positions[k].reshape(-1)
        s = 0.0
        for t in range(faces.shape[0]):
            ia, ib, ic = 3 * faces[t, 0], 3 * faces[t, 1], 3 * faces[t, 2]
            ax, ay, az = np.float64(p[ia]), np.float64(p[ia + 1]), np.float64(p[ia + 2])
            bx, by, bz = np.float64(p[ib]), np.float64(p[ib + 1]), np.float64(p[ib + 2])
            cx, cy, cz = np.float64(p[ic]), np.float64(p[ic + 1]), np.float64(p[ic + 2])
            s += ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        out[k] = s / 6.0
    return out


@numba.njit(parallel=True, nogil=True, cache=True, fastmath=True)
def slab_radius_sums(positions, vertices, group_start, group_slab, group_segment, chain, n_slabs):  # pragma: no cover - compiled
    """(f, S) sum per slab of each vertex's distance from its posed bone line (p→c or c→cc).

    The vertices come grouped by (segment, slab): group g is ``vertices[group_start[g]:
    group_start[g + 1]]``, all in slab ``group_slab[g]`` on segment ``group_segment[g]``, so the
    inner loop is a plain reduction (no scatter, no branch) that LLVM vectorises.
    """
    f = positions.shape[0]
    out = np.zeros((f, n_slabs))
    for k in numba.prange(f):
        p = positions[k].reshape(-1)
        for g in range(group_slab.shape[0]):
            s = group_segment[g]
            ax, ay, az = chain[k, s, 0], chain[k, s, 1], chain[k, s, 2]
            dx, dy, dz = chain[k, s + 1, 0] - ax, chain[k, s + 1, 1] - ay, chain[k, s + 1, 2] - az
            norm = max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-30)
            dx, dy, dz = dx / norm, dy / norm, dz / norm
            total = 0.0
            for i in range(group_start[g], group_start[g + 1]):
                v = 3 * vertices[i]
                px = p[v] - ax
                py = p[v + 1] - ay
                pz = p[v + 2] - az
                cx = py * dz - pz * dy
                cy = pz * dx - px * dz
                cz = px * dy - py * dx
                total += np.sqrt(cx * cx + cy * cy + cz * cz)
            out[k, group_slab[g]] += total
    return out


@numba.njit(nogil=True, cache=True)
def rigid_face_sums(rest, faces, single_joint, n_joints):  # pragma: no cover - compiled
    """One pass of :func:`dwskin.metrics.measures.rigid_faces`: per joint the faces' ``Σ a · (b × c)``,
    ``Σ (a × b + b × c + c × a)`` and face count, and the mask of faces on one joint."""
    constant = np.zeros(n_joints)
    normal = np.zeros((n_joints, 3))
    count = np.zeros(n_joints, np.int64)
    rigid = np.zeros(faces.shape[0], np.bool_)
    for t in range(faces.shape[0]):
        ia, ib, ic = faces[t, 0], faces[t, 1], faces[t, 2]
        j = single_joint[ia]
        if j < 0 or single_joint[ib] != j or single_joint[ic] != j:
            continue
        rigid[t] = True
        ax, ay, az = rest[ia, 0], rest[ia, 1], rest[ia, 2]
        bx, by, bz = rest[ib, 0], rest[ib, 1], rest[ib, 2]
        cx, cy, cz = rest[ic, 0], rest[ic, 1], rest[ic, 2]
        bcx, bcy, bcz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
        constant[j] += ax * bcx + ay * bcy + az * bcz
        normal[j, 0] += (ay * bz - az * by) + bcx + (cy * az - cz * ay)
        normal[j, 1] += (az * bx - ax * bz) + bcy + (cz * ax - cx * az)
        normal[j, 2] += (ax * by - ay * bx) + bcz + (cx * ay - cy * ax)
        count[j] += 1
    return constant, normal, count, rigid


@numba.njit(nogil=True, cache=True, fastmath=True)
def _group_max(xs, ys, zs, lo, hi, d):  # pragma: no cover - compiled
    """max over points [lo, hi) of ``|[A|t] x|²`` for the 12 row-major entries d.

    Running maxima per SIMD lane over whole blocks, then the tail: one running max is a
    dependency chain that LLVM keeps scalar (5× slower).
    """
    a0, a1, a2, a3 = d[0], d[1], d[2], d[3]
    b0, b1, b2, b3 = d[4], d[5], d[6], d[7]
    c0, c1, c2, c3 = d[8], d[9], d[10], d[11]
    lanes = np.zeros(_LANES, np.float32)
    full = lo + (hi - lo) - (hi - lo) % _LANES
    for i0 in range(lo, full, _LANES):
        for lane in range(_LANES):
            i = i0 + lane
            x, y, z = xs[i], ys[i], zs[i]
            dx = a0 * x + a1 * y + a2 * z + a3
            dy = b0 * x + b1 * y + b2 * z + b3
            dz = c0 * x + c1 * y + c2 * z + c3
            v = dx * dx + dy * dy + dz * dz
            lanes[lane] = v if v > lanes[lane] else lanes[lane]
    best = np.float32(0.0)
    for lane in range(_LANES):
        best = max(best, lanes[lane])
    for i in range(full, hi):
        x, y, z = xs[i], ys[i], zs[i]
        dx = a0 * x + a1 * y + a2 * z + a3
        dy = b0 * x + b1 * y + b2 * z + b3
        dz = c0 * x + c1 * y + c2 * z + c3
        best = max(best, dx * dx + dy * dy + dz * dz)
    return best


@numba.njit(parallel=True, nogil=True, cache=True, fastmath=True)
def rigid_steps(xs, ys, zs, group_start, group_joint, delta):  # pragma: no cover - compiled
    """(f,) largest ``|ΔM_j x|`` over points grouped by the joint j that alone moves them.

    xs, ys, zs (m,) float32 bind-space coordinates, group g = ``[group_start[g],
    group_start[g + 1])`` moved by joint ``group_joint[g]``; delta (f, J, 12) float32 rows of
    ``M_j(k) − M_j(k − 1)`` ([A|t], row-major).
    """
    f = delta.shape[0]
    out = np.zeros(f)
    for k in numba.prange(f):
        best = np.float32(0.0)
        for g in range(group_joint.shape[0]):
            d = delta[k, group_joint[g]]
            still = True
            for e in range(12):
                still = still and d[e] == 0.0
            if not still:  # a joint that did not move moves none of its points
                best = max(best, _group_max(xs, ys, zs, group_start[g], group_start[g + 1], d))
        out[k] = np.sqrt(np.float64(best))
    return out


@numba.njit(parallel=True, nogil=True, cache=True, fastmath=True)
def largest_steps_of(positions, previous, vertices):  # pragma: no cover - compiled
    """(f,) largest distance of the vertices ``vertices`` (q,) in each frame from the frame before
    (``previous`` before frame 0).

    float32 differences and squares (the positions' own precision) in per-lane running maxima
    (one running max is a dependency chain LLVM keeps scalar); the square root in float64.
    """
    f = positions.shape[0]
    out = np.zeros(f)
    q = vertices.shape[0]
    for k in numba.prange(f):
        a = positions[k].reshape(-1)
        b = previous.reshape(-1) if k == 0 else positions[k - 1].reshape(-1)
        lanes = np.zeros(_LANES, np.float32)
        for i0 in range(0, q, _LANES):
            for lane in range(min(_LANES, q - i0)):
                v = 3 * vertices[i0 + lane]
                dx = a[v] - b[v]
                dy = a[v + 1] - b[v + 1]
                dz = a[v + 2] - b[v + 2]
                d = dx * dx + dy * dy + dz * dz
                lanes[lane] = d if d > lanes[lane] else lanes[lane]
        out[k] = np.sqrt(np.float64(lanes.max()))
    return out


@numba.njit(parallel=True, nogil=True, cache=True)
def limb_coordinates(rest, idx, p, c, cc, tie):  # pragma: no cover - compiled
    """Per vertex ``rest[idx]`` of a limb p → c → cc: its nearer segment (0, 1; within ``tie`` of
    a tie it stays on 0), arc-length ``u`` from c of its clamped projection, and distance from
    that segment's line.

    The numbers of :func:`dwskin.metrics.measures.limb_slabs`'s numpy path, in one pass.
    """
    m = idx.shape[0]
    seg = np.zeros(m, np.int64)
    u = np.zeros(m)
    radius = np.zeros(m)
    d0 = c - p
    d1 = cc - c
    l0 = np.sqrt(d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2])
    l1 = np.sqrt(d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2])
    d0 = d0 / max(l0, 1e-30)
    d1 = d1 / max(l1, 1e-30)
    for i in numba.prange(m):
        v = idx[i]
        ax, ay, az = rest[v, 0] - p[0], rest[v, 1] - p[1], rest[v, 2] - p[2]
        bx, by, bz = rest[v, 0] - c[0], rest[v, 1] - c[1], rest[v, 2] - c[2]
        a0 = ax * d0[0] + ay * d0[1] + az * d0[2]
        a1 = bx * d1[0] + by * d1[1] + bz * d1[2]
        t0 = min(max(a0, 0.0), l0)
        t1 = min(max(a1, 0.0), l1)
        rx, ry, rz = ax - t0 * d0[0], ay - t0 * d0[1], az - t0 * d0[2]
        sx, sy, sz = bx - t1 * d1[0], by - t1 * d1[1], bz - t1 * d1[2]
        if np.sqrt(sx * sx + sy * sy + sz * sz) < np.sqrt(rx * rx + ry * ry + rz * rz) - tie:
            seg[i] = 1
            u[i] = t1
            radius[i] = np.sqrt(max(bx * bx + by * by + bz * bz - a1 * a1, 0.0))
        else:
            u[i] = t0 - l0
            radius[i] = np.sqrt(max(ax * ax + ay * ay + az * az - a0 * a0, 0.0))
    return seg, u, radius


@numba.njit(nogil=True, cache=True)
def lbs_triple_index(joints, weights, faces, n_joints):  # pragma: no cover - compiled
    """(J³,) int32 the index of each joint triple ``(i · J + j) · J + l`` that some face's corners'
    nonzero influences form (−1 for the others), and their count."""
    index = np.full(n_joints * n_joints * n_joints, -1, np.int32)
    k = joints.shape[1]
    count = 0
    for t in range(faces.shape[0]):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        for r in range(k):
            if weights[a, r] == 0.0:
                continue
            for s in range(k):
                if weights[b, s] == 0.0:
                    continue
                for q in range(k):
                    if weights[c, q] == 0.0:
                        continue
                    key = (joints[a, r] * n_joints + joints[b, s]) * n_joints + joints[c, q]
                    if index[key] < 0:
                        index[key] = count
                        count += 1
    return index, count


@numba.njit(parallel=True, nogil=True, cache=True, fastmath=True)
def lbs_cubic_tensors(positions, joints, weights, faces, index, n_joints, n_terms, parts):  # pragma: no cover - compiled
    """(t, 4, 4, 4) ``T[(i,j,l)][α,β,γ] = Σ w_ai w_bj w_cl x̂_aα x̂_bβ x̂_cγ`` over faces (a, b, c),
    x̂ = (x, y, z, 1), the triples numbered by :func:`lbs_triple_index`.

    Per face the outer product ``x̂_a ⊗ x̂_b ⊗ x̂_c`` is formed once and the (triple, weight
    product) pairs of its nonzero influences listed; each pair then adds the product times its
    weight to its triple (64 contiguous entries: a vector loop, kept apart from the branches
    over the influences, which stopped LLVM vectorising it: 4× faster). The faces are split in
    ``parts`` (the threads), each summed into its own copy; the copies are added at the end.
    """
    k = joints.shape[1]
    m = faces.shape[0]
    partial = np.zeros((parts, n_terms, 64))
    for p in numba.prange(parts):
        acc = partial[p]
        outer = np.empty(64)
        coef = np.empty(k * k * k)
        term = np.empty(k * k * k, np.int64)
        for t in range(p * m // parts, (p + 1) * m // parts):
            a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
            count = 0
            for r in range(k):
                wa = weights[a, r]
                if wa == 0.0:
                    continue
                for s in range(k):
                    wb = weights[b, s]
                    if wb == 0.0:
                        continue
                    base = (joints[a, r] * n_joints + joints[b, s]) * n_joints
                    wab = wa * wb
                    for q in range(k):
                        wc = weights[c, q]
                        if wc == 0.0:
                            continue
                        term[count] = index[base + joints[c, q]]
                        coef[count] = wab * wc
                        count += 1
            ha = (positions[a, 0], positions[a, 1], positions[a, 2], 1.0)
            hb = (positions[b, 0], positions[b, 1], positions[b, 2], 1.0)
            hc = (positions[c, 0], positions[c, 1], positions[c, 2], 1.0)
            for i in range(4):
                for j in range(4):
                    ab = ha[i] * hb[j]
                    for g in range(4):
                        outer[16 * i + 4 * j + g] = ab * hc[g]
            for u in range(count):
                row = acc[term[u]]
                w = coef[u]
                for e in range(64):
                    row[e] += w * outer[e]
    return partial.sum(axis=0).reshape(n_terms, 4, 4, 4)


@numba.njit(parallel=True, nogil=True, cache=True)
def lbs_cubic_volume(tensors, triples, mats):  # pragma: no cover - compiled
    """(f,) ``Σ_t Σ_αβγ T_t[α,β,γ] det(M_i[:, α], M_j[:, β], M_l[:, γ])`` for mats (f, J, 3, 4)."""
    f = mats.shape[0]
    out = np.zeros(f)
    for k in numba.prange(f):
        total = 0.0
        cross = np.empty((4, 4, 3))
        for t in range(triples.shape[0]):
            mi, mj, ml = mats[k, triples[t, 0]], mats[k, triples[t, 1]], mats[k, triples[t, 2]]
            for b in range(4):
                for g in range(4):
                    cross[b, g, 0] = mj[1, b] * ml[2, g] - mj[2, b] * ml[1, g]
                    cross[b, g, 1] = mj[2, b] * ml[0, g] - mj[0, b] * ml[2, g]
                    cross[b, g, 2] = mj[0, b] * ml[1, g] - mj[1, b] * ml[0, g]
            for a in range(4):
                x, y, z = mi[0, a], mi[1, a], mi[2, a]
                for b in range(4):
                    for g in range(4):
                        total += tensors[t, a, b, g] * (x * cross[b, g, 0] + y * cross[b, g, 1] + z * cross[b, g, 2])
        out[k] = total
    return out


@numba.njit(parallel=True, nogil=True, cache=True)
def largest_differences(a, b, frames, vertices):  # pragma: no cover - compiled
    """(len(frames),) per frame k of ``frames`` the largest ``|a[k, v] − b[k, v]|`` over ``vertices``.

    a, b (f, n, 3) float32; the differences in float64 (a float32 difference would round it).
    """
    out = np.zeros(frames.shape[0])
    for i in numba.prange(frames.shape[0]):
        pa = a[frames[i]].reshape(-1)
        pb = b[frames[i]].reshape(-1)
        best = 0.0
        for j in range(vertices.shape[0]):
            v = 3 * vertices[j]
            dx = np.float64(pa[v]) - np.float64(pb[v])
            dy = np.float64(pa[v + 1]) - np.float64(pb[v + 1])
            dz = np.float64(pa[v + 2]) - np.float64(pb[v + 2])
            best = max(best, dx * dx + dy * dy + dz * dz)
        out[i] = np.sqrt(best)
    return out
