"""dwskin.gltf.load_asset against documents built in code and the Khronos sample assets.

Truths: the numpy arrays handed to tests/gltf_builder.py (which writes the bytes the glTF 2.0
spec describes), the spec's formulas (normalized integers §3.11, strip/fan topology
§3.7.2.1), hand-written triangles, and the counts in /work/shared/assets/README.md.
"""

from __future__ import annotations

import hashlib
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from dwskin import kernel_switch
from dwskin.errors import InputError
from dwskin.gltf.extensions import VERTEX_STORAGE_EXTENSIONS
from dwskin.gltf import load_asset, primitive_attribute, read_accessor

from tests.gltf_builder import (
    BYTE, FLOAT, SHORT, TRIANGLE_FAN, TRIANGLE_STRIP, TRIANGLES, UNSIGNED_BYTE, UNSIGNED_INT,
    UNSIGNED_SHORT, GltfBuilder, encode_elements, two_joint_strip,
)

from tests.paths import ASSETS  # noqa: E402
FORMS = ("glb", "embedded", "separate")
BITS = {BYTE: 8, UNSIGNED_BYTE: 8, SHORT: 16, UNSIGNED_SHORT: 16, UNSIGNED_INT: 32}


def spec_normalized(c: np.ndarray, component_type: int) -> np.ndarray:
    """glTF 2.0 §3.11: unsigned c / (2^n − 1), signed max(c / (2^(n−1) − 1), −1)."""
    n = BITS[component_type]
    c = np.asarray(c, dtype=np.float64)
    if component_type in (BYTE, SHORT):
        return np.maximum(c / (2 ** (n - 1) - 1), -1.0)
    return c / (2**n - 1)


def attrs(b: GltfBuilder) -> dict:
    return b.gltf["meshes"][0]["primitives"][0]["attributes"]


def load(b: GltfBuilder, tmp_path, form="glb", name="doc"):
    return load_asset(b.save(tmp_path, name, form))


# --------------------------------------------------------------------------- the builder


def test_builder_matrix_bytes_follow_the_spec_column_padding():
    # MAT2 of unsigned bytes [[1, 2], [3, 4]]: columns (1, 3) and (2, 4), each padded to 4
    m = np.array([[[1, 2], [3, 4]]])
    got = encode_elements(m, UNSIGNED_BYTE, "MAT2")
    assert got == bytes([1, 3, 0xCD, 0xCD, 2, 4, 0xCD, 0xCD])
    # MAT3 of shorts: 6-byte columns padded to 8
    m3 = np.arange(9).reshape(1, 3, 3)
    got3 = encode_elements(m3, SHORT, "MAT3")
    assert len(got3) == 24
    assert struct.unpack_from("<3h", got3, 8) == (1, 4, 7)  # second column = second matrix column


def test_builder_output_passes_the_khronos_validator(tmp_path):
    from tests.validator import errors, validate_glb

    for mode in (TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN):
        b, _ = two_joint_strip(mode=mode, weights_type=UNSIGNED_BYTE)
        for form in FORMS:
            report = validate_glb(b.save(tmp_path, f"m{mode}", form))
            assert not errors(report), (mode, form, errors(report))


# --------------------------------------------------------------------------- containers


@pytest.mark.parametrize("form", FORMS)
def test_two_joint_strip_decodes_to_the_encoded_arrays(tmp_path, form):
    b, truth = two_joint_strip()
    path = b.save(tmp_path, "strip", form)
    asset = load_asset(path)
    assert asset.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert asset.path == str(path)
    (p,) = asset.primitives
    np.testing.assert_allclose(p.positions, truth["positions"])
    np.testing.assert_allclose(p.normals, truth["normals"])
    np.testing.assert_array_equal(p.joints, truth["joints"])
    np.testing.assert_allclose(p.weights, truth["weights"], atol=1e-7)
    np.testing.assert_array_equal(p.indices, truth["indices"])
    # two triangles per ribbon segment, written by hand
    expected = [[0, 1, 2], [2, 1, 3], [2, 3, 4], [4, 3, 5], [4, 5, 6], [6, 5, 7]]
    np.testing.assert_array_equal(p.faces, expected)
    assert (p.node, p.mesh, p.primitive, p.skin, p.mode) == (2, 0, 0, 0, TRIANGLES)
    assert p.positions.dtype == np.float64 and p.joints.dtype == np.int64
    (skin,) = asset.skins
    np.testing.assert_array_equal(skin.joints, [0, 1])
    np.testing.assert_allclose(skin.inverse_bind, truth["inverse_bind"])
    assert [n.name for n in asset.nodes] == ["root", "child", "skinned"]
    np.testing.assert_array_equal(asset.parents(), [-1, 0, -1])
    assert asset.scene_roots == [0, 2]
    child = np.eye(4)
    child[1, 3] = 1.0
    np.testing.assert_allclose(asset.nodes[1].matrix, child)
    assert asset.vertex_count == 8
    assert asset.extras == {}  # the file has no asset.extras


def test_three_container_forms_give_identical_arrays(tmp_path):
    b, _ = two_joint_strip(weights_type=UNSIGNED_SHORT)
    loaded = [load(b, tmp_path, form, f"f{form}") for form in FORMS]
    for other in loaded[1:]:
        for field in ("positions", "normals", "joints", "weights", "faces", "indices"):
            np.testing.assert_array_equal(getattr(other.primitives[0], field),
                                          getattr(loaded[0].primitives[0], field))
        np.testing.assert_array_equal(other.skins[0].inverse_bind, loaded[0].skins[0].inverse_bind)


def test_external_bin_with_an_escaped_name(tmp_path):
    b, truth = two_joint_strip()
    asset = load_asset(b.save(tmp_path, "esc", "separate", bin_name="my data.bin"))
    np.testing.assert_allclose(asset.primitives[0].positions, truth["positions"])


# --------------------------------------------------------------------------- topology


def test_triangle_strip_follows_the_spec_winding(tmp_path):
    b, truth = two_joint_strip(mode=TRIANGLE_STRIP)
    p = load(b, tmp_path).primitives[0]
    # p_i = {v_i, v_{i+1+i%2}, v_{i+2-i%2}} written out for 8 vertices
    expected = [[0, 1, 2], [1, 3, 2], [2, 3, 4], [3, 5, 4], [4, 5, 6], [5, 7, 6]]
    np.testing.assert_array_equal(p.faces, expected)
    # every triangle of the flat ribbon faces +z: the winding is consistent
    v = p.positions[p.faces]
    z = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])[:, 2]
    assert np.all(z > 0)


@pytest.mark.parametrize("indexed", [True, False])
def test_triangle_fan(tmp_path, indexed):
    b, _ = two_joint_strip(mode=TRIANGLE_FAN, indexed=indexed)
    p = load(b, tmp_path).primitives[0]
    expected = [[1, 2, 0], [2, 3, 0], [3, 4, 0], [4, 5, 0], [5, 6, 0], [6, 7, 0]]
    np.testing.assert_array_equal(p.faces, expected)
    assert (p.indices is None) == (not indexed)
    assert p.mode == TRIANGLE_FAN


def test_non_indexed_triangles_and_no_normals(tmp_path):
    b, _ = two_joint_strip(segments=2, indexed=False, normals=False)
    p = load(b, tmp_path).primitives[0]
    assert p.indices is None and p.normals is None
    np.testing.assert_array_equal(p.faces, [[0, 1, 2], [3, 4, 5]])


# --------------------------------------------------------------------------- accessors


@pytest.mark.parametrize("component_type, normalized",
                         [(ct, norm) for ct in (BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT)
                          for norm in (False, True)] + [(FLOAT, False)])
def test_every_component_type(tmp_path, component_type, normalized):
    rng = np.random.default_rng(component_type + normalized)
    b, truth = two_joint_strip()
    n = len(truth["positions"])
    if component_type == FLOAT:
        stored = rng.normal(size=(n, 3)).astype(np.float32)
        expected = stored.astype(np.float64)
    else:
        info = np.iinfo(encode_dtype(component_type))
        stored = rng.integers(info.min, info.max, size=(n, 3), endpoint=True)
        stored[0] = [info.min, info.max, 0]  # the extremes, where −1 clamping matters
        expected = spec_normalized(stored, component_type) if normalized else stored.astype(float)
    attrs(b)["POSITION"] = b.add_accessor(stored, component_type, normalized=normalized)
    p = load(b, tmp_path).primitives[0]
    np.testing.assert_array_equal(p.positions, expected)
    if normalized and component_type in (BYTE, SHORT):
        assert p.positions[0, 0] == -1.0


def encode_dtype(component_type):
    return {BYTE: np.int8, UNSIGNED_BYTE: np.uint8, SHORT: np.int16, UNSIGNED_SHORT: np.uint16,
            UNSIGNED_INT: np.uint32}[component_type]


def test_interleaved_view_with_stride(tmp_path):
    rng = np.random.default_rng(1)
    b, truth = two_joint_strip()
    n = len(truth["positions"])
    positions = rng.normal(size=(n, 3)).astype(np.float32)
    normals = rng.integers(-127, 127, size=(n, 3), endpoint=True)
    weights = np.zeros((n, 4), dtype=np.int64)
    weights[:, 0] = rng.integers(1, 65535, size=n)
    weights[:, 1] = 65535 - weights[:, 0]
    pos, nrm, wts = b.add_interleaved([(positions, FLOAT), (normals, BYTE), (weights, UNSIGNED_SHORT)],
                                      normalized=(1, 2))
    assert b.gltf["bufferViews"][b.gltf["accessors"][pos]["bufferView"]]["byteStride"] == 12 + 4 + 8
    attrs(b).update(POSITION=pos, NORMAL=nrm, WEIGHTS_0=wts)
    p = load(b, tmp_path).primitives[0]
    np.testing.assert_array_equal(p.positions, positions.astype(np.float64))
    np.testing.assert_array_equal(p.normals, spec_normalized(normals, BYTE))
    w = spec_normalized(weights, UNSIGNED_SHORT)
    np.testing.assert_allclose(p.weights, w / w.sum(1, keepdims=True), rtol=1e-15)


def test_accessor_and_view_byte_offsets_and_stride(tmp_path):
    rng = np.random.default_rng(2)
    b, truth = two_joint_strip()
    n = len(truth["positions"])
    positions = rng.normal(size=(n, 3)).astype(np.float32)
    attrs(b)["POSITION"] = b.add_accessor(positions, FLOAT, byte_offset=8, view_gap=12, byte_stride=20)
    acc = b.gltf["accessors"][attrs(b)["POSITION"]]
    assert acc["byteOffset"] == 8 and b.gltf["bufferViews"][acc["bufferView"]]["byteOffset"] % 4 == 0
    p = load(b, tmp_path).primitives[0]
    np.testing.assert_array_equal(p.positions, positions.astype(np.float64))


@pytest.mark.parametrize("weights_type", [UNSIGNED_BYTE, UNSIGNED_SHORT])
def test_normalized_integer_weights(tmp_path, weights_type):
    b, truth = two_joint_strip(weights_type=weights_type)
    p = load(b, tmp_path).primitives[0]
    w = spec_normalized(truth["stored_weights"], weights_type)
    np.testing.assert_allclose(p.weights, w, atol=1e-15)
    np.testing.assert_allclose(p.weights.sum(1), 1.0, atol=1e-15)
    np.testing.assert_allclose(p.weights, truth["weights"], atol=1.0 / (2 ** BITS[weights_type] - 1))


def test_weights_are_normalized_to_sum_one(tmp_path):
    rng = np.random.default_rng(3)
    b, truth = two_joint_strip()
    n = len(truth["positions"])
    raw = rng.uniform(0.1, 2.0, size=(n, 4)).astype(np.float32)
    attrs(b)["WEIGHTS_0"] = b.add_accessor(raw, FLOAT)
    attrs(b)["JOINTS_0"] = b.add_accessor(np.tile([0, 1, 0, 1], (n, 1)), UNSIGNED_BYTE)
    p = load(b, tmp_path).primitives[0]
    r = raw.astype(np.float64)
    np.testing.assert_allclose(p.weights, r / r.sum(1, keepdims=True), rtol=1e-15)


def test_sparse_over_base_and_over_zeros_and_no_view_zeros(tmp_path):
    rng = np.random.default_rng(4)
    b, truth = two_joint_strip()
    n = len(truth["positions"])
    base = truth["positions"].astype(np.float32)
    where = np.array([1, 4, 6])
    values = rng.normal(size=(3, 3)).astype(np.float32)
    attrs(b)["POSITION"] = b.add_accessor(base, FLOAT, sparse={"indices": where, "values": values,
                                                               "index_type": UNSIGNED_BYTE})
    delta_where = np.array([0, 7])
    delta_values = rng.normal(size=(2, 3)).astype(np.float32)
    target = {"POSITION": b.add_accessor(None, FLOAT, count=n, sparse={
                  "indices": delta_where, "values": delta_values, "index_type": UNSIGNED_INT}),
              "NORMAL": b.add_accessor(None, FLOAT, count=n, type="VEC3")}
    b.gltf["meshes"][0]["primitives"][0]["targets"] = [target]
    p = load(b, tmp_path).primitives[0]
    expected = base.astype(np.float64)
    expected[where] = values
    np.testing.assert_array_equal(p.positions, expected)
    delta = np.zeros((n, 3))
    delta[delta_where] = delta_values
    np.testing.assert_array_equal(p.targets[0].positions, delta)
    np.testing.assert_array_equal(p.targets[0].normals, np.zeros((n, 3)))
    np.testing.assert_array_equal(p.morph_weights, [0.0])


def test_matrix_accessors_are_column_major_with_padding(tmp_path):
    rng = np.random.default_rng(5)
    b, _ = two_joint_strip()
    cases = [("MAT2", UNSIGNED_BYTE, False), ("MAT3", BYTE, True), ("MAT3", SHORT, False),
             ("MAT2", SHORT, True), ("MAT4", UNSIGNED_BYTE, False), ("MAT3", FLOAT, False)]
    made = []
    for type, ct, normalized in cases:
        k = int(type[3])
        if ct == FLOAT:
            m = rng.normal(size=(5, k, k)).astype(np.float32)
        else:
            info = np.iinfo(encode_dtype(ct))
            m = rng.integers(info.min, info.max, size=(5, k, k), endpoint=True)
        made.append((b.add_accessor(m, ct, type=type, normalized=normalized), m, ct, normalized))
    ibm = np.tile(np.eye(4), (2, 1, 1))
    ibm[:, :3, :3] = rng.normal(size=(2, 3, 3))
    ibm[:, :3, 3] = rng.normal(size=(2, 3))
    ibm = ibm.astype(np.float32)
    b.gltf["skins"][0]["inverseBindMatrices"] = b.add_accessor(ibm, FLOAT)
    asset = load(b, tmp_path)
    np.testing.assert_array_equal(asset.skins[0].inverse_bind, ibm.astype(np.float64))
    for index, m, ct, normalized in made:
        expected = spec_normalized(m, ct) if normalized else np.asarray(m, dtype=np.float64)
        np.testing.assert_array_equal(read_accessor(asset, index), expected)


def test_eight_influences_side_by_side(tmp_path):
    rng = np.random.default_rng(6)
    b, truth = two_joint_strip()
    n = len(truth["positions"])
    extra = [b.add("nodes", {"name": f"j{k}"}) for k in range(6)]
    b.gltf["nodes"][1]["children"] = extra
    b.gltf["skins"][0] = {"joints": [0, 1, *extra]}  # no inverseBindMatrices: identity
    joints = np.stack([rng.permutation(8) for _ in range(n)])
    weights = rng.uniform(0.05, 1.0, size=(n, 8)).astype(np.float32)
    weights /= weights.sum(1, keepdims=True)
    attrs(b).update(JOINTS_0=b.add_accessor(joints[:, :4], UNSIGNED_BYTE),
                    JOINTS_1=b.add_accessor(joints[:, 4:], UNSIGNED_SHORT),
                    WEIGHTS_0=b.add_accessor(weights[:, :4], FLOAT),
                    WEIGHTS_1=b.add_accessor(weights[:, 4:], FLOAT))
    asset = load(b, tmp_path)
    p = asset.primitives[0]
    np.testing.assert_array_equal(p.joints, joints)
    w = weights.astype(np.float64)
    np.testing.assert_allclose(p.weights, w / w.sum(1, keepdims=True), rtol=1e-15)
    np.testing.assert_array_equal(asset.skins[0].inverse_bind, np.tile(np.eye(4), (8, 1, 1)))
    assert p.joints.shape == (n, 8)


def test_twist_attributes_and_curvature(tmp_path):
    rng = np.random.default_rng(7)
    b, truth = two_joint_strip()
    n = len(truth["positions"])
    tj = np.tile([1, 0, 0, 0], (n, 1))
    tw = np.zeros((n, 4), dtype=np.float32)
    tw[:, 0] = rng.uniform(0.2, 0.8, size=n)
    tw[:, 1] = 1 - tw[:, 0]
    curvature = rng.normal(size=n).astype(np.float32)
    attrs(b).update(_JOINTS_TWIST_0=b.add_accessor(tj, UNSIGNED_BYTE),
                    _WEIGHTS_TWIST_0=b.add_accessor(tw, FLOAT),
                    _CURVATURE=b.add_accessor(curvature, FLOAT),
                    TEXCOORD_0=b.add_accessor(rng.uniform(size=(n, 2)).astype(np.float32), FLOAT))
    asset = load(b, tmp_path)
    p = asset.primitives[0]
    np.testing.assert_array_equal(p.twist_joints, tj)
    np.testing.assert_allclose(p.twist_weights, tw / tw.sum(1, keepdims=True), rtol=1e-7)
    np.testing.assert_array_equal(p.curvature, curvature.astype(np.float64))
    assert primitive_attribute(asset, p, "TEXCOORD_0").shape == (n, 2)
    assert primitive_attribute(asset, p, "COLOR_0") is None
    plain = load(two_joint_strip()[0], tmp_path, name="plain").primitives[0]
    assert plain.twist_joints is None and plain.twist_weights is None and plain.curvature is None


# --------------------------------------------------------------------------- nodes


def test_matrix_node_is_kept_and_decomposed(tmp_path):
    b, _ = two_joint_strip()
    t, s = np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.0, 4.0])
    rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    m = np.eye(4)
    m[:3, :3] = rz90 * s  # columns scaled: R · S
    m[:3, 3] = t
    b.gltf["nodes"][1] = {"name": "child", "matrix": m.T.reshape(-1).tolist()}  # column-major
    node = load(b, tmp_path).nodes[1]
    assert node.has_matrix
    np.testing.assert_array_equal(node.matrix, m)
    np.testing.assert_allclose(node.translation, t)
    np.testing.assert_allclose(node.scale, s)
    np.testing.assert_allclose(node.rotation, [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)


@pytest.mark.parametrize("field, value", [("matrix", [1e308] + [0.0] * 4 + [1.0] + [0.0] * 4 + [1.0] + [0.0] * 4 + [1.0]),
                                          ("translation", [0.0, -1e39, 0.0]), ("scale", [1.0, 1.0, 4e38])])
def test_node_values_past_float32_are_refused_in_one_line(tmp_path, field, value):
    """A node value past float32's range (fuzzing found a 1e308 matrix entry: its column norm
    overflowed with a numpy warning) is refused by name; one at the edge of the range loads."""
    import warnings

    b, _ = two_joint_strip()
    b.gltf["nodes"][1] = {"name": "child", field: value}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        line = expect_error(saved(b, tmp_path), f"the {field} of node 1", "past float32's range")
    assert "3.403e+38" in line
    b.gltf["nodes"][1] = {"name": "child", "translation": [0.0, 3.4e38, 0.0]}
    assert load(b, tmp_path).nodes[1].translation[1] == 3.4e38


def test_trs_node_with_unnormalized_rotation(tmp_path):
    b, _ = two_joint_strip()
    b.gltf["nodes"][1] = {"translation": [1.0, 0.0, 0.0], "rotation": [0.0, 0.0, 2.0, 2.0],
                          "scale": [1.0, 2.0, 1.0]}
    node = load(b, tmp_path).nodes[1]
    assert not node.has_matrix and node.name == "node1"
    np.testing.assert_allclose(node.rotation, [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    expected = np.array([[0.0, -2.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                         [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_allclose(node.matrix, expected, atol=1e-15)


def morph_document():
    b, truth = two_joint_strip()
    n = len(truth["positions"])
    rng = np.random.default_rng(8)
    deltas = rng.normal(size=(2, n, 3)).astype(np.float32)
    ndeltas = rng.normal(size=(2, n, 3)).astype(np.float32)
    b.gltf["meshes"][0]["primitives"][0]["targets"] = [
        {"POSITION": b.add_accessor(deltas[t], FLOAT, min_max=True),
         "NORMAL": b.add_accessor(ndeltas[t], FLOAT)} for t in range(2)]
    return b, deltas, ndeltas


def test_morph_targets_and_node_weights_recovered(tmp_path):
    b, deltas, ndeltas = morph_document()
    b.gltf["meshes"][0]["weights"] = [0.1, 0.2]
    b.gltf["nodes"][2]["weights"] = [0.75, 0.25]
    for form in ("glb", "embedded"):
        asset = load(b, tmp_path, form, f"morph{form}")
        p = asset.primitives[0]
        for t in range(2):
            np.testing.assert_array_equal(p.targets[t].positions, deltas[t].astype(np.float64))
            np.testing.assert_array_equal(p.targets[t].normals, ndeltas[t].astype(np.float64))
        np.testing.assert_array_equal(p.morph_weights, [0.75, 0.25])
        np.testing.assert_array_equal(asset.nodes[2].weights, [0.75, 0.25])
    del b.gltf["nodes"][2]["weights"]
    np.testing.assert_array_equal(load(b, tmp_path, name="mesh").primitives[0].morph_weights, [0.1, 0.2])
    del b.gltf["meshes"][0]["weights"]
    np.testing.assert_array_equal(load(b, tmp_path, name="none").primitives[0].morph_weights, [0.0, 0.0])


def test_two_skinned_nodes_sharing_a_mesh_come_in_node_order(tmp_path):
    b, truth = two_joint_strip()
    b.add("nodes", {"name": "second", "mesh": 0, "skin": 0})
    b.gltf["scenes"][0]["nodes"].append(3)
    asset = load(b, tmp_path)
    assert [p.node for p in asset.primitives] == [2, 3]
    np.testing.assert_array_equal(asset.vertex_offsets(), [0, 8, 16])


# --------------------------------------------------------------------------- animations


def test_animation_channels(tmp_path):
    rng = np.random.default_rng(9)
    b, deltas, _ = morph_document()
    times = np.array([0.0, 0.5, 0.5, 1.25], dtype=np.float32)  # equal times are allowed
    k = times.size
    translation = rng.normal(size=(k, 3)).astype(np.float32)
    q = rng.normal(size=(k, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q_short = np.round(q * 32767).astype(np.int64)
    q_byte = np.round(q * 127).astype(np.int64)
    cubic = rng.normal(size=(k, 3, 3)).astype(np.float32)  # (in-tangent, value, out-tangent)
    scale = rng.uniform(0.5, 2, size=(k, 3)).astype(np.float32)
    morph = rng.uniform(size=(k, 2)).astype(np.float32)
    morph_cubic = rng.uniform(size=(k, 3, 2)).astype(np.float32)
    b.add_animation([
        {"node": 1, "path": "translation", "times": times, "values": translation},
        {"node": 1, "path": "rotation", "times": times, "values": q_short,
         "component_type": SHORT, "normalized": True},
        {"node": 0, "path": "rotation", "times": times, "values": q_byte,
         "component_type": BYTE, "normalized": True, "interpolation": "STEP"},
        {"node": 0, "path": "translation", "times": times, "values": cubic.reshape(-1, 3),
         "interpolation": "CUBICSPLINE"},
        {"node": 0, "path": "scale", "times": times, "values": scale, "interpolation": "STEP"},
        {"node": 2, "path": "weights", "times": times, "values": morph},
        {"node": 2, "path": "weights", "times": times, "values": morph_cubic,
         "interpolation": "CUBICSPLINE"},
    ])
    b.add_animation([{"node": 0, "path": "scale", "times": times[:2], "values": scale[:2]}], name="Walk")
    asset = load(b, tmp_path)
    first, second = asset.animations
    assert (first.name, second.name) == ("animation0", "Walk")
    tr, rs, rb, cu, sc, mw, mc = first.channels
    for ch in first.channels:
        np.testing.assert_array_equal(ch.times, times.astype(np.float64))
    np.testing.assert_array_equal(tr.values, translation.astype(np.float64))
    np.testing.assert_array_equal(rs.values, spec_normalized(q_short, SHORT))
    np.testing.assert_array_equal(rb.values, spec_normalized(q_byte, BYTE))
    assert (rb.interpolation, rb.node, rb.path) == ("STEP", 0, "rotation")
    assert cu.values.shape == (k, 3, 3) and cu.interpolation == "CUBICSPLINE"
    np.testing.assert_array_equal(cu.values, cubic.astype(np.float64))
    np.testing.assert_array_equal(sc.values, scale.astype(np.float64))
    np.testing.assert_array_equal(mw.values, morph.astype(np.float64))
    np.testing.assert_array_equal(mc.values, morph_cubic.astype(np.float64))
    assert (first.start, first.end) == (0.0, 1.25)


# --------------------------------------------------------------------------- real assets

# From /work/shared/assets/README.md: vertices, triangles, joints, animations (name or None,
# channels, last keyframe time), influences per vertex (1, 2, 3, 4 joints).
README = {
    "RiggedSimple": (96, 188, 2, [(None, 6, 2.08)], [64, 32, 0, 0]),
    "SimpleSkin": (10, 8, 2, [(None, 1, 5.5)], [4, 6, 0, 0]),
    "RiggedFigure": (370, 256, 19, [(None, 57, 1.25)], [36, 127, 117, 90]),
    "CesiumMan": (3273, 4672, 19, [(None, 57, 2.0)], [458, 1678, 717, 420]),
    "Fox": (1728, 576, 24, [("Survey", 21, 3.42), ("Walk", 21, 0.71), ("Run", 21, 1.16)],
            [772, 917, 33, 6]),
}
ASSET_FILES = sorted(p for p in ASSETS.glob("*/*") if p.suffix in (".glb", ".gltf"))


@pytest.mark.parametrize("path", ASSET_FILES, ids=lambda p: p.name)
def test_khronos_assets_match_the_readme(path):
    vertices, triangles, joints, animations, influences = README[path.parent.name]
    asset = load_asset(path)
    assert asset.vertex_count == vertices
    assert sum(len(p.faces) for p in asset.primitives) == triangles
    assert [len(s.joints) for s in asset.skins] == [joints]
    assert len(asset.animations) == len(animations)
    for a, (name, channels, end) in zip(asset.animations, animations):
        assert a.name == (name or f"animation{a.index}")
        assert len(a.channels) == channels
        assert abs(a.end - end) < 0.01
    used = np.concatenate([(p.weights > 0).sum(axis=1) for p in asset.primitives])
    np.testing.assert_array_equal(np.bincount(used, minlength=5)[1:], influences)
    for p in asset.primitives:
        np.testing.assert_allclose(p.weights.sum(axis=1), 1.0, atol=1e-12)
        assert p.faces.max() < p.vertex_count


def test_khronos_joint_names_and_fox_layout():
    fig = load_asset(ASSETS / "RiggedFigure" / "RiggedFigure.glb")
    names = [fig.joint_name(j) for j in fig.skins[0].joints]
    assert names[:3] == ["torso_joint_1", "torso_joint_2", "torso_joint_3"]
    assert names[-1] == "leg_joint_R_5"
    simple = load_asset(ASSETS / "RiggedSimple" / "RiggedSimple.gltf")
    assert [simple.joint_name(j) for j in simple.skins[0].joints] == ["node2", "node3"]
    fox = load_asset(ASSETS / "Fox" / "Fox.glb")
    (p,) = fox.primitives
    assert p.indices is None and p.normals is None  # triangle soup without normals
    np.testing.assert_array_equal(p.faces.reshape(-1), np.arange(1728))


@pytest.mark.parametrize("name", ["RiggedSimple", "SimpleSkin"])
def test_khronos_gltf_and_its_glb_repack_agree(name):
    a = load_asset(ASSETS / name / f"{name}.gltf")
    b = load_asset(ASSETS / name / f"{name}.glb")
    for pa, pb in zip(a.primitives, b.primitives):
        for field in ("positions", "normals", "joints", "weights", "faces"):
            np.testing.assert_array_equal(getattr(pa, field), getattr(pb, field))
    for ca, cb in zip(a.animations[0].channels, b.animations[0].channels):
        np.testing.assert_array_equal(ca.values, cb.values)


# --------------------------------------------------------------------------- bad input


def expect_error(path, *words):
    with pytest.raises(InputError) as info:
        load_asset(path)
    line = info.value.line()
    assert Path(path).name in line and "\n" not in line
    for word in words:
        assert word in line, line
    return line


def saved(b, tmp_path, name="bad", form="glb"):
    return b.save(tmp_path, name, form)


def test_bad_json(tmp_path):
    p = tmp_path / "broken.gltf"
    p.write_text('{"asset": {"version": "2.0"}, ')
    expect_error(p, "not a glTF file", "JSON")
    q = tmp_path / "list.gltf"
    q.write_text("[1, 2]")
    expect_error(q, "not a glTF file")


def test_wrong_magic(tmp_path):
    b, _ = two_joint_strip()
    data = bytearray(b.glb_bytes())
    data[:4] = b"glTX"
    p = tmp_path / "magic.glb"
    p.write_bytes(bytes(data))
    expect_error(p, "not a GLB")


def test_truncated_glb(tmp_path):
    b, _ = two_joint_strip()
    data = b.glb_bytes()
    p = tmp_path / "cut.glb"
    p.write_bytes(data[:-40])
    expect_error(p, "truncated")
    # header length fixed to the cut size: now the BIN chunk runs past the end
    cut = bytearray(data[:-40])
    cut[8:12] = struct.pack("<I", len(cut))
    p.write_bytes(bytes(cut))
    expect_error(p, "truncated", "chunk")
    p.write_bytes(data[:7])
    expect_error(p, "truncated")


def test_gltf_1_0(tmp_path):
    b, _ = two_joint_strip()
    b.gltf["asset"]["version"] = "1.0"
    expect_error(saved(b, tmp_path, form="embedded"), "glTF 1.0", "2.0")


def test_missing_and_short_external_bin(tmp_path):
    b, _ = two_joint_strip()
    p = saved(b, tmp_path, "ext", "separate")
    (tmp_path / "ext.bin").write_bytes(bytes(b.blob[:10]))
    expect_error(p, "buffer 0", "10 bytes")
    (tmp_path / "ext.bin").unlink()
    expect_error(p, "ext.bin", "cannot be read")


def test_accessor_and_buffer_view_out_of_range(tmp_path):
    b, _ = two_joint_strip()
    attrs(b)["POSITION"] = 99
    expect_error(saved(b, tmp_path, "acc"), "accessor 99")
    b, _ = two_joint_strip()
    b.gltf["accessors"][attrs(b)["POSITION"]]["bufferView"] = 42
    expect_error(saved(b, tmp_path, "view"), "bufferView 42")
    b, _ = two_joint_strip()
    b.gltf["accessors"][attrs(b)["POSITION"]]["byteOffset"] = 64
    expect_error(saved(b, tmp_path, "range"), "needs", "bytes of bufferView")
    b, _ = two_joint_strip()
    b.gltf["bufferViews"][0]["byteLength"] = 10_000
    expect_error(saved(b, tmp_path, "past"), "past the end of buffer 0")


def test_indices_past_the_vertex_count(tmp_path):
    b, truth = two_joint_strip()
    idx = truth["indices"].copy()
    idx[4] = 8
    b.gltf["meshes"][0]["primitives"][0]["indices"] = b.add_accessor(idx, UNSIGNED_SHORT)
    expect_error(saved(b, tmp_path), "indices", "vertex 8", "8 vertices")


def test_no_skinned_mesh(tmp_path):
    b, _ = two_joint_strip()
    del b.gltf["nodes"][2]["skin"]
    expect_error(saved(b, tmp_path), "no skinned mesh")


def test_skin_joints_not_nodes(tmp_path):
    b, _ = two_joint_strip()
    b.gltf["skins"][0]["joints"] = [0, 7]
    expect_error(saved(b, tmp_path), "joint 7", "not a node")


def test_node_cycle_and_two_parents(tmp_path):
    b, _ = two_joint_strip()
    b.gltf["nodes"][1]["children"] = [0]
    expect_error(saved(b, tmp_path, "cycle"), "cycle")
    b, _ = two_joint_strip()
    b.gltf["nodes"][2]["children"] = [1]
    expect_error(saved(b, tmp_path, "parents"), "two parents")


def test_joint_index_past_the_skin(tmp_path):
    b, truth = two_joint_strip()
    j = truth["joints"].copy()
    j[3, 1] = 5  # vertex 3 has weight on slot 1
    attrs(b)["JOINTS_0"] = b.add_accessor(j, UNSIGNED_BYTE)
    expect_error(saved(b, tmp_path), "joint 5", "vertex 3", "2 joints")
    # a zero-weight slot pointing past the skin is harmless and reads as joint 0
    j = truth["joints"].copy()
    j[3, 3] = 200
    attrs(b)["JOINTS_0"] = b.add_accessor(j, UNSIGNED_BYTE)
    np.testing.assert_array_equal(load(b, tmp_path, name="zero").primitives[0].joints[3], [0, 1, 0, 0])


def test_non_finite_positions(tmp_path):
    b, truth = two_joint_strip()
    pos = truth["positions"].copy()
    pos[5, 1] = np.nan
    attrs(b)["POSITION"] = b.add_accessor(pos, FLOAT)
    expect_error(saved(b, tmp_path), "NaN", "vertex 5")


@pytest.mark.parametrize("kind", ["zero", "negative", "nan"])
def test_bad_weights(tmp_path, kind):
    b, truth = two_joint_strip()
    w = truth["weights"].copy()
    w[2] = {"zero": [0, 0, 0, 0], "negative": [1.5, -0.5, 0, 0], "nan": [np.nan, 1, 0, 0]}[kind]
    attrs(b)["WEIGHTS_0"] = b.add_accessor(w, FLOAT)
    word = {"zero": "all zero", "negative": "negative", "nan": "NaN"}[kind]
    expect_error(saved(b, tmp_path, kind), word, "vertex 2")


@pytest.mark.parametrize("kind", ["nan_time", "inf_value", "decreasing"])
def test_bad_keyframes(tmp_path, kind):
    b, _ = two_joint_strip()
    times = np.array([0.0, 1.0, 2.0])
    values = np.zeros((3, 3))
    if kind == "nan_time":
        times[1] = np.nan
    elif kind == "inf_value":
        values[2, 0] = np.inf
    else:
        times[2] = 0.5
    b.add_animation([{"node": 1, "path": "translation", "times": times, "values": values}])
    word = {"nan_time": "NaN", "inf_value": "infinity", "decreasing": "decrease"}[kind]
    expect_error(saved(b, tmp_path, kind), "animation 0 channel 0", word)


def test_wrong_json_types_name_the_field(tmp_path):
    b, _ = two_joint_strip()
    b.gltf["meshes"] = {"not": "a list"}
    line = expect_error(saved(b, tmp_path, "weird"))
    assert "meshes is" in line and "not a list" in line
    expect_error(tmp_path / "missing.glb", "cannot be read")


def test_large_meshes_check_influences_in_one_pass_with_the_same_result(tmp_path, monkeypatch):
    # from kernel_switch.KERNEL_VERTICES on, one numba pass checks and normalises the influences; it must
    # give numpy's arrays, and a bad weight must still get numpy's worded error
    import pygltflib

    from benchmarks.bench import tube_glb

    path = tube_glb(tmp_path / "tube.glb", 2 * kernel_switch.KERNEL_VERTICES)
    fused = load_asset(path).primitives[0]
    monkeypatch.setenv("DWSKIN_NO_NUMBA", "1")
    plain = load_asset(path).primitives[0]
    monkeypatch.delenv("DWSKIN_NO_NUMBA")
    assert fused.vertex_count >= kernel_switch.KERNEL_VERTICES
    np.testing.assert_array_equal(fused.joints, plain.joints)
    np.testing.assert_array_equal(fused.weights, plain.weights)
    assert fused.joints.dtype == np.int64 and fused.weights.dtype == np.float64

    doc = pygltflib.GLTF2().load(str(path))
    accessor = doc.accessors[doc.meshes[0].primitives[0].attributes.WEIGHTS_0]
    view = doc.bufferViews[accessor.bufferView]
    blob = bytearray(doc.binary_blob())
    struct.pack_into("<f", blob, view.byteOffset + (accessor.byteOffset or 0) + 16 * 7, -0.5)
    doc.set_binary_blob(bytes(blob))
    bad = tmp_path / "bad.glb"
    doc.save(str(bad))
    with pytest.raises(InputError, match="negative weights .first at vertex 7"):
        load_asset(bad)


# --------------------------------------------------------------------------- extensionsRequired


def required(tmp_path, extension: str, name: str = "ext") -> Path:
    """The two-joint strip as a .glb that lists ``extension`` in extensionsUsed and extensionsRequired
    (on its material, where a material extension lives)."""
    b, _ = two_joint_strip()
    b.gltf["extensionsUsed"] = [extension]
    b.gltf["extensionsRequired"] = [extension]
    b.gltf["materials"] = [{"name": "lit", "extensions": {extension: {"emissiveStrength": 4.0}}}]
    b.gltf["meshes"][0]["primitives"][0]["material"] = 0
    return b.save(tmp_path, name, "glb")


def cli(*args):
    from click.testing import CliRunner

    from dwskin.cli.main import cli as main

    return CliRunner().invoke(main, [str(a) for a in args], prog_name="dwskin")


@pytest.mark.parametrize("extension, words", [
    ("EXT_made_up_thing", "requires the glTF extension EXT_made_up_thing, which dwskin does not support"),
    ("KHR_draco_mesh_compression", "requires KHR_draco_mesh_compression (Draco-compressed meshes), "
                                   "which dwskin does not decode"),
    ("EXT_meshopt_compression", "requires EXT_meshopt_compression (meshopt-compressed buffers)"),
    ("KHR_mesh_quantization", "requires KHR_mesh_quantization (quantized vertex attributes)"),
])
def test_a_required_extension_dwskin_cannot_read_is_one_error_line(tmp_path, extension, words):
    from tests.cli_checks import one_line

    path = required(tmp_path, extension)
    with pytest.raises(InputError, match=words.replace("(", r"\(").replace(")", r"\)")):
        load_asset(path)
    line = one_line(cli("inspect", path))
    assert words in line and str(path) in line
    # the refusal comes before anything else is read: the same line with a broken mesh
    assert "KHR_materials" in line or extension in VERTEX_STORAGE_EXTENSIONS


def test_a_required_material_extension_loads_and_is_kept_in_the_weights_copy(tmp_path):
    # KHR_materials_emissive_strength only changes how the material looks: the geometry is core glTF
    path = required(tmp_path, "KHR_materials_emissive_strength")
    asset = load_asset(path)
    assert asset.vertex_count == 8
    out = tmp_path / "ext.dw.glb"
    result = cli("weights", path, "-o", out, "--joint", "child", "-q")
    assert result.exit_code == 0, result.output
    doc = glb_json(out)
    assert doc["extensionsRequired"] == ["KHR_materials_emissive_strength"]
    assert doc["extensionsUsed"] == ["KHR_materials_emissive_strength"]
    assert doc["materials"][0]["extensions"] == {"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}}
    # and a frame of it carries the material with its extension
    from dwskin.gltf import write_frame_glb

    frame = write_frame_glb(tmp_path / "frame.glb", asset.primitives,
                            np.concatenate([p.positions for p in asset.primitives]), materials_source=asset)
    written = glb_json(frame)
    assert written["extensionsRequired"] == ["KHR_materials_emissive_strength"]
    assert written["materials"] == doc["materials"]


def glb_json(path: Path) -> dict:
    data = Path(path).read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + length])


def test_the_writers_work_from_what_was_loaded_not_from_the_file(tmp_path):
    # the input is read once: with the file gone, the frame, the baked file and the weights copy
    # are still written, from the loaded JSON and buffers
    from dwskin.gltf import BakedGlbWriter, frame_source, write_frame_glb, write_weights_copy

    src = tmp_path / "in.glb"
    src.write_bytes((ASSETS / "CesiumMan" / "CesiumMan.glb").read_bytes())
    asset = load_asset(src)
    source = frame_source(asset)
    src.unlink()
    rest = np.concatenate([p.positions for p in asset.primitives])
    frame = write_frame_glb(tmp_path / "frame.glb", asset.primitives, rest, materials_source=source)
    with BakedGlbWriter(tmp_path / "baked.glb", asset.primitives, rest, 1, 30.0,
                        materials_source=source) as baked:
        baked.add_frame(rest)
    n = asset.primitives[0].vertex_count
    copy = write_weights_copy(asset, tmp_path / "copy.glb",
                              {(0, 0): {"_CURVATURE": np.zeros(n)}}, {"version": "test"})
    again = load_asset(copy)
    np.testing.assert_array_equal(again.primitives[0].positions, asset.primitives[0].positions)
    np.testing.assert_array_equal(again.primitives[0].curvature, np.zeros(n))
    assert again.extras["dwskin"] == {"version": "test"}
    # the frame's texture coordinates are the input's stored float32 values, bit for bit
    uv = primitive_attribute(asset, asset.primitives[0], "TEXCOORD_0")
    doc, data = glb_json(frame), Path(frame).read_bytes()
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"]]
    view = doc["bufferViews"][acc["bufferView"]]
    start = 20 + struct.unpack_from("<I", data, 12)[0] + 8 + view["byteOffset"]
    assert acc["componentType"] == FLOAT and acc["count"] == len(uv)
    np.testing.assert_array_equal(np.frombuffer(data, "<f4", 2 * len(uv), start).reshape(-1, 2), uv)
    assert glb_json(tmp_path / "baked.glb")["images"] == glb_json(frame)["images"]
