"""Welding of coincident vertex positions in (n, 3) float form.

glTF meshes are split at UV and normal seams: one surface point becomes several vertices
with the same position. `weld_vertices` merges them back so topology-dependent quantities
(curvature, boundaries, neighbours) see one surface, and `weld_faces` re-indexes triangles
onto the merged vertices.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .kernel_switch import kernel_module, one_pass_kernels

#: default weld tolerance, as a fraction of the bounding-box diagonal
WELD_TOLERANCE = 1e-6

# Side of the coarse screening cells, in tolerances. A point alone in its coarse cell and at
# least one tolerance away from the cell's faces has no partner and skips the fine pass.
_COARSE_CELLS = 128
# Quantized coordinates are packed 21 bits per axis into one int64 sort key.
_BITS = 21


def weld_vertices(vertices, tolerance=None):
    """Merge vertices whose positions coincide within a tolerance.

    Parameters
    ----------
    vertices : (n, 3) float
        Positions, any length unit.
    tolerance : float or None
        Merge distance as a fraction of the bounding-box diagonal of ``vertices``
        (``None``: `WELD_TOLERANCE` = 1e-6). ``0`` merges bitwise-equal positions only.

    Returns
    -------
    unique_vertices : (u, 3) float64
        One position per merged vertex: that of its first member, in order of first
        occurrence (no duplicates in, ``vertices`` out unchanged).
    inverse : (n,) int64
        ``unique_vertices[inverse]`` gives back each original vertex's merged position.

    Notes
    -----
    With ``t = tolerance × diagonal``, two vertices closer than ``t`` in every coordinate
    are always merged, and two vertices are merged directly only when closer than ``2t``
    in every coordinate; merging is transitive (chains of close vertices become one).
    Method: positions are quantized on eight grids of cell side ``2t`` offset by ``t``
    along each combination of axes; any pair closer than ``t`` per axis shares a cell in
    at least one grid, and vertices sharing a cell are joined by connected components.
    Vertices alone in a coarse screening cell skip this pass, so a mesh without seams
    costs one sort.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"weld_vertices: vertices must have shape (n, 3), got {v.shape}")
    # a finite sum proves every entry finite; only a non-finite sum needs the full check
    if not np.isfinite(v.sum()) and not np.isfinite(v).all():
        raise InputError("weld_vertices: vertices contain NaN or infinite positions")
    rel = WELD_TOLERANCE if tolerance is None else float(tolerance)
    if not np.isfinite(rel) or rel < 0:
        raise InputError(f"weld_vertices: tolerance must be a finite number >= 0, got {tolerance}")
    n = len(v)
    if n == 0:
        return v.copy(), np.zeros(0, dtype=np.int64)

    # column-wise: numpy's axis-0 reduction over (n, 3) rows is several times slower
    lo = np.array([c.min() for c in v.T])
    extent = np.array([c.max() for c in v.T]) - lo
    tol = rel * float(np.linalg.norm(extent))
    if tol == 0:
        labels = _exact_labels(v)
    else:
        # cell coordinates fit 21 bits per axis unless the tolerance is tiny for the extent
        packed = bool(np.all(extent / tol < 2.0**_BITS))
        # the numba kernel from kernel_switch.KERNEL_VERTICES on (below, the numpy path: the same labels)
        kernels = kernel_module("dwskin._weld_kernels") if packed and one_pass_kernels(n) else None
        labels = kernels.grid_labels(v - lo, tol) if kernels is not None else _grid_labels(v - lo, tol, packed)
    return _first_occurrence(v, labels)


def weld_mesh(positions, faces) -> tuple[np.ndarray, np.ndarray]:
    """A mesh's seams closed: what the loader stores on each primitive.

    Parameters
    ----------
    positions : (n, 3) float   vertex positions
    faces : (m, 3) int64       triangles over them

    Returns
    -------
    inverse : (n,) int64       the welded vertex of each vertex (`weld_vertices`, default tolerance)
    welded_faces : (m, 3) int64  ``inverse[faces]``
    """
    inverse = weld_vertices(positions)[1]
    return inverse, inverse[faces]


def weld_faces(faces, inverse):
    """Re-index triangles onto welded vertices.

    Parameters
    ----------
    faces : (m, 3) int
        Vertex indices into the original (unwelded) vertices.
    inverse : (n,) int
        The map returned by `weld_vertices`.

    Returns
    -------
    (m, 3) int64
        ``inverse[faces]``. Triangles whose corners merged keep a repeated index; they are
        not removed here (curvature skips them).
    """
    f = np.asarray(faces)
    inv = np.asarray(inverse, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"weld_faces: faces must have shape (m, 3), got {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= len(inv)):
        raise InputError(
            f"weld_faces: faces index vertices outside 0..{len(inv) - 1}",
            hint="faces and inverse must come from the same vertex array",
        )
    return inv[f.astype(np.int64, copy=False)]


def _exact_labels(v):
    """Per row of (n, 3) ``v``, the smallest index of a bitwise-equal row."""
    # +0.0 turns -0.0 into 0.0 so the two zeros compare equal bytewise
    rows = np.ascontiguousarray(v + 0.0).view(np.dtype((np.void, 24))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    return first[inverse.ravel()].astype(np.int64)


def _pack(q):
    """(k, 3) non-negative int64 cell coordinates -> (k,) int64 keys, 21 bits per axis."""
    return (q[:, 0] << (2 * _BITS)) | (q[:, 1] << _BITS) | q[:, 2]


def _first_of_cell(q, packed):
    """Per row of (k, 3) int64 cell coordinates, the smallest row index in the same cell."""
    if packed:
        _, first, inverse = np.unique(_pack(q), return_index=True, return_inverse=True)
    else:
        _, first, inverse = np.unique(q, axis=0, return_index=True, return_inverse=True)
    return first[inverse.ravel()]


def _in_shared_cell(q, packed):
    """(k,) bool: the row of (k, 3) int64 cell coordinates occurs more than once."""
    if not packed:
        first = _first_of_cell(q, packed)
        shared = first != np.arange(len(q))
        shared[first[shared]] = True
        return shared
    keys = _pack(q)
    s = np.sort(keys)
    if not np.any(s[1:] == s[:-1]):
        return np.zeros(len(q), dtype=bool)
    # a key's count from the sorted keys (np.isin's np.unique would import numpy.ma: ~12 ms)
    return np.searchsorted(s, keys, side="right") - np.searchsorted(s, keys, side="left") > 1


def _grid_labels(p, tol, packed):
    """Per point of (n, 3) ``p`` (origin at the bbox corner), the smallest index of its
    weld component."""
    n = len(p)
    labels = np.arange(n, dtype=np.int64)

    scaled = p / (_COARSE_CELLS * tol)
    cq = np.floor(scaled).astype(np.int64)
    frac = scaled - cq
    margin = 1.0 / _COARSE_CELLS
    near_face = np.zeros(n, dtype=bool)
    for axis in range(3):
        near_face |= (frac[:, axis] < margin) | (frac[:, axis] > 1.0 - margin)
    shared = _in_shared_cell(cq, packed)
    todo = np.flatnonzero(shared | near_face)
    if len(todo) < 2:
        return labels

    sub = p[todo]
    k = len(sub)
    h = 2.0 * tol
    shifts = tol * np.array(list(np.ndindex(2, 2, 2)), dtype=np.float64)
    links = np.concatenate([_first_of_cell(np.floor((sub + s) / h).astype(np.int64), packed) for s in shifts])
    # todo is ascending, so a component's smallest member is its smallest original index
    labels[todo] = todo[component_minima(np.tile(np.arange(k), len(shifts)), links, k)]
    return labels


def component_minima(a, b, n: int) -> np.ndarray:
    """(n,) int64: for each node of the undirected graph on ``n`` nodes with edges ``a[e] – b[e]``
    ((e,) int), the smallest node of its connected component.

    Min-label hooking with pointer jumping (Shiloach–Vishkin): each label is a node of the same
    component no larger than the node, and a root is a node labelled itself; every round hooks,
    for each edge whose ends' roots differ, the larger root onto the smaller, then jumps every
    label to its label's label until none moves. Each round is a few vectorised passes, and a
    weld's components (seam copies, short chains) take one or two; scipy's
    ``connected_components`` would cost its import (~0.15 s) in a command that needs nothing
    else of scipy.sparse.
    """
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    label = np.arange(n, dtype=np.int64)
    while True:
        la, lb = label[a], label[b]
        moved = la != lb
        if not moved.any():
            return label
        la, lb = la[moved], lb[moved]
        low = np.minimum(la, lb)
        np.minimum.at(label, np.maximum(la, lb), low)
        while True:  # pointer jumping: every node straight to its root
            jumped = label[label]
            if np.array_equal(jumped, label):
                break
            label = jumped


def _first_occurrence(v, labels):
    """Unique positions in first-occurrence order and the (n,) map, from labels that hold
    each vertex's smallest same-component index."""
    is_first = labels == np.arange(len(labels))
    rank = np.cumsum(is_first) - 1
    return v[is_first], rank[labels].astype(np.int64)


def first_copies(inverse: np.ndarray) -> np.ndarray:
    """(u,) int64 index of the first original vertex in each welded group.

    Every copy of a welded vertex is skinned alike, so ``positions[first_copies(inverse)]``
    is the welded mesh's vertex array for any frame.
    """
    inverse = np.asarray(inverse, dtype=np.int64)
    first = np.zeros(int(inverse.max()) + 1 if inverse.size else 0, dtype=np.int64)
    # assigning in reverse leaves the smallest index of each group
    first[inverse[::-1]] = np.arange(inverse.size, dtype=np.int64)[::-1]
    return first
