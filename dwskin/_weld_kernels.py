"""numba kernel behind :func:`dwskin.weld.weld_vertices` (``dwskin.weld`` keeps the numpy reference).

The same grids and the same components as the numpy path, with hash tables in place of sorts
(``np.unique`` sorts every key) and union-find in place of a sparse graph: one pass over the
points that releases the GIL, so a weld runs beside other work.
"""

from __future__ import annotations

import numba
import numpy as np

from dwskin.kernel_switch import listen_for_compiles

listen_for_compiles()  # one line on stderr if a kernel misses the cache and compiles

# must match dwskin.weld
_BITS = 21
_COARSE_CELLS = 128
_EMPTY = -1
#: Fibonacci hashing: keys times 2⁶⁴/φ, the top bits index the table
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@numba.njit(nogil=True, cache=True)
def _table_size(n):  # pragma: no cover - compiled
    bits = 4
    while (1 << bits) < 2 * n:
        bits += 1
    return bits


@numba.njit(nogil=True, cache=True)
def _slot(keys, key, bits):  # pragma: no cover - compiled
    """Index of ``key``'s slot in the open-addressed ``keys`` (linear probing): its own or the empty one."""
    mask = (1 << bits) - 1
    h = np.int64((np.uint64(key) * _GOLDEN) >> np.uint64(64 - bits))
    while keys[h] != _EMPTY and keys[h] != key:
        h = (h + 1) & mask
    return h


@numba.njit(nogil=True, cache=True)
def _pack(qx, qy, qz):  # pragma: no cover - compiled
    return (qx << (2 * _BITS)) | (qy << _BITS) | qz


@numba.njit(nogil=True, cache=True)
def _find(parent, i):  # pragma: no cover - compiled
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@numba.njit(nogil=True, cache=True)
def grid_labels(p, tol):  # pragma: no cover - compiled
    """(n,) int64 per point of ``p`` (n, 3) (origin at the bounding box's corner, every cell
    coordinate within 21 bits) the smallest index of its weld component.

    :func:`dwskin.weld._grid_labels` step by step: a coarse screen (cells of 128 tolerances;
    a point alone in its cell and a tolerance away from its faces has no partner), then, for
    the other points, the eight grids of cell side ``2 tol`` shifted by ``tol`` per axis: each
    point is joined to the first point of its cell in every grid.
    """
    n = p.shape[0]
    labels = np.arange(n)
    # coarse screen: count each coarse cell's points
    bits = _table_size(n)
    keys = np.full(1 << bits, _EMPTY, np.int64)
    counts = np.zeros(1 << bits, np.int64)
    slots = np.empty(n, np.int64)
    near = np.zeros(n, np.bool_)
    coarse = _COARSE_CELLS * tol
    margin = 1.0 / _COARSE_CELLS
    for i in range(n):
        key = np.int64(0)
        for a in range(3):
            s = p[i, a] / coarse
            c = np.floor(s)
            frac = s - c
            key = (key << _BITS) | np.int64(c)
            if frac < margin or frac > 1.0 - margin:
                near[i] = True
        h = _slot(keys, key, bits)
        keys[h] = key
        counts[h] += 1
        slots[i] = h
    todo = np.empty(n, np.int64)
    k = 0
    for i in range(n):
        if near[i] or counts[slots[i]] > 1:
            todo[k] = i
            k += 1
    if k < 2:
        return labels
    todo = todo[:k]
    # fine pass: union-find over the todo points, rooted at the smallest position
    parent = np.arange(k)
    fbits = _table_size(k)
    first = np.empty(1 << fbits, np.int64)
    fkeys = np.empty(1 << fbits, np.int64)
    h2 = 2.0 * tol
    for sx in range(2):
        for sy in range(2):
            for sz in range(2):
                fkeys[:] = _EMPTY
                for j in range(k):
                    i = todo[j]
                    qx = np.int64(np.floor((p[i, 0] + sx * tol) / h2))
                    qy = np.int64(np.floor((p[i, 1] + sy * tol) / h2))
                    qz = np.int64(np.floor((p[i, 2] + sz * tol) / h2))
                    key = _pack(qx, qy, qz)
                    h = _slot(fkeys, key, fbits)
                    if fkeys[h] == _EMPTY:
                        fkeys[h] = key
                        first[h] = j
                    else:
                        ra = _find(parent, j)
                        rb = _find(parent, first[h])
                        if ra < rb:
                            parent[rb] = ra
                        elif rb < ra:
                            parent[ra] = rb
    for j in range(k):
        labels[todo[j]] = todo[_find(parent, j)]
    return labels
