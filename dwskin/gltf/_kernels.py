"""numba kernels of the frame writers (``dwskin.gltf.write`` keeps the numpy reference).

Each one is a single pass over a frame's float32 rows giving the bytes the numpy form gives:
the same IEEE operations in the same order on each entry (no ``fastmath``: it would let LLVM
reassociate or fuse them), only without numpy's full-size temporaries and fancy-indexed
passes. Serial and ``nogil``: they run on the bake's main thread beside its file writer.
"""

from __future__ import annotations

import numba
import numpy as np

from dwskin.kernel_switch import listen_for_compiles

listen_for_compiles()  # one line on stderr if a kernel misses the cache and compiles


@numba.njit(nogil=True, cache=True)
def exact_delta(target, base):  # pragma: no cover - compiled
    """(N,) float32 ``d`` with ``float32(base + d) == target`` wherever float32 allows it.

    target, base : (N,) float32. ``d = float32(target - base)``; where the float32 sum misses,
    ``d`` is nudged one ulp towards the target, kept only where ``|(base + step) − target|``
    (float64) is smaller, twice at most: ``dwskin.gltf.write.exact_delta``'s steps, entry by entry.
    """
    n = target.shape[0]
    out = np.empty(n, np.float32)
    bits = out.view(np.int32)  # why: the one-ulp step as an integer step (libm's nextafterf is a call per miss)
    for i in range(n):
        t, b = target[i], base[i]
        out[i] = np.float32(np.float64(t) - np.float64(b))
        for _ in range(2):
            s = b + out[i]  # float32 + float32: the sum a viewer computes
            if s == t:
                break
            t64 = np.float64(t)
            miss = np.float64(s) - t64
            keep = bits[i]
            _step(bits, i, miss < 0)
            if not abs(np.float64(b + out[i]) - t64) < abs(miss):
                bits[i] = keep
    return out


@numba.njit(nogil=True, cache=True, inline="always")
def _step(bits, i, up):  # pragma: no cover - compiled
    """``nextafter(x, +inf if up else -inf)`` of the finite float32 whose bits are ``bits[i]``."""
    b = bits[i]
    if b == 0 or b == -2147483648:  # ±0: the smallest subnormal of the step's sign
        bits[i] = 1 if up else -2147483647
    elif (b > 0) == up:
        bits[i] = b + 1  # away from zero
    else:
        bits[i] = b - 1  # towards zero


@numba.njit(nogil=True, cache=True)
def unit_normals(normals):  # pragma: no cover - compiled
    """(n, 3) float32 ``n / |n|``, ``|n| = sqrt((x² + y²) + z²)`` in float64; a zero normal → +Z."""
    m = normals.shape[0]
    out = np.empty((m, 3), np.float32)
    for i in range(m):
        x, y, z = np.float64(normals[i, 0]), np.float64(normals[i, 1]), np.float64(normals[i, 2])
        length = np.sqrt((x * x + y * y) + z * z)
        zero = length == 0
        length = 1.0 if zero else length
        out[i, 0] = 0.0 if zero else x / length
        out[i, 1] = 0.0 if zero else y / length
        out[i, 2] = 1.0 if zero else z / length
    return out


@numba.njit(nogil=True, cache=True)
def bounds3(matrix):  # pragma: no cover - compiled
    """(low, high) (3,) float32: per column the minimum and maximum of a finite (count ≥ 1, 3)
    float32 ``matrix``. A zero bound's sign is the caller's to settle (it depends on the order)."""
    lo0, lo1, lo2 = matrix[0, 0], matrix[0, 1], matrix[0, 2]
    hi0, hi1, hi2 = lo0, lo1, lo2
    for i in range(1, matrix.shape[0]):
        x, y, z = matrix[i, 0], matrix[i, 1], matrix[i, 2]
        lo0, lo1, lo2 = min(lo0, x), min(lo1, y), min(lo2, z)
        hi0, hi1, hi2 = max(hi0, x), max(hi1, y), max(hi2, z)
    return np.array([lo0, lo1, lo2], np.float32), np.array([hi0, hi1, hi2], np.float32)
