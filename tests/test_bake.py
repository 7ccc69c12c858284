"""`dwskin bake` end to end: the candy-wrapper closed form, the outputs, and nothing lost.

Truths here are independent of dwskin's code: the arm sample is built so the ring at x = 1
carries 0.5 / 0.5 weights, and LBS of a point and its copy turned by θ about the bone axis is
their midpoint, at radius r·|cos(θ/2)|; the baked .glb is decoded with pygltflib and numpy.
"""

from __future__ import annotations

import hashlib
import json
import struct
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh

from dwskin.bake import bake, bake_positions
from dwskin.errors import DwskinError, OutputError

from tests.validator import assert_valid

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
LEG = ROOT / "samples" / "leg.glb"


def read_raw_glb(path: Path) -> tuple[dict, bytes]:
    """JSON and BIN chunk of a .glb, parsed by hand (independent of dwskin's readers)."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    json_len, _ = struct.unpack_from("<II", data, 12)
    doc = json.loads(data[20:20 + json_len])
    bin_len, _ = struct.unpack_from("<II", data, 20 + json_len)
    return doc, data[28 + json_len:28 + json_len + bin_len]


def float_accessor(doc: dict, blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    assert acc["componentType"] == 5126
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc["type"]]
    view = doc["bufferViews"][acc["bufferView"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    stride = view.get("byteStride", 4 * width)
    assert stride == 4 * width
    return np.frombuffer(blob, np.float32, acc["count"] * width, start).reshape(acc["count"], width)


def elbow_ring(positions: np.ndarray) -> np.ndarray:
    """Indices of the side vertices of the ring at x = 1 (the caps are at x = 0 and 2)."""
    return np.flatnonzero(np.abs(positions[:, 0] - 1.0) < 1e-6)


@pytest.mark.parametrize("clip,angle", [("twist90", 90.0), ("twist150", 150.0), ("twist180", 180.0)])
def test_lbs_candy_wrapper_follows_cos_half_angle(clip, angle):
    frames = bake_positions(ARM, clip, "lbs", fps=30)
    rest = frames[0].astype(np.float64)
    ring = elbow_ring(rest)
    assert ring.size == 48
    r0 = np.hypot(rest[ring, 1], rest[ring, 2])
    # the procedural twist turns at a constant rate: θ_k = angle · k / (f − 1)
    theta = np.radians(angle) * np.arange(len(frames)) / (len(frames) - 1)
    r = np.hypot(frames[:, ring, 1], frames[:, ring, 2])
    np.testing.assert_allclose(r, r0[None] * np.abs(np.cos(theta / 2))[:, None], atol=2e-6)
    # and the ring stays in its plane (the midpoint of two points turned about the x axis)
    np.testing.assert_allclose(frames[:, ring, 0], 1.0, atol=1e-6)


def test_identity_pose_gives_the_rest_mesh():
    import pygltflib

    frames = bake_positions(ARM, "twist180", "lbs", fps=10)
    gltf = pygltflib.GLTF2().load(str(ARM))
    acc = gltf.accessors[gltf.meshes[0].primitives[0].attributes.POSITION]
    view = gltf.bufferViews[acc.bufferView]
    blob = gltf.binary_blob()
    rest = np.frombuffer(blob, np.float32, acc.count * 3, view.byteOffset + (acc.byteOffset or 0)).reshape(-1, 3)
    # frame 0 of a procedural clip is the rest pose; the sample's bind pose is its rest pose
    np.testing.assert_allclose(frames[0], rest, atol=1e-6)


@pytest.fixture(scope="module")
def arm_bake(tmp_path_factory):
    out = tmp_path_factory.mktemp("bake") / "arm.bake"
    digest = hashlib.sha256(ARM.read_bytes()).hexdigest()
    manifest = bake(ARM, "twist180", ["lbs", "dw"], fps=10, outdir=out)
    assert hashlib.sha256(ARM.read_bytes()).hexdigest() == digest  # the input is never touched
    return out, manifest


def test_bake_writes_every_output(arm_bake):
    out, manifest = arm_bake
    f = 21  # 2 s at 10 fps, both ends
    assert len(manifest["frames"]) == f
    for method in ("lbs", "dw"):
        frames = sorted((out / method / "frames").glob("frame_*.glb"))
        assert [p.name for p in frames] == [f"frame_{k:04d}.glb" for k in range(f)]
        positions = np.load(out / method / "positions.npy")
        assert positions.dtype == np.float32 and positions.shape == (f, 3986, 3)
        assert (out / method / "baked.glb").is_file()
    on_disk = json.loads((out / "manifest.json").read_text())
    assert on_disk["primitives"] == [{"node": 3, "mesh": 0, "primitive": 0, "vertex_offset": 0,
                                      "vertex_count": 3986, "skinned": True}]
    assert on_disk["input"]["sha256"] == hashlib.sha256(ARM.read_bytes()).hexdigest()
    assert on_disk["twist_joints"][0]["name"] == "ForeArm" and on_disk["twist_joints"][0]["parent"] == 0
    assert on_disk["twist_joints"][0]["axis_child"] == 2
    assert on_disk["frames"][5]["files"]["dw"] == "dw/frames/frame_0005.glb"


def test_every_written_glb_passes_the_validator(arm_bake):
    out, _ = arm_bake
    for method in ("lbs", "dw"):
        for k in (0, 10, 20):
            assert_valid(out / method / "frames" / f"frame_{k:04d}.glb")
        assert_valid(out / method / "baked.glb")


def test_frame_glb_holds_the_frame_in_original_order(arm_bake):
    out, _ = arm_bake
    positions = np.load(out / "lbs" / "positions.npy")
    for k in (0, 13, 20):
        doc, blob = read_raw_glb(out / "lbs" / "frames" / f"frame_{k:04d}.glb")
        prim = doc["meshes"][0]["primitives"][0]
        assert "JOINTS_0" not in prim["attributes"] and "skins" not in doc  # static, unskinned
        np.testing.assert_array_equal(float_accessor(doc, blob, prim["attributes"]["POSITION"]), positions[k])
        normals = float_accessor(doc, blob, prim["attributes"]["NORMAL"])
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
        # a second reader agrees, with the input's index buffer
        mesh = trimesh.load(out / "lbs" / "frames" / f"frame_{k:04d}.glb", force="mesh", process=False)
        np.testing.assert_allclose(mesh.vertices, positions[k], atol=1e-6)
        source = pygltflib.GLTF2().load(str(ARM))
        assert len(mesh.faces) == source.accessors[source.meshes[0].primitives[0].indices].count // 3


def test_baked_glb_played_at_frame_k_reproduces_positions(arm_bake):
    out, _ = arm_bake
    positions = np.load(out / "dw" / "positions.npy")
    doc, blob = read_raw_glb(out / "dw" / "baked.glb")
    prim = doc["meshes"][0]["primitives"][0]
    rest = float_accessor(doc, blob, prim["attributes"]["POSITION"])
    channel = doc["animations"][0]["channels"][0]
    sampler = doc["animations"][0]["samplers"][channel["sampler"]]
    assert channel["target"]["path"] == "weights"
    times = float_accessor(doc, blob, sampler["input"])[:, 0]
    weights = float_accessor(doc, blob, sampler["output"])[:, 0].reshape(len(times), -1)
    np.testing.assert_allclose(times, np.arange(len(positions)) / 10.0, atol=1e-6)
    for k in range(len(positions)):
        deltas = np.stack([float_accessor(doc, blob, t["POSITION"]) for t in prim["targets"]])
        played = rest + np.tensordot(weights[k], deltas, axes=1)  # glTF §3.7.2.2 at key k
        # float32 rest + delta is exact to rounding: a few ulps of the larger magnitude
        bound = 4 * np.finfo(np.float32).eps * (np.abs(rest) + np.abs(positions[k]))
        assert np.all(np.abs(played - positions[k]) <= bound + 1e-12)


def test_existing_output_needs_force(arm_bake, tmp_path):
    out = tmp_path / "again.bake"
    bake(ARM, "twist90", ["lbs"], fps=5, outdir=out, outputs=["positions"])
    before = (out / "manifest.json").read_bytes()
    with pytest.raises(OutputError, match="force"):
        bake(ARM, "twist150", ["lbs"], fps=5, outdir=out, outputs=["positions"])
    assert (out / "manifest.json").read_bytes() == before
    manifest = bake(ARM, "twist150", ["lbs"], fps=5, outdir=out, outputs=["positions"], force=True)
    assert manifest["clip"]["name"] == "twist150"
    assert sorted(p.name for p in out.iterdir()) == ["lbs", "manifest.json"]
    assert sorted(p.name for p in (out / "lbs").iterdir()) == ["positions.npy"]


def test_a_failed_bake_leaves_nothing(tmp_path):
    out = tmp_path / "failed.bake"
    with pytest.raises(DwskinError, match="twist181"):
        bake(ARM, "twist181", ["lbs"], fps=5, outdir=out)
    assert list(tmp_path.iterdir()) == []


def test_leg_sample_bakes_with_its_own_animation(tmp_path):
    manifest = bake(LEG, "anim:0", ["lbs", "dw-twist"], fps=10, outdir=tmp_path / "leg.bake",
                    outputs=["positions"])
    assert [tj["name"] for tj in manifest["twist_joints"]] == ["Shin"]
    positions = np.load(tmp_path / "leg.bake" / "lbs" / "positions.npy")
    # the kick bends the knee and returns: the last frame is the first
    np.testing.assert_allclose(positions[-1], positions[0], atol=1e-6)
    assert np.abs(positions[10] - positions[0]).max() > 0.1


def test_morph_targets_are_applied_before_skinning(tmp_path):
    """glTF §3.7.2.2 then §3.7.3: morph the rest shape by the animated weights, then skin it."""
    from tests.gltf_builder import FLOAT, two_joint_strip

    b, truth = two_joint_strip(segments=4)
    rest = truth["positions"]
    delta = np.stack([np.zeros(len(rest)), np.zeros(len(rest)), 0.1 + rest[:, 1]], axis=1)
    prim = b.gltf["meshes"][0]["primitives"][0]
    prim["targets"] = [{"POSITION": b.add_accessor(delta, FLOAT, min_max=True)}]
    b.gltf["meshes"][0]["weights"] = [0.25]
    angle = np.pi / 2
    b.add_animation([
        {"node": 2, "path": "weights", "times": [0.0, 1.0], "values": [[0.0], [1.0]]},
        {"node": 1, "path": "rotation", "times": [0.0, 1.0],
         "values": [[0, 0, 0, 1], [0, 0, np.sin(angle / 2), np.cos(angle / 2)]]},
    ])
    path = b.save(tmp_path, "morph")
    frames = bake_positions(path, "anim:0", "lbs", fps=4)
    assert frames.shape == (5, len(rest), 3)
    half = 1.0  # the child joint sits at y = length / 2
    for k, t in enumerate(np.arange(5) / 4):
        morphed = rest + t * delta  # the animated weight wins over mesh.weights
        a = angle * t  # slerp about a fixed axis turns at a constant rate
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        child = (morphed - [0, half, 0]) @ rot.T + [0, half, 0]
        w1 = truth["weights"][:, 1:2]
        np.testing.assert_allclose(frames[k], (1 - w1) * morphed + w1 * child, atol=1e-6)


def test_a_mesh_of_two_primitives_bakes_as_each_alone(tmp_path):
    # the arm's primitive twice in one mesh: positions.npy holds the same frames side by side,
    # baked.glb animates both, and every metric (sums over both copies) equals the single arm's
    import copy

    doc = pygltflib.GLTF2().load(str(ARM))
    doc.meshes[0].primitives.append(copy.deepcopy(doc.meshes[0].primitives[0]))
    twice = tmp_path / "twice.glb"
    doc.save(str(twice))
    methods = ["lbs", "dw-blend", "dqs"]
    one = bake(ARM, "bend90-twist180", methods, fps=10, outdir=tmp_path / "one", outputs=["positions"])
    two = bake(twice, "bend90-twist180", methods, fps=10, outdir=tmp_path / "two",
               outputs=["positions", "baked"])
    assert [p["vertex_offset"] for p in two["primitives"]] == [0, one["primitives"][0]["vertex_count"]]
    for method in methods:
        single = np.load(tmp_path / "one" / method / "positions.npy")
        double = np.load(tmp_path / "two" / method / "positions.npy")
        n = single.shape[1]
        assert double.shape == (single.shape[0], 2 * n, 3)
        np.testing.assert_array_equal(double[:, :n], single)
        np.testing.assert_array_equal(double[:, n:], single)
        a, b = one["metrics"][method], two["metrics"][method]
        for name in ("volume_ratio", "pop"):
            np.testing.assert_allclose(b[name]["per_frame"], a[name]["per_frame"], atol=2e-6)
        for joint, c in a["collapse"].items():
            np.testing.assert_allclose(b["collapse"][joint]["per_frame"], c["per_frame"], atol=2e-6)
        assert_valid(tmp_path / "two" / method / "baked.glb")


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_metrics_prepared_from_the_asset_alone_match_the_planned_ones(method):
    """lbs and dqs read the file's weights only, so their mesh measures are made from the asset
    while the clip is planned; with rotation weights in the rig (a dw bake beside them) they
    still give the metrics of the direct sums."""
    from dwskin.deform import skin_chunk
    from dwskin.gltf import load_asset
    from dwskin.metrics import MetricsAccumulator
    from dwskin.metrics.accumulate import asset_measures, single_joints
    from dwskin.metrics.measures import enclosed_volume_frames, frame_steps
    from dwskin.plan import plan_clip

    asset = load_asset(ARM)
    plan = plan_clip(asset, "bend90-twist180", fps=12, rotation=True)
    pr = plan.rig.primitives[0]
    assert pr.rot_weights is not pr.prim.weights  # the rig carries a second weight set
    measures = asset_measures(asset, method)
    # a vertex alone on a joint in the file's weights counts as rigid whatever its rotation weights
    single, both = measures[0].single, single_joints(pr.prim, "dw", (pr.rot_joints, pr.rot_weights))
    assert np.all(single[both >= 0] == both[both >= 0]) and (single >= 0).sum() > (both >= 0).sum()
    frames = skin_chunk(plan.rig, plan.pose, plan.motion, method, slice(0, len(plan.times)), with_normals=False)[0][0]
    early, planned = MetricsAccumulator(plan, method, measures), MetricsAccumulator(plan, method)
    for acc in (early, planned):
        for chunk in (slice(0, 7), slice(7, len(plan.times))):
            acc.add(chunk, frames[chunk], None)
    (ev, es, ec), (pv, ps, pc) = [(acc.states["volume_ratio"].volume, acc.states["pop"].steps,
                                   acc.states["collapse"].collapse) for acc in (early, planned)]
    np.testing.assert_allclose(ev, pv, rtol=1e-9)
    np.testing.assert_allclose(es, ps, rtol=1e-6)
    np.testing.assert_allclose(ec, pc, rtol=1e-9)
    faces = measures[0].volume_faces
    direct = enclosed_volume_frames(frames, faces) / enclosed_volume_frames(plan.rest[0][None], faces)[0]
    np.testing.assert_allclose(ev, direct, rtol=1e-5)
    np.testing.assert_allclose(es, frame_steps(frames), rtol=1e-5, atol=1e-7)


def test_metrics_do_not_depend_on_the_chunking(tmp_path, monkeypatch):
    """A bake skinned in chunks of 5 frames (one set of buffers, filled again chunk after chunk)
    reports the same metrics as one chunk: the step into a chunk's first frame needs the frame
    before it, which the next chunk's skinning overwrites."""
    import dwskin.plan as plan_module

    whole = bake(ARM, "bend90-twist180", ["lbs", "dw"], fps=10, outdir=tmp_path / "whole", outputs=["positions"])
    monkeypatch.setattr(plan_module, "CHUNK_FRAMES", 5)
    chunked = bake(ARM, "bend90-twist180", ["lbs", "dw"], fps=10, outdir=tmp_path / "chunked", outputs=["positions"])
    assert whole["clip"]["frames"] > 10
    np.testing.assert_array_equal(np.load(tmp_path / "whole" / "lbs" / "positions.npy"),
                                  np.load(tmp_path / "chunked" / "lbs" / "positions.npy"))
    for method in ("lbs", "dw"):
        a, b = whole["metrics"][method], chunked["metrics"][method]
        np.testing.assert_allclose(b["pop"]["per_frame"], a["pop"]["per_frame"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(b["volume_ratio"]["per_frame"], a["volume_ratio"]["per_frame"], rtol=1e-6)
        for joint in a["collapse"]:
            np.testing.assert_allclose(b["collapse"][joint]["per_frame"], a["collapse"][joint]["per_frame"], rtol=1e-6)
        assert b.get("bend_fidelity") == a.get("bend_fidelity")


def test_bend_fidelity_equals_the_distance_to_lbs_over_the_bend_frames(tmp_path):
    """Bend fidelity (SPEC §4) read back from the two positions.npy: the largest distance between
    the method and lbs over each twist joint's region, in the frames classified as bends."""
    from dwskin.gltf import load_asset
    from dwskin.metrics.accumulate import region_vertices
    from dwskin.plan import plan_clip
    from tests.paths import ASSET_FILES

    path = next(p for p in ASSET_FILES if p.name == "CesiumMan.glb")
    m = bake(path, "anim:0", ["lbs", "dw-blend"], fps=15, outdir=tmp_path / "b", outputs=["positions"])
    lbs = np.load(tmp_path / "b" / "lbs" / "positions.npy").astype(np.float64)
    blend = np.load(tmp_path / "b" / "dw-blend" / "positions.npy").astype(np.float64)
    plan = plan_clip(load_asset(path), "anim:0", fps=15)
    bends = plan.motion.classes == "bend"
    assert bends.any()
    for i, (tj, region) in enumerate(zip(plan.rig.twist_joints, region_vertices(plan))):
        frames = np.flatnonzero(bends[:, i])
        want = np.linalg.norm(blend[frames][:, region] - lbs[frames][:, region], axis=-1).max() if frames.size else 0.0
        assert m["metrics"]["dw-blend"]["bend_fidelity"]["per_joint"][tj.name] == pytest.approx(want, abs=2e-6)
    assert m["metrics"]["dw-blend"]["bend_fidelity"]["max"] > 0  # dw-blend leaves lbs in some bends here


@pytest.mark.parametrize("where", ["asset_measures", "MetricsAccumulator"])
def test_an_error_on_a_helper_thread_fails_the_bake_and_leaves_the_old_output(tmp_path, monkeypatch, where):
    """The metrics are prepared on helper threads; their error is the bake's, raised on the
    main thread, and a bake with --force that fails keeps the output it would have replaced."""
    import dwskin.bake as bake_module

    out = tmp_path / "arm.bake"
    bake(ARM, "twist180", ["lbs"], fps=5, outdir=out, outputs=["positions"])
    before = (out / "lbs" / "positions.npy").read_bytes()

    def broken(*args, **kwargs):
        raise OutputError("disk on fire")

    monkeypatch.setattr(bake_module, where, broken)
    with pytest.raises(OutputError, match="disk on fire"):
        bake(ARM, "twist180", ["lbs"], fps=7, outdir=out, outputs=["positions"], force=True)
    assert (out / "lbs" / "positions.npy").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.bake"]  # no temporary left


def test_dw_volume_from_a_cubic_form_per_weight_set_pattern_equals_the_direct_sum():
    """dw's frames are LBS with the rotation weights in the twist regions that use them: one
    cubic form per pattern gives the welded mesh's volume, frame by frame, as the faces do."""
    from dwskin.deform import skin_chunk
    from dwskin.gltf import load_asset
    from dwskin.metrics import MetricsAccumulator
    from dwskin.metrics.measures import enclosed_volume_frames
    from dwskin.plan import plan_clip

    plan = plan_clip(load_asset(ARM), "bend90-twist180", fps=12)
    frames = skin_chunk(plan.rig, plan.pose, plan.motion, "dw", slice(0, len(plan.times)), with_normals=False)[0][0]
    acc = MetricsAccumulator(plan, "dw")
    volume = acc.states["volume_ratio"]
    forms, pattern = volume.patterns[0]
    assert len(forms) >= 2 and len(np.unique(pattern)) >= 2  # the bend and the twist use different weights
    for chunk in (slice(0, 9), slice(9, len(plan.times))):
        acc.add(chunk, frames[chunk])
    faces = volume.volume_faces[0]
    direct = enclosed_volume_frames(frames, faces) / enclosed_volume_frames(plan.rest[0][None], faces)[0]
    np.testing.assert_allclose(volume.volume, direct, rtol=1e-5)


def _tree_bytes(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_writer_threads_write_what_the_inline_writers_write(tmp_path, monkeypatch):
    """A large bake writes its frames and baked.glb on threads of their own, in chunks read
    from buffers the next chunk fills again; a small one inline. Forced both ways on the
    same bake (chunks of 4 frames, so the threads outlive several refills), every file is
    byte for byte the same."""
    import dwskin.bake as bake_module
    import dwskin.plan as plan_module

    monkeypatch.setattr(plan_module, "CHUNK_FRAMES", 4)
    monkeypatch.setattr(bake_module, "WRITER_THREADS_FROM", 1 << 62)
    inline = bake(ARM, "bend90-twist180", ["lbs", "dw"], fps=10, outdir=tmp_path / "inline")
    monkeypatch.setattr(bake_module, "WRITER_THREADS_FROM", 0)
    threaded = bake(ARM, "bend90-twist180", ["lbs", "dw"], fps=10, outdir=tmp_path / "threaded")
    assert inline["clip"]["frames"] > 8
    a, b = _tree_bytes(tmp_path / "inline"), _tree_bytes(tmp_path / "threaded")
    assert len([name for name in a if name.endswith(".glb")]) == 2 * (inline["clip"]["frames"] + 1)
    manifest = a.pop("manifest.json"), b.pop("manifest.json")  # names its own output folder
    assert a == b
    assert json.loads(manifest[0])["metrics"] == json.loads(manifest[1])["metrics"]


@pytest.mark.parametrize("writer", ["write_new", "add_frame"])
def test_an_error_on_a_writer_thread_fails_the_bake_and_leaves_the_old_output(tmp_path, monkeypatch, writer):
    """A frame file or a morph target that fails on its writer thread fails the bake with that
    error, on the main thread; nothing of the new bake is left and the old output stays."""
    import dwskin.bake as bake_module
    import dwskin.plan as plan_module
    from dwskin.gltf.write import BakedGlbWriter, FrameWriter

    out = tmp_path / "arm.bake"
    bake(ARM, "twist180", ["lbs"], fps=5, outdir=out)
    before = _tree_bytes(out)
    monkeypatch.setattr(plan_module, "CHUNK_FRAMES", 3)
    monkeypatch.setattr(bake_module, "WRITER_THREADS_FROM", 0)
    owner = FrameWriter if writer == "write_new" else BakedGlbWriter
    original = getattr(owner, writer)
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            raise OutputError("disk on fire")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(owner, writer, failing)
    with pytest.raises(OutputError, match="disk on fire"):
        bake(ARM, "twist180", ["lbs"], fps=7, outdir=out, force=True)
    assert _tree_bytes(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.bake"]  # no temporary left


def test_progress_counts_every_frame_of_every_method_once_in_order(tmp_path, monkeypatch):
    """progress(done, total) rises chunk by chunk (frames written, not only skinned) to the
    frames of all methods, whichever way the writers run."""
    import dwskin.bake as bake_module
    import dwskin.plan as plan_module

    monkeypatch.setattr(plan_module, "CHUNK_FRAMES", 4)
    for threads_from in (0, 1 << 62):
        monkeypatch.setattr(bake_module, "WRITER_THREADS_FROM", threads_from)
        calls = []
        m = bake(ARM, "twist180", ["lbs", "dw"], fps=10, outdir=tmp_path / f"p{threads_from}",
                 progress=lambda done, total: calls.append((done, total)))
        f = m["clip"]["frames"]
        assert calls[-1] == (2 * f, 2 * f)
        assert all(total == 2 * f for _, total in calls)
        done = [d for d, _ in calls]
        assert done == sorted(done) and len(set(done)) == len(done)
        assert len(calls) == 2 * -(-f // 4)  # one call per chunk and method
