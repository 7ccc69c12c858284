"""Skinning kernels against hand computations, closed forms and an independent per-vertex DQS.

Every test that skins runs on both paths (numba kernels and pure numpy, chosen with the
DWSKIN_NO_NUMBA environment variable); test_paths_agree compares them directly.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from dwskin import skinning as sk
from dwskin.errors import InputError, OutputError

#: numba is a declared dependency; without it only the numpy path is tested
HAVE_NUMBA = importlib.util.find_spec("numba") is not None


@pytest.fixture
def backend(kernels):
    """``kernels`` (tests/conftest.py), with the switch checked as skinning reads it."""
    if kernels == "numba" and not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    assert sk.numba_enabled() == (kernels == "numba")
    return kernels


# --- independent helpers (hand-written here, not taken from dwskin) --------------------------

def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def affine(r=np.eye(3), t=(0, 0, 0)):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def about_point(r, c):
    """Rotation r about the point c: T(c) R T(−c)."""
    c = np.asarray(c, float)
    return affine(r, c - r @ c)


def qmul(a, b):
    """Hamilton product of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def qconj(q):
    return np.array([-q[0], -q[1], -q[2], q[3]])


def axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([axis * np.sin(angle / 2), [np.cos(angle / 2)]])


def reference_dqs(p, bones, weights):
    """Straightforward per-vertex DQS. bones: list of (quaternion, translation) rigid transforms x -> R x + t."""
    duals = []
    for q, t in bones:
        duals.append((q, 0.5 * qmul(np.concatenate([t, [0.0]]), q)))
    ref = duals[int(np.argmax(weights))][0]
    b0 = np.zeros(4)
    be = np.zeros(4)
    for (q0, qe), w in zip(duals, weights):
        sign = -1.0 if np.dot(q0, ref) < 0 else 1.0
        b0 += sign * w * q0
        be += sign * w * qe
    norm = np.linalg.norm(b0)
    q0, qe = b0 / norm, be / norm
    rotated = qmul(qmul(q0, np.concatenate([p, [0.0]])), qconj(q0))[:3]
    translation = 2.0 * qmul(qe, qconj(q0))[:3]
    return rotated + translation


def quat_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def ring(radius, x, count=16):
    a = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.stack([np.full(count, x), radius * np.cos(a), radius * np.sin(a)], axis=1)


def random_rigid(rng, frames, joints):
    m = np.zeros((frames, joints, 4, 4))
    for f in range(frames):
        for j in range(joints):
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            q *= np.sign(np.linalg.det(q))
            m[f, j] = affine(q, rng.normal(size=3))
    return m


def random_skin(rng, n, joints, k=4):
    jnt = np.stack([rng.choice(joints, k, replace=False) for _ in range(n)])
    w = rng.random((n, k)) + 0.05
    return jnt, w / w.sum(axis=1, keepdims=True)


# --- LBS ----------------------------------------------------------------------------------

def test_two_bone_arm_by_hand(backend):
    # bone 1 identity, bone 2 rotated 90° about z at the elbow (1, 0, 0)
    mats = np.stack([np.eye(4), about_point(rot_z(np.pi / 2), (1, 0, 0))])[None]
    pos = np.array([[1.5, 0.1, 0.0], [0.5, 0.0, 0.0], [2.0, 0.0, 0.0]])
    joints = np.array([[0, 1], [0, 1], [0, 1]])
    weights = np.array([[0.5, 0.5], [1.0, 0.0], [0.0, 1.0]])
    out = sk.lbs(pos, joints, weights, mats)
    # (1.5, 0.1) under bone 2: elbow + Rz90 (0.5, 0.1) = (1 − 0.1, 0.5) = (0.9, 0.5); the mean with (1.5, 0.1)
    np.testing.assert_allclose(out[0], [[1.2, 0.3, 0.0], [0.5, 0.0, 0.0], [1.0, 1.0, 0.0]], atol=1e-6)
    # DQS blends the two coaxial rotations into the rotation by 45° about the elbow
    out = sk.dqs(pos[:1], joints[:1], weights[:1], mats)
    h = np.sqrt(0.5)
    np.testing.assert_allclose(out[0, 0], [1 + 0.5 * h - 0.1 * h, 0.5 * h + 0.1 * h, 0.0], atol=1e-6)


@pytest.mark.parametrize("theta_deg", [0, 45, 90, 135, 180, 270])
def test_lbs_candy_wrapper_radius(backend, theta_deg):
    r = 0.3
    pts = ring(r, 1.0)
    mats = np.stack([np.eye(4), affine(rot_x(np.radians(theta_deg)))])[None]
    out = sk.lbs(pts, np.tile([0, 1], (len(pts), 1)), np.full((len(pts), 2), 0.5), mats)[0]
    radius = np.hypot(out[:, 1], out[:, 2])
    np.testing.assert_allclose(radius, r * abs(np.cos(np.radians(theta_deg) / 2)), atol=1e-6)
    np.testing.assert_allclose(out[:, 0], 1.0, atol=1e-6)


def test_identity_joints_give_rest(backend):
    rng = np.random.default_rng(1)
    n, nj, f = 300, 6, 3
    pos = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    jnt, w = random_skin(rng, n, nj)
    mats = np.tile(np.eye(4), (f, nj, 1, 1))
    for fn in (sk.lbs, sk.dqs):
        p, nn = fn(pos, jnt, w, mats, normals=nrm)
        np.testing.assert_allclose(p, np.broadcast_to(pos, p.shape), atol=1e-6)
        np.testing.assert_allclose(nn, np.broadcast_to(nrm, nn.shape), atol=1e-6)
    p = sk.dw_twist(pos, jnt, w, mats, rng.random((n, 2)), rng.normal(size=(f, 2, 3)),
                    rng.normal(size=(f, 2, 3)), np.zeros((f, 2)))
    np.testing.assert_allclose(p, np.broadcast_to(pos, p.shape), atol=1e-6)


def test_one_rigid_transform_everywhere(backend):
    rng = np.random.default_rng(2)
    n, nj = 200, 5
    pos = rng.normal(size=(n, 3))
    tangent = rng.normal(size=(n, 3))
    nrm = np.cross(tangent, rng.normal(size=(n, 3)))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    jnt, w = random_skin(rng, n, nj)
    r = rot_z(0.7) @ rot_x(-1.2)
    t = np.array([0.3, -2.0, 1.5])
    mats = np.tile(affine(r, t), (2, nj, 1, 1))
    for fn in (sk.lbs, sk.dqs):
        p, nn = fn(pos, jnt, w, mats, normals=nrm)
        np.testing.assert_allclose(p[1], pos @ r.T + t, atol=2e-6)
        np.testing.assert_allclose(nn[1], nrm @ r.T, atol=1e-6)
        # still unit and still perpendicular to the rigidly moved tangents
        np.testing.assert_allclose(np.linalg.norm(nn[1], axis=1), 1.0, atol=1e-6)
        np.testing.assert_allclose(np.sum(nn[1] * (tangent @ r.T), axis=1), np.sum(nrm * tangent, axis=1), atol=2e-6)


def test_lbs_normals_inverse_transpose_of_blend(backend):
    # one joint with non-uniform scale: normals go by the inverse transpose, not the matrix
    a = np.diag([2.0, 1.0, 0.5])
    mats = affine(a)[None, None]
    nrm = np.array([[1.0, 1.0, 0.0]]) / np.sqrt(2)
    _, nn = sk.lbs(np.zeros((1, 3)), [[0]], [[1.0]], mats, normals=nrm)
    expect = np.array([0.5, 1.0, 0.0]) / np.linalg.norm([0.5, 1.0, 0.0])
    np.testing.assert_allclose(nn[0, 0], expect, atol=1e-6)
    # a mirror keeps the normal on the mirrored side (sign of det)
    _, nn = sk.lbs(np.zeros((1, 3)), [[0]], [[1.0]], affine(np.diag([-1.0, 1, 1]))[None, None], normals=[[1.0, 0, 0]])
    np.testing.assert_allclose(nn[0, 0], [-1.0, 0, 0], atol=1e-6)


# --- DQS ----------------------------------------------------------------------------------

def test_dqs_matches_independent_reference(backend):
    qa = axis_angle([0, 0, 1], np.radians(40))
    qb = axis_angle([1, 1, 0], np.radians(110))
    ta = np.array([0.2, -0.1, 0.0])
    tb = np.array([1.0, 0.5, -0.3])
    mats = np.stack([affine(quat_matrix(qa), ta), affine(quat_matrix(qb), tb)])[None]
    rng = np.random.default_rng(3)
    pos = rng.uniform(-1, 1, size=(7, 3))  # unit-sized, so float32 output can hold 1e-6
    w0 = np.array([0.0, 0.2, 0.35, 0.5, 0.7, 0.9, 1.0])
    weights = np.stack([w0, 1 - w0], axis=1)
    out = sk.dqs(pos, np.tile([0, 1], (7, 1)), weights, mats)[0]
    expect = [reference_dqs(p, [(qa, ta), (qb, tb)], w) for p, w in zip(pos, weights)]
    np.testing.assert_allclose(out, expect, atol=1e-6)


@pytest.mark.parametrize("theta_deg", [30, 90, 150, 179])
def test_dqs_pure_twist_keeps_ring_radius(backend, theta_deg):
    r = 0.3
    pts = ring(r, 1.0)
    mats = np.stack([np.eye(4), affine(rot_x(np.radians(theta_deg)))])[None]
    out = sk.dqs(pts, np.tile([0, 1], (len(pts), 1)), np.full((len(pts), 2), 0.5), mats)[0]
    assert np.min(np.hypot(out[:, 1], out[:, 2])) >= 0.999 * r
    # the ring turns by half the twist
    np.testing.assert_allclose(out, pts @ rot_x(np.radians(theta_deg) / 2).T, atol=1e-6)


def test_dqs_flips_between_179_and_181_degrees(backend):
    # known DQS behaviour: past 180° the joint's quaternion is closer to the other way round,
    # so the blend turns by −89.5° instead of +90.5°: the ring jumps by about 180°
    r = 0.3
    pts = ring(r, 1.0)
    jnt = np.tile([0, 1], (len(pts), 1))
    w = np.full((len(pts), 2), 0.5)
    out = {}
    for deg in (179, 181):
        mats = np.stack([np.eye(4), affine(rot_x(np.radians(deg)))])[None]
        out[deg] = sk.dqs(pts, jnt, w, mats)[0]
    np.testing.assert_allclose(out[179], pts @ rot_x(np.radians(89.5)).T, atol=1e-6)
    np.testing.assert_allclose(out[181], pts @ rot_x(np.radians(-89.5)).T, atol=1e-6)
    assert np.min(np.linalg.norm(out[179] - out[181], axis=1)) > 1.9 * r


def test_dqs_uniform_scale_is_scale_then_rigid(backend):
    s = 1.7
    qa = axis_angle([0, 1, 0], np.radians(30))
    qb = axis_angle([0, 0, 1], np.radians(-75))
    ta, tb = np.array([0.0, 1.0, 0.0]), np.array([0.5, 0.0, 2.0])
    mats = np.stack([affine(s * quat_matrix(qa), ta), affine(s * quat_matrix(qb), tb)])[None]
    rng = np.random.default_rng(4)
    pos = rng.normal(size=(5, 3))
    w0 = np.array([1.0, 0.8, 0.5, 0.3, 0.0])
    weights = np.stack([w0, 1 - w0], axis=1)
    nrm = rng.normal(size=(5, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    out, nn = sk.dqs(pos, np.tile([0, 1], (5, 1)), weights, mats, normals=nrm)
    expect = [reference_dqs(s * p, [(qa, ta), (qb, tb)], w) for p, w in zip(pos, weights)]
    np.testing.assert_allclose(out[0], expect, atol=2e-6)
    # a vertex on one joint only moves exactly as that joint's matrix
    np.testing.assert_allclose(out[0, 0], mats[0, 0, :3, :3] @ pos[0] + ta, atol=2e-6)
    # uniform scale leaves normal directions to the rotation
    np.testing.assert_allclose(nn[0, 0], quat_matrix(qa) @ nrm[0], atol=1e-6)


def test_rigid_scale_split_recomposes():
    rng = np.random.default_rng(5)
    m = random_rigid(rng, 2, 3)
    m[..., :3, :3] = m[..., :3, :3] @ np.diag([1.5, 0.7, 1.0]) @ rot_x(0.3)  # scale and shear
    rigid, scale = sk.rigid_scale_split(m)
    back = rigid.copy()
    back[..., :3, :3] = rigid[..., :3, :3] @ scale
    np.testing.assert_allclose(back, m, atol=1e-12)
    np.testing.assert_allclose(scale, np.swapaxes(scale, -1, -2), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rigid[..., :3, :3]), 1.0, atol=1e-12)


# --- dw-twist -----------------------------------------------------------------------------

def test_dw_twist_zero_angle_is_lbs_exactly(backend):
    rng = np.random.default_rng(6)
    n, nj, f = 700, 8, 5
    pos = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    jnt, w = random_skin(rng, n, nj)
    mats = random_rigid(rng, f, nj)
    theta = np.zeros((f, 2))
    p, nn = sk.dw_twist(pos, jnt, w, mats, rng.random((n, 2)), rng.normal(size=(f, 2, 3)),
                        rng.normal(size=(f, 2, 3)), theta, normals=nrm)
    p_lbs, n_lbs = sk.lbs(pos, jnt, w, mats, normals=nrm)
    assert np.array_equal(p, p_lbs)
    assert np.array_equal(nn, n_lbs)


def test_dw_twist_full_weight_moves_as_the_twist(backend):
    rng = np.random.default_rng(7)
    n, nj, f = 50, 3, 4
    pos = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    jnt, w = random_skin(rng, n, nj, k=2)
    mats = random_rigid(rng, f, nj)
    origin = rng.normal(size=(f, 1, 3))
    direction = rng.normal(size=(f, 1, 3))
    theta = np.radians([0.0, 60.0, 179.0, -135.0])[:, None]
    tau = np.ones((n, 1))
    tau[::2] = 0.0
    p, nn = sk.dw_twist(pos, jnt, w, mats, tau, origin, direction, theta, normals=nrm)
    p_lbs, n_lbs = sk.lbs(pos, jnt, w, mats, normals=nrm)
    for fi in range(f):
        d = direction[fi, 0] / np.linalg.norm(direction[fi, 0])
        k = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
        r = np.eye(3) + np.sin(theta[fi, 0]) * k + (1 - np.cos(theta[fi, 0])) * k @ k  # Rodrigues
        o = origin[fi, 0]
        np.testing.assert_allclose(p[fi, 1::2], (p_lbs[fi, 1::2] - o) @ r.T + o, atol=2e-6)
        np.testing.assert_allclose(nn[fi, 1::2], n_lbs[fi, 1::2] @ r.T, atol=1e-6)
        np.testing.assert_allclose(p[fi, ::2], p_lbs[fi, ::2], atol=0)


def test_dw_twist_half_weight_ring_keeps_radius(backend):
    # the SPEC's reason for dw-twist: the 0.5/0.5 ring at a 180° twist does not collapse
    r = 0.3
    pts = ring(r, 1.0)
    m = len(pts)
    out = sk.dw_twist(pts, np.zeros((m, 1), int), np.ones((m, 1)), np.eye(4)[None, None], np.full((m, 1), 0.5),
                      np.zeros((1, 1, 3)), np.array([[[1.0, 0, 0]]]), np.array([[np.pi]]))[0]
    np.testing.assert_allclose(np.hypot(out[:, 1], out[:, 2]), r, atol=1e-6)
    np.testing.assert_allclose(out, pts @ rot_x(np.pi / 2).T, atol=1e-6)


# --- two weight sets mixed per frame and vertex group (dw, dw-blend) ----------------------

def union_blend_reference(pos, nrm, ja, wa, jb, wb, s, mats):
    """Hand-written LBS of weights (1 − s)·A + s·B over both sets' joints side by side, per frame:
    positions (f, n, 3) and normals by the blended 3×3's inverse transpose; s (f, n)."""
    joints = np.concatenate([ja, jb], axis=1)
    p = np.zeros((len(mats), len(pos), 3))
    nn = np.zeros_like(p)
    for f in range(len(mats)):
        w = np.concatenate([(1 - s[f])[:, None] * wa, s[f][:, None] * wb], axis=1)
        blended = np.einsum("nk,nkij->nij", w, mats[f][joints][:, :, :3, :])
        p[f] = np.einsum("nij,nj->ni", blended[:, :, :3], pos) + blended[:, :, 3]
        r = np.einsum("nji,nj->ni", np.linalg.inv(blended[:, :, :3]), nrm)
        nn[f] = r / np.linalg.norm(r, axis=1, keepdims=True)
    return p, nn


def two_sets(rng, n, nj):
    """Sets A and B: some vertices with other joints, some with the same joints and other weights,
    some with identical sets (the kernel's three cases)."""
    ja, wa = random_skin(rng, n, nj)
    jb, wb = random_skin(rng, n, nj)
    jb[::3] = ja[::3]
    wb[::6] = wa[::6]
    return ja, wa, jb, wb


def test_lbs_blend_is_the_union_blend_of_the_two_sets(backend):
    # s[f, v] = factors[f, group[v]] (0 outside every group), any s in [0, 1]: LBS of (1 − s)·A + s·B
    rng = np.random.default_rng(8)
    n, nj, f = 700, 10, 9
    pos = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    ja, wa, jb, wb = two_sets(rng, n, nj)
    group = rng.integers(-1, 3, n)
    factors = rng.random((f, 3))
    factors[2] = 0.0
    factors[4, 1] = 1.0
    mats = random_rigid(rng, f, nj)
    p, nn = sk.lbs_blend(pos, ja, wa, jb, wb, group, factors, mats, normals=nrm)
    s = np.where(group[None] >= 0, factors[:, np.maximum(group, 0)], 0.0)
    rp, rn = union_blend_reference(pos, nrm, ja, wa, jb, wb, s, mats)
    np.testing.assert_allclose(p, rp, atol=2e-6)
    np.testing.assert_allclose(nn, rn, atol=2e-6)
    pa, na = sk.lbs(pos, ja, wa, mats, normals=nrm)
    # factor 0 (a frame, and every vertex outside the groups): lbs on set A bit for bit
    assert np.array_equal(p[2], pa[2]) and np.array_equal(nn[2], na[2])
    assert np.array_equal(p[:, group < 0], pa[:, group < 0]) and np.array_equal(nn[:, group < 0], na[:, group < 0])
    with pytest.raises(InputError, match="factors"):
        sk.lbs_blend(pos, ja, wa, jb, wb, group, np.full((f, 3), np.nan), mats)


def test_lbs_blend_switch_is_lbs_of_the_chosen_set(backend):
    # dw: factors of 0 or 1 choose a set per frame and group; every vertex is lbs of its set, bit
    # for bit on set A, and the same numbers as the blending pass gives for s ≈ 1
    rng = np.random.default_rng(9)
    n, nj, f = 500, 6, 7
    pos = rng.normal(size=(n, 3))
    ja, wa, jb, wb = two_sets(rng, n, nj)
    group = rng.integers(-1, 4, n)
    factors = (rng.random((f, 4)) < 0.5).astype(float)
    factors[[1, 5]] = factors[3]  # a pattern in several runs of frames
    mats = random_rigid(rng, f, nj)
    p = sk.lbs_blend(pos, ja, wa, jb, wb, group, factors, mats)
    on_b = np.where(group[None] >= 0, factors[:, np.maximum(group, 0)], 0.0) == 1
    pa, pb = sk.lbs(pos, ja, wa, mats), sk.lbs(pos, jb, wb, mats)
    assert np.array_equal(p[~on_b], pa[~on_b])
    np.testing.assert_allclose(p[on_b], pb[on_b], atol=2e-6)
    # just below 1 in float64 is 1 in float32: the blending pass, the same numbers
    blended = sk.lbs_blend(pos, ja, wa, jb, wb, group, np.where(factors == 1, 1 - 1e-12, 0.0), mats)
    np.testing.assert_allclose(blended, p, atol=2e-6)
    # sets of different widths (4 and 6 influences) pad to each other
    jc = np.concatenate([jb, (jb[:, :2] + 1) % nj], axis=1)
    wc = np.concatenate([wb, np.zeros((n, 2))], axis=1)
    np.testing.assert_allclose(sk.lbs_blend(pos, ja, wa, jc, wc, group, factors, mats), p, atol=2e-6)
    # no groups at all: set A everywhere
    assert np.array_equal(sk.lbs_blend(pos, ja, wa, jb, wb, np.full(n, -1), np.zeros((f, 0)), mats), pa)


def test_union_influences():
    ja = np.array([[0, 1], [2, 3]])
    wa = np.array([[0.6, 0.4], [1.0, 0.0]])
    jb = np.array([[1, 4], [5, 2]])
    wb = np.array([[0.5, 0.5], [0.3, 0.7]])
    joints, u_a, u_b = sk.union_influences(ja, wa, jb, wb)
    np.testing.assert_array_equal(joints, [[0, 1, 1, 4], [2, 3, 5, 2]])
    np.testing.assert_allclose(u_a, [[0.6, 0.4, 0, 0], [1.0, 0, 0, 0]])
    np.testing.assert_allclose(u_b, [[0, 0.5, 0, 0.5], [0.7, 0, 0.3, 0]])


# --- both paths, outputs, errors ----------------------------------------------------------

def test_paths_agree(monkeypatch):
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(9)
    n, nj, f = 700, 12, 133  # several tiles and frame blocks, ragged ends
    pos = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    jnt, w = random_skin(rng, n, nj, k=5)
    jb, wb = random_skin(rng, n, nj, k=3)
    mats = random_rigid(rng, f, nj)
    scaled = mats.copy()
    scaled[..., :3, :3] *= rng.uniform(0.8, 1.25, size=(f, nj, 1, 3))
    tau = rng.random((n, 2))
    tau[::4] = 0
    twist = (rng.normal(size=(f, 2, 3)), rng.normal(size=(f, 2, 3)), rng.uniform(-4, 4, (f, 2)))
    group = np.arange(n) % 5 - 1
    factors = rng.random((f, 4))
    calls = {
        "lbs": lambda: sk.lbs(pos, jnt, w, scaled, normals=nrm),
        "dqs": lambda: sk.dqs(pos, jnt, w, mats, normals=nrm),
        "dqs_scaled": lambda: sk.dqs(pos, jnt, w, scaled, normals=nrm),
        "dw_twist": lambda: sk.dw_twist(pos, jnt, w, mats, tau, *twist, normals=nrm),
        "lbs_blend": lambda: sk.lbs_blend(pos, jnt, w, jb, wb, group, factors, scaled, normals=nrm),
    }
    for name, call in calls.items():
        monkeypatch.setenv("DWSKIN_NO_NUMBA", "1")
        p_np, n_np = call()
        monkeypatch.setenv("DWSKIN_NO_NUMBA", "0")
        p_nb, n_nb = call()
        np.testing.assert_allclose(p_nb, p_np, atol=1e-5, err_msg=name)
        np.testing.assert_allclose(n_nb, n_np, atol=1e-5, err_msg=name)


def test_out_chunks_memmap_and_strided(backend, tmp_path):
    rng = np.random.default_rng(10)
    n, nj, f = 300, 4, 20
    pos = rng.normal(size=(n, 3))
    jnt, w = random_skin(rng, n, nj)
    mats = random_rigid(rng, f, nj)
    full = sk.lbs(pos, jnt, w, mats)
    mm = np.lib.format.open_memmap(tmp_path / "positions.npy", mode="w+", dtype=np.float32, shape=(f, n, 3))
    chunks = sk.frame_chunks(f, n, max_bytes=12 * n * 6)
    assert [c.start for c in chunks] == [0, 6, 12, 18] and chunks[-1].stop == f
    for c in chunks:
        r = sk.lbs(pos, jnt, w, mats[c], out=mm[c])
        assert r is mm[c] or np.shares_memory(r, mm)
    mm.flush()
    np.testing.assert_array_equal(np.load(tmp_path / "positions.npy"), full)
    strided = np.zeros((f, n, 6), np.float32)[:, :, ::2]
    sk.dqs(pos, jnt, w, mats, out=strided)
    np.testing.assert_allclose(strided, sk.dqs(pos, jnt, w, mats), atol=0)


def test_errors_are_one_line_input_errors():
    pos = np.zeros((3, 3))
    mats = np.tile(np.eye(4), (1, 2, 1, 1))
    with pytest.raises(InputError, match="joint 5"):
        sk.lbs(pos, [[0], [5], [1]], [[1.0], [1.0], [1.0]], mats)
    # an out-of-range joint with zero weight is padding, not an error
    sk.lbs(pos, [[0, 9], [1, 9], [1, 9]], [[1.0, 0], [1.0, 0], [1.0, 0]], mats)
    with pytest.raises(InputError, match="positions"):
        sk.lbs(np.zeros((3, 2)), [[0]] * 3, [[1.0]] * 3, mats)
    with pytest.raises(InputError, match="joint_mats"):
        sk.dqs(pos, [[0]] * 3, [[1.0]] * 3, np.eye(4))
    with pytest.raises(InputError, match="NaN"):
        sk.lbs(np.full((3, 3), np.nan), [[0]] * 3, [[1.0]] * 3, mats)
    with pytest.raises(InputError, match="zero-length"):
        sk.dw_twist(pos, [[0]] * 3, [[1.0]] * 3, mats, np.ones((3, 1)), np.zeros((1, 1, 3)), np.zeros((1, 1, 3)),
                    np.ones((1, 1)))
    with pytest.raises(OutputError, match="float32"):
        sk.lbs(pos, [[0]] * 3, [[1.0]] * 3, mats, out=np.zeros((1, 3, 3)))
    with pytest.raises(InputError, match="factors"):
        sk.lbs_blend(pos, [[0]] * 3, [[1.0]] * 3, [[0]] * 3, [[1.0]] * 3, [0, 0, 1], np.zeros((2, 1)), mats)
    with pytest.raises(InputError, match="group"):
        sk.lbs_blend(pos, [[0]] * 3, [[1.0]] * 3, [[0]] * 3, [[1.0]] * 3, [0.0, 0.0, 0.0], np.zeros((1, 1)), mats)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_factors_and_weights_are_input_errors(backend, bad):
    # factors are checked whole, also a group's whose vertices' sets agree (s unused there);
    # weights likewise, in any dtype
    rng = np.random.default_rng(12)
    n, nj, f = 1200, 4, 3
    pos = rng.normal(size=(n, 3))
    ja, wa = random_skin(rng, n, nj)
    wb = wa.copy()
    wb[:5] = wb[:5, ::-1]  # only the first tile's first vertices vary
    mats = random_rigid(rng, f, nj)
    group = np.where(np.arange(n) < 600, 0, 1)
    for g in (0, 1):
        factors = np.full((f, 2), 0.5)
        factors[f - 1, g] = bad
        with pytest.raises(InputError, match="factors"):
            sk.lbs_blend(pos, ja, wa, ja, wb, group, factors, mats)
    w_bad = wa.astype(np.float32)
    w_bad[n - 1, 1] = bad
    with pytest.raises(InputError, match="weights"):
        sk.lbs(pos, ja.astype(np.int32), w_bad, mats)
    with pytest.raises(InputError, match="weights"):
        sk.lbs_blend(pos, ja, wa, ja, w_bad, group, np.full((f, 2), 0.5), mats)


def test_kernel_dtypes_and_padding_give_the_same_numbers(backend):
    # int32 / uint8 joints, float32 weights, k = 5 (padded to 8) and an out-of-range joint with
    # zero weight: the same result as the plain int64 / float64 case, compared with a hand sum
    rng = np.random.default_rng(13)
    n, nj, f = 300, 6, 2
    pos = rng.normal(size=(n, 3))
    jnt = rng.integers(0, nj, (n, 5))
    w = rng.random((n, 5))
    w[:, 4] = 0.0
    jnt[:, 4] = 99  # unused padding joint
    mats = random_rigid(rng, f, nj)
    m = mats[:, np.minimum(jnt, nj - 1)]  # (f, n, 5, 4, 4); the padding column has weight 0
    ref = np.einsum("nk,fnkij,nj->fni", w, m[..., :3, :3], pos) + np.einsum("nk,fnki->fni", w, m[..., :3, 3])
    for j, ww in ((jnt, w), (jnt.astype(np.int32), w.astype(np.float32)), (jnt.astype(np.uint8), w)):
        np.testing.assert_allclose(sk.lbs(pos, j, ww, mats), ref, atol=2e-5)


def test_kernel_influences_are_checked_once_and_skin_as_the_originals(monkeypatch):
    # what a chunked caller converts once (kernel_influences, kernel_points) skins bit for bit as
    # the file's int64 / float64 arrays; given back, the arrays are used as they are, still
    # checked (the kernels' forms are for the numba path only)
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    monkeypatch.setenv("DWSKIN_NO_NUMBA", "0")
    rng = np.random.default_rng(21)
    n, nj, f = 700, 5, 3
    pos = rng.normal(size=(n, 3))
    jnt, w = random_skin(rng, n, nj)
    jnt[::7, 3], w[::7, 3] = 42, 0.0  # unweighted, past the skin: pointed at joint 0
    mats = random_rigid(rng, f, nj)
    j32, w32 = sk.kernel_influences(jnt, w, nj)
    assert j32.dtype == np.int32 and w32.dtype == np.float32 and j32.shape == (n, 4)
    assert j32[0, 3] == 0
    p32 = sk.kernel_points(pos)
    assert sk.kernel_points(p32) is p32
    np.testing.assert_array_equal(sk.lbs(p32, j32, w32, mats), sk.lbs(pos, jnt, w, mats))
    again = sk._influences32(j32, w32, n, nj)
    assert again[0] is j32 and again[1] is w32
    wb = w.copy()
    wb[:, :3] = w[:, [1, 2, 0]]
    _, wb32 = sk.kernel_influences(jnt, wb, nj)
    group, factors = np.arange(n) % 3 - 1, rng.random((f, 2))
    np.testing.assert_array_equal(sk.lbs_blend(p32, j32, w32, j32, wb32, group, factors, mats),
                                  sk.lbs_blend(pos, jnt, w, jnt, wb, group, factors, mats))
    bad = j32.copy()
    bad[5, 0] = nj  # a weighted joint past the skin
    with pytest.raises(InputError, match="uses joint"):
        sk.lbs(p32, bad, w32, mats)
    w_nan = w32.copy()
    w_nan[n - 1, 0] = np.nan
    with pytest.raises(InputError, match="weights"):
        sk.lbs(p32, j32, w_nan, mats)


def test_region_sets_give_dw_blend_the_larger_factor_where_regions_overlap():
    # dw-blend's s[f, v] = max over the vertex's regions of the joint's factor (0 outside all),
    # as one factor per frame and set of regions: the dense formula, exactly
    from dwskin.deform import set_factors
    from dwskin.rig import region_sets

    rng = np.random.default_rng(21)
    n, f = 500, 7
    for t in (3, 64):  # rows packed into integers, and (over 62 regions) unique as rows
        regions = rng.random((n, t)) < (0.3 if t == 3 else 0.02)  # vertices in none, one or several
        blend = rng.random((f, t))
        dense = np.max(blend[:, None, :] * regions[None, :, :], axis=2, initial=0.0)
        region, sets = region_sets(regions)
        factors = set_factors(sets, blend)
        assert factors.shape[1] == len({tuple(r) for r in regions if r.any()})
        padded = np.concatenate([np.zeros((f, 1)), factors], axis=1)
        np.testing.assert_array_equal(padded[:, region + 1], dense)
    none, no_sets = region_sets(np.zeros((n, 0), bool))
    empty = set_factors(no_sets, np.zeros((f, 0)))
    assert (none == -1).all() and empty.shape == (f, 0)


def test_a_chunk_shorter_than_a_frame_block_gives_the_same_bits_as_the_whole():
    # a large mesh's chunk holds fewer frames than a kernel block (FB): the kernels then compute
    # only its lanes (rounded up to 32), and each frame's result is the same bits as when it is
    # skinned in a full block, for every kernel, positions and normals
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    from dwskin import _kernels

    rng = np.random.default_rng(33)
    n, nj, f = 600, 6, _kernels.FB + 9
    pos = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    jnt, w = random_skin(rng, n, nj)
    mats = random_rigid(rng, f, nj)
    mats[..., :3, :3] *= rng.uniform(0.8, 1.2, size=(f, nj, 1, 1))  # scaled joints: dqs's phase 1 too
    wb = w[:, [1, 0, 2, 3]]
    jb = jnt.copy()
    jb[::3, 0] = (jb[::3, 0] + 1) % nj  # other joints for a third of the vertices
    group, factors = (np.arange(n) % 3 - 1), rng.random((f, 2))
    tau, origin, axis, theta = (rng.random((n, 2)), rng.normal(size=(f, 2, 3)), rng.normal(size=(f, 2, 3)),
                                rng.normal(size=(f, 2)))

    def every_kernel(s):
        return [*sk.lbs(pos, jnt, w, mats[s], normals=nrm), *sk.dqs(pos, jnt, w, mats[s], normals=nrm),
                *sk.lbs_blend(pos, jnt, w, jb, wb, group, factors[s], mats[s], normals=nrm),
                sk.lbs_blend(pos, jnt, w, jnt, wb, group, factors[s], mats[s]),
                *sk.dw_twist(pos, jnt, w, mats[s], tau, origin[s], axis[s], theta[s], normals=nrm)]

    whole = every_kernel(slice(None))
    for s in (slice(0, 1), slice(3, 8), slice(10, 31), slice(5, 38), slice(_kernels.FB, f), slice(60, f)):
        for part, full in zip(every_kernel(s), whole):
            np.testing.assert_array_equal(part.view(np.uint32), full[s].view(np.uint32))


def test_influences_the_rig_checked_are_not_checked_again(monkeypatch):
    # a chunked bake passes the same converted influences once per chunk: the pass over them is
    # made once, when kernel_influences converts them, and the caller says so (checked_for, the
    # rig's joint count); nothing is remembered between calls, so any other call still checks
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    from dwskin import _kernels

    monkeypatch.setenv("DWSKIN_NO_NUMBA", "0")
    rng = np.random.default_rng(34)
    n, nj = 300, 4
    jnt, w = random_skin(rng, n, nj)
    j32, w32 = sk.kernel_influences(jnt, w, nj)
    mine, theirs = sk.kernel_influences(j32, w32, nj)  # already in the kernels' form: copied
    assert mine is not j32 and np.array_equal(mine, j32) and np.array_equal(theirs, w32)
    calls = []
    real = _kernels.influences_status
    monkeypatch.setattr(_kernels, "influences_status", lambda *a: calls.append(1) or real(*a))
    pos, mats = rng.normal(size=(n, 3)), random_rigid(rng, 3, nj)
    for _ in range(3):
        again = sk._influences32(j32, w32, n, nj, checked_for=nj)
        assert again[0] is j32 and again[1] is w32
    assert calls == []
    again = sk._influences32(j32, w32, n, nj)  # the same pair, not said to be checked: checked
    assert calls == [1] and again[0] is j32 and again[1] is w32
    with pytest.raises(InputError, match="uses joint"):
        sk._influences32(j32, w32, n, nj - 1, checked_for=nj)  # checked for more joints than these mats have
    bad = j32.copy()
    bad[7, 0] = nj  # not in range: caught unless the caller vouches for it
    with pytest.raises(InputError, match="uses joint"):
        sk.lbs(pos, bad, w32, mats)
    np.testing.assert_array_equal(sk.lbs(pos, j32, w32, mats, checked_for=nj), sk.lbs(pos, jnt, w, mats))
    wb = w[:, [1, 0, 2, 3]]
    jb32, wb32 = sk.kernel_influences(jnt, wb, nj)
    group, factors = np.arange(n) % 2 - 1, rng.random((3, 1))
    calls.clear()
    np.testing.assert_array_equal(sk.lbs_blend(pos, j32, w32, jb32, wb32, group, factors, mats, checked_for=nj),
                                  sk.lbs_blend(pos, jnt, w, jnt, wb, group, factors, mats))
    assert calls == []  # only the int64 originals' conversion ran a pass (prepare_influences, not this one)


def test_kernel_influences_without_numba_are_the_same_arrays(monkeypatch):
    # the rig makes its kernel forms whether or not numba runs: numpy's conversion gives the same
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(35)
    n, nj = 500, 6
    jnt, w = random_skin(rng, n, nj, k=5)
    jnt[::9, 4], w[::9, 4] = 77, 0.0  # unweighted, past the skin
    monkeypatch.setenv("DWSKIN_NO_NUMBA", "0")
    fast = sk.kernel_influences(jnt, w, nj)
    monkeypatch.setenv("DWSKIN_NO_NUMBA", "1")
    plain = sk.kernel_influences(jnt, w, nj)
    for a, b in zip(fast, plain):
        assert a.dtype == b.dtype and a.shape == b.shape == (n, 8)
        np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))
