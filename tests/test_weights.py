"""Rotation weights on a synthetic tube arm (elbow at x = 1) and the weight transfer by hand."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dwskin.asset import Asset, Node, Skin
from dwskin.errors import OptionError
from dwskin.transforms import trs_to_matrix
from dwskin.twist import find_twist_joints, rest_global_matrices
from dwskin.weights import (DEFAULTS, WeightParams, falloff, rotation_weights, transfer_weight,
                            twist_region)

from tests.paths import ASSETS

RINGS, SEGMENTS, RADIUS = 81, 16, 0.1


def arm_asset():
    """upper (0,0,0) > fore (1,0,0) > hand (2,0,0): shoulder, elbow, wrist on the x axis."""
    nodes = []
    for i, name in enumerate(["upper", "fore", "hand"]):
        t = np.array([0.0 if i == 0 else 1.0, 0, 0])
        r, s = np.array([0, 0, 0, 1.0]), np.ones(3)
        nodes.append(Node(index=i, name=name, parent=i - 1, children=[i + 1] if i < 2 else [],
                          translation=t, rotation=r, scale=s, matrix=trs_to_matrix(t, r, s)))
    asset = Asset(path="mem", sha256="", nodes=nodes, skins=[], primitives=[], animations=[], scene_roots=[0])
    g = rest_global_matrices(asset)
    asset.skins = [Skin(index=0, name="arm", joints=np.array([0, 1, 2]), inverse_bind=np.linalg.inv(g))]
    return asset


def tube(seam_split=False):
    """Rings around the x axis from x = 0 to 2; weights blend upper→fore over x in [0.8, 1.2].

    With ``seam_split`` the first column of every ring is duplicated (a UV seam), and the
    weld map is returned too.
    """
    x = np.linspace(0.0, 2.0, RINGS)
    cols = SEGMENTS + 1 if seam_split else SEGMENTS
    a = 2 * np.pi * (np.arange(cols) % SEGMENTS) / SEGMENTS
    X, A = np.meshgrid(x, a, indexing="ij")
    pos = np.stack([X, RADIUS * np.cos(A), RADIUS * np.sin(A)], axis=-1).reshape(-1, 3)
    vid = np.arange(RINGS * cols).reshape(RINGS, cols)
    nxt = np.roll(vid, -1, axis=1) if not seam_split else vid[:, 1:]
    cur = vid if not seam_split else vid[:, :-1]
    q = [cur[:-1], nxt[:-1], nxt[1:], cur[1:]]
    faces = np.concatenate([np.stack([q[0], q[1], q[2]], -1).reshape(-1, 3),
                            np.stack([q[0], q[2], q[3]], -1).reshape(-1, 3)])
    t = np.clip((pos[:, 0] - 0.8) / 0.4, 0, 1)
    wc = t * t * (3 - 2 * t)
    joints = np.tile(np.array([0, 1, 2, 0]), (len(pos), 1))
    weights = np.stack([1 - wc, wc, np.zeros_like(wc), np.zeros_like(wc)], axis=1)
    # curvature "given": high near the elbow, small noise elsewhere
    rng = np.random.default_rng(7)
    k = 50.0 * np.exp(-((pos[:, 0] - 1.0) / 0.15) ** 2) + rng.normal(0, 0.01, len(pos))
    if seam_split:
        k = k.reshape(RINGS, cols)
        k[:, -1] = k[:, 0]
        k = k.reshape(-1)
        weld = (vid % SEGMENTS + (vid // cols) * SEGMENTS).reshape(-1)
        return pos, faces, joints, weights, k, weld
    return pos, faces, joints, weights, k


def setup():
    asset = arm_asset()
    tj = find_twist_joints(asset, ["fore"])[0]
    return asset, tj, rest_global_matrices(asset)


def test_falloff_closed_form():
    t = np.array([0.0, 0.25, 0.5, 1.0, 2.0, -0.5])
    np.testing.assert_allclose(falloff(t), [1, 1 - (3 / 16 - 2 / 64), 0.5, 0, 0, 0.5])
    np.testing.assert_allclose(falloff(t, "linear"), [1, 0.75, 0.5, 0, 0, 0.5])


def test_region_is_the_band_around_the_elbow():
    asset, tj, g = setup()
    pos, faces, joints, weights, k = tube()
    skin = asset.skins[0]
    mask, axial = twist_region(pos, joints, weights, tj, g, skin.joints, 0.5, skin.inverse_bind)
    np.testing.assert_allclose(axial, pos[:, 0] - 1.0, atol=1e-12)
    # every vertex has upper or fore weight, so R is exactly |x − 1| <= 0.5
    np.testing.assert_array_equal(mask, np.abs(pos[:, 0] - 1.0) <= 0.5 + 1e-12)
    # a vertex on the hand alone is not in R
    joints2, weights2 = joints.copy(), weights.copy()
    joints2[0], weights2[0] = [2, 0, 0, 0], [1, 0, 0, 0]
    pos2 = pos.copy()
    pos2[0] = [1.0, 0, 0.1]
    assert not twist_region(pos2, joints2, weights2, tj, g, skin.joints, 0.5, skin.inverse_bind)[0][0]


def test_rotation_weights_closed_form_without_smoothing():
    asset, tj, g = setup()
    pos, faces, joints, weights, k = tube()
    skin = asset.skins[0]
    params = WeightParams(reach=0.5, strength=0.8, curvature_threshold=1.0, smooth=0)
    j2, w2, info = rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints, params,
                                    inverse_bind=skin.inverse_bind)
    s = pos[:, 0] - 1.0
    sel = (np.abs(s) <= 0.5 + 1e-12) & (np.abs(k) > 1.0)
    t = np.clip(np.abs(s) / 0.5, 0, 1)
    beta = np.where(sel, 0.8 * (1 - (3 * t**2 - 2 * t**3)), 0.0)
    np.testing.assert_array_equal(j2, joints)
    np.testing.assert_allclose(w2[:, 0], (1 - beta) * weights[:, 0], atol=1e-12)
    np.testing.assert_allclose(w2[:, 1], weights[:, 1] + beta * weights[:, 0], atol=1e-12)
    assert info[0]["selected_vertices"] == int(sel.sum())
    assert info[0]["region_vertices"] == int((np.abs(s) <= 0.5 + 1e-12).sum())
    assert info[0]["threshold"] == 1.0
    assert info[0]["changed_vertices"] == int((sel & (weights[:, 0] > 0)).sum())


def test_rotation_weights_defaults_invariants():
    asset, tj, g = setup()
    pos, faces, joints, weights, k = tube()
    j0, w0 = joints.copy(), weights.copy()
    skin = asset.skins[0]
    j2, w2, info = rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints,
                                    inverse_bind=skin.inverse_bind)
    np.testing.assert_array_equal(joints, j0)  # inputs untouched
    np.testing.assert_array_equal(weights, w0)
    region = np.abs(pos[:, 0] - 1.0) <= 0.5 + 1e-12
    outside = ~region
    np.testing.assert_array_equal(j2[outside], joints[outside])
    np.testing.assert_array_equal(w2[outside], weights[outside])
    np.testing.assert_allclose(w2.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(w2[:, 1] >= weights[:, 1] - 1e-15)
    assert np.all(w2[:, 0] <= weights[:, 0] + 1e-15)
    gained = w2[:, 1] - weights[:, 1]
    selected = region & (np.abs(k) > info[0]["threshold"])
    assert gained[selected & (weights[:, 0] > 0.05)].min() > 0.01
    assert np.all((w2 > 0).sum(axis=1) <= 4)
    assert info[0]["changed_vertices"] == int((np.abs(w2 - weights).max(axis=1) > 1e-12).sum())
    # the default threshold is the median |K| in R
    assert info[0]["threshold"] == pytest.approx(np.percentile(np.abs(k[region]), 50))


def test_smoothing_evens_out_beta_between_neighbours():
    asset, tj, g = setup()
    pos, faces, joints, weights, k = tube()
    # checkerboard curvature: every other vertex selected
    k = np.where(np.arange(len(k)) % 2 == 0, 10.0, 0.0)
    skin = asset.skins[0]

    def worst_jump(smooth):
        p = WeightParams(curvature_threshold=1.0, smooth=smooth)
        _, w2, _ = rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints, p,
                                    inverse_bind=skin.inverse_bind)
        d = w2[:, 1] - weights[:, 1]
        return np.abs(d[faces[:, 0]] - d[faces[:, 1]]).max()

    assert worst_jump(3) < 0.5 * worst_jump(0)


def test_seam_copies_get_the_same_weights_when_welded():
    asset, tj, g = setup()
    pos, faces, joints, weights, k, weld = tube(seam_split=True)
    skin = asset.skins[0]
    k = np.where(np.arange(len(k)) % 3 == 0, 10.0, 0.0)
    k = k[np.unique(weld, return_index=True)[1]][weld]  # copies share K
    _, w2, _ = rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints,
                                WeightParams(curvature_threshold=1.0), inverse_bind=skin.inverse_bind,
                                weld_inverse=weld)
    cols = SEGMENTS + 1
    w2 = w2.reshape(RINGS, cols, 4)
    np.testing.assert_allclose(w2[:, 0], w2[:, -1], atol=1e-12)


def test_transfer_when_twist_joint_is_not_an_influence():
    # k = 2; vertex 0: [p, q] 0.7/0.3, β 0.5 -> candidates p 0.35, q 0.3, c 0.35: q dropped
    # vertex 1: 0.9/0.1, β 0.05 -> c would get 0.045, the smallest: dropped, rest renormalized
    # vertex 2: [p, pad] 1/0, β 0.25 -> c takes the empty slot
    j = np.array([[0, 3], [0, 3], [0, 0]])
    w = np.array([[0.7, 0.3], [0.9, 0.1], [1.0, 0.0]])
    j2, w2 = transfer_weight(j, w, ip=0, ic=1, beta=np.array([0.5, 0.05, 0.25]))
    np.testing.assert_array_equal(j2, [[0, 1], [0, 3], [0, 1]])
    np.testing.assert_allclose(w2, [[0.5, 0.5], [0.855 / 0.955, 0.1 / 0.955], [0.75, 0.25]])
    np.testing.assert_array_equal(j, [[0, 3], [0, 3], [0, 0]])


def test_skin_without_parent_joint_gives_empty_region():
    asset, tj, g = setup()
    pos, faces, joints, weights, k = tube()
    mask, _ = twist_region(pos, joints, weights, tj, g, np.array([1, 2, 5]), 0.5)
    assert not mask.any()


@pytest.mark.parametrize("bad", [dict(reach=0), dict(strength=1.5), dict(curvature_percentile=101),
                                 dict(smooth=-1), dict(smooth=1.5), dict(falloff="cubic")])
def test_bad_params_are_option_errors(bad):
    with pytest.raises(OptionError):
        WeightParams(**bad).validate()


def test_defaults():
    assert DEFAULTS == WeightParams(reach=0.5, strength=0.8, curvature_percentile=50.0,
                                    curvature_threshold=None, smooth=3, falloff="smoothstep")


# --- real assets ---------------------------------------------------------------------------

@pytest.mark.parametrize("rel", ["CesiumMan/CesiumMan.glb", "Fox/Fox.glb", "RiggedFigure/RiggedFigure.glb"])
def test_real_asset_rotation_weights(rel):
    import os

    from dwskin.gltf import load_asset

    path = os.path.join(str(ASSETS), rel)
    if not os.path.exists(path):
        pytest.skip(f"{path} not present")
    a = load_asset(path)
    tjs = find_twist_joints(a)
    prim = a.primitives[0]
    j0, w0 = prim.joints.copy(), prim.weights.copy()
    # exact-position weld: seam copies are one vertex
    _, first, weld = np.unique(prim.positions, axis=0, return_index=True, return_inverse=True)
    rng = np.random.default_rng(1)
    k = rng.normal(size=len(first))[weld.reshape(-1)]
    skin = a.skins[prim.skin]
    j2, w2, info = rotation_weights(prim.positions, prim.faces, prim.joints, prim.weights, k, tjs,
                                    rest_global_matrices(a), skin.joints, DEFAULTS,
                                    inverse_bind=skin.inverse_bind, weld_inverse=weld.reshape(-1))
    np.testing.assert_array_equal(prim.joints, j0)
    np.testing.assert_array_equal(prim.weights, w0)
    np.testing.assert_allclose(w2.sum(axis=1), 1, atol=1e-9)
    assert j2.shape == j0.shape
    skin = a.skins[prim.skin]
    region = np.zeros(prim.vertex_count, dtype=bool)
    g = rest_global_matrices(a)
    for tj, entry in zip(tjs, info):
        r, _ = twist_region(prim.positions, j0, w0, tj, g, skin.joints, DEFAULTS.reach, skin.inverse_bind)
        region |= r
        assert 0 < entry["changed_vertices"] <= entry["region_vertices"] == r.sum()
    changed = np.any((j2 != j0) | (np.abs(w2 - w0) > 1e-12), axis=1)
    assert not np.any(changed & ~region)
    # the twist joints gained weight (summed over the mesh), their parents lost it
    for tj in tjs:
        ic = int(np.flatnonzero(skin.joints == tj.joint)[0])
        ip = int(np.flatnonzero(skin.joints == tj.parent)[0])
        assert (w2 * (j2 == ic)).sum() > (w0 * (j0 == ic)).sum()
        assert (w2 * (j2 == ip)).sum() < (w0 * (j0 == ip)).sum()
    # copies of one position keep identical influences (README: they start identical)
    order = np.argsort(weld.reshape(-1), kind="stable")
    same = weld.reshape(-1)[order][1:] == weld.reshape(-1)[order][:-1]
    a_, b_ = order[1:][same], order[:-1][same]
    np.testing.assert_array_equal(j2[a_], j2[b_])
    np.testing.assert_allclose(w2[a_], w2[b_], atol=1e-12)


def test_weight_change_is_total_variation_over_the_union_of_joints():
    from dwskin.weights import weight_change

    j0 = np.array([[0, 1], [3, 3]])
    w0 = np.array([[0.5, 0.5], [0.6, 0.4]])
    j1 = np.array([[1, 2], [3, 0]])
    w1 = np.array([[0.7, 0.3], [1.0, 0.0]])
    # row 0: {0: .5, 1: .5} vs {1: .7, 2: .3} -> (.5 + .2 + .3) / 2; row 1: joint 3 listed twice sums to 1
    np.testing.assert_allclose(weight_change(j0, w0, j1, w1), [0.5, 0.0])


def broadcast_weight_change(j0, w0, j1, w1):
    """The (n, k0 + k1, k) broadcast form :func:`weight_change` was first written as (and whose
    bits ``compare --heatmap weights`` drew): the reference for the column-by-column form."""
    union = np.concatenate([j0, j1], axis=1)
    first = ~np.any(np.triu(union[:, :, None] == union[:, None, :], k=1), axis=1)
    a = np.sum(np.where(j0[:, None, :] == union[:, :, None], w0[:, None, :], 0.0), axis=2)
    b = np.sum(np.where(j1[:, None, :] == union[:, :, None], w1[:, None, :], 0.0), axis=2)
    return 0.5 * np.sum(np.abs(a - b) * first, axis=1)


@pytest.mark.parametrize("k0, k1", [(1, 1), (2, 3), (4, 4), (4, 5), (8, 8), (12, 12), (70, 70)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_weight_change_has_the_bits_of_the_broadcast_form(k0, k1, dtype):
    """Every sum in numpy's order: one by one below 8 terms, eight running sums up to 128 (the
    union of 8 + 8 or 12 + 12 influences), halves above (70 + 70); joints repeated within a set
    and across both, zero weights, weights of very different sizes, mixed index types."""
    from dwskin.weights import _numpy_sum, weight_change

    rng = np.random.default_rng(k0 * 100 + k1)
    n = 5000
    j0 = rng.integers(0, 6, (n, k0))
    j1 = rng.integers(0, 6, (n, k1)).astype(np.uint16)
    w0 = (rng.random((n, k0)) * np.exp(rng.normal(size=(n, k0)) * 4)).astype(dtype)
    w0[rng.random((n, k0)) < 0.2] = 0
    w1 = rng.random((n, k1)).astype(dtype)
    got = weight_change(j0, w0, j1, w1)
    assert got.dtype == dtype
    np.testing.assert_array_equal(got, broadcast_weight_change(j0, w0, j1, w1))
    terms = list(rng.normal(size=(k0 + k1, n)) * np.exp(rng.normal(size=(k0 + k1, n)) * 8))
    np.testing.assert_array_equal(_numpy_sum(terms), np.sum(np.stack(terms, axis=-1), axis=-1))


def test_weight_change_of_a_real_rig_has_the_bits_of_the_broadcast_form():
    from dwskin.gltf import load_asset
    from dwskin.rig import build_rig
    from dwskin.weights import weight_change

    rig = build_rig(load_asset(ASSETS / "CesiumMan" / "CesiumMan.glb"), None, None, recompute=True)
    for pr in rig.primitives:
        if pr.prim.skinned:
            got = weight_change(pr.prim.joints, pr.prim.weights, pr.rot_joints, pr.rot_weights)
            assert got.max() > 0.1  # the rotation weights did move weight
            np.testing.assert_array_equal(got, broadcast_weight_change(pr.prim.joints, pr.prim.weights,
                                                                       pr.rot_joints, pr.rot_weights))


# --------------------------------------------------------------------------------------------
# issue 13 item 4: a region the curvature does not separate; item 7: one "changed" count


def rounded_tube(offset: float = 1000.0, bump: float = 0.0):
    """:func:`tube` turned off the axes, moved ``offset`` away and stored as float32 (exactly, its
    quads are rectangles, so K is 0 at every vertex that is not on a rim; turned, the rounding
    differs from vertex to vertex); with ``bump`` a radial bulge at the elbow. Also the axial x."""
    pos, faces, joints, weights, _ = tube()
    x = pos[:, 0].copy()
    if bump:
        pos[:, 1:] *= (1.0 + bump * np.exp(-((x - 1.0) / 0.1) ** 2))[:, None]
    a, b = np.radians(30.0), np.radians(20.0)
    turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ \
        np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    return (pos @ turn.T + offset).astype(np.float32).astype(np.float64), faces, x


def test_curvature_noise_bounds_what_float32_rounding_gives_a_flat_tube():
    from dwskin.curvature import gaussian_curvature
    from dwskin.weights import FLOAT32_EPS, curvature_noise

    exact, faces, _, _, _ = tube()
    assert np.abs(gaussian_curvature(exact, faces, weld=False)[SEGMENTS:-SEGMENTS]).max() < 1e-9
    pos, faces, _ = rounded_tube()
    inner = slice(SEGMENTS, -SEGMENTS)  # the open rims are boundaries
    k = np.abs(gaussian_curvature(pos, faces, weld=False))[inner]
    noise = curvature_noise(pos, faces)[inner]
    assert k.max() > 0  # rounding to float32 far from the origin does bend the tube a little
    assert np.all(k <= noise)
    # the bound's scale by hand: δ = ε/2 · max|x|, six triangles' twelve edges at a vertex, A ≈ ring × circle step
    ring, step = 2.0 / (RINGS - 1), 2 * np.pi * RADIUS / SEGMENTS
    diagonal = np.hypot(ring, step)
    hand = 2 * (0.5 * FLOAT32_EPS * np.abs(pos).max()) * (4 / ring + 4 / step + 4 / diagonal) / (ring * step)
    np.testing.assert_allclose(np.median(noise), hand, rtol=0.1)


def test_curvature_noise_takes_the_curvatures_mixed_area_bit_for_bit():
    from dwskin.curvature import gaussian_curvature
    from dwskin.weights import curvature_noise

    pos, faces, _, _, _, weld = tube(seam_split=True)
    pos = pos.astype(np.float32).astype(np.float64) + 1000.0
    # the seam's weld, no weld, and a weld that only renumbers the vertices (no two merged)
    renumber = np.random.default_rng(5).permutation(len(pos))
    for inverse in (weld, None, renumber):
        _, area = gaussian_curvature(pos, faces, weld_inverse=np.arange(len(pos)) if inverse is None else inverse,
                                     return_area=True)
        own = curvature_noise(pos, faces, inverse)
        assert own.max() > 0
        np.testing.assert_array_equal(curvature_noise(pos, faces, inverse, area), own)
        np.testing.assert_allclose(curvature_noise(pos, faces, inverse, 2.0 * area), own / 2, rtol=1e-15)
    # the seam's copies share their welded vertex's bound
    own = curvature_noise(pos, faces, weld)
    cols = SEGMENTS + 1
    np.testing.assert_array_equal(own.reshape(RINGS, cols)[:, -1], own.reshape(RINGS, cols)[:, 0])


def test_rotation_weights_count_changed_vertices_over_the_regions_given():
    from dwskin.weights import changed_counts

    asset, tj, g = setup()
    pos, faces, joints, weights, k = tube()
    skin = asset.skins[0]
    j2, w2, info = rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints,
                                    inverse_bind=skin.inverse_bind)
    region = np.abs(pos[:, 0] - 1.0) <= DEFAULTS.reach + 1e-12
    assert info[0]["changed_vertices"] == changed_counts(joints, weights, j2, w2, region[:, None])[0] > 0
    # half the region (x below the elbow): the same weights, counted there only
    half = region & (pos[:, 0] < 1.0)
    j3, w3, info = rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints,
                                    inverse_bind=skin.inverse_bind, count_regions=half[:, None])
    np.testing.assert_array_equal(w3, w2)
    count = info[0]["changed_vertices"]
    assert count == changed_counts(joints, weights, j2, w2, half[:, None])[0]
    assert 0 < count < changed_counts(joints, weights, j2, w2, region[:, None])[0]
    with pytest.raises(ValueError):
        rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints, inverse_bind=skin.inverse_bind,
                         count_regions=np.stack([half, half], axis=1))


def test_selection_falls_back_to_the_falloff_where_curvature_does_not_separate():
    from dwskin.curvature import gaussian_curvature
    from dwskin.weights import curvature_noise, select_vertices, vertex_adjacency

    pos, faces, x = rounded_tube()
    n = len(pos)
    weld = vertex_adjacency(faces, n)
    region = np.abs(x - 1.0) <= 0.5
    k = np.abs(gaussian_curvature(pos, faces, weld=False))
    noise = curvature_noise(pos, faces)
    selected, _, selection, reason = select_vertices(k, region, weld, DEFAULTS, noise)
    assert selection == "falloff" and "rounding noise" in reason
    np.testing.assert_array_equal(selected, region)
    # every vertex tied at the threshold (all 0), no noise test: the tie rule falls back
    selected, threshold, selection, reason = select_vertices(np.zeros(n), region, weld, DEFAULTS)
    assert (selection, threshold) == ("falloff", 0.0) and "tie" in reason
    # asked for nothing (the 100th percentile) or an absolute threshold: as asked, no fallback
    for p in (WeightParams(curvature_percentile=100.0), WeightParams(curvature_threshold=1.0)):
        selected, _, selection, reason = select_vertices(np.zeros(n), region, weld, p)
        assert selection == "curvature" and reason is None and not selected.any()
    # a real bump separates the region: the percentile rule as SPEC §1.3 says
    pos, faces, _ = rounded_tube(offset=0.0, bump=0.2)  # near the origin rounding is small beside the bump
    k = np.abs(gaussian_curvature(pos, faces, weld=False))
    selected, threshold, selection, reason = select_vertices(k, region, weld, DEFAULTS, curvature_noise(pos, faces))
    assert selection == "curvature" and reason is None
    np.testing.assert_array_equal(selected, region & (k > threshold))
    assert threshold == pytest.approx(np.percentile(k[region], 50))


def test_rotation_weights_take_one_parameter_set_per_twist_joint():
    asset, tj, g = setup()
    pos, faces, joints, weights, k = tube()
    skin = asset.skins[0]
    kept = replace(DEFAULTS, strength=0.0)
    j2, w2, info = rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints, [kept],
                                    inverse_bind=skin.inverse_bind)
    np.testing.assert_array_equal(w2, weights)
    assert info[0]["changed_vertices"] == 0 and info[0]["region_vertices"] > 0
    wide = replace(DEFAULTS, reach=0.8)
    _, _, info = rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints, [wide],
                                  inverse_bind=skin.inverse_bind)
    assert info[0]["region_vertices"] == int((np.abs(pos[:, 0] - 1.0) <= 0.8 + 1e-12).sum())
    with pytest.raises(ValueError):
        rotation_weights(pos, faces, joints, weights, k, [tj], g, skin.joints, [wide, wide])


def test_changed_vertices_ignores_float32_storage_and_counts_a_real_change():
    from dwskin.weights import CHANGE_TOLERANCE, changed_vertices

    rng = np.random.default_rng(3)
    w = rng.dirichlet(np.ones(4), size=1000)
    j = np.tile(np.arange(4), (1000, 1))
    stored = w.astype(np.float32).astype(np.float64)
    stored /= stored.sum(axis=1, keepdims=True)
    assert changed_vertices(j, w, j, stored) == 0
    moved = w.copy()
    moved[:10, 0] -= 10 * CHANGE_TOLERANCE
    moved[:10, 1] += 10 * CHANGE_TOLERANCE
    assert changed_vertices(j, w, j, moved) == 10
    region = np.zeros(1000, dtype=bool)
    region[5:500] = True
    assert changed_vertices(j, w, j, moved, region) == 5
    # the same weights in other slots are no change
    assert changed_vertices(j, w, j[:, ::-1], w[:, ::-1]) == 0


def test_changed_counts_per_region_are_each_region_s_count():
    """Several overlapping regions measured at once give what each region counts alone, by hand:
    a vertex changed when ½ Σ_joints |w1 − w0| (joints merged across slots) exceeds the tolerance."""
    from dwskin.weights import CHANGE_TOLERANCE, changed_counts, changed_vertices

    rng = np.random.default_rng(8)
    n = 600
    j0 = rng.integers(0, 6, (n, 4))
    w0 = rng.dirichlet(np.ones(4), size=n)
    j1, w1 = j0.copy(), w0.copy()
    moved = rng.random(n) < 0.4
    w1[moved, 0] -= 0.01 * w1[moved, 0]
    w1[moved, 1] += 0.01 * w0[moved, 0]
    swapped = rng.random(n) < 0.2  # other joints in the same slots: a change only if the sets differ
    j1[swapped] = rng.integers(0, 6, (int(swapped.sum()), 4))
    regions = rng.random((n, 3)) < np.array([0.3, 0.5, 0.8])

    def by_hand(v):
        a, b = {}, {}
        for jj, ww in zip(j0[v], w0[v]):
            a[jj] = a.get(jj, 0.0) + ww
        for jj, ww in zip(j1[v], w1[v]):
            b[jj] = b.get(jj, 0.0) + ww
        return 0.5 * sum(abs(a.get(k, 0.0) - b.get(k, 0.0)) for k in set(a) | set(b)) > CHANGE_TOLERANCE

    truth = np.array([by_hand(v) for v in range(n)])
    expected = [int(np.count_nonzero(truth & regions[:, t])) for t in range(3)]
    assert changed_counts(j0, w0, j1, w1, regions) == expected
    assert [changed_vertices(j0, w0, j1, w1, regions[:, t]) for t in range(3)] == expected
    assert changed_counts(j0, w0, j1, w1) == [int(truth.sum())]


# --------------------------------------------------------------------------- the smoothing graph against scipy.sparse


def _scipy_graph(faces, n, inv):
    """The smoothing's graph as scipy.sparse built it before WeldGraph: (u, u) adjacency, (n, u) weld map."""
    import scipy.sparse as sp

    u = int(inv.max()) + 1
    f = inv[faces]
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    keep = a != b
    a, b = a[keep], b[keep]
    adj = sp.coo_matrix((np.ones(2 * a.size), (np.r_[a, b], np.r_[b, a])), shape=(u, u)).tocsr()
    adj.data[:] = 1.0
    return adj, sp.csr_matrix((np.ones(n), (np.arange(n), inv)), shape=(n, u))


def _scipy_smooth(beta, region, adj, weld, iterations):
    import scipy.sparse as sp

    copies = np.asarray(weld.sum(axis=0)).ravel()
    rw = (weld.T @ region.astype(np.float64)) > 0
    bw = (weld.T @ beta) / np.maximum(copies, 1.0)
    d = sp.diags(rw.astype(np.float64))
    a_r = (d @ adj @ d).tocsr()
    deg = np.asarray(a_r.sum(axis=1)).ravel()
    for _ in range(int(iterations)):
        bw = np.where(rw, (bw + a_r @ bw) / (1.0 + deg), 0.0)
    return np.where(region, weld @ bw, 0.0)


def _seamed_mesh(rng, rows=30, cols=40):
    """A grid of quads whose vertices are duplicated up to 3 times (seams: one welded vertex, several copies)."""
    grid = np.arange(rows * cols).reshape(rows, cols)
    quads = np.stack([grid[:-1, :-1], grid[1:, :-1], grid[1:, 1:], grid[:-1, 1:]], -1).reshape(-1, 4)
    welded_faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    copies = rng.integers(1, 4, rows * cols)
    inv = np.repeat(np.arange(rows * cols), copies)
    rng.shuffle(inv)
    slots = {w: list(np.flatnonzero(inv == w)) for w in range(rows * cols)}
    faces = np.array([[slots[w][rng.integers(len(slots[w]))] for w in face] for face in welded_faces])
    return faces, inv


@pytest.mark.parametrize("seed", range(4))
def test_smoothing_gives_scipy_sparse_s_bits(seed):
    """WeldGraph's sums (numpy bincount) in scipy's order: the smoothed β, the selection's welded
    |K| and tune's restricted graph are the same floats, bit for bit, as the scipy.sparse code gave."""
    from dwskin.weights import select_vertices, smooth_in_region, vertex_adjacency

    rng = np.random.default_rng(seed)
    faces, inv = _seamed_mesh(rng)
    n = len(inv)
    graph = vertex_adjacency(faces, n, inv)
    adj, weld = _scipy_graph(faces, n, inv)
    np.testing.assert_array_equal(graph.indptr, adj.indptr)
    np.testing.assert_array_equal(graph.indices, adj.indices)
    region = rng.random(n) < 0.6
    beta = np.where(region, rng.random(n), 0.0)
    for iterations in (1, 3, 7):
        ours = smooth_in_region(beta, region, graph, iterations)
        assert ours.tobytes() == _scipy_smooth(beta, region, adj, weld, iterations).tobytes()
    k = rng.random(n) ** 3
    params = replace(DEFAULTS, curvature_percentile=37.0)
    ours = select_vertices(k, region, graph, params, noise=rng.random(n) * 1e-3)
    copies_in_r = weld.T @ region.astype(np.float64)
    kw = ((weld.T @ np.where(region, k, 0.0)) / np.maximum(copies_in_r, 1.0))[copies_in_r > 0]
    assert ours[1] == float(np.percentile(kw, 37.0))
    # tune's graph of a subset of the vertices (scipy: weld[rows] → its columns → adj[cols][:, cols])
    rows = np.sort(rng.choice(n, n // 3, replace=False))
    sub = graph.restricted(rows)
    w = weld[rows].tocsc()
    cols = np.flatnonzero(np.diff(w.indptr))
    adj_s, weld_s = adj[cols][:, cols].tocsr(), w[:, cols].tocsr()
    np.testing.assert_array_equal(sub.indptr, adj_s.indptr)
    np.testing.assert_array_equal(sub.indices, adj_s.indices)
    np.testing.assert_array_equal(sub.inv, weld_s.indices)
    r_region, r_beta = region[rows], beta[rows]
    assert (smooth_in_region(r_beta, r_region, sub, 3).tobytes()
            == _scipy_smooth(r_beta, r_region, adj_s, weld_s, 3).tobytes())
