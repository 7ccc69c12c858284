"""numba kernels for the per-frame metrics (``dwskin.metrics`` keeps the numpy reference).

Each kernel fuses what numpy does in several passes with float64 temporaries (a gather, a
cross product, a reduction) into one pass over the frames' float32 positions, accumulating in
float64. ``parallel=True`` splits the frames over the cores.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(parallel=True, cache=True)
def enclosed_volume_frames(positions, faces):  # pragma: no cover - compiled
    """(f,) ``Σ a · (b × c) / 6`` over ``faces`` (m, 3) int32 of each frame of ``positions``."""
    f = positions.shape[0]
    out = np.zeros(f)
    for k in numba.prange(f):
        p = positions[k]
        s = 0.0
        for t in range(faces.shape[0]):
            ia, ib, ic = faces[t, 0], faces[t, 1], faces[t, 2]
            ax, ay, az = np.float64(p[ia, 0]), np.float64(p[ia, 1]), np.float64(p[ia, 2])
            bx, by, bz = np.float64(p[ib, 0]), np.float64(p[ib, 1]), np.float64(p[ib, 2])
            cx, cy, cz = np.float64(p[ic, 0]), np.float64(p[ic, 1]), np.float64(p[ic, 2])
            s += ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        out[k] = s / 6.0
    return out


@numba.njit(parallel=True, cache=True)
def slab_radius_sums(positions, vertices, segment, slab, chain, n_slabs):  # pragma: no cover - compiled
    """(f, S) sum per slab of each vertex's distance from its posed bone line (p→c or c→cc)."""
    f = positions.shape[0]
    out = np.zeros((f, n_slabs))
    for k in numba.prange(f):
        for s in range(2):
            ax, ay, az = chain[k, s, 0], chain[k, s, 1], chain[k, s, 2]
            dx, dy, dz = chain[k, s + 1, 0] - ax, chain[k, s + 1, 1] - ay, chain[k, s + 1, 2] - az
            norm = np.sqrt(dx * dx + dy * dy + dz * dz)
            if norm < 1e-30:
                norm = 1e-30
            dx, dy, dz = dx / norm, dy / norm, dz / norm
            for i in range(vertices.shape[0]):
                if segment[i] != s:
                    continue
                v = vertices[i]
                px = positions[k, v, 0] - ax
                py = positions[k, v, 1] - ay
                pz = positions[k, v, 2] - az
                cx = py * dz - pz * dy
                cy = pz * dx - px * dz
                cz = px * dy - py * dx
                out[k, slab[i]] += np.sqrt(cx * cx + cy * cy + cz * cz)
    return out


@numba.njit(parallel=True, cache=True)
def largest_steps(positions, previous):  # pragma: no cover - compiled
    """(f,) largest per-vertex distance of each frame from the one before (``previous`` before frame 0)."""
    f, n = positions.shape[0], positions.shape[1]
    out = np.zeros(f)
    for k in numba.prange(f):
        best = 0.0
        for v in range(n):
            if k == 0:
                dx = np.float64(positions[0, v, 0]) - previous[v, 0]
                dy = np.float64(positions[0, v, 1]) - previous[v, 1]
                dz = np.float64(positions[0, v, 2]) - previous[v, 2]
            else:
                dx = np.float64(positions[k, v, 0]) - positions[k - 1, v, 0]
                dy = np.float64(positions[k, v, 1]) - positions[k - 1, v, 1]
                dz = np.float64(positions[k, v, 2]) - positions[k - 1, v, 2]
            d = dx * dx + dy * dy + dz * dz
            if d > best:
                best = d
        out[k] = np.sqrt(best)
    return out
