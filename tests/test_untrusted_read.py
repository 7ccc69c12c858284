"""Issue 12, what an input may make dwskin read: URIs stay inside the asset's folder, only
regular files, never past byteLength, nothing unused, images of the type they claim, and the
memory, node and number limits of the loader."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from dwskin.errors import InputError, LimitError
from dwskin.gltf.container import referenced_files
from dwskin.gltf import load_asset

from .gltf_builder import two_joint_strip

SECRET = b"root:x:0:0:SECRET-LINE-dwskin-test:/root:/bin/bash\n" * 4


def separate(tmp_path: Path, name: str = "m") -> tuple[Path, dict]:
    """A .gltf with its .bin beside it in ``tmp_path/asset``, and its JSON dict."""
    folder = tmp_path / "asset"
    folder.mkdir(exist_ok=True)
    b, _ = two_joint_strip()
    path = b.save(folder, name, "separate")
    return path, json.loads(path.read_text())


def save(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


def outside_secret(tmp_path: Path, name: str = "outside.bin") -> Path:
    secret = tmp_path / name
    secret.write_bytes(SECRET)
    return secret


def refused(path: Path, uri: str, call=load_asset) -> str:
    """The one error line of reading ``path``; it names the file and the URI."""
    with pytest.raises(InputError) as info:
        call(path)
    line = info.value.line()
    assert "\n" not in line and str(path) in line
    return line


# --------------------------------------------------------------------------- referenced_files


def test_referenced_files_lists_the_input_and_its_buffer(tmp_path):
    path, _ = separate(tmp_path)
    assert referenced_files(path) == [Path(os.path.realpath(path)),
                                      Path(os.path.realpath(path.with_suffix(".bin")))]


def test_referenced_files_of_a_glb_is_the_glb(tmp_path):
    b, _ = two_joint_strip()
    path = b.save(tmp_path, "m", "glb")
    assert referenced_files(path) == [Path(os.path.realpath(path))]


@pytest.mark.parametrize("uri", ["../outside.bin", "..%2Foutside.bin", "%2E%2E/outside.bin",
                                 "sub/../../outside.bin", "file:///etc/passwd", "a\x00b.bin",
                                 "\\etc\\passwd", "C:\\outside.bin", "https://example.com/x.bin"])
def test_referenced_files_refuses_uris_outside(tmp_path, uri):
    path, doc = separate(tmp_path)
    outside_secret(tmp_path)
    doc["buffers"][0]["uri"] = uri
    line = refused(save(path, doc), uri, referenced_files)
    assert "outside" in line or "refused" in line


# --------------------------------------------------------------------------- the loader's reads

ROOT = Path(__file__).resolve().parents[1]


def cli_in_child(*args: str, seconds: float = 60, env: dict | None = None):
    """``python -m dwskin ARGS`` in a child process capped at 2 GiB of address space, so that a
    loader that reads a device or waits on a pipe fails this test instead of hanging it."""
    import resource
    import subprocess
    import sys

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))

    return subprocess.run([sys.executable, "-m", "dwskin", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=seconds, preexec_fn=cap,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})


def one_line(result, path: Path) -> str:
    assert result.returncode == 1, (result.returncode, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dwskin: error: "), result.stderr
    assert str(path) in lines[0] and "Traceback" not in result.stderr
    return lines[0]


@pytest.mark.parametrize("kind", ["absolute", "../", "%2F", "symlink"])
@pytest.mark.parametrize("field", ["buffer", "image"])
def test_uri_outside_the_folder_is_refused_and_says_nothing_of_the_target(tmp_path, kind, field):
    path, doc = separate(tmp_path)
    secret = outside_secret(tmp_path)
    uri = {"absolute": str(secret), "../": "../outside.bin", "%2F": "..%2Foutside.bin",
           "symlink": "link.bin"}[kind]
    if kind == "symlink":
        (path.parent / "link.bin").symlink_to(secret)
    if field == "buffer":
        doc["buffers"][0]["uri"] = uri
    else:
        doc["images"] = [{"uri": uri, "mimeType": "image/png"}]
        doc["textures"] = [{"source": 0}]
    line = refused(save(path, doc), uri)
    assert printable_uri(uri) in line and "refused" in line
    # the same line when the target does not exist: nothing about it (size, existence) leaks
    secret.unlink()
    assert refused(path, uri) == line
    # the folder's own name may hold any digits (pytest-204): look only past it
    assert str(len(SECRET)) not in line.replace(str(tmp_path), "<tmp>")


def printable_uri(uri: str) -> str:
    return uri if len(uri) <= 80 else uri[:80]


def test_a_uri_to_dev_zero_is_refused(tmp_path):
    path, doc = separate(tmp_path)
    doc["buffers"][0]["uri"] = "zero.bin"
    (path.parent / "zero.bin").symlink_to("/dev/zero")  # inside by name, a device in fact
    save(path, doc)
    doc["buffers"][0]["uri"] = "/dev/zero"
    absolute = save(path.with_name("abs.gltf"), doc)
    for file in (path, absolute):
        line = one_line(cli_in_child("inspect", str(file), seconds=60), file)
        assert "refused" in line or "not a regular file" in line


def test_a_fifo_is_refused_in_seconds(tmp_path):
    path, doc = separate(tmp_path)
    os.mkfifo(path.parent / "pipe.bin")
    doc["buffers"][0]["uri"] = "pipe.bin"
    save(path, doc)
    line = one_line(cli_in_child("inspect", str(path), seconds=30), path)
    assert "buffer 0" in line and "not a regular file" in line


def test_the_input_itself_must_be_a_regular_file(tmp_path):
    fifo = tmp_path / "m.glb"
    os.mkfifo(fifo)
    line = one_line(cli_in_child("inspect", str(fifo), seconds=30), fifo)
    assert "not a regular file" in line


def rchar() -> int:
    """Bytes this process has read by read(2) so far (/proc/self/io)."""
    for row in Path("/proc/self/io").read_text().splitlines():
        if row.startswith("rchar:"):
            return int(row.split()[1])
    raise AssertionError("no rchar")


def test_a_longer_file_is_read_only_to_its_byte_length(tmp_path):
    path, doc = separate(tmp_path)
    bin_path = path.with_suffix(".bin")
    declared = bin_path.stat().st_size
    with open(bin_path, "r+b") as fh:  # 64 MiB more than declared (sparse: instant to make)
        fh.truncate(declared + (64 << 20))
    load_asset(path)  # warm: imports read files too
    before = rchar()
    asset = load_asset(path)
    read = rchar() - before
    assert read < 4 << 20, f"read {read} bytes for a {declared}-byte buffer"
    assert asset.primitives[0].vertex_count == 8


def test_a_shorter_file_says_so(tmp_path):
    path, doc = separate(tmp_path)
    path.with_suffix(".bin").write_bytes(b"\0" * 10)
    with pytest.raises(InputError, match="shorter than its declared byteLength"):
        load_asset(path)


def test_a_byte_length_over_the_memory_limit_is_refused_before_reading(tmp_path, monkeypatch):
    path, doc = separate(tmp_path)
    bin_path = path.with_suffix(".bin")
    with open(bin_path, "r+b") as fh:
        fh.truncate(12 << 30)  # a 12 GB sparse file
    doc["buffers"][0]["byteLength"] = 12 << 30
    save(path, doc)
    monkeypatch.setenv("DWSKIN_MAX_MEMORY", "1GiB")
    before = rchar()
    with pytest.raises(LimitError) as info:
        load_asset(path)
    assert rchar() - before < 4 << 20
    line = info.value.line()
    assert "buffer 0" in line and "DWSKIN_MAX_MEMORY" in line and str(path) in line


def test_an_unused_buffer_is_not_opened(tmp_path):
    path, doc = separate(tmp_path)
    os.mkfifo(path.parent / "pipe.bin")
    doc["buffers"].append({"uri": "missing.bin", "byteLength": 100})
    doc["buffers"].append({"uri": "pipe.bin", "byteLength": 100})
    doc["bufferViews"].append({"buffer": 1, "byteLength": 100})  # a view nothing uses
    save(path, doc)
    result = cli_in_child("inspect", str(path), seconds=60)
    assert result.returncode == 0, result.stderr
    asset = load_asset(path)
    assert asset.source_files == [Path(os.path.realpath(path)),
                                  Path(os.path.realpath(path.with_suffix(".bin")))]
    assert referenced_files(path) == asset.source_files


def test_a_data_uri_buffer_decodes_only_its_byte_length(tmp_path):
    b, _ = two_joint_strip()
    path = b.save(tmp_path, "m", "embedded")
    doc = json.loads(path.read_text())
    declared = doc["buffers"][0]["byteLength"]
    doc["buffers"][0]["byteLength"] = declared + 1
    save(path, doc)
    with pytest.raises(InputError, match="shorter than its declared byteLength"):
        load_asset(path)
    doc["buffers"][0]["byteLength"] = declared
    save(path, doc)
    assert load_asset(path).primitives[0].vertex_count == 8


# --------------------------------------------------------------------------- memory the file declares


def shared_inverse_binds(tmp_path: Path, count: int, skins: int = 8) -> Path:
    """The strip with ``skins`` skins whose inverseBindMatrices are one accessor of ``count``
    MAT4 without a bufferView: zeros, but the first two matrices identity (sparse)."""
    from .gltf_builder import FLOAT, UNSIGNED_INT, encode_elements

    b, _ = two_joint_strip()
    indices = b.add_view(encode_elements(np.array([0, 1]), UNSIGNED_INT, "SCALAR"))
    values = b.add_view(encode_elements(np.stack([np.eye(4)] * 2), FLOAT, "MAT4"))
    big = b.add("accessors", {"componentType": FLOAT, "type": "MAT4", "count": count, "sparse": {
        "count": 2, "indices": {"bufferView": indices, "componentType": UNSIGNED_INT},
        "values": {"bufferView": values}}})
    skin = dict(b.gltf["skins"][0], inverseBindMatrices=big)
    b.gltf["skins"] = [dict(skin) for _ in range(skins)]
    return b.save(tmp_path, "shared", "glb")


def test_an_accessor_shared_by_eight_skins_is_decoded_once(tmp_path, monkeypatch):
    # 2^16 MAT4: 4 MiB stored, 8 MiB as float64; eight separate decodes would need > 64 MiB
    path = shared_inverse_binds(tmp_path, 1 << 16)
    monkeypatch.setenv("DWSKIN_MAX_MEMORY", "40MiB")
    asset = load_asset(path)
    assert len(asset.skins) == 8
    base = asset.skins[0].inverse_bind
    assert all(np.shares_memory(base, s.inverse_bind) for s in asset.skins[1:])
    np.testing.assert_array_equal(base, np.stack([np.eye(4)] * 2))


def test_a_2_24_element_accessor_is_refused_with_the_limit_line(tmp_path, monkeypatch):
    path = shared_inverse_binds(tmp_path, 1 << 24)
    assert path.stat().st_size < 10_000
    monkeypatch.setenv("DWSKIN_MAX_MEMORY", "256MiB")
    with pytest.raises(LimitError) as info:
        load_asset(path)
    line = info.value.line()
    assert str(path) in line and "inverseBindMatrices of skin 0" in line
    assert "over the limit of 256.0 MiB" in line and "DWSKIN_MAX_MEMORY" in line


def test_the_cli_refuses_it_in_a_bounded_process(tmp_path):
    """The same file through `inspect` with the default limit under a 4 GiB address-space cap
    in the child: it loads (3 GiB decoded once) or is refused, never killed."""
    path = shared_inverse_binds(tmp_path, 1 << 24)
    result = cli_in_child("inspect", str(path), seconds=120, env={"DWSKIN_MAX_MEMORY": "1GiB"})
    line = one_line(result, path)
    assert "over the limit of 1.0 GiB" in line


# --------------------------------------------------------------------------- what the writers copy

ARM = ROOT / "samples" / "arm.glb"
PASSWD = b"root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1:SECRET-LINE-dwskin-test:/usr/sbin\n"


def tiny_png() -> bytes:
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    header = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(b"\x00\xff\x80\x00")) + chunk(b"IEND", b""))


def arm_gltf(folder: Path, image: bytes | None = None, mime: str = "image/png") -> tuple[Path, dict]:
    """samples/arm.glb as ``folder/arm.gltf`` + ``arm.bin``, textured by ``image`` (``tex.png``)."""
    import struct

    data = ARM.read_bytes()
    json_length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + json_length])
    bin_length = struct.unpack_from("<I", data, 20 + json_length)[0]
    blob = data[28 + json_length:28 + json_length + bin_length]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "arm.bin").write_bytes(blob)
    doc["buffers"][0]["uri"] = "arm.bin"
    if image is not None:
        (folder / "tex.png").write_bytes(image)
        doc["images"] = [{"uri": "tex.png", "mimeType": mime}]
        doc["textures"] = [{"source": 0}]
        doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
        for mesh in doc["meshes"]:
            for primitive in mesh["primitives"]:
                primitive["material"] = 0
    return save(folder / "arm.gltf", doc), doc


def run_cli(*args: str):
    from click.testing import CliRunner

    from dwskin.cli.main import cli

    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def files_holding(folder: Path, needle: bytes) -> list[str]:
    return [str(p) for p in folder.rglob("*") if p.is_file() and needle in p.read_bytes()]


def test_weights_copies_no_unused_buffer_or_image(tmp_path):
    secret = outside_secret(tmp_path)
    path, doc = arm_gltf(tmp_path / "asset")
    doc["buffers"].append({"uri": str(secret), "byteLength": len(SECRET)})
    doc["bufferViews"].append({"buffer": 1, "byteLength": len(SECRET)})  # used by nothing
    doc["images"] = [{"uri": str(secret), "mimeType": "image/png"}]  # used by no texture
    save(path, doc)
    out = tmp_path / "out"
    out.mkdir()
    result = run_cli("weights", path, "-o", out / "arm.dw.glb", "-q")
    assert result.exit_code == 0, result.output
    assert files_holding(out, b"SECRET-LINE") == []
    after = load_asset(out / "arm.dw.glb")
    assert after.gltf.json.get("images") is None


@pytest.mark.parametrize("command", ["weights", "bake"])
def test_text_declared_as_png_is_refused_and_copied_nowhere(tmp_path, command):
    path, _ = arm_gltf(tmp_path / "asset", image=PASSWD)
    out = tmp_path / "out"
    out.mkdir()
    args = (["weights", path, "-o", out / "arm.dw.glb"] if command == "weights" else
            ["bake", path, "--clip", "twist90", "--fps", "2", "--duration", "1", "--outputs",
             "frames,baked", "-o", out / "arm.bake"])
    result = run_cli(*args)
    assert result.exit_code == 1, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and str(path) in lines[0], result.stderr
    assert "image 0 is not a PNG, JPEG, WebP or KTX2 image" in lines[0]
    assert files_holding(out, b"SECRET-LINE") == []


def test_a_jpeg_declared_png_is_refused(tmp_path):
    path, _ = arm_gltf(tmp_path / "asset", image=b"\xff\xd8\xff\xe0" + b"\0" * 64)
    result = run_cli("weights", path, "-o", tmp_path / "arm.dw.glb")
    assert result.exit_code == 1
    assert "image 0 is declared 'image/png' but holds image/jpeg" in result.stderr


def test_a_valid_png_is_carried_into_frames_and_baked(tmp_path):
    path, _ = arm_gltf(tmp_path / "asset", image=tiny_png())
    out = tmp_path / "arm.bake"
    result = run_cli("bake", path, "--clip", "twist90", "--fps", "2", "--duration", "1",
                     "--outputs", "frames,baked", "-o", out, "-q")
    assert result.exit_code == 0, result.output
    frames = sorted((out / "lbs" / "frames").glob("*.glb"))
    # the frames name the image, written once beside them; baked.glb embeds it
    assert (out / "lbs" / "frames" / "textures" / "image0.png").read_bytes() == tiny_png()
    assert frames and all(b'"uri": "textures/image0.png"' in f.read_bytes().replace(b'":"', b'": "')
                          and tiny_png() not in f.read_bytes() for f in frames)
    assert tiny_png() in (out / "lbs" / "baked.glb").read_bytes()
    result = run_cli("weights", path, "-o", tmp_path / "arm.dw.glb", "-q")
    assert result.exit_code == 0 and tiny_png() in (tmp_path / "arm.dw.glb").read_bytes()


# --------------------------------------------------------------------------- nodes and depth


def chain(folder: Path, depth: int) -> Path:
    """The strip with its child joint continued by a chain of joints ``depth`` nodes deep."""
    return chain_builder(depth).save(folder, f"chain{depth}", "glb")


def chain_builder(depth: int):
    """The builder of `chain`: nodes 0, 1 the strip's joints, 2 its mesh, 3… the chain."""
    b, _ = two_joint_strip()
    skin = b.gltf["skins"][0]
    skin.pop("inverseBindMatrices")  # identity for every joint
    last = 1
    for k in range(depth - 2):
        b.gltf["nodes"].append({"name": f"c{k}", "translation": [0, 0.01, 0]})
        b.gltf["nodes"][last].setdefault("children", []).append(len(b.gltf["nodes"]) - 1)
        last = len(b.gltf["nodes"]) - 1
        skin["joints"].append(last)
    return b


def test_a_600_deep_chain_loads_and_inspect_prints_it(tmp_path):
    path = chain(tmp_path, 600)
    asset = load_asset(path)
    assert len(asset.nodes) == 601 and asset.nodes[600].parent == 599
    result = run_cli("inspect", path)
    assert result.exit_code == 0, result.output
    assert "c597 [600]" in result.stdout and "RecursionError" not in result.output


@pytest.mark.parametrize("links, variable, shown, nodes", [
    (600, "DWSKIN_MAX_DEPTH", "600 levels of node nesting", 601),  # a root is depth 1
    (100, "DWSKIN_MAX_NODES", "101 nodes", 101),
])
def test_a_tree_over_a_limit_is_refused_and_loads_at_it(tmp_path, monkeypatch, links, variable, shown, nodes):
    path = chain(tmp_path, links)
    needed = int(shown.split()[0])
    monkeypatch.setenv(variable, str(needed - 1))
    with pytest.raises(LimitError) as info:
        load_asset(path)
    line = info.value.line()
    assert str(path) in line and shown in line and variable in line
    monkeypatch.setenv(variable, str(needed))
    assert len(load_asset(path).nodes) == nodes


# --------------------------------------------------------------------------- numbers in the loader


def test_a_zero_scale_is_carried_through_a_bake(tmp_path):
    """Zero scale is legal glTF (it hides or flattens a part): the upper arm's y scale of 0
    flattens every joint below it into y = 0, as the file says; the twist joint below it
    (its rest matrix singular) still has a bone axis, and no LinAlgError is raised."""
    path, doc = arm_gltf(tmp_path / "asset")
    doc["nodes"][0]["scale"] = [1.0, 0.0, 1.0]
    save(path, doc)
    out = tmp_path / "arm.bake"
    result = run_cli("bake", path, "--clip", "twist90", "--joint", "ForeArm", "--fps", "4",
                     "--duration", "1", "--method", "lbs", "--outputs", "positions", "-o", out, "-q")
    assert result.exit_code == 0, result.output
    positions = np.load(out / "lbs" / "positions.npy")
    assert positions.shape[0] == 5 and np.isfinite(positions).all()
    assert np.abs(positions[..., 1]).max() < 1e-9


@pytest.mark.parametrize("matrix, weights_exit", [([1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 1, 0, 0, 1], 0),
                                                  ([0] * 12 + [1, 0, 0, 1], 1)])
def test_a_singular_node_matrix_loads_and_inspects(tmp_path, matrix, weights_exit):
    path, doc = arm_gltf(tmp_path / "asset")
    doc["nodes"][1].pop("translation", None)
    doc["nodes"][1]["matrix"] = matrix
    save(path, doc)
    node = load_asset(path).nodes[1]
    assert np.isfinite(node.rotation).all() and np.isclose(np.linalg.norm(node.rotation), 1.0)
    np.testing.assert_allclose(node.matrix, np.array(matrix, float).reshape(4, 4).T)
    result = run_cli("inspect", path)
    assert result.exit_code == 0 and "ForeArm [1]" in result.stdout, result.output
    # a flattened frame keeps its twist joint; a matrix of no linear part collapses the arm onto
    # its elbow, so the forearm's bone has no length and no twist joint is found: one line
    result = run_cli("weights", path, "-o", tmp_path / "w.glb", "-q")
    assert result.exit_code == weights_exit and "internal error" not in result.output, result.output
    assert len(result.stderr.splitlines()) == weights_exit
    if weights_exit:
        assert "no twist joint found" in result.stderr


def test_a_zero_quaternion_node_rotation_is_refused(tmp_path):
    path, doc = arm_gltf(tmp_path / "asset")
    doc["nodes"][1]["rotation"] = [0, 0, 0, 0]
    save(path, doc)
    result = run_cli("bake", path, "--clip", "twist90", "--method", "lbs", "--outputs",
                     "positions", "-o", tmp_path / "out")
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and str(path) in lines[0]
    assert "the rotation of node 1 ('ForeArm') is [0.0, 0.0, 0.0, 0.0], a zero quaternion" in lines[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("interpolation", ["LINEAR", "CUBICSPLINE"])
def test_a_zero_quaternion_key_is_refused(tmp_path, interpolation):
    b, _ = two_joint_strip()
    keys = np.array([[0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0.7071068, 0.7071068]])
    if interpolation == "CUBICSPLINE":  # tangents may be zero; a value may not
        keys = np.stack([np.zeros_like(keys), keys, np.zeros_like(keys)], axis=1).reshape(-1, 4)
    b.add_animation([{"node": 1, "path": "rotation", "times": [0, 1, 2], "values": keys,
                      "interpolation": interpolation}])
    path = b.save(tmp_path, "anim", "glb")
    with pytest.raises(InputError) as info:
        load_asset(path)
    line = info.value.line()
    assert str(path) in line
    assert "animation 0 channel 0 (rotation of node 1) has a zero quaternion at key 1" in line


def test_nan_normals_name_the_file_mesh_primitive_and_vertex(tmp_path):
    b, truth = two_joint_strip()
    doc = b.gltf
    normals = np.tile([0.0, 0.0, 1.0], (8, 1))
    normals[3] = [np.nan, 0, 1]
    normals[5] = [np.inf, 0, 1]
    from .gltf_builder import FLOAT

    doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = b.add_accessor(normals, FLOAT)
    path = b.save(tmp_path, "nan", "glb")
    with pytest.raises(InputError) as info:
        load_asset(path)
    line = info.value.line()
    assert line.startswith(str(path)) and "mesh 0 primitive 0 has NaN or infinite normals " \
                                          "(first at vertex 3)" in line


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_clip_file_must_be_a_regular_file(tmp_path, kind):
    import subprocess
    import sys

    clip = tmp_path / "clip.json"
    if kind == "fifo":
        os.mkfifo(clip)
    else:
        clip.symlink_to("/dev/zero")
    code = ("from dwskin.clips import load_clip_file\nfrom dwskin.errors import OptionError\n"
            "from dwskin.gltf import load_asset\n"
            f"try:\n    load_clip_file({str(clip)!r}, load_asset({str(ARM)!r}))\n"
            "except OptionError as exc:\n    print(exc.line())\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          timeout=30, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.stdout.strip() == f"{clip}: cannot read clip file: it is not a regular file " \
                                  "(dwskin reads only regular files, not devices, pipes or folders)"


def test_an_animation_over_the_keys_limit_is_refused(tmp_path, monkeypatch):
    b, _ = two_joint_strip()
    times = np.arange(300) / 30
    keys = np.tile([0.0, 0.0, 0.0, 1.0], (300, 1))
    b.add_animation([{"node": 1, "path": "rotation", "times": times, "values": keys}], name="long")
    path = b.save(tmp_path, "anim", "glb")
    monkeypatch.setenv("DWSKIN_MAX_KEYS", "299")
    with pytest.raises(LimitError) as info:
        load_asset(path)
    line = info.value.line()
    assert str(path) in line and "animation 0 ('long') needs 300 keyframes" in line
    assert "DWSKIN_MAX_KEYS" in line
    monkeypatch.setenv("DWSKIN_MAX_KEYS", "300")
    assert load_asset(path).animations[0].channels[0].times.size == 300


def test_keys_shared_by_30_channels_are_held_once(tmp_path, monkeypatch):
    """One sampler (2^16 rotation keys: 1 MiB stored, 2 MiB decoded) driving 30 joints: its
    accessors are decoded once and every channel holds the same arrays."""
    b = chain_builder(32)
    n = 1 << 16
    b.add_animation([{"node": 3, "path": "rotation", "times": np.arange(n) / 30.0,
                      "values": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))}])
    b.gltf["animations"][0]["channels"] = [{"sampler": 0, "target": {"node": 3 + k, "path": "rotation"}}
                                           for k in range(30)]
    path = b.save(tmp_path, "shared_keys", "glb")
    monkeypatch.setenv("DWSKIN_MAX_MEMORY", "24MiB")  # 30 decoded copies would need ~75 MiB
    channels = load_asset(path).animations[0].channels
    assert len(channels) == 30
    assert all(np.shares_memory(c.values, channels[0].values) and
               np.shares_memory(c.times, channels[0].times) for c in channels[1:])
