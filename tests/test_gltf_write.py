"""Tests of dwskin.gltf.write, dwskin.gltf.copy and dwskin.atomic.

Every file written is read back independently (pygltflib for the JSON and the GLB chunks,
numpy for the bytes, following the glTF 2.0 accessor rules here in the test; trimesh as a
second loader) and checked with the Khronos glTF-Validator.
"""

from __future__ import annotations

import base64
import json
import os
import struct
import urllib.parse
import zlib
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh

from dwskin.asset import SkinnedPrimitive
from dwskin.atomic import atomic_directory, atomic_output
from dwskin.errors import OutputError
from dwskin.gltf import BakedGlbWriter, frame_source, load_asset, write_frame_glb, write_weights_copy
from tests.validator import assert_valid, validate_glb

from tests.paths import ASSET_FILES, ASSETS

DTYPES = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


# ----------------------------------------------------------------- independent glTF reading


def load(path):
    """(pygltflib document, bytes of each buffer) of any .glb / .gltf file."""
    path = Path(path)
    gltf = pygltflib.GLTF2().load(str(path))
    blobs = []
    for i, buf in enumerate(gltf.buffers):
        if buf.uri is None:
            blobs.append(gltf.binary_blob())
        elif buf.uri.startswith("data:"):
            blobs.append(base64.b64decode(buf.uri.split(",", 1)[1]))
        else:
            blobs.append((path.parent / urllib.parse.unquote(buf.uri)).read_bytes())
    return gltf, blobs


def element_bytes(gltf, blobs, index) -> np.ndarray:
    """(count, element bytes) uint8: the stored bytes of each element (strides skipped)."""
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    size = np.dtype(DTYPES[acc.componentType]).itemsize * WIDTHS[acc.type]
    stride = view.byteStride or size
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    blob = np.frombuffer(blobs[view.buffer], dtype=np.uint8)
    rows = np.arange(acc.count)[:, None] * stride + np.arange(size)[None, :] + start
    assert rows.max(initial=0) < view.byteOffset + view.byteLength <= len(blob)
    return blob[rows]


def decode(gltf, blobs, index) -> np.ndarray:
    """(count, width) values of an accessor (non-sparse, the only kind written here)."""
    acc = gltf.accessors[index]
    assert acc.sparse is None
    rows = element_bytes(gltf, blobs, index)
    return rows.copy().view(DTYPES[acc.componentType]).reshape(acc.count, WIDTHS[acc.type])


def glb_json(path) -> dict:
    data = Path(path).read_bytes()
    magic, version, total = struct.unpack_from("<III", data)
    assert (magic, version, total) == (0x46546C67, 2, len(data))
    length, kind = struct.unpack_from("<II", data, 12)
    assert kind == 0x4E4F534A and length % 4 == 0
    return json.loads(data[20 : 20 + length])


def raw_json(path) -> dict:
    path = Path(path)
    return glb_json(path) if path.suffix == ".glb" else json.loads(path.read_text())


# ----------------------------------------------------------------- hand-made primitives


def quad(node=3, mesh=0, primitive=0, z=0.0) -> SkinnedPrimitive:
    """A unit square in the xy plane: 4 vertices, 2 triangles by an index buffer."""
    positions = np.array([[0, 0, z], [1, 0, z], [1, 1, z], [0, 1, z]], dtype=np.float64)
    indices = np.array([0, 1, 2, 0, 2, 3])
    return SkinnedPrimitive(
        node=node, mesh=mesh, primitive=primitive, skin=0, positions=positions,
        normals=np.tile([0.0, 0.0, 1.0], (4, 1)), joints=np.zeros((4, 1), np.int64),
        weights=np.ones((4, 1)), faces=indices.reshape(2, 3), indices=indices)


def soup(node=3, mesh=0, primitive=1) -> SkinnedPrimitive:
    """Two triangles without an index buffer (6 vertices)."""
    positions = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1], [2, 0, 1], [3, 0, 1], [2, 1, 1]],
                         dtype=np.float64)
    return SkinnedPrimitive(
        node=node, mesh=mesh, primitive=primitive, skin=0, positions=positions, normals=None,
        joints=np.zeros((6, 1), np.int64), weights=np.ones((6, 1)),
        faces=np.arange(6).reshape(2, 3), indices=None)


def primitives():
    """Quad and soup on node 3 (one mesh), and the quad's mesh again on node 5."""
    return [quad(), soup(), quad(node=5)]


def random_frame(prims, rng):
    positions = [p.positions + rng.normal(scale=0.3, size=p.positions.shape) for p in prims]
    normals = []
    for p in prims:
        if p.normals is None:
            normals.append(None)
        else:
            n = rng.normal(size=p.positions.shape)
            normals.append(n / np.linalg.norm(n, axis=1, keepdims=True))
    return positions, normals


def mesh_primitives(gltf, node):
    return gltf.meshes[gltf.nodes[node].mesh].primitives


# ----------------------------------------------------------------- frame files


def test_frame_glb_decodes_to_the_given_arrays(tmp_path):
    rng = np.random.default_rng(7)
    prims = primitives()
    positions, normals = random_frame(prims, rng)
    path = write_frame_glb(tmp_path / "frame.glb", prims, positions, normals,
                           node_names=["n0", "n1", "n2", "body", "n4", "copy"])
    assert_valid(path)
    gltf, blobs = load(path)
    # one mesh node per skinned node, in order, at the world origin (no transform)
    assert [n.name for n in gltf.nodes] == ["body", "copy"]
    assert gltf.scenes[gltf.scene].nodes == [0, 1]
    assert all(n.skin is None and n.matrix is None and n.translation is None for n in gltf.nodes)
    written = mesh_primitives(gltf, 0) + mesh_primitives(gltf, 1)
    assert len(written) == 3
    for prim, out, pos, nrm in zip(prims, written, positions, normals):
        np.testing.assert_array_equal(decode(gltf, blobs, out.attributes.POSITION),
                                      pos.astype(np.float32))
        acc = gltf.accessors[out.attributes.POSITION]
        np.testing.assert_array_equal(acc.min, pos.astype(np.float32).min(axis=0))
        np.testing.assert_array_equal(acc.max, pos.astype(np.float32).max(axis=0))
        if nrm is None:
            assert out.attributes.NORMAL is None
        else:
            np.testing.assert_allclose(decode(gltf, blobs, out.attributes.NORMAL), nrm,
                                       atol=1e-7)
        if prim.indices is None:
            assert out.indices is None
        else:
            np.testing.assert_array_equal(decode(gltf, blobs, out.indices)[:, 0], prim.indices)
            assert gltf.accessors[out.indices].componentType == 5123
        assert out.mode in (None, 4) and out.material is None


def test_frame_glb_loads_in_trimesh(tmp_path):
    rng = np.random.default_rng(8)
    prims = primitives()
    positions, normals = random_frame(prims, rng)
    path = write_frame_glb(tmp_path / "frame.glb", prims, np.concatenate(positions),
                           normals)
    scene = trimesh.load(path, force="scene", process=False)
    meshes = list(scene.geometry.values())
    assert len(meshes) == 3
    for prim, pos in zip(prims, positions):
        match = [m for m in meshes if len(m.vertices) == len(pos)
                 and np.allclose(m.vertices, pos, atol=1e-6)]
        assert len(match) == 1
        np.testing.assert_array_equal(match[0].faces, prim.faces)
    # world space: every mesh node's transform is the identity
    assert len(scene.graph.nodes_geometry) == 3
    for node in scene.graph.nodes_geometry:
        np.testing.assert_array_equal(scene.graph[node][0], np.eye(4))


def test_frame_normals_are_written_unit_length(tmp_path):
    prim = quad()
    normals = np.array([[0, 0, 2.0], [3, 4, 0], [0, 0, 0], [1, 1, 1]])
    path = write_frame_glb(tmp_path / "f.glb", [prim], [prim.positions], [normals])
    assert_valid(path)
    gltf, blobs = load(path)
    got = decode(gltf, blobs, gltf.meshes[0].primitives[0].attributes.NORMAL)
    s = 1 / np.sqrt(3)
    np.testing.assert_allclose(got, [[0, 0, 1], [0.6, 0.8, 0], [0, 0, 1], [s, s, s]],
                               atol=1e-7)


def test_frame_rejects_nan_and_leaves_nothing(tmp_path):
    prim = quad()
    bad = prim.positions.copy()
    bad[1, 2] = np.nan
    with pytest.raises(OutputError):
        write_frame_glb(tmp_path / "f.glb", [prim], [bad])
    assert list(tmp_path.iterdir()) == []


def pygltf_primitives(path):
    """SkinnedPrimitive per skinned node's primitive of a real asset, read with pygltflib."""
    gltf, blobs = load(path)
    prims = []
    for node_index, node in enumerate(gltf.nodes):
        if node.skin is None or node.mesh is None:
            continue
        for p, prim in enumerate(gltf.meshes[node.mesh].primitives):
            pos = decode(gltf, blobs, prim.attributes.POSITION).astype(np.float64)
            nrm = (None if prim.attributes.NORMAL is None
                   else decode(gltf, blobs, prim.attributes.NORMAL).astype(np.float64))
            idx = None if prim.indices is None else decode(gltf, blobs, prim.indices)[:, 0]
            faces = (np.arange(len(pos)) if idx is None else idx).reshape(-1, 3)
            prims.append(SkinnedPrimitive(
                node=node_index, mesh=node.mesh, primitive=p, skin=node.skin, positions=pos,
                normals=nrm, joints=np.zeros((len(pos), 1), np.int64),
                weights=np.ones((len(pos), 1)), faces=faces.astype(np.int64),
                indices=None if idx is None else idx.astype(np.int64),
                material=prim.material))
    return gltf, blobs, prims


@pytest.mark.parametrize("name", ["CesiumMan/CesiumMan.glb", "Fox/Fox.glb"])
def test_frame_keeps_the_inputs_materials_and_textures(tmp_path, name):
    source_path = ASSETS / name
    src, src_blobs, prims = pygltf_primitives(source_path)
    rng = np.random.default_rng(3)
    positions, normals = random_frame(prims, rng)
    path = write_frame_glb(tmp_path / "frame.glb", prims, positions, normals,
                           materials_source=frame_source(load_asset(source_path)))
    report = assert_valid(path)
    assert report["issues"]["numWarnings"] == 0
    gltf, blobs = load(path)
    assert [m.to_dict() for m in gltf.materials] == [m.to_dict() for m in src.materials]
    assert [t.to_dict() for t in gltf.textures] == [t.to_dict() for t in src.textures]
    assert [s.to_dict() for s in gltf.samplers] == [s.to_dict() for s in src.samplers]
    for image, src_image in zip(gltf.images, src.images, strict=True):
        view, src_view = gltf.bufferViews[image.bufferView], src.bufferViews[src_image.bufferView]
        assert image.mimeType == src_image.mimeType
        assert (blobs[0][view.byteOffset : view.byteOffset + view.byteLength]
                == src_blobs[0][src_view.byteOffset : src_view.byteOffset + src_view.byteLength])
    assert gltf.nodes[0].name == src.nodes[prims[0].node].name
    out = gltf.meshes[0].primitives
    for prim, written in zip(prims, out, strict=True):
        assert written.material == prim.material
        source_prim = src.meshes[prim.mesh].primitives[prim.primitive]
        np.testing.assert_array_equal(decode(gltf, blobs, written.attributes.TEXCOORD_0),
                                      decode(src, src_blobs, source_prim.attributes.TEXCOORD_0))
        assert written.attributes.JOINTS_0 is None and written.attributes.WEIGHTS_0 is None


# ----------------------------------------------------------------- baked morph-target file


def glb_sample(times, values, interpolation, t):
    """glTF 2.0 Appendix C: a LINEAR/STEP sampler's (k,) output row at time t."""
    k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1))
    if interpolation == "STEP" or k == len(times) - 1:
        return values[k]
    u = (t - times[k]) / (times[k + 1] - times[k])
    return (1 - u) * values[k] + u * values[k + 1]


@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP"])
def test_baked_glb_plays_every_frame(tmp_path, interpolation):
    rng = np.random.default_rng(11)
    prims = primitives()
    fps, count = 24.0, 6
    rest = [p.positions for p in prims]
    frames = [random_frame(prims, rng) for _ in range(count)]
    path = tmp_path / "baked.glb"
    with BakedGlbWriter(path, prims, rest, count, fps, rest_normals=[p.normals for p in prims],
                        interpolation=interpolation) as writer:
        for positions, normals in frames:
            writer.add_frame(positions, normals)
    assert_valid(path)
    gltf, blobs = load(path)
    assert len(gltf.animations) == 1
    animation = gltf.animations[0]
    assert sorted(c.target.node for c in animation.channels) == [0, 1]
    assert {c.target.path for c in animation.channels} == {"weights"}
    written = mesh_primitives(gltf, 0) + mesh_primitives(gltf, 1)
    for channel in animation.channels:
        sampler = animation.samplers[channel.sampler]
        assert sampler.interpolation == interpolation
        times = decode(gltf, blobs, sampler.input)[:, 0]
        np.testing.assert_array_equal(times, (np.arange(count) / fps).astype(np.float32))
        weights = decode(gltf, blobs, sampler.output)[:, 0].reshape(count, count)
        np.testing.assert_array_equal(weights, np.eye(count))
        for prim in mesh_primitives(gltf, channel.target.node):
            assert len(prim.targets) == count
    for i, (prim, out) in enumerate(zip(prims, written)):
        base = decode(gltf, blobs, out.attributes.POSITION)
        np.testing.assert_array_equal(base, prim.positions.astype(np.float32))
        for k, (positions, normals) in enumerate(frames):
            delta = decode(gltf, blobs, out.targets[k]["POSITION"])
            acc = gltf.accessors[out.targets[k]["POSITION"]]
            np.testing.assert_array_equal(acc.min, delta.min(axis=0))
            # what a viewer computes at weight 1: base + 1.0 * delta in float32, within
            # float32 rounding of the delta and of the sum: eps * (|base| + |target|)
            target = positions[i].astype(np.float32)
            error = np.abs((base + delta).astype(np.float64) - target)
            assert np.all(error <= 2.0**-23 * (np.abs(base) + np.abs(target)))
            if normals[i] is not None:
                got = (decode(gltf, blobs, out.attributes.NORMAL)
                       + decode(gltf, blobs, out.targets[k]["NORMAL"]))
                np.testing.assert_allclose(got, normals[i], atol=1e-6)
            else:
                assert "NORMAL" not in out.targets[k]
        # sampled between keys by Appendix C: LINEAR blends frames k and k+1, STEP holds k
        t = (2 + 0.25) / fps
        row = glb_sample(times, weights, interpolation, t)
        deltas = np.stack([decode(gltf, blobs, out.targets[k]["POSITION"])
                           for k in range(count)])
        shown = base + np.tensordot(row, deltas, axes=1)
        expect = (frames[2][0][i] if interpolation == "STEP"
                  else 0.75 * frames[2][0][i] + 0.25 * frames[3][0][i])
        np.testing.assert_allclose(shown, expect, atol=1e-5)


def test_baked_glb_streams_frames_to_a_temporary_file(tmp_path):
    prims = [quad()]
    path = tmp_path / "baked.glb"
    writer = BakedGlbWriter(path, prims, [prims[0].positions], 3, 30)
    sizes = []
    for k in range(3):
        writer.add_frame([prims[0].positions + k])
        # an unnamed temporary (O_TMPFILE): nothing in the folder to plant a link at or leave behind
        assert list(tmp_path.iterdir()) == []
        sizes.append(os.fstat(writer._bin.fileno()).st_size)
    # each frame appends exactly one (4, 3) float32 POSITION delta
    assert np.diff(sizes).tolist() == [48, 48]
    writer.close()
    assert [p.name for p in tmp_path.iterdir()] == ["baked.glb"]
    assert_valid(path)


def test_baked_glb_failure_leaves_nothing(tmp_path):
    prims = [quad()]
    with pytest.raises(RuntimeError):
        with BakedGlbWriter(tmp_path / "b.glb", prims, [prims[0].positions], 3, 30) as w:
            w.add_frame([prims[0].positions])
            raise RuntimeError("skinning failed")
    assert list(tmp_path.iterdir()) == []
    writer = BakedGlbWriter(tmp_path / "b.glb", prims, [prims[0].positions], 3, 30)
    writer.add_frame([prims[0].positions])
    with pytest.raises(ValueError, match="frame_count"):
        writer.close()
    assert list(tmp_path.iterdir()) == []


def test_baked_glb_is_byte_identical_on_two_runs(tmp_path):
    rng = np.random.default_rng(5)
    prims = primitives()
    frames = [random_frame(prims, rng) for _ in range(4)]
    for name in ("a.glb", "b.glb"):
        with BakedGlbWriter(tmp_path / name, prims, [p.positions for p in prims], 4, 30,
                            rest_normals=[p.normals for p in prims]) as w:
            for positions, normals in frames:
                w.add_frame(positions, normals)
    assert (tmp_path / "a.glb").read_bytes() == (tmp_path / "b.glb").read_bytes()


# ----------------------------------------------------------------- weights copy


def twist_attributes(path, joint_top=3, seed=0):
    """New attributes for every skinned primitive of an input, by (mesh, primitive)."""
    doc = raw_json(path)
    rng = np.random.default_rng(seed)
    out = {}
    for node in doc["nodes"]:
        if "skin" not in node:
            continue
        for p, prim in enumerate(doc["meshes"][node["mesh"]]["primitives"]):
            n = doc["accessors"][prim["attributes"]["POSITION"]]["count"]
            w = rng.random((n, 4))
            out[(node["mesh"], p)] = {
                "_JOINTS_TWIST_0": rng.integers(0, joint_top + 1, (n, 4)),
                "_WEIGHTS_TWIST_0": w / w.sum(axis=1, keepdims=True),
                "_CURVATURE": rng.normal(scale=10.0, size=n),
            }
    return out


EXTRAS = {"version": "0.1.0", "twist_joints": [{"joint": 3, "name": "elbow"}],
          "parameters": {"reach": 0.5, "strength": 1.0}}


def check_copy(source, out, attributes):
    """The copy keeps every original accessor's bytes and JSON, and adds the attributes."""
    src, src_blobs = load(source)
    gltf, blobs = load(out)
    assert len(gltf.buffers) == 1 and gltf.buffers[0].uri is None
    assert len(gltf.accessors) == len(src.accessors) + sum(len(a) for a in attributes.values())
    for i in range(len(src.accessors)):
        assert gltf.accessors[i].to_dict() == src.accessors[i].to_dict()
        np.testing.assert_array_equal(element_bytes(gltf, blobs, i),
                                      element_bytes(src, src_blobs, i))
    for (m, p), named in attributes.items():
        prim = gltf.meshes[m].primitives[p]
        for name, values in named.items():
            index = prim.attributes.__dict__.get(name)
            if index is None:  # pygltflib keeps custom attributes as extra fields
                index = getattr(prim.attributes, name)
            got = decode(gltf, blobs, index)
            acc = gltf.accessors[index]
            if name == "_JOINTS_TWIST_0":
                assert acc.type == "VEC4"
                assert acc.componentType == (5121 if values.max() <= 255 else 5123)
                np.testing.assert_array_equal(got, values)
            elif name == "_WEIGHTS_TWIST_0":
                assert (acc.type, acc.componentType) == ("VEC4", 5126)
                np.testing.assert_allclose(got, values, rtol=1e-7)
            else:
                assert (acc.type, acc.componentType) == ("SCALAR", 5126)
                np.testing.assert_allclose(got[:, 0], values, rtol=1e-7)
            assert gltf.bufferViews[acc.bufferView].target == 34962
    # the JSON is the input's own, plus the new attributes and asset.extras.dwskin
    before, after = raw_json(source), glb_json(out)
    assert after["asset"]["extras"].pop("dwskin") == EXTRAS
    if not after["asset"]["extras"]:
        del after["asset"]["extras"]
    for (m, p), named in attributes.items():
        for name in named:
            del after["meshes"][m]["primitives"][p]["attributes"][name]
    for doc in (before, after):
        for key in ("buffers", "bufferViews", "accessors"):
            doc.pop(key, None)
        for image in doc.get("images", []):
            image.pop("uri", None)
            image.pop("bufferView", None)
            image.pop("mimeType", None)
    assert after == before


@pytest.mark.parametrize("source", ASSET_FILES, ids=lambda p: p.name)
def test_weights_copy_of_each_asset(tmp_path, source):
    attributes = twist_attributes(source)
    out = write_weights_copy(load_asset(source), tmp_path / "copy.glb", attributes, EXTRAS)
    report = assert_valid(out)
    original = validate_glb(source)
    # no issue the input did not already have
    assert ({m["code"] for m in report["issues"]["messages"]}
            <= {m["code"] for m in original["issues"]["messages"]})
    check_copy(source, out, attributes)
    scene = trimesh.load(out, force="scene", process=False)
    assert sum(len(g.vertices) for g in scene.geometry.values()) > 0
    again = write_weights_copy(load_asset(source), tmp_path / "again.glb", attributes, EXTRAS)
    assert out.read_bytes() == again.read_bytes()


def test_weights_copy_uint16_joints(tmp_path):
    source = ASSETS / "RiggedSimple" / "RiggedSimple.glb"
    attributes = twist_attributes(source, joint_top=300)
    out = write_weights_copy(load_asset(source), tmp_path / "copy.glb", attributes, EXTRAS)
    check_copy(source, out, attributes)


def tiny_png() -> bytes:
    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))
    header = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(b"\x00\xff\x80\x00")) + chunk(b"IEND", b""))


def test_weights_copy_of_gltf_with_external_files(tmp_path):
    """.gltf + .bin + .png: buffers merged, image embedded, node.weights and extras kept."""
    doc = json.loads((ASSETS / "RiggedSimple" / "RiggedSimple.gltf").read_text())
    blob = base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])
    (tmp_path / "in dir").mkdir()
    (tmp_path / "in dir" / "data file.bin").write_bytes(blob)
    (tmp_path / "in dir" / "tex.png").write_bytes(tiny_png())
    doc["buffers"][0]["uri"] = "data%20file.bin"
    doc["images"] = [{"uri": "tex.png", "name": "tex"}]
    doc["textures"] = [{"source": 0}]
    mesh = next(n["mesh"] for n in doc["nodes"] if "skin" in n)
    position = doc["meshes"][mesh]["primitives"][0]["attributes"]["POSITION"]
    doc["meshes"][mesh]["primitives"][0]["targets"] = [{"POSITION": position}]
    doc["meshes"][mesh]["weights"] = [0.0]
    for node in doc["nodes"]:
        if node.get("mesh") == mesh:
            node["weights"] = [0.25]
    doc["asset"]["extras"] = {"studio": "x"}
    doc["extras"] = {"keep": [1, 2.5, "three"]}
    source = tmp_path / "in dir" / "rig.gltf"
    source.write_text(json.dumps(doc))
    attributes = twist_attributes(source)
    out = write_weights_copy(load_asset(source), tmp_path / "copy.glb", attributes, EXTRAS)
    assert_valid(out)
    after = glb_json(out)
    assert [n.get("weights") for n in after["nodes"]] == [n.get("weights") for n in doc["nodes"]]
    assert after["asset"]["extras"]["studio"] == "x" and after["extras"] == doc["extras"]
    image = after["images"][0]
    assert image["mimeType"] == "image/png" and "uri" not in image
    gltf, blobs = load(out)
    view = gltf.bufferViews[image["bufferView"]]
    assert blobs[0][view.byteOffset : view.byteOffset + view.byteLength] == tiny_png()
    check_copy(source, out, attributes)


def test_weights_copy_never_replaces_its_input(tmp_path):
    source = tmp_path / "in.glb"
    source.write_bytes((ASSETS / "SimpleSkin" / "SimpleSkin.glb").read_bytes())
    before = source.read_bytes()
    with pytest.raises(OutputError, match="input"):
        write_weights_copy(load_asset(source), source, twist_attributes(source), EXTRAS, force=True)
    assert source.read_bytes() == before
    out = tmp_path / "out.glb"
    out.write_bytes(b"glTF old")  # a GLB by its magic: --force replaces only what dwskin writes
    with pytest.raises(OutputError, match="exists"):
        write_weights_copy(load_asset(source), out, twist_attributes(source), EXTRAS)
    assert out.read_bytes() == b"glTF old"
    write_weights_copy(load_asset(source), out, twist_attributes(source), EXTRAS, force=True)
    assert_valid(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.glb", "out.glb"]


# ----------------------------------------------------------------- atomic outputs


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_atomic_output_leaves_no_file_when_the_body_raises(tmp_path, error):
    target = tmp_path / "out.glb"
    with pytest.raises(error):
        with atomic_output(target) as tmp:
            assert tmp.parent == tmp_path and tmp.name.startswith(".out.glb.tmp-")
            tmp.write_bytes(b"partial")
            raise error()
    assert list(tmp_path.iterdir()) == []


def test_atomic_output_refuses_an_existing_file_without_force(tmp_path):
    target = tmp_path / "out.glb"
    target.write_bytes(b"old")
    ran = []
    with pytest.raises(OutputError, match="already exists"):
        with atomic_output(target):
            ran.append(True)
    assert ran == [] and target.read_bytes() == b"old"
    with atomic_output(target, force=True) as tmp:
        tmp.write_bytes(b"new")
        assert target.read_bytes() == b"old"  # replaced only when complete
    assert target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["out.glb"]


def test_atomic_output_takes_back_the_folder_it_made_and_refuses_a_protected_input(tmp_path):
    # a missing folder is made for the output (as a batch makes its -o), and removed again
    # when the output fails: here nothing was written
    with pytest.raises(OutputError, match="nothing was written"):
        with atomic_output(tmp_path / "no" / "out.glb"):
            pass
    assert not (tmp_path / "no").exists()
    source = tmp_path / "in.glb"
    source.write_bytes(b"input")
    with pytest.raises(OutputError, match="input"):
        with atomic_output(source, force=True, protect=[source]):
            pass
    assert source.read_bytes() == b"input"


def test_atomic_directory_replaces_only_a_complete_folder(tmp_path):
    target = tmp_path / "bake"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(OutputError, match="already exists"):
        with atomic_directory(target):
            pass
    with pytest.raises(ZeroDivisionError):
        with atomic_directory(target, force=True) as tmp:
            (tmp / "new.txt").write_text("new")
            1 / 0
    assert [p.name for p in target.iterdir()] == ["old.txt"]
    with atomic_directory(target, force=True) as tmp:
        (tmp / "new.txt").write_text("new")
        assert (target / "old.txt").exists()
    assert [p.name for p in target.iterdir()] == ["new.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["bake"]


# ----------------------------------------------------------------- the validator itself


def test_remove_tree_removes_every_file_and_follows_no_link(tmp_path):
    """A replaced bake is unlinked on several threads, by folder descriptors: every file and
    folder goes, a link (to a folder or a file outside) is removed itself, never what it
    names; removing what is gone already is no error."""
    from dwskin.atomic import remove_tree

    outside = tmp_path / "outside"
    (outside / "sub").mkdir(parents=True)
    (outside / "keep.txt").write_text("keep")
    (outside / "sub" / "keep.bin").write_bytes(b"k")
    tree = tmp_path / "old.bake"
    for method in ("lbs", "dw"):
        (tree / method / "frames" / "textures").mkdir(parents=True)
        for k in range(30):
            (tree / method / "frames" / f"frame_{k:04d}.glb").write_bytes(bytes(100))
        (tree / method / "frames" / "textures" / "image0.png").write_bytes(b"png")
        (tree / method / "positions.npy").write_bytes(b"npy")
    (tree / "lbs" / "to_folder").symlink_to(outside)
    (tree / "dw" / "to_file").symlink_to(outside / "keep.txt")
    remove_tree(tree)
    assert not tree.exists()
    assert (outside / "keep.txt").read_text() == "keep" and (outside / "sub" / "keep.bin").exists()
    remove_tree(tree)


def test_validator_reports_what_pygltflib_gets_wrong(tmp_path):
    """An accessor without a bufferView but with byteOffset (pygltflib 1.16.5's habit) is an
    error the wrapper must surface, so a passing assert_valid means something."""
    prim = quad()
    good = write_frame_glb(tmp_path / "good.glb", [prim], [prim.positions])
    doc = glb_json(good)
    doc["accessors"].append({"byteOffset": 0, "componentType": 5126, "count": 4,
                             "type": "VEC3"})
    data = good.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    rest = data[20 + length :]
    bad = tmp_path / "bad.glb"
    bad.write_bytes(struct.pack("<IIIII", 0x46546C67, 2, 20 + len(text) + len(rest),
                                len(text), 0x4E4F534A) + text + rest)
    with pytest.raises(AssertionError, match="byteOffset|UNSATISFIED_DEPENDENCY"):
        assert_valid(bad)
    assert assert_valid(good)["issues"]["numErrors"] == 0


# ----------------------------------------------------------------- with dwskin.gltf.read


def test_weights_copy_reads_back_through_load_asset(tmp_path):
    source = ASSETS / "CesiumMan" / "CesiumMan.glb"
    asset = load_asset(source)
    rng = np.random.default_rng(2)
    attributes = {}
    for prim in asset.primitives:
        n = prim.vertex_count
        w = rng.random((n, 4))
        attributes[(prim.mesh, prim.primitive)] = {
            "_JOINTS_TWIST_0": prim.joints[:, :4],
            "_WEIGHTS_TWIST_0": w / w.sum(axis=1, keepdims=True),
            "_CURVATURE": rng.normal(size=n),
        }
    out = write_weights_copy(load_asset(source), tmp_path / "copy.glb", attributes, EXTRAS)
    again = load_asset(out)
    for prim, back in zip(asset.primitives, again.primitives, strict=True):
        new = attributes[(prim.mesh, prim.primitive)]
        np.testing.assert_array_equal(back.positions, prim.positions)
        np.testing.assert_array_equal(back.joints, prim.joints)
        np.testing.assert_array_equal(back.twist_joints, new["_JOINTS_TWIST_0"])
        np.testing.assert_allclose(back.twist_weights, new["_WEIGHTS_TWIST_0"], rtol=1e-6)
        np.testing.assert_allclose(back.curvature, new["_CURVATURE"], rtol=1e-6)
    # and a rest-pose frame of the loaded asset, with its materials, is valid
    frame = write_frame_glb(tmp_path / "frame.glb", asset.primitives,
                            np.concatenate([p.positions for p in asset.primitives]),
                            [p.normals for p in asset.primitives], materials_source=asset)
    assert assert_valid(frame)["issues"]["numWarnings"] == 0


# ----------------------------------------------------------------- the prepared frame container


# ``kernels`` (tests/conftest.py): the writers' numba passes (dwskin.gltf._kernels) and the numpy
# reference, each checked


def test_unit_normals_match_linalg_norm_bit_for_bit(kernels):
    """The fast length (x² + y²) + z² in float64 is numpy's norm, bit for bit; zero -> +Z."""
    from dwskin.gltf.write import unit_normals

    rng = np.random.default_rng(3)
    n = (rng.normal(size=(20000, 3)) * rng.uniform(1e-3, 1e3, size=(20000, 1))).astype(np.float32)
    n[::97] = 0.0
    n64 = n.astype(np.float64)
    length = np.linalg.norm(n64, axis=1, keepdims=True)
    expect = np.where(length > 0, n64 / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])
    got = unit_normals(n)
    assert got.dtype == np.float32
    assert got.tobytes() == expect.astype(np.float32).tobytes()
    np.testing.assert_array_equal(got[::97], np.tile([0.0, 0.0, 1.0], (len(got[::97]), 1)))


def test_column_bounds_are_numpys_axis0_bounds_signed_zeros_included(kernels):
    """The per-column shortcut gives matrix.min(axis=0) / max(axis=0) exactly, also where a
    bound is a zero whose sign depends on the order of the reduction."""
    from dwskin.gltf.write import column_bounds

    rng = np.random.default_rng(4)
    m = rng.normal(size=(5000, 3)).astype(np.float32)
    m[:, 1] = np.abs(m[:, 1])
    m[rng.choice(5000, 40, replace=False), 1] = rng.choice([0.0, -0.0], 40)  # min of y is a zero
    for matrix in (m, -m, m[:1], np.zeros((7, 3), np.float32), -np.zeros((7, 3), np.float32)):
        low, high = column_bounds(matrix)
        assert [np.float32(v).tobytes() for v in low] == [v.tobytes() for v in matrix.min(axis=0)]
        assert [np.float32(v).tobytes() for v in high] == [v.tobytes() for v in matrix.max(axis=0)]
        assert all(type(v) is float for v in low + high)


def reference_exact_delta(target, base):
    """exact_delta as first written (every entry nudged over whole arrays): the bytes to keep."""
    target = np.asarray(target, dtype=np.float32)
    base = np.asarray(base, dtype=np.float32)
    delta = (target.astype(np.float64) - base).astype(np.float32)
    for _ in range(2):
        miss = (base + delta) - target.astype(np.float64)
        if not np.any(miss):
            break
        step = np.nextafter(delta, np.where(miss > 0, -np.inf, np.inf).astype(np.float32))
        better = np.abs((base + step) - target.astype(np.float64)) < np.abs(miss)
        delta = np.where(better, step, delta)
    return delta


def test_exact_delta_keeps_its_bytes_and_lands_on_the_target(kernels):
    from dwskin.gltf.write import exact_delta

    rng = np.random.default_rng(5)
    base = (rng.normal(size=(30000, 3)) * rng.uniform(1e-4, 1e4, size=(30000, 1))).astype(np.float32)
    target = (base + rng.normal(size=base.shape) * rng.uniform(1e-6, 1e2, size=(30000, 1))).astype(np.float32)
    target[::11] = base[::11]  # no motion: a zero delta
    d = exact_delta(target, base)
    assert d.tobytes() == reference_exact_delta(target, base).tobytes()
    # the sum a viewer computes lands on the target wherever float32 allows (almost everywhere)
    assert np.mean((base + d) == target) > 0.99


def test_exact_delta_keeps_its_bytes_at_the_edges_of_float32(kernels):
    """Subnormals, signed zeros, far-apart exponents and steps through zero: the bytes of the
    reference, whichever path runs."""
    from dwskin.gltf.write import exact_delta

    rng = np.random.default_rng(7)
    tiny = np.float32(1e-45) * rng.integers(-40, 40, size=(4000, 3)).astype(np.float32)  # subnormals
    scale = np.float32(10.0) ** rng.integers(-38, 38, size=(4000, 1)).astype(np.float32)
    wide = (rng.normal(size=(4000, 3)) * scale).astype(np.float32)
    for base, target in ((tiny, tiny[::-1].copy()), (wide, wide[::-1].copy()), (wide, tiny), (-tiny, tiny),
                         (np.zeros((5, 3), np.float32), -np.zeros((5, 3), np.float32))):
        assert exact_delta(target, base).tobytes() == reference_exact_delta(target, base).tobytes()


def test_frame_writer_reused_writes_what_a_fresh_write_writes(tmp_path):
    """One prepared container, many frames: each file is byte for byte the one-off writer's,
    and decodes to its own frame (no row or bound left from the frame before)."""
    from dwskin.gltf.write import FrameWriter

    prims = primitives()
    rng = np.random.default_rng(6)
    writer = FrameWriter(prims, [p.normals is not None for p in prims])
    for k in range(3):
        positions, normals = random_frame(prims, rng)
        reused = writer.write(tmp_path / f"reused{k}.glb", positions, normals)
        fresh = write_frame_glb(tmp_path / f"fresh{k}.glb", prims, positions, normals)
        assert reused.read_bytes() == fresh.read_bytes()
        gltf, blobs = load(reused)
        prim = mesh_primitives(gltf, 0)[0]
        got = decode(gltf, blobs, prim.attributes.POSITION)
        np.testing.assert_array_equal(got, positions[0].astype(np.float32))
        acc = gltf.accessors[prim.attributes.POSITION]
        np.testing.assert_array_equal(acc.min, got.min(axis=0))
        np.testing.assert_array_equal(acc.max, got.max(axis=0))
    assert_valid(tmp_path / "reused2.glb")
    # normals where the writer has no NORMAL, or none where it has: refused, nothing written
    positions, normals = random_frame(prims, rng)
    with pytest.raises(ValueError, match=r"normals\[1\]: given"):
        writer.write(tmp_path / "bad.glb", positions, [normals[0], np.tile([0.0, 0.0, 1.0], (6, 1)), normals[2]])
    with pytest.raises(ValueError, match=r"normals\[0\]: required"):
        writer.write(tmp_path / "bad.glb", positions, [None, None, normals[2]])
    assert not (tmp_path / "bad.glb").exists()
