"""Gaussian curvature (Meyer et al. 2002) and vertex welding against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from dwskin.curvature import angle_defect, corner_angles, gaussian_curvature, mixed_voronoi_area
from dwskin import kernel_switch
from dwskin.errors import InputError
from dwskin.weld import weld_faces, weld_vertices

TAU = 2.0 * np.pi


# --- meshes built in code ----------------------------------------------------------------


def grid_faces(rows, cols, wrap_cols=False, wrap_rows=False):
    """Two triangles per cell of a rows × cols vertex grid (index i * cols + j)."""
    ci = rows if wrap_rows else rows - 1
    cj = cols if wrap_cols else cols - 1
    i, j = np.meshgrid(np.arange(ci), np.arange(cj), indexing="ij")
    a = i * cols + j
    b = ((i + 1) % rows) * cols + j
    c = ((i + 1) % rows) * cols + (j + 1) % cols
    d = i * cols + (j + 1) % cols
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([a, c, d], -1).reshape(-1, 3)]).astype(np.int64)


def uv_sphere(radius, n_lat, n_lon, split=False):
    """UV sphere. ``split=False``: one vertex per point, a single pole vertex each end.
    ``split=True``: as exporters write it, a seam column at longitude 2π duplicating
    longitude 0 and one pole vertex per column; faces index the copies.
    Returns vertices, faces, and the polar angle of each vertex."""
    theta = np.linspace(0.0, np.pi, n_lat + 1)
    cols = n_lon + 1 if split else n_lon
    phi = np.linspace(0.0, TAU, n_lon + 1)[:cols]
    if split:
        t, p = np.meshgrid(theta, phi, indexing="ij")
        v = radius * np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)
        f = grid_faces(n_lat + 1, cols)
        return v.reshape(-1, 3), f, t.ravel()
    t, p = np.meshgrid(theta[1:-1], phi, indexing="ij")
    ring = radius * np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)
    v = np.concatenate([[[0, 0, radius]], ring.reshape(-1, 3), [[0, 0, -radius]]])
    body = grid_faces(n_lat - 1, n_lon, wrap_cols=True) + 1
    j = np.arange(n_lon)
    top = np.stack([np.zeros(n_lon, int), 1 + j, 1 + (j + 1) % n_lon], -1)
    last = len(v) - 1
    base = 1 + (n_lat - 2) * n_lon
    bottom = np.stack([np.full(n_lon, last), base + (j + 1) % n_lon, base + j], -1)
    polar = np.concatenate([[0.0], t.ravel(), [np.pi]])
    return v, np.concatenate([top, body, bottom]).astype(np.int64), polar


def torus(big_r, small_r, nu, nv):
    u = np.linspace(0, TAU, nu, endpoint=False)
    w = np.linspace(0, TAU, nv, endpoint=False)
    uu, ww = np.meshgrid(u, w, indexing="ij")
    rad = big_r + small_r * np.cos(ww)
    v = np.stack([rad * np.cos(uu), rad * np.sin(uu), small_r * np.sin(ww)], -1).reshape(-1, 3)
    return v, grid_faces(nu, nv, wrap_cols=True, wrap_rows=True), ww.ravel()


def split_cube(k):
    """Unit cube [0, 1]³, each face a separate k × k grid (seams duplicated, as glTF)."""
    s = np.linspace(0.0, 1.0, k + 1)
    a, b = (c.ravel() for c in np.meshgrid(s, s, indexing="ij"))
    one, zero = np.ones_like(a), np.zeros_like(a)
    sides = [np.stack(c, -1) for c in [
        (a, b, zero), (a, b, one), (a, zero, b), (a, one, b), (zero, a, b), (one, a, b)]]
    faces = [grid_faces(k + 1, k + 1) + i * (k + 1) ** 2 for i in range(6)]
    return np.concatenate(sides), np.concatenate(faces)


def flat_grid(n, jitter, rng):
    """n × n grid in the z = 0 plane, interior vertices moved in-plane at random."""
    s = np.linspace(0.0, 1.0, n)
    x, y = (c.ravel() for c in np.meshgrid(s, s, indexing="ij"))
    v = np.stack([x, y, np.zeros_like(x)], -1)
    i, j = np.divmod(np.arange(n * n), n)
    inner = (i > 0) & (i < n - 1) & (j > 0) & (j < n - 1)
    v[inner, :2] += rng.uniform(-jitter, jitter, (inner.sum(), 2)) / (n - 1)
    return v, grid_faces(n, n), i, j


# --- curvature against closed forms --------------------------------------------------------


def test_sphere_curvature_is_one_over_r_squared():
    r = 2.5
    v, f, polar = uv_sphere(r, 40, 80)
    k = gaussian_curvature(v, f)
    # the pole fans are long thin triangles, where the mixed area is no consistent
    # estimate of the vertex area; away from them the estimate converges as O(h²)
    away = (polar > 0.15 * np.pi) & (polar < 0.85 * np.pi)
    rel = np.abs(k[away] * r**2 - 1.0)
    assert np.median(rel) < 0.01
    assert np.isfinite(k).all()


def test_torus_curvature_matches_cos_v_formula():
    big_r, small_r = 2.0, 0.7
    v, f, w = torus(big_r, small_r, 64, 32)
    k = gaussian_curvature(v, f)
    truth = np.cos(w) / (small_r * (big_r + small_r * np.cos(w)))
    err = np.abs(k - truth) / np.abs(truth).max()
    # edge length h ≈ 2π·0.7/32: an O(h²) error of about 0.1 % of max|K|
    assert np.median(err) < 0.005
    assert err.max() < 0.01


def test_open_cylinder_is_flat_everywhere():
    n_ring, n_rows, r = 24, 10, 0.8
    phi = np.linspace(0, TAU, n_ring, endpoint=False)
    zz, pp = np.meshgrid(np.linspace(0.0, 3.0, n_rows), phi, indexing="ij")
    v = np.stack([r * np.cos(pp), r * np.sin(pp), zz], -1).reshape(-1, 3)
    f = grid_faces(n_rows, n_ring, wrap_cols=True)
    k = gaussian_curvature(v, f)
    # each strip is a planar rectangle: 4 right angles inside, 2 at an end ring (π rule)
    np.testing.assert_allclose(k, 0.0, atol=1e-9)


def test_gauss_bonnet_sphere_cube_torus():
    # Σ K·A = Σ defect = 2πχ exactly for the discrete defect
    for (v, f), chi in [
        (uv_sphere(1.3, 17, 23)[:2], 2),
        (split_cube(4), 2),
        (torus(3.0, 1.0, 31, 17)[:2], 0),
    ]:
        k, area = gaussian_curvature(v, f, return_area=True)
        _, inverse = weld_vertices(v)
        first = np.unique(inverse, return_index=True)[1]  # one copy per welded vertex
        assert abs(np.sum(k[first] * area[first]) - TAU * chi) < 1e-9


def test_cube_corners_have_defect_half_pi():
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    np.testing.assert_allclose(angle_defect(v, f), np.pi / 2, rtol=0, atol=1e-12)
    # split cube: corners π/2, edges and face interiors 0, on every seam copy
    v, f = split_cube(3)
    k, area = gaussian_curvature(v, f, return_area=True)
    corner = np.isin(v, (0.0, 1.0)).all(axis=1)
    np.testing.assert_allclose((k * area)[corner], np.pi / 2, atol=1e-12)
    np.testing.assert_allclose(k[~corner], 0.0, atol=1e-9)


def test_flat_grid_zero_inside_and_pi_rule_on_boundary():
    rng = np.random.default_rng(7)
    n = 12
    # at most 0.2 cell per axis: no triangle folds over, about half turn obtuse
    v, f, i, j = flat_grid(n, 0.2, rng)
    assert (corner_angles(v, f).max(axis=1) > np.pi / 2).sum() > len(f) // 4
    defect = angle_defect(v, f)
    edge_i, edge_j = (i == 0) | (i == n - 1), (j == 0) | (j == n - 1)
    corner = edge_i & edge_j
    # straight boundary: Σθ = π there, so π − Σθ = 0; grid corners: π − π/2
    np.testing.assert_allclose(defect[~corner], 0.0, atol=1e-12)
    np.testing.assert_allclose(defect[corner], np.pi / 2, atol=1e-12)
    assert abs(defect.sum() - TAU) < 1e-9  # disc: χ = 1
    np.testing.assert_allclose(gaussian_curvature(v, f)[~corner], 0.0, atol=1e-9)


def test_corner_angles_of_a_right_triangle():
    v = np.array([[0.0, 0, 0], [3, 0, 0], [0, 4, 0]])
    np.testing.assert_allclose(corner_angles(v, [[0, 1, 2]]),
                               [[np.pi / 2, np.arctan2(4, 3), np.arctan2(3, 4)]], rtol=1e-14)
    # right angle: the Voronoi region is half the triangle (circumcentre on the hypotenuse)
    np.testing.assert_allclose(mixed_voronoi_area(v, [[0, 1, 2]]), [3.0, 1.5, 1.5], rtol=1e-12)


def test_obtuse_triangle_area_split():
    v = np.array([[0.0, 0, 0], [4, 0, 0], [2, 0.5, 0]])  # obtuse at vertex 2, area 1
    np.testing.assert_allclose(mixed_voronoi_area(v, [[0, 1, 2]]), [0.25, 0.25, 0.5], rtol=1e-12)


def test_equilateral_voronoi_is_a_third():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    np.testing.assert_allclose(mixed_voronoi_area(v, [[0, 1, 2]]), np.sqrt(3) / 12, rtol=1e-12)


def test_edge_reciprocal_sum_by_hand():
    from dwskin.curvature import edge_reciprocal_sum

    # a 3-4-5 right triangle: each corner's two edges; vertex 3 is in no triangle
    v = np.array([[0.0, 0, 0], [3, 0, 0], [0, 4, 0], [9, 9, 9]])
    np.testing.assert_allclose(edge_reciprocal_sum(v, [[0, 1, 2]]),
                               [1 / 3 + 1 / 4, 1 / 3 + 1 / 5, 1 / 4 + 1 / 5, 0.0], rtol=1e-15)
    # two triangles sharing the edge 0-2: its ends count it once per triangle
    v = np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0], [-2, 0, 0]])
    d = 1 / np.hypot(2, 2)
    np.testing.assert_allclose(edge_reciprocal_sum(v, [[0, 1, 2], [0, 2, 3]]),
                               [2 * (0.5 + 0.5), 0.5 + d, 2 * (0.5 + d), 0.5 + d], rtol=1e-15)
    # a zero-length edge (a repeated position) adds nothing instead of infinity
    v = np.array([[0.0, 0, 0], [0, 0, 0], [1, 0, 0]])
    np.testing.assert_allclose(edge_reciprocal_sum(v, [[0, 1, 2]]), [1.0, 1.0, 2.0], rtol=1e-15)


def test_edge_reciprocal_sum_equals_the_norm_of_each_edge_bit_for_bit():
    from dwskin.curvature import edge_reciprocal_sum

    rng = np.random.default_rng(3)
    v = rng.normal(size=(3000, 3)) * 1e3
    f = rng.integers(0, 3000, (20000, 3))  # more faces than a block, repeated indices included
    edge = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2)  # edge i: corner i to corner i + 1
    recip = np.zeros_like(edge)
    np.divide(1.0, edge, out=recip, where=edge > 0)
    reference = sum(np.bincount(f[:, i], weights=recip[:, i] + recip[:, (i + 2) % 3], minlength=len(v))
                    for i in range(3))
    np.testing.assert_array_equal(edge_reciprocal_sum(v, f), reference)


# --- seams --------------------------------------------------------------------------------


def test_split_sphere_gives_welded_values_at_every_copy():
    r, n_lat, n_lon = 1.7, 20, 32
    v_split, f_split, _ = uv_sphere(r, n_lat, n_lon, split=True)
    v, f, _ = uv_sphere(r, n_lat, n_lon)
    k_split = gaussian_curvature(v_split, f_split)
    k = gaussian_curvature(v, f, weld=False)
    # copy (row i, column j) of the split sphere is welded vertex: pole, or ring (i-1, j mod n)
    i, j = np.divmod(np.arange(len(v_split)), n_lon + 1)
    target = np.where(i == 0, 0, np.where(i == n_lat, len(v) - 1, 1 + (i - 1) * n_lon + j % n_lon))
    np.testing.assert_allclose(k_split, k[target], rtol=1e-9)
    # without the weld, the seam and the split poles are boundaries: different values
    assert not np.allclose(gaussian_curvature(v_split, f_split, weld=False), k[target])


# --- libigl ---------------------------------------------------------------------------------


def _perturbed_sphere(rng):
    v, f, _ = uv_sphere(1.0, 14, 22)
    v = v * rng.uniform(0.8, 1.2, (len(v), 1)) + rng.normal(0, 0.04, v.shape)
    return v, f


def _bumpy_grid(rng):
    v, f, _, _ = flat_grid(15, 0.45, rng)
    v[:, 2] = rng.normal(0, 0.03, len(v))
    v[:, :2] += rng.normal(0, 0.01, (len(v), 2))
    return v, f


@pytest.mark.parametrize("make", [_perturbed_sphere, _bumpy_grid])
def test_agrees_with_libigl(make):
    igl = pytest.importorskip("igl")
    rng = np.random.default_rng(3)
    v, f = make(rng)
    theta = corner_angles(v, f)
    assert (theta.max(axis=1) > np.pi / 2).sum() > len(f) // 10  # obtuse triangles present
    mass = igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_VORONOI).diagonal()
    np.testing.assert_allclose(mixed_voronoi_area(v, f), mass, rtol=1e-6)
    # libigl uses 2π at every vertex; the boundary rule uses π
    boundary = np.zeros(len(v), dtype=bool)
    boundary[np.asarray(igl.boundary_loop(f), dtype=np.int64)] = True  # empty when closed
    defect_igl = igl.gaussian_curvature(v, f) - np.pi * boundary
    np.testing.assert_allclose(angle_defect(v, f), defect_igl, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(gaussian_curvature(v, f, weld=False), defect_igl / mass,
                               rtol=1e-6, atol=1e-9)


# --- degenerate input -----------------------------------------------------------------------


def test_degenerate_triangles_give_finite_values():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [5, 5, 5], [0.5, 0, 0]])
    f = np.array([
        [0, 1, 2],   # a real triangle
        [0, 0, 1],   # repeated vertex
        [0, 5, 1],   # collinear: zero area
        [1, 3, 3],   # repeated vertex, vertex 3 only in degenerate faces
    ])
    k, area = gaussian_curvature(v, f, return_area=True)
    assert np.isfinite(k).all() and np.isfinite(area).all()
    assert k[4] == 0.0 and area[4] == 0.0       # unreferenced
    assert k[3] == 0.0                          # in degenerate triangles only
    assert k[5] == 0.0 and area[5] == 0.0       # zero area
    np.testing.assert_allclose(corner_angles(v, f[2:3]), [[0.0, np.pi, 0.0]], atol=1e-15)
    assert np.isfinite(corner_angles(v, f)).all()
    np.testing.assert_allclose(area[:3].sum(), 0.5, rtol=1e-12)


def test_bad_input_raises_input_error():
    v = np.zeros((3, 3))
    with pytest.raises(InputError, match="faces"):
        gaussian_curvature(v, [[0, 1, 3]])
    with pytest.raises(InputError, match="vertices"):
        gaussian_curvature(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(InputError, match="NaN"):
        gaussian_curvature(np.full((3, 3), np.nan), [[0, 1, 2]])


# --- welding --------------------------------------------------------------------------------


def test_weld_merges_within_tolerance_across_cell_boundaries():
    rng = np.random.default_rng(11)
    base = rng.uniform(-1, 1, (2000, 3))
    diag = np.linalg.norm(np.ptp(base, axis=0))
    tol = 1e-6 * diag
    # copies closer than tol in every coordinate must merge wherever the grid cells fall
    copies = base + rng.uniform(-0.99, 0.99, base.shape) * tol
    v = np.concatenate([base, copies])
    unique, inverse = weld_vertices(v)
    assert len(unique) == len(base)
    np.testing.assert_array_equal(inverse, np.tile(np.arange(len(base)), 2))
    np.testing.assert_array_equal(unique, base)  # first occurrence kept, in order


def test_weld_keeps_points_farther_than_twice_the_tolerance():
    rng = np.random.default_rng(12)
    base = rng.uniform(-1, 1, (500, 3))
    tol = 1e-6 * np.linalg.norm(np.ptp(base, axis=0))
    v = np.concatenate([base, base + 2.01 * tol * np.array([1.0, 0, 0])])
    unique, inverse = weld_vertices(v)
    assert len(unique) == len(v)
    np.testing.assert_array_equal(inverse, np.arange(len(v)))


def test_weld_zero_tolerance_and_faces():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [-0.0, 0, 0], [1, 0, 1e-12]])
    unique, inverse = weld_vertices(v, tolerance=0)
    np.testing.assert_array_equal(inverse, [0, 1, 0, 2])
    np.testing.assert_array_equal(weld_faces([[0, 1, 3], [2, 3, 1]], inverse),
                                  [[0, 1, 2], [0, 2, 1]])
    with pytest.raises(InputError):
        weld_faces([[0, 1, 4]], inverse)
    assert weld_vertices(np.zeros((0, 3)))[0].shape == (0, 3)


def _weld_cases():
    rng = np.random.default_rng(13)
    base = rng.uniform(-1, 1, (3000, 3))
    tol = 1e-6 * np.linalg.norm(np.ptp(base, axis=0))
    near = base[rng.integers(0, 3000, 1500)] + rng.uniform(-1.9, 1.9, (1500, 3)) * tol
    # chains: each point 1.5 tol from the one before, merged transitively through their neighbours
    chain = base[:50, None] + np.arange(6)[None, :, None] * np.array([1.5 * tol, 0, 0])
    grid = np.stack(np.meshgrid(*[np.linspace(0, 1, 12)] * 3), -1).reshape(-1, 3)  # on cell faces
    yield "random copies", np.concatenate([base, near, base[:200]])
    yield "chains", np.concatenate([base, chain.reshape(-1, 3)])
    yield "grid", np.concatenate([grid, grid + 3e-7, grid - 6e-7])
    from dwskin.gltf import load_asset
    from tests.paths import ASSET_FILES

    for path in ASSET_FILES:
        if path.suffix == ".glb" and path.parent.name in ("CesiumMan", "Fox"):
            yield path.name, load_asset(path).primitives[0].positions


@pytest.mark.parametrize("name, v", list(_weld_cases()), ids=lambda x: x if isinstance(x, str) else "")
def test_weld_kernel_equals_the_numpy_weld(name, v, monkeypatch):
    """The numba weld (hash tables, union-find) gives exactly the numpy weld's merges and order."""
    monkeypatch.setenv("DWSKIN_NO_NUMBA", "1")
    unique_np, inverse_np = weld_vertices(v)
    monkeypatch.setenv("DWSKIN_NO_NUMBA", "0")
    monkeypatch.setattr(kernel_switch, "KERNEL_VERTICES", 0)  # the kernel at every size, not only large meshes
    unique, inverse = weld_vertices(v)
    np.testing.assert_array_equal(inverse, inverse_np)
    np.testing.assert_array_equal(unique, unique_np)
    assert len(unique) < len(v)  # the case has merges to get right


def test_curvature_with_the_weld_given_equals_welding_inside():
    v, f, _ = uv_sphere(1.3, 12, 20, split=True)  # seam and pole copies to merge
    unique, inverse = weld_vertices(v)
    assert len(unique) < len(v)
    k, area = gaussian_curvature(v, f, return_area=True)
    k2, area2 = gaussian_curvature(v, f, return_area=True, weld_inverse=inverse)
    np.testing.assert_array_equal(k2, k)
    np.testing.assert_array_equal(area2, area)
