"""The three.js skinning reference (tests/reference/) checked against hand truths, then dwskin's
LBS bake checked against it.

The truths here read glTF with json + base64 + numpy only (no dwskin, no pygltflib) and apply
the glTF 2.0 formulas: node matrix = T·R·S (or ``matrix``), world = parent world · local,
LINEAR rotation = slerp along the shorter arc (Appendix C), skinned position
``v' = Σ_k w_k · G_k · IBM_k · v`` in world space, the skinned mesh node's transform ignored.
"""

from __future__ import annotations

import base64
import importlib
import importlib.util
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from tests.reference.threejs import bbox_diagonal, threejs_available, threejs_frames, threejs_positions

from tests.paths import ASSETS

SIMPLE_SKIN = ASSETS / "SimpleSkin" / "SimpleSkin.gltf"
RIGGED_SIMPLE = ASSETS / "RiggedSimple" / "RiggedSimple.gltf"
from tests.paths import ASSET_FILES  # noqa: E402
# Vertex counts from ASSETS/README.md (one skinned primitive per asset).
README_VERTICES = {
    "RiggedSimple": 96, "SimpleSkin": 10, "RiggedFigure": 370, "CesiumMan": 3273, "Fox": 1728,
}
FPS = 30

_missing = threejs_available()
pytestmark = pytest.mark.skipif(_missing is not None, reason=f"three.js reference: {_missing}")


# --- a minimal glTF reader and evaluator (numpy only) -------------------------------------

_COMPONENT = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def read_gltf(path: Path) -> tuple[dict, list[bytes]]:
    """The JSON document and its buffers' bytes, from .gltf (data URI or file) or .glb."""
    data = path.read_bytes()
    binary = b""
    if data[:4] == b"glTF":
        length = struct.unpack_from("<I", data, 8)[0]
        offset, doc = 12, None
        while offset < length:
            size, kind = struct.unpack_from("<II", data, offset)
            chunk = data[offset + 8: offset + 8 + size]
            if kind == 0x4E4F534A:
                doc = json.loads(chunk)
            elif kind == 0x004E4942:
                binary = chunk
            offset += 8 + size
    else:
        doc = json.loads(data)
    buffers = []
    for buffer in doc["buffers"]:
        uri = buffer.get("uri")
        if uri is None:
            buffers.append(binary)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            buffers.append((path.parent / uri).read_bytes())
    return doc, buffers


def accessor(doc: dict, buffers: list[bytes], index: int) -> np.ndarray:
    """(count, width) float64 values of a non-sparse accessor (byteStride honoured)."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = np.dtype(_COMPONENT[acc["componentType"]])
    width = _WIDTH[acc["type"]]
    stride = view.get("byteStride", dtype.itemsize * width)
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    raw = np.frombuffer(buffers[view["buffer"]], dtype=np.uint8)
    rows = np.stack([raw[start + i * stride: start + i * stride + dtype.itemsize * width]
                     for i in range(acc["count"])])
    values = rows.copy().view(dtype).reshape(acc["count"], width).astype(np.float64)
    if acc.get("normalized"):
        values /= np.iinfo(dtype).max
    return values


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of quaternion (x, y, z, w) by the standard formula, q used as given."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """glTF Appendix C slerp: a = arccos|q0·q1|, s = sign(q0·q1),
    slerp = sin(a(1-u))/sin(a) q0 + s sin(a u)/sin(a) q1 (lerp when a ≈ 0).

    Equal keys give that key as stored: with non-unit keys (SimpleSkin's |q|² = 0.9997) the
    formula would otherwise scale it by 1/cos(a/2), a = arccos|q|²."""
    if np.array_equal(q0, q1):
        return q0
    d = float(np.dot(q0, q1))
    s = 1.0 if d >= 0 else -1.0
    a = np.arccos(min(abs(d), 1.0))
    if np.sin(a) < 1e-8:
        return (1 - u) * q0 + s * u * q1
    return np.sin(a * (1 - u)) / np.sin(a) * q0 + s * np.sin(a * u) / np.sin(a) * q1


def sample_channel(times: np.ndarray, values: np.ndarray, kind: str, path: str, t: float):
    """A LINEAR/STEP sampler at time t, clamped to its first and last keys."""
    if t <= times[0]:
        return values[0]
    if t >= times[-1]:
        return values[-1]
    k = int(np.searchsorted(times, t, side="right")) - 1
    if kind == "STEP":
        return values[k]
    assert kind == "LINEAR", f"truth evaluator handles LINEAR/STEP, got {kind}"
    u = (t - times[k]) / (times[k + 1] - times[k])
    if path == "rotation":
        return slerp(values[k], values[k + 1], u)
    return (1 - u) * values[k] + u * values[k + 1]


def node_matrix(node: dict, trs: dict, normalize: bool) -> np.ndarray:
    """(4, 4) local matrix: ``matrix`` (column-major) or T·R·S."""
    if "matrix" in node and not trs:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T
    q = np.asarray(trs.get("rotation", node.get("rotation", [0, 0, 0, 1])), dtype=np.float64)
    if normalize:
        q = q / np.linalg.norm(q)
    m = np.eye(4)
    m[:3, :3] = quat_matrix(q) * np.asarray(trs.get("scale", node.get("scale", [1, 1, 1])))
    m[:3, 3] = trs.get("translation", node.get("translation", [0, 0, 0]))
    return m


def truth_positions(path: Path, anim_index: int, times, normalize: bool = False) -> np.ndarray:
    """(f, V, 3) skinned world positions by the glTF formulas, primitives in positions.npy order."""
    doc, buffers = read_gltf(path)
    nodes = doc["nodes"]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    anim = doc["animations"][anim_index]
    channels = [
        (c["target"]["node"], c["target"]["path"],
         accessor(doc, buffers, anim["samplers"][c["sampler"]]["input"])[:, 0],
         accessor(doc, buffers, anim["samplers"][c["sampler"]]["output"]),
         anim["samplers"][c["sampler"]].get("interpolation", "LINEAR"))
        for c in anim["channels"]
    ]
    frames = []
    for t in times:
        trs = {i: {} for i in range(len(nodes))}
        for node, prop, key_t, key_v, kind in channels:
            if prop != "weights":
                trs[node][prop] = sample_channel(key_t, key_v, kind, prop, t)
        local = [node_matrix(n, trs[i], normalize) for i, n in enumerate(nodes)]
        world = {}

        def world_of(i):
            if i not in world:
                world[i] = local[i] if i not in parent else world_of(parent[i]) @ local[i]
            return world[i]

        frame = []
        for i, n in enumerate(nodes):
            if "skin" not in n or "mesh" not in n:
                continue
            skin = doc["skins"][n["skin"]]
            ibm = accessor(doc, buffers, skin["inverseBindMatrices"]).reshape(-1, 4, 4)
            joints_m = np.stack([world_of(j) for j in skin["joints"]]) @ ibm.transpose(0, 2, 1)
            for prim in doc["meshes"][n["mesh"]]["primitives"]:
                attrs = prim["attributes"]
                v = accessor(doc, buffers, attrs["POSITION"])
                j = accessor(doc, buffers, attrs["JOINTS_0"]).astype(int)
                w = accessor(doc, buffers, attrs["WEIGHTS_0"])
                vh = np.c_[v, np.ones(len(v))]
                skinned = np.einsum("vk,vkab,vb->va", w, joints_m[j], vh)
                frame.append(skinned[:, :3])
        frames.append(np.concatenate(frame))
    return np.stack(frames)


def clip_frame_times(path: Path, anim_index: int, fps: int = FPS) -> np.ndarray:
    """start + k/fps for k = 0 … ⌊duration·fps⌋ over the clip's first to last key (SPEC §3)."""
    doc, buffers = read_gltf(path)
    anim = doc["animations"][anim_index]
    key_times = [accessor(doc, buffers, s["input"])[:, 0] for s in anim["samplers"]]
    start = min(k[0] for k in key_times)
    end = max(k[-1] for k in key_times)
    count = int(np.floor((end - start) * fps + 1e-9))
    return start + np.arange(count + 1) / fps


# --- the reference against hand truths ------------------------------------------------------

def test_simple_skin_matches_hand_rotation_about_joint():
    """SimpleSkin: joint 1 sits at (0, 1, 0) with IBM = T(0, -1, 0); node 2's rotation about z
    turns the upper vertices about that point: v' = w0 v + w1 (p + R(q)(v − p)), p = (0, 1, 0).
    t = 0.8 interpolates between keys, 1.25 holds a key, 5.5 is the clip's end (last key)."""
    doc, buffers = read_gltf(SIMPLE_SKIN)
    key_t = accessor(doc, buffers, 5)[:, 0]
    key_q = accessor(doc, buffers, 6)
    v = accessor(doc, buffers, 1)
    w = accessor(doc, buffers, 3)
    j = accessor(doc, buffers, 2).astype(int)
    assert np.all(j[:, :2] == [0, 1]) and np.all(w[:, 2:] == 0)
    # both joints: IBM = T(0, -1, 0); joint 1 (node 1) at T(0, 1, 0) is never animated
    shift = np.eye(4)
    shift[1, 3] = -1.0
    np.testing.assert_array_equal(accessor(doc, buffers, 4).reshape(2, 4, 4).transpose(0, 2, 1),
                                  [shift, shift])
    assert doc["nodes"][1]["translation"] == [0.0, 1.0, 0.0]
    assert [c["target"] for c in doc["animations"][0]["channels"]] == [
        {"node": 2, "path": "rotation"}]
    p = np.array([0.0, 1.0, 0.0])
    times = [0.8, 1.25, 5.5]
    expected = []
    for t in times:
        k = int(np.searchsorted(key_t, t, side="right")) - 1
        q = key_q[-1] if k == len(key_t) - 1 else slerp(
            key_q[k], key_q[k + 1], (t - key_t[k]) / (key_t[k + 1] - key_t[k]))
        turned = p + (v - p) @ quat_matrix(q).T
        expected.append(w[:, :1] * v + w[:, 1:2] * turned)
    got = threejs_positions(SIMPLE_SKIN, 0, times)
    np.testing.assert_allclose(got, np.stack(expected), rtol=0, atol=1e-6)
    # the end of the clip is the last key (identity): LoopOnce + clamp, not wrapped to t = 0
    np.testing.assert_allclose(got[2], v, rtol=0, atol=1e-6)


def test_simple_skin_unit_rotations_match_normalized_truth():
    """With --normalize-rotations the held key (0, 0, .707, .707) is a clean 90° turn: the top
    vertex (-0.5, 2, 0), fully on joint 2, goes to p + R90(v − p) = (-1, 0.5, 0)."""
    got = threejs_positions(SIMPLE_SKIN, 0, [1.25], normalize_rotations=True)[0]
    doc, buffers = read_gltf(SIMPLE_SKIN)
    v = accessor(doc, buffers, 1)
    top = int(np.flatnonzero((v[:, 0] == -0.5) & (v[:, 1] == 2.0))[0])
    np.testing.assert_allclose(got[top], [-1.0, 0.5, 0.0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got, truth_positions(SIMPLE_SKIN, 0, [1.25], normalize=True)[0],
                               rtol=0, atol=1e-6)


def test_rigged_simple_world_space_under_parent_transform():
    """RiggedSimple's mesh node hangs under a Z_UP node (non-identity world matrix): the
    reference must return Σ w G IBM v, not the mesh-local result three computes."""
    times = [0.0, 0.5, 1.0, 2.08]
    got = threejs_positions(RIGGED_SIMPLE, 0, times)
    truth = truth_positions(RIGGED_SIMPLE, 0, times)
    np.testing.assert_allclose(got, truth, rtol=0, atol=1e-6 * bbox_diagonal(truth[0]))
    # the bend moves the cylinder's upper half: the frames really differ
    assert np.abs(truth[2] - truth[0]).max() > 0.1


@pytest.mark.parametrize("path", ASSET_FILES, ids=lambda p: p.name)
def test_every_asset_loads_and_matches_numpy_truth(path: Path):
    """Every asset: README vertex count, finite positions, and agreement with the glTF
    formulas evaluated here to 1e-6 of the bounding-box diagonal at four frames."""
    times = clip_frame_times(path, 0)[[0, 7, -8, -1]]
    ref = threejs_frames(path, 0, times)
    assert ref.positions.shape == (4, README_VERTICES[path.parent.name], 3)
    assert np.isfinite(ref.positions).all()
    assert [p["primitive"] for p in ref.primitives] == [0]
    truth = truth_positions(path, 0, times)
    np.testing.assert_allclose(ref.positions, truth, rtol=0,
                               atol=1e-6 * bbox_diagonal(truth[0]))


def test_glb_and_gltf_forms_agree():
    """The .glb repacking carries the same data, so three gives the same frames."""
    times = clip_frame_times(SIMPLE_SKIN, 0)[::20]
    for stem in (SIMPLE_SKIN, RIGGED_SIMPLE):
        np.testing.assert_array_equal(threejs_positions(stem, 0, times),
                                      threejs_positions(stem.with_suffix(".glb"), 0, times))


def test_gltf_with_external_bin_files(tmp_path: Path):
    """A .gltf whose buffers are separate .bin files (one with a space in its name) loads
    with its buffers resolved beside it."""
    doc, buffers = read_gltf(SIMPLE_SKIN)
    for i, (buffer, data) in enumerate(zip(doc["buffers"], buffers)):
        name = f"part {i}.bin"
        (tmp_path / name).write_bytes(data)
        buffer["uri"] = name.replace(" ", "%20")
    external = tmp_path / "external.gltf"
    external.write_text(json.dumps(doc))
    times = [0.8, 4.2]
    np.testing.assert_array_equal(threejs_positions(external, 0, times),
                                  threejs_positions(SIMPLE_SKIN, 0, times))


def test_missing_animation_is_a_clear_error():
    with pytest.raises(RuntimeError, match="animation 3 does not exist"):
        threejs_positions(SIMPLE_SKIN, 3, [0.0])


# --- dwskin against the reference -----------------------------------------------------------

@pytest.mark.parametrize("path", ASSET_FILES, ids=lambda p: p.name)
def test_lbs_bake_matches_threejs(path: Path):
    """`bake --clip anim:0 --method lbs` positions agree with three.js to 1e-4 of the
    bounding-box diagonal (of the reference's frame 0) at every 30 fps frame, per primitive."""
    bake = importlib.import_module("dwskin.bake")
    times = clip_frame_times(path, 0)
    # glTF requires unit rotation quaternions; SimpleSkin's keys have |q|² = 0.9997, which three
    # uses as stored (it moves the tip by 2e-4 of the diagonal). dwskin normalizes, as the
    # specification intends, so the reference is asked to normalize too.
    ref = threejs_frames(path, 0, times, normalize_rotations=True)
    got = np.asarray(bake.bake_positions(path, clip="anim:0", method="lbs", fps=FPS))
    assert got.shape == ref.positions.shape, (
        f"{path.name}: dwskin gives {got.shape}, three {ref.positions.shape} "
        f"({len(times)} frames expected)")
    tolerance = 1e-4 * bbox_diagonal(ref.positions[0])
    for prim in ref.primitives:
        rows = slice(prim["vertex_offset"], prim["vertex_offset"] + prim["vertex_count"])
        error = np.abs(got[:, rows] - ref.positions[:, rows]).max(axis=(1, 2))
        worst = int(np.argmax(error))
        assert error[worst] <= tolerance, (
            f"{path.name} node {prim['node']} primitive {prim['primitive']}: frame {worst} "
            f"(t = {times[worst]:.4f} s) differs by {error[worst]:.3g} > {tolerance:.3g}")
