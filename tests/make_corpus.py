"""A corpus of bad glTF inputs, each made by one exact corruption of a small valid skinned asset.

The base is ``samples/arm.glb`` (UpperArm → ForeArm → Hand, a 3,986-vertex tube, the
``wave`` animation). The GLB container is parsed here by hand (glTF 2.0 §4.4: 12-byte
header, 8-byte chunk headers, JSON then BIN), so every corruption touches exactly the bytes
or JSON field it names, independently of dwskin and pygltflib. Each case is one file named
for its problem; ``build_corpus`` returns where it is and a phrase the loader's one-line
error should contain.

Usage: ``python tests/make_corpus.py OUTDIR`` (prints one line per file), or
``build_corpus(outdir)`` from a test (the corpus is generated at test time; nothing binary
is committed).
"""

from __future__ import annotations

import contextlib
import copy
import json
import struct
import sys
from pathlib import Path
from typing import Callable

import numpy as np

BASE = Path(__file__).resolve().parents[1] / "samples" / "arm.glb"

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

#: glTF componentType -> little-endian dtype; accessor type -> components per element
DTYPES = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


# --------------------------------------------------------------------------- the container


def split_glb(data: bytes) -> tuple[dict, bytes]:
    """(JSON dict, BIN chunk bytes) of a well-formed GLB (the base asset)."""
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == GLB_MAGIC and version == 2 and length == len(data), "the base is not a GLB 2"
    json_length, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == CHUNK_JSON
    doc = json.loads(data[20:20 + json_length])
    offset = 20 + json_length
    bin_length, bin_type = struct.unpack_from("<II", data, offset)
    assert bin_type == CHUNK_BIN
    return doc, data[offset + 8:offset + 8 + bin_length]


def pack_glb(doc: dict | bytes, blob: bytes | None, version: int = 2) -> bytes:
    """A GLB of a JSON dict (or raw JSON chunk bytes) and an optional BIN chunk (§4.4 padding)."""
    js = doc if isinstance(doc, bytes) else json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), CHUNK_JSON) + js
    if blob is not None:
        blob = bytes(blob) + b"\0" * (-len(blob) % 4)
        body += struct.pack("<II", len(blob), CHUNK_BIN) + blob
    return struct.pack("<4sII", GLB_MAGIC, version, 12 + len(body)) + body


def chunk_offsets(data: bytes) -> list[int]:
    """Byte offsets of each chunk header of a well-formed GLB."""
    offsets, offset = [], 12
    while offset < len(data):
        offsets.append(offset)
        offset += 8 + struct.unpack_from("<I", data, offset)[0]
    return offsets


# --------------------------------------------------------------------------- exact edits


def element_view(doc: dict, blob: bytearray, accessor: int) -> np.ndarray:
    """(count, components) writable view of a tightly packed accessor's elements in ``blob``."""
    acc = doc["accessors"][accessor]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = np.dtype(DTYPES[acc["componentType"]])
    k = COMPONENTS[acc["type"]]
    assert view.get("byteStride") in (None, dtype.itemsize * k), "strided accessors are not patched"
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.frombuffer(blob, dtype=dtype, count=acc["count"] * k, offset=start).reshape(acc["count"], k)


def primitive(doc: dict) -> dict:
    return doc["meshes"][0]["primitives"][0]


def attribute(doc: dict, name: str) -> int:
    return primitive(doc)["attributes"][name]


def sampler(doc: dict) -> dict:
    return doc["animations"][0]["samplers"][0]


def vertex_with_two_influences(doc: dict, blob: bytearray) -> int:
    """A vertex whose weights are shared by two joints (the ring at the elbow)."""
    w = element_view(doc, blob, attribute(doc, "WEIGHTS_0"))
    return int(np.flatnonzero(np.count_nonzero(w, axis=1) >= 2)[0])


# --------------------------------------------------------------------------- the cases
#
# Each case takes (base JSON, base BIN, folder, file name) and writes the file (and any
# companion .bin); it returns the phrase the error line must contain.

Case = Callable[[dict, bytes, Path, str], str]
CASES: dict[str, Case] = {}


def case(name: str) -> Callable[[Case], Case]:
    def register(fn: Case) -> Case:
        CASES[name] = fn
        return fn
    return register


def glb_case(name: str, expected: str) -> Callable:
    """A case that edits (doc, blob) in place and is written as a GLB."""
    def wrap(edit: Callable[[dict, bytearray], None]) -> Case:
        def make(doc: dict, blob: bytes, folder: Path, filename: str) -> str:
            doc, blob = copy.deepcopy(doc), bytearray(blob)
            edit(doc, blob)
            (folder / filename).write_bytes(pack_glb(doc, blob))
            return expected
        CASES[name] = make
        return make
    return wrap


@case("not_gltf.txt")
def _not_gltf(doc, blob, folder, filename):
    (folder / filename).write_text("These are my notes about the arm rig, not a glTF file.\n")
    return "not a glTF"


@case("empty.glb")
def _empty(doc, blob, folder, filename):
    (folder / filename).write_bytes(b"")
    return "GLB"


@case("truncated.glb")
def _truncated(doc, blob, folder, filename):
    data = pack_glb(doc, blob)
    (folder / filename).write_bytes(data[: len(data) // 2])
    return "truncated"


@case("truncated_header.glb")
def _truncated_header(doc, blob, folder, filename):
    (folder / filename).write_bytes(pack_glb(doc, blob)[:9])
    return "truncated"


@case("wrong_magic.glb")
def _wrong_magic(doc, blob, folder, filename):
    data = bytearray(pack_glb(doc, blob))
    data[:4] = b"glTX"
    (folder / filename).write_bytes(bytes(data))
    return "not a GLB"


@case("json_chunk_past_end.glb")
def _json_chunk_past_end(doc, blob, folder, filename):
    data = bytearray(pack_glb(doc, blob))
    struct.pack_into("<I", data, 12, len(data))  # the JSON chunk claims the whole file and more
    (folder / filename).write_bytes(bytes(data))
    return "truncated"


@case("bin_chunk_past_end.glb")
def _bin_chunk_past_end(doc, blob, folder, filename):
    data = bytearray(pack_glb(doc, blob))
    at = chunk_offsets(bytes(data))[1]
    length = struct.unpack_from("<I", data, at)[0]
    struct.pack_into("<I", data, at, length + 4096)
    (folder / filename).write_bytes(bytes(data))
    return "truncated"


@case("bad_json.glb")
def _bad_json_glb(doc, blob, folder, filename):
    js = bytearray(json.dumps(doc, separators=(",", ":")).encode("utf-8"))
    js[len(js) // 2] = ord("}")  # an unbalanced brace in the middle of the JSON chunk
    (folder / filename).write_bytes(pack_glb(bytes(js), blob))
    return "JSON"


@case("bad_json.gltf")
def _bad_json_gltf(doc, blob, folder, filename):
    text = json.dumps({"asset": {"version": "2.0"}, "nodes": [{"name": "a"}]}, indent=1)
    (folder / filename).write_text(text[: len(text) - 5])
    return "JSON"


@case("gltf1.gltf")
def _gltf1(doc, blob, folder, filename):
    # glTF 1.0 keeps its top-level collections as dictionaries keyed by id (glTF 1.0 §5)
    gltf1 = {
        "asset": {"version": "1.0", "generator": "collada2gltf@1.0"},
        "scene": "defaultScene",
        "scenes": {"defaultScene": {"nodes": ["arm"]}},
        "nodes": {"arm": {"name": "arm", "children": [], "meshes": ["tube"]}},
        "meshes": {"tube": {"primitives": []}},
        "buffers": {"data": {"uri": "data.bin", "byteLength": 0}},
    }
    (folder / filename).write_text(json.dumps(gltf1, indent=1))
    return "glTF 1.0"


@case("gltf1_container.glb")
def _gltf1_container(doc, blob, folder, filename):
    # binary glTF 1.0 (KHR_binary_glTF): version 1, one content chunk of JSON
    content = json.dumps({"asset": {"version": "1.0"}}).encode("utf-8")
    header = struct.pack("<4sIIII", GLB_MAGIC, 1, 20 + len(content), len(content), 0)
    (folder / filename).write_bytes(header + content)
    return "version 1"


def _separate(doc: dict, bin_name: str) -> dict:
    doc = copy.deepcopy(doc)
    doc["buffers"][0]["uri"] = bin_name
    return doc


@case("missing_bin.gltf")
def _missing_bin(doc, blob, folder, filename):
    (folder / filename).write_text(json.dumps(_separate(doc, "missing_bin.bin"), indent=1))
    return "missing_bin.bin"


@case("short_bin.gltf")
def _short_bin(doc, blob, folder, filename):
    (folder / filename).write_text(json.dumps(_separate(doc, "short_bin.bin"), indent=1))
    (folder / "short_bin.bin").write_bytes(blob[: len(blob) // 3])
    return f"{len(blob) // 3} bytes"


@case("missing_bin_chunk.glb")
def _missing_bin_chunk(doc, blob, folder, filename):
    (folder / filename).write_bytes(pack_glb(doc, None))
    return "binary chunk"


@glb_case("accessor_out_of_range.glb", "bytes of bufferView")
def _accessor_out_of_range(doc, blob):
    doc["accessors"][attribute(doc, "POSITION")]["count"] += 1


@glb_case("accessor_index_missing.glb", "accessor 99")
def _accessor_index_missing(doc, blob):
    primitive(doc)["attributes"]["NORMAL"] = 99


@glb_case("view_out_of_range.glb", "past the end of buffer")
def _view_out_of_range(doc, blob):
    view = doc["bufferViews"][doc["accessors"][attribute(doc, "POSITION")]["bufferView"]]
    view["byteOffset"] = len(blob) - view["byteLength"] // 2


@glb_case("view_index_missing.glb", "bufferView 42")
def _view_index_missing(doc, blob):
    doc["accessors"][attribute(doc, "WEIGHTS_0")]["bufferView"] = 42


@glb_case("index_past_vertices.glb", "vertex 3986")
def _index_past_vertices(doc, blob):
    count = doc["accessors"][attribute(doc, "POSITION")]["count"]
    assert count == 3986
    element_view(doc, blob, primitive(doc)["indices"])[7, 0] = count


@glb_case("no_skin.glb", "no skinned mesh")
def _no_skin(doc, blob):
    for node in doc["nodes"]:
        node.pop("skin", None)


@glb_case("joint_not_a_node.glb", "not a node")
def _joint_not_a_node(doc, blob):
    doc["skins"][0]["joints"][2] = len(doc["nodes"]) + 3


@glb_case("joint_not_in_scene.glb", "scene")
def _joint_not_in_scene(doc, blob):
    # the Hand joint is replaced by a stray root node that no scene lists
    doc["nodes"].append({"name": "Stray", "translation": [2.0, 0.0, 0.0]})
    doc["skins"][0]["joints"][2] = len(doc["nodes"]) - 1


@glb_case("skeleton_not_in_scene.glb", "scene")
def _skeleton_not_in_scene(doc, blob):
    # the default scene holds the mesh node only; the whole armature is left out of it
    doc["scenes"][0]["nodes"] = [3]


@glb_case("cycle.glb", "cycle")
def _cycle(doc, blob):
    doc["nodes"][2]["children"] = [0]  # Hand -> UpperArm closes UpperArm -> ForeArm -> Hand


@glb_case("two_parents.glb", "two parents")
def _two_parents(doc, blob):
    doc["nodes"][3]["children"] = [2]


@glb_case("weights_zero.glb", "all zero")
def _weights_zero(doc, blob):
    element_view(doc, blob, attribute(doc, "WEIGHTS_0"))[11] = 0.0


@glb_case("weights_negative.glb", "negative")
def _weights_negative(doc, blob):
    v = vertex_with_two_influences(doc, blob)
    w = element_view(doc, blob, attribute(doc, "WEIGHTS_0"))
    slots = np.flatnonzero(w[v])
    w[v, slots[0]], w[v, slots[1]] = 1.5, -0.5


@glb_case("weights_nan.glb", "NaN")
def _weights_nan(doc, blob):
    element_view(doc, blob, attribute(doc, "WEIGHTS_0"))[11, 0] = np.nan


@glb_case("positions_nan.glb", "NaN")
def _positions_nan(doc, blob):
    element_view(doc, blob, attribute(doc, "POSITION"))[20, 1] = np.nan


@glb_case("joint_index_out_of_range.glb", "uses joint 7")
def _joint_index_out_of_range(doc, blob):
    v = vertex_with_two_influences(doc, blob)
    w = element_view(doc, blob, attribute(doc, "WEIGHTS_0"))
    element_view(doc, blob, attribute(doc, "JOINTS_0"))[v, int(np.flatnonzero(w[v])[0])] = 7


@glb_case("keyframe_nan.glb", "NaN")
def _keyframe_nan(doc, blob):
    element_view(doc, blob, sampler(doc)["output"])[2, 3] = np.nan


@glb_case("keyframe_time_inf.glb", "infinity")
def _keyframe_time_inf(doc, blob):
    element_view(doc, blob, sampler(doc)["input"])[-1, 0] = np.inf


@glb_case("keyframe_decreasing.glb", "decrease")
def _keyframe_decreasing(doc, blob):
    times = element_view(doc, blob, sampler(doc)["input"])
    times[1, 0], times[2, 0] = times[2, 0], times[1, 0]


@glb_case("huge_count_no_view.glb", "2147483647 elements")
def _huge_count_no_view(doc, blob):
    # an accessor without a bufferView is all zeros (glTF 2.0 §3.6.2.3) — 2^31 of them here
    doc["accessors"].append({"componentType": 5126, "type": "VEC3", "count": 2**31 - 1})
    primitive(doc)["targets"] = [{"POSITION": len(doc["accessors"]) - 1}]


# JSON that parses but is not glTF: a field of the wrong type must be named in the error line


@glb_case("field_wrong_type.glb", "bufferView")
def _field_wrong_type(doc, blob):
    doc["accessors"][attribute(doc, "POSITION")]["bufferView"] = [1]


@glb_case("attributes_not_object.glb", "attributes")
def _attributes_not_object(doc, blob):
    primitive(doc)["attributes"] = []


@glb_case("node_null.glb", "node")
def _node_null(doc, blob):
    doc["nodes"][1] = None


@glb_case("joint_index_huge.glb", "18446744073709551616")
def _joint_index_huge(doc, blob):
    doc["skins"][0]["joints"][1] = 2**64


@glb_case("inverse_bind_singular.glb", "singular")
def _inverse_bind_singular(doc, blob):
    # UpperArm's inverse bind matrix all zeros: finite, but no bind pose can be recovered
    element_view(doc, blob, doc["skins"][0]["inverseBindMatrices"])[0] = 0.0


@contextlib.contextmanager
def memory_cap(extra_bytes: int = 2 << 30):
    """Cap this process's address space at its current size + ``extra_bytes`` while inside.

    A corrupt file can declare billions of elements; under the cap the loader gets a
    MemoryError at once instead of paging the test machine to death. No-op off Linux.
    """
    try:
        import resource

        status = Path("/proc/self/status").read_text()
    except (ImportError, OSError):
        yield
        return
    vm = next(int(line.split()[1]) * 1024 for line in status.splitlines() if line.startswith("VmSize:"))
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = vm + extra_bytes if hard == resource.RLIM_INFINITY else min(vm + extra_bytes, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def build_corpus(outdir: str | Path) -> dict[str, tuple[Path, str]]:
    """Write every case into ``outdir``.

    Returns
    -------
    dict
        File name -> (path, phrase the error line must contain), in ``CASES`` order.
    """
    folder = Path(outdir)
    folder.mkdir(parents=True, exist_ok=True)
    doc, blob = split_glb(BASE.read_bytes())
    return {name: (folder / name, make(doc, blob, folder, name)) for name, make in CASES.items()}


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python tests/make_corpus.py OUTDIR", file=sys.stderr)
        return 2
    for name, (path, expected) in build_corpus(argv[0]).items():
        print(f"{path}\t{expected}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
