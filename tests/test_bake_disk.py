"""What a bake puts on disk (issue 15): each input image once per method, named by the frames;
a baked.glb over GLB's 4 GiB or a bake larger than the free disk refused before the work.

Truths: the input's image bytes read here from CesiumMan.glb's own JSON and BIN chunk (glTF
2.0 §4.4), the frames' accessor bytes compared with a frame written with its images embedded
(the form before issue 15), the Khronos validator, trimesh's own loader, and the GLB header's
uint32 length (glTF 2.0 §4.4.2).
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

import dwskin.estimate as estimate
from dwskin.atomic import is_bake_folder
from dwskin.cli.main import cli
from dwskin.gltf import load_asset, write_frame_glb
from dwskin.params import DEFAULT_FPS
from tests.cli_checks import one_line
from tests.paths import ASSETS, ROOT
from tests.validator import assert_valid

CESIUM = ASSETS / "CesiumMan" / "CesiumMan.glb"
ARM = ROOT / "samples" / "arm.glb"
#: 4 frames at 30 fps: enough to see one image shared by several frames, quick to bake
SHORT = ["--clip", "twist180", "--duration", f"{3 / DEFAULT_FPS}"]


def run(args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def glb_parts(path: Path) -> tuple[dict, bytes]:
    """(JSON, BIN chunk) of a .glb, read by the spec's layout: 12-byte header, JSON chunk, BIN chunk."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert (magic, version, length) == (0x46546C67, 2, len(data))
    json_length, json_type = struct.unpack_from("<II", data, 12)
    assert json_type == 0x4E4F534A
    doc = json.loads(data[20:20 + json_length])
    rest = data[20 + json_length:]
    return doc, (bytes(rest[8:8 + struct.unpack_from("<I", rest, 0)[0]]) if rest else b"")


def accessor_bytes(doc: dict, binary: bytes) -> list[tuple[str, bytes]]:
    """Every accessor's JSON (less its bufferView index) and the bytes of its bufferView."""
    out = []
    for acc in doc["accessors"]:
        view = doc["bufferViews"][acc["bufferView"]]
        start = view.get("byteOffset", 0)
        out.append((json.dumps({k: v for k, v in acc.items() if k != "bufferView"}, sort_keys=True),
                    binary[start:start + view["byteLength"]]))
    return out


def cesium_image() -> bytes:
    """CesiumMan's one texture image, from its own JSON and BIN chunk."""
    doc, binary = glb_parts(CESIUM)
    (image,) = doc["images"]
    view = doc["bufferViews"][image["bufferView"]]
    return binary[view.get("byteOffset", 0):view.get("byteOffset", 0) + view["byteLength"]]


@pytest.fixture(scope="module")
def cesium_bake(tmp_path_factory) -> Path:
    """CesiumMan baked with the default outputs and two methods."""
    out = tmp_path_factory.mktemp("disk") / "cesium.bake"
    result = run(["bake", CESIUM, *SHORT, "--method", "lbs,dqs", "-o", out, "--quiet"])
    assert result.exit_code == 0, result.output
    return out


def test_each_image_is_written_once_per_method_and_named_by_every_frame(cesium_bake):
    image = cesium_image()
    for method in ("lbs", "dqs"):
        frames = cesium_bake / method / "frames"
        textures = sorted((frames / "textures").iterdir())
        assert [p.name for p in textures] == ["image0.jpg"]
        assert textures[0].read_bytes() == image
        files = sorted(frames.glob("frame_*.glb"))
        assert len(files) == 4
        for path in files:
            doc, binary = glb_parts(path)
            assert doc["images"] == [{"uri": "textures/image0.jpg", "mimeType": "image/jpeg"}]
            assert image[:4096] not in binary  # the frame holds no copy of it
            assert path.stat().st_size < len(image)  # CesiumMan's 3273 vertices: geometry < its texture
        # baked.glb is one file: it embeds its images once
        doc, binary = glb_parts(cesium_bake / method / "baked.glb")
        (embedded,) = doc["images"]
        view = doc["bufferViews"][embedded["bufferView"]]
        assert binary[view["byteOffset"]:view["byteOffset"] + view["byteLength"]] == image
    assert is_bake_folder(cesium_bake)


def test_frames_with_external_images_pass_the_validator(cesium_bake):
    assert_valid(cesium_bake / "lbs" / "frames" / "frame_0002.glb")
    assert_valid(cesium_bake / "dqs" / "baked.glb")


def test_frame_geometry_is_that_of_a_frame_with_its_images_embedded(cesium_bake, tmp_path):
    """Only where the images are stored changes: every accessor's bytes and the rest of the JSON
    are those of the same frame written with its images embedded."""
    asset = load_asset(CESIUM)
    positions = np.load(cesium_bake / "lbs" / "positions.npy")
    baked_doc, baked_bin = glb_parts(cesium_bake / "lbs" / "frames" / "frame_0003.glb")
    normal = baked_doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]
    normals = np.frombuffer(accessor_bytes(baked_doc, baked_bin)[normal][1], "<f4").reshape(-1, 3)
    embedded = write_frame_glb(tmp_path / "embedded.glb", asset.primitives, positions[3], normals,
                               materials_source=asset)
    doc, binary = glb_parts(embedded)
    ours, theirs = accessor_bytes(baked_doc, baked_bin), accessor_bytes(doc, binary)
    # NORMAL is normalized again when written: a unit float32 vector may move by an ulp
    assert np.allclose(np.frombuffer(theirs[normal][1], "<f4").reshape(-1, 3), normals, atol=1e-7)
    assert [a for i, a in enumerate(ours) if i != normal] == [a for i, a in enumerate(theirs) if i != normal]
    others = ("accessors", "bufferViews", "buffers", "images")
    assert ({k: v for k, v in baked_doc.items() if k not in others}
            == {k: v for k, v in doc.items() if k not in others})
    # the embedded form's BIN is the frame's plus the image (and its 4-byte alignment)
    assert len(binary) - len(baked_bin) == -(-len(cesium_image()) // 4) * 4


def test_trimesh_loads_a_frame_with_its_texture(cesium_bake, monkeypatch):
    """trimesh resolves the image URI beside the frame; Pillow is not installed here, so a
    stand-in ``PIL.Image.open`` receives the bytes trimesh read for the texture."""
    opened = []

    class Texture:
        def __init__(self, data: bytes):
            self.data, self.mode, self.size = data, "RGB", (1024, 1024)

    fake = types.ModuleType("PIL.Image")
    fake.open = lambda stream: opened.append(stream.read()) or Texture(opened[-1])
    package = types.ModuleType("PIL")
    package.Image = fake
    monkeypatch.setitem(sys.modules, "PIL", package)
    monkeypatch.setitem(sys.modules, "PIL.Image", fake)
    scene = trimesh.load(cesium_bake / "lbs" / "frames" / "frame_0001.glb", process=False)
    (mesh,) = scene.geometry.values()
    assert opened == [cesium_image()]
    assert mesh.visual.material.baseColorTexture.data == cesium_image()
    assert mesh.visual.uv.shape == (len(mesh.vertices), 2)


def test_force_replaces_a_bake_with_textures_but_not_a_stray_file(cesium_bake, tmp_path):
    copy = tmp_path / "copy.bake"
    shutil.copytree(cesium_bake, copy)
    assert is_bake_folder(copy)
    (copy / "lbs" / "frames" / "textures" / "notes.txt").write_text("mine")
    assert not is_bake_folder(copy)
    os.remove(copy / "lbs" / "frames" / "textures" / "notes.txt")
    os.symlink("/etc/passwd", copy / "lbs" / "frames" / "textures" / "image1.png")
    assert not is_bake_folder(copy)
    os.remove(copy / "lbs" / "frames" / "textures" / "image1.png")
    assert is_bake_folder(copy)
    assert run(["bake", CESIUM, *SHORT, "--method", "lbs", "-o", copy, "--force", "--quiet"]).exit_code == 0
    assert sorted(p.name for p in copy.iterdir()) == ["lbs", "manifest.json"]


# --------------------------------------------------------------------------- refused before work


def test_a_baked_glb_over_the_glb_limit_is_refused_before_work(tmp_path, monkeypatch):
    out = tmp_path / "arm.bake"
    monkeypatch.setattr(estimate, "GLB_LIMIT", 10_000)
    line = one_line(run(["bake", ARM, *SHORT, "--method", "lbs", "-o", out]))
    assert "baked.glb would hold at least" in line and "over the GLB format's limit of 9.8 KiB" in line
    assert "--outputs frames,positions" in line and "--fps" in line
    assert not out.exists() and list(tmp_path.iterdir()) == []
    # without baked.glb the same bake is not refused by that limit
    sizes = estimate.output_bytes(load_asset(ARM), 4, ["frames", "positions"])
    assert sizes.baked == 0 and sizes.frames > 0


def test_a_bake_larger_than_the_free_disk_is_refused_before_work(tmp_path, monkeypatch):
    out = tmp_path / "deeper" / "arm.bake"  # its folder not made yet: the nearest one's disk counts
    asked = []

    def disk_usage(folder):
        asked.append(Path(folder))
        return shutil._ntuple_diskusage(10**9, 10**9 - 5000, 5000)

    monkeypatch.setattr(estimate.shutil, "disk_usage", disk_usage)
    line = one_line(run(["bake", ARM, *SHORT, "-o", out]))
    assert "on disk, and 4.9 KiB is free where arm.bake goes" in line and "--outputs" in line
    assert asked == [tmp_path]
    assert list(tmp_path.iterdir()) == []


def test_the_size_estimate_is_a_lower_bound_of_what_a_bake_writes(tmp_path):
    """output_bytes counts the geometry: at most what the files take, and most of it."""
    out = tmp_path / "arm.bake"
    assert run(["bake", ARM, *SHORT, "--method", "lbs", "-o", out, "--quiet"]).exit_code == 0
    size = estimate.output_bytes(load_asset(ARM), 4, ["frames", "baked", "positions"])
    baked = (out / "lbs" / "baked.glb").stat().st_size
    frames = sum(p.stat().st_size for p in (out / "lbs" / "frames").glob("*.glb"))
    assert size.positions == (out / "lbs" / "positions.npy").stat().st_size
    assert 0.8 * baked < size.baked <= baked
    assert 0.8 * frames < size.frames <= frames
