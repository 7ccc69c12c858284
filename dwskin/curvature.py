"""Discrete Gaussian curvature of triangle meshes in (n, 3) float / (m, 3) int form.

Meyer, Desbrun, Schröder, Barr, "Discrete Differential-Geometry Operators for Triangulated
2-Manifolds" (2002), the operator of the paper's §4 eq. 6:
``K(v) = (2π − Σθ_j) / A_mixed(v)``, with π instead of 2π at boundary vertices.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .weld import first_copies, weld_faces, weld_vertices


def corner_angles(vertices, faces):
    """Interior angle at each corner of each triangle.

    Parameters
    ----------
    vertices : (n, 3) float
        Positions, any length unit.
    faces : (m, 3) int
        Vertex indices per triangle.

    Returns
    -------
    (m, 3) float64
        Radians; column ``i`` is the angle at ``faces[:, i]``:
        ``θ = atan2(|e_a × e_b|, e_a · e_b)`` for the two edges leaving the corner, the dot
        product taken by the law of cosines ``(|e_a|² + |e_b|² − |e_opp|²) / 2``. The
        atan2 form is exact near 0 and π where ``arccos`` loses digits, and is finite for
        degenerate triangles: a collinear triangle gives (0, 0, π), a repeated vertex 0.
    """
    v, f = _check_mesh(vertices, faces, "corner_angles")
    return _corner_terms(v, f)[0].T


def angle_defect(vertices, faces):
    """Angle defect per vertex: ``2π − Σθ`` inside, ``π − Σθ`` on the boundary.

    Parameters
    ----------
    vertices : (n, 3) float
        Positions, any length unit.
    faces : (m, 3) int
        Vertex indices per triangle (the mesh is taken as given: no welding).

    Returns
    -------
    (n,) float64
        Radians. ``Σθ`` sums the corner angles (`corner_angles`) of the triangles at the
        vertex. A boundary vertex lies on an edge used by exactly one triangle. Triangles
        with a repeated vertex index are ignored. A vertex in no triangle gets ``2π``
        (empty sum), so ``Σ defect = 2π χ`` holds with isolated points counted in χ.
    """
    v, f = _check_mesh(vertices, faces, "angle_defect")
    f = _proper(f)
    angles, _, keys = _corner_terms(v, f, edge_keys=True)
    return _defect(len(v), f, angles, keys)


def mixed_voronoi_area(vertices, faces):
    """Mixed Voronoi area per vertex (Meyer, Desbrun, Schröder, Barr 2002, Fig. 4).

    Parameters
    ----------
    vertices : (n, 3) float
        Positions, any length unit.
    faces : (m, 3) int
        Vertex indices per triangle (no welding).

    Returns
    -------
    (n,) float64
        Area in length² units. Per triangle with area ``A``: if no angle is obtuse, the
        Voronoi region ``(1/8) Σ |e|² cot θ_opposite`` over the two edges at the corner;
        if one angle is obtuse (cos θ < 0), ``A/2`` to that corner and ``A/4`` to the
        other two. Right angles take the Voronoi branch (both branches agree there).
        Equals the diagonal of libigl's ``massmatrix(V, F, MASSMATRIX_TYPE_VORONOI)``.
        Zero-area triangles add nothing; vertices in no triangle get 0.
    """
    v, f = _check_mesh(vertices, faces, "mixed_voronoi_area")
    f = _proper(f)
    return _scatter(len(v), f, _corner_terms(v, f)[1])


def gaussian_curvature(vertices, faces, weld=True, return_area=False, tolerance=None, weld_inverse=None):
    """Discrete Gaussian curvature per vertex, ``K = angle_defect / mixed_voronoi_area``.

    Parameters
    ----------
    vertices : (n, 3) float
        Positions, any length unit.
    faces : (m, 3) int
        Vertex indices per triangle.
    weld : bool
        Merge coincident positions first (`dwskin.weld.weld_vertices`) so a mesh split at
        UV/normal seams is one surface; results are mapped back to every original vertex,
        so all copies of a seam vertex get the same value. ``False`` takes the topology
        as given (faster; open seams then count as boundaries).
    return_area : bool
        Also return the mixed Voronoi area.
    tolerance : float or None
        Weld tolerance as a fraction of the bounding-box diagonal (None: 1e-6).
    weld_inverse : (n,) int or None
        The weld already made (``weld_vertices(vertices, tolerance)[1]``), used instead of
        welding again.

    Returns
    -------
    K : (n,) float64
        1 / length². ``K = (2π − Σθ) / A_mixed`` (π at boundary vertices; Meyer et al.
        2002). Vertices with zero mixed area (in no triangle, or only in zero-area
        triangles) get 0, never NaN or infinity.
    area : (n,) float64, only with ``return_area``
        ``A_mixed`` of the welded vertex each original vertex maps to (seam copies share
        it, so sum it over welded vertices, not over copies).
    """
    v, f = _check_mesh(vertices, faces, "gaussian_curvature")
    if weld:
        if weld_inverse is None:
            unique, inverse = weld_vertices(v, tolerance)
        else:
            inverse = np.asarray(weld_inverse, dtype=np.int64)
            unique = v[first_copies(inverse)]
        if len(unique) == len(v):
            # no duplicates: inverse is the identity, skip the gathers
            weld = False
        else:
            v, f = unique, weld_faces(f, inverse)
    f = _proper(f)
    angles, corner_area, keys = _corner_terms(v, f, edge_keys=True)
    defect = _defect(len(v), f, angles, keys)
    area = _scatter(len(v), f, corner_area)
    k = np.zeros(len(v))
    np.divide(defect, area, out=k, where=area > 0)
    if weld:
        k, area = k[inverse], area[inverse]
    return (k, area) if return_area else k


def edge_reciprocal_sum(vertices, faces):
    """Per vertex, ``Σ (1/ℓ_a + 1/ℓ_b)`` over its corners' two edges (the rounding bound of
    :func:`dwskin.weights.curvature_noise`).

    Parameters
    ----------
    vertices : (n, 3) float
        Positions, any length unit.
    faces : (m, 3) int
        Vertex indices per triangle (no welding, no check for repeated indices).

    Returns
    -------
    (n,) float64
        1 / length. An edge of zero length adds 0; a vertex in no triangle gets 0.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    x, y, z = (np.ascontiguousarray(c) for c in v.T)
    ft = np.ascontiguousarray(f.T)
    per_corner = np.empty((3, len(f)))
    for start in range(0, len(f), _BLOCK):
        idx = ft[:, start:start + _BLOCK]
        px, py, pz = x[idx], y[idx], z[idx]
        # edge i runs from corner i to corner i + 1; corner i's other edge is edge i + 2
        dx, dy, dz = px[_NEXT] - px, py[_NEXT] - py, pz[_NEXT] - pz
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        recip = np.zeros_like(length)
        np.divide(1.0, length, out=recip, where=length > 0)
        np.add(recip, recip[_PREV], out=per_corner[:, start:start + idx.shape[1]])
    return _scatter(len(v), f, per_corner)


# --- internals -------------------------------------------------------------------------


def _check_mesh(vertices, faces, name):
    """(n, 3) float64 and (m, 3) int64 arrays, or an InputError naming the argument."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"{name}: vertices must have shape (n, 3), got {v.shape}")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"{name}: faces must have shape (m, 3), got {f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"{name}: faces must be integer vertex indices, got {f.dtype}")
    f = f.astype(np.int64, copy=False)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(f"{name}: faces index vertices outside 0..{len(v) - 1}")
    # a finite sum proves every entry finite; only a non-finite sum needs the full check
    if not np.isfinite(v.sum()) and not np.isfinite(v).all():
        raise InputError(f"{name}: vertices contain NaN or infinite positions")
    return v, f


def _proper(f):
    """Faces without a repeated index: a triangle (a, a, b) spans no surface (strip
    padding, or two corners merged by welding) and would miscount edge uses."""
    bad = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    return f[~bad] if bad.any() else f


# Faces per block: every temporary of a block stays in the L2 cache, which makes the
# dozens of elementwise passes several times faster than on whole (m,) arrays.
_BLOCK = 8192
# corner i's two neighbours, i + 1 and i + 2 (mod 3)
_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def _corner_terms(v, f, edge_keys=False):
    """Corner angles and mixed-area shares of every triangle, block by block.

    Parameters
    ----------
    v : (n, 3) float64
    f : (m, 3) int64, no repeated index within a row
    edge_keys : bool
        Also return the undirected edge key ``min·n + max`` of edge ``(f[:, i], f[:, i+1])``.

    Returns
    -------
    angles : (3, m) float64
        ``θ_i = atan2(2A, d_i)`` with ``d_i = (s_j + s_k − s_i) / 2`` the dot product of the
        two edges at corner i (law of cosines on squared lengths ``s``, as libigl does) and
        ``2A = |e_1 × e_2|``.
    areas : (3, m) float64
        Mixed Voronoi share (Meyer et al. 2002): non-obtuse triangle
        ``(1/8)(s_j cot θ_j + s_k cot θ_k)`` with ``cot θ = d / 2A``; a triangle with
        ``d_i < 0`` at some corner gives ``A/2`` there and ``A/4`` elsewhere; 0 when A = 0.
    keys : (3, m) int64, only with ``edge_keys``
    """
    n, m = len(v), len(f)
    x, y, z = (np.ascontiguousarray(c) for c in v.T)
    ft = np.ascontiguousarray(f.T)
    angles = np.empty((3, m))
    areas = np.empty((3, m))
    keys = np.empty((3, m), dtype=np.int64) if edge_keys else None
    for start in range(0, m, _BLOCK):
        idx = ft[:, start:start + _BLOCK]
        px, py, pz = x[idx], y[idx], z[idx]
        # edge i is opposite corner i: p[i+2] - p[i+1]
        ex, ey, ez = px[_PREV] - px[_NEXT], py[_PREV] - py[_NEXT], pz[_PREV] - pz[_NEXT]
        s = ex * ex + ey * ey + ez * ez
        d = 0.5 * (s[_NEXT] + s[_PREV] - s)
        cx = ey[1] * ez[2] - ez[1] * ey[2]
        cy = ez[1] * ex[2] - ex[1] * ez[2]
        cz = ex[1] * ey[2] - ey[1] * ex[2]
        dbl = np.sqrt(cx * cx + cy * cy + cz * cz)
        block = slice(start, start + idx.shape[1])
        np.arctan2(dbl, d, out=angles[:, block])

        inv = np.zeros_like(dbl)
        np.divide(0.125, dbl, out=inv, where=dbl > 0)
        sd = s * d
        voronoi = (sd[_NEXT] + sd[_PREV]) * inv
        obtuse = d < 0
        quarter = 0.125 * dbl
        hybrid = np.where(obtuse, 2.0 * quarter, quarter)
        np.copyto(areas[:, block], np.where(obtuse.any(axis=0), hybrid, voronoi))
        if edge_keys:
            other = idx[_NEXT]
            keys[:, block] = np.minimum(idx, other) * n + np.maximum(idx, other)
    if edge_keys:
        return angles, areas, keys
    return angles, areas


def _scatter(n, f, per_corner):
    """(n,) sums of (3, m) corner values onto the vertices ``f`` (m, 3) names."""
    # one bincount per corner column: no (3m,) concatenation, and far faster than np.add.at
    out = np.zeros(n)
    for i in range(3):
        out += np.bincount(f[:, i], weights=per_corner[i], minlength=n)
    return out


def _defect(n, f, angles, keys):
    """(n,) ``2π − Σθ``, ``π − Σθ`` at boundary vertices, from (3, m) corner angles and
    (3, m) edge keys."""
    full = np.full(n, 2.0 * np.pi)
    full[_boundary_vertices(n, keys)] = np.pi
    return full - _scatter(n, f, angles)


def _boundary_vertices(n, keys):
    """Indices of vertices on an edge used by exactly one face, from edge keys
    ``min·n + max``: a key that occurs once in the sorted list."""
    k = np.sort(keys, axis=None)
    if len(k) == 0:
        return np.zeros(0, dtype=np.int64)
    once = np.ones(len(k), dtype=bool)
    same = k[1:] == k[:-1]
    once[1:] &= ~same
    once[:-1] &= ~same
    edges = k[once]
    return np.concatenate([edges // n, edges % n])
