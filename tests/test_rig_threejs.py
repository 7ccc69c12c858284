"""The rigged file played by three.js r187 (GLTFLoader + AnimationMixer, CPU skinning in Node):
a player dwskin does not contain, skinning plain LBS as every engine does.

What issue 16 asks to be shown: the rigged arm under ``twist180`` keeps every ring's radius
(≥ 0.9) where the input collapses to 0; CesiumMan's elbows under ``twist150`` are at least as
good as ``dw-twist`` within 0.05; three.js equals dwskin's own ``lbs`` bake of the rigged file
to 1e-4 of the bounding-box diagonal; and equals the input's LBS where no twist joint twists
(a bend clip; vertices outside every region, at every frame). The input is played with the
same clip by adding the rigged file's own keys of the twist joints to it (json + struct here).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.cli.main import cli
from tests.paths import ASSETS
from tests.reference.threejs import bbox_diagonal, threejs_available, threejs_positions
from tests.test_threejs_reference import accessor, node_matrix, read_gltf

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
CESIUM = ASSETS / "CesiumMan" / "CesiumMan.glb"
FPS = 30

_missing = threejs_available()
pytestmark = pytest.mark.skipif(_missing is not None, reason=f"three.js reference: {_missing}")


def run(args):
    result = CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")
    assert result.exit_code == 0, result.output
    return result


def rig(path: Path, out: Path, *clips: str) -> Path:
    run(["rig", path, "-o", out, "--quiet", *[a for c in clips for a in ("--clip", c)]])
    return out


def bake(path: Path, clip: str, method: str, out: Path) -> np.ndarray:
    run(["bake", path, "--clip", clip, "--method", method, "--fps", FPS, "--outputs", "positions", "-o", out,
         "--quiet"])
    return np.load(out / method / "positions.npy").astype(np.float64)


def times_of(seconds: float) -> np.ndarray:
    return np.arange(int(round(seconds * FPS)) + 1) / FPS


def with_animation_of(source: Path, rigged: Path, anim_name: str, out: Path) -> Path:
    """``source`` as a GLB with one animation more: the rigged file's animation ``anim_name``
    restricted to nodes ``source`` has (the twist joints' own keys, not the helpers')."""
    doc, buffers = read_gltf(source)
    rdoc, rbuffers = read_gltf(rigged)
    anim = next(a for a in rdoc["animations"] if a.get("name") == anim_name)
    blob = bytearray(b"".join(buffers))
    offsets = np.cumsum([0] + [len(b) for b in buffers])
    for view in doc.get("bufferViews", []):
        view["byteOffset"] = int(offsets[view["buffer"]]) + view.get("byteOffset", 0)
        view["buffer"] = 0
    new = {"name": anim_name, "samplers": [], "channels": []}
    for channel in anim["channels"]:
        if channel["target"]["node"] >= len(doc["nodes"]):
            continue
        sampler = anim["samplers"][channel["sampler"]]
        indices = []
        for key in ("input", "output"):
            values = accessor(rdoc, rbuffers, sampler[key]).astype("<f4")
            while len(blob) % 4:
                blob.append(0)
            doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": values.nbytes})
            blob += values.tobytes()
            entry = {"bufferView": len(doc["bufferViews"]) - 1, "componentType": 5126, "count": len(values),
                     "type": "SCALAR" if values.shape[1] == 1 else f"VEC{values.shape[1]}"}
            if key == "input":
                entry.update(min=[float(values.min())], max=[float(values.max())])
            doc["accessors"].append(entry)
            indices.append(len(doc["accessors"]) - 1)
        new["samplers"].append({"input": indices[0], "output": indices[1],
                                "interpolation": sampler.get("interpolation", "LINEAR")})
        new["channels"].append({"sampler": len(new["samplers"]) - 1, "target": channel["target"]})
    doc.setdefault("animations", []).append(new)
    while len(blob) % 4:
        blob.append(0)
    doc["buffers"] = [{"byteLength": len(blob)}]
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + bytes(blob)
    out.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
    return out


def animation_index(path: Path, name: str) -> int:
    doc, _ = read_gltf(path)
    return [a.get("name") for a in doc["animations"]].index(name)


# --------------------------------------------------------------------------- the arm sample


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rig3")
    rigged = rig(ARM, folder / "arm.rig.glb", "twist180", "bend90")
    inputs = {c: with_animation_of(ARM, rigged, c, folder / f"arm.{c}.glb") for c in ("twist180", "bend90")}
    return folder, rigged, inputs


def ring_ratios(rest: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(f, rings) mean distance from the arm's axis (the X axis: the twist turns about it) of each
    side ring of the tube (rest x on the sample's 81 rings; caps excluded), posed / rest."""
    radius = np.hypot(rest[:, 1], rest[:, 2])
    side = radius > 0.05
    xs = np.unique(np.round(rest[side, 0], 6))
    out = np.zeros((len(frames), len(xs)))
    for i, x in enumerate(xs):
        ring = side & (np.abs(rest[:, 0] - x) < 1e-5)
        r0 = radius[ring].mean()
        out[:, i] = np.hypot(frames[:, ring, 1], frames[:, ring, 2]).mean(axis=1) / r0
    return out


def test_the_rigged_arm_keeps_every_ring_under_twist180(arm):
    folder, rigged, inputs = arm
    times = times_of(2.0)
    after = threejs_positions(rigged, animation_index(rigged, "twist180"), times)
    before = threejs_positions(inputs["twist180"], animation_index(inputs["twist180"], "twist180"), times)
    rest = before[0]
    ratios_after, ratios_before = ring_ratios(rest, after), ring_ratios(rest, before)
    assert ratios_before.shape[1] == 81
    assert ratios_before[-1].min() < 0.01          # the input collapses to 0 at 180°
    assert ratios_after.min() >= 0.9               # every slab, every frame
    # the bound of the issue: a 0.5 / 0.5 vertex keeps cos(θ / (2(N+1))) = 0.92 at 180°, N = 3
    assert ratios_after[-1].min() >= np.cos(np.pi / 8) - 1e-4


def test_threejs_equals_dwskins_lbs_bake_of_the_rigged_file(arm):
    folder, rigged, _ = arm
    times = times_of(2.0)
    played = threejs_positions(rigged, animation_index(rigged, "twist180"), times)
    diagonal = bbox_diagonal(played[0])
    for clip in ("anim:1", "twist180"):  # the file's animation, and the procedural clip on the rigged file
        baked = bake(rigged, clip, "lbs", folder / f"bake-{clip.replace(':', '')}")
        assert baked.shape == played.shape
        assert np.max(np.linalg.norm(baked - played, axis=-1)) <= 1e-4 * diagonal, clip


def test_threejs_equals_the_input_where_no_twist_joint_twists(arm):
    from dwskin.gltf import load_asset
    from dwskin.rig import build_rig

    folder, rigged, inputs = arm
    times = times_of(2.0)
    # a bend: every vertex, every frame (float32 rounding of the helpers' matrices apart)
    bent = threejs_positions(rigged, animation_index(rigged, "bend90"), times)
    bent_in = threejs_positions(inputs["bend90"], animation_index(inputs["bend90"], "bend90"), times)
    assert np.max(np.abs(bent - bent_in)) <= 1e-6 * bbox_diagonal(bent_in[0])
    # a twist: vertices outside every region are the input's, bit for bit
    twisted = threejs_positions(rigged, animation_index(rigged, "twist180"), times)
    twisted_in = threejs_positions(inputs["twist180"], animation_index(inputs["twist180"], "twist180"), times)
    outside = ~build_rig(load_asset(ARM)).primitives[0].regions.any(axis=1)
    assert outside.sum() > 1000
    np.testing.assert_array_equal(twisted[:, outside], twisted_in[:, outside])
    # and the wave animation the input carried plays the same (a bend of the elbow)
    wave = threejs_positions(rigged, 0, times)
    wave_in = threejs_positions(ARM, 0, times)
    assert np.max(np.abs(wave - wave_in)) <= 1e-6 * bbox_diagonal(wave_in[0])


# --------------------------------------------------------------------------- CesiumMan


def _rest_globals(doc: dict) -> np.ndarray:
    """(N, 4, 4) rest global matrices of the nodes (T·R·S or matrix, parent first)."""
    parent = {c: i for i, n in enumerate(doc["nodes"]) for c in n.get("children", [])}
    out = {}

    def glob(i):
        if i not in out:
            local = node_matrix(doc["nodes"][i], {}, True)
            out[i] = glob(parent[i]) @ local if i in parent else local
        return out[i]

    return np.stack([glob(i) for i in range(len(doc["nodes"]))])


def elbow_ratios(path: Path, frames: np.ndarray, rest: np.ndarray, elbow: str) -> float:
    """The worst over frames and slabs of the mean distance from the elbow's twist axis, posed /
    rest, of the arm's vertices (more than half their weight on the upper arm, the elbow or
    below it, read from the input's JOINTS_0/WEIGHTS_0), slabs along the axis from half the upper
    arm before the elbow to 0.9 of the forearm after it."""
    doc, buffers = read_gltf(path)
    names = [n.get("name") for n in doc["nodes"]]
    c = names.index(elbow)
    parent = next(i for i, n in enumerate(doc["nodes"]) if c in n.get("children", []))
    child = doc["nodes"][c]["children"][0]
    g = _rest_globals(doc)
    # three.js places the mesh in world space through the skinned mesh's own node: its positions
    # are G_joint · IBM · v, so the axis is where the joints are in the rest pose
    origin, tip, top = g[c][:3, 3], g[child][:3, 3], g[parent][:3, 3]
    axis = (tip - origin) / np.linalg.norm(tip - origin)
    skin = doc["skins"][0]
    below = {c}
    stack = [c]
    while stack:
        for k in doc["nodes"][stack.pop()].get("children", []):
            below.add(k)
            stack.append(k)
    member = np.array([j in below or j == parent for j in skin["joints"]])
    prim = doc["meshes"][0]["primitives"][0]
    joints = accessor(doc, buffers, prim["attributes"]["JOINTS_0"]).astype(int)
    weights = accessor(doc, buffers, prim["attributes"]["WEIGHTS_0"])
    limb = np.sum(np.where(member[joints], weights, 0), axis=1) > 0.5
    s = (rest - origin) @ axis
    lo, hi = -0.5 * np.linalg.norm(origin - top), 0.9 * np.linalg.norm(tip - origin)
    edges = np.linspace(lo, hi, 13)

    def radial(p):
        d = p - origin
        return np.linalg.norm(d - (d @ axis)[..., None] * axis, axis=-1)

    r0 = radial(rest)
    worst = 1.0
    for a, b in zip(edges[:-1], edges[1:]):
        slab = limb & (s >= a) & (s < b)
        if slab.sum() < 6:
            continue
        worst = min(worst, float(np.min(radial(frames[:, slab]).mean(axis=1) / r0[slab].mean())))
    return worst


def test_cesium_man_elbows_are_at_least_as_good_as_dw_twist(tmp_path):
    rigged = rig(CESIUM, tmp_path / "cm.rig.glb", "twist150")
    times = times_of(2.0)
    played = threejs_positions(rigged, animation_index(rigged, "twist150"), times)
    dw_twist = bake(CESIUM, "twist150", "dw-twist", tmp_path / "dw")
    lbs_in = bake(CESIUM, "twist150", "lbs", tmp_path / "lbs")
    rest = played[0]  # the clip starts at the rest pose
    assert played.shape == dw_twist.shape
    for elbow in ("Skeleton_arm_joint_R__2_", "Skeleton_arm_joint_L__3_"):
        fixed = elbow_ratios(CESIUM, played, rest, elbow)
        reference = elbow_ratios(CESIUM, dw_twist, rest, elbow)
        before = elbow_ratios(CESIUM, lbs_in, rest, elbow)
        assert fixed >= reference - 0.05, (elbow, fixed, reference)
        assert fixed > before + 0.1, (elbow, fixed, before)
    # three.js and dwskin's own lbs of the rigged file agree on CesiumMan too, its walk included
    diagonal = bbox_diagonal(played[0])
    baked = bake(rigged, "anim:1", "lbs", tmp_path / "rigged")
    assert np.max(np.linalg.norm(baked - played, axis=-1)) <= 1e-4 * diagonal
    doc, _ = read_gltf(CESIUM)
    start = min(doc["accessors"][s["input"]]["min"][0] for s in doc["animations"][0]["samplers"])
    walk_times = start + times_of(1.0)  # the bake's frames: start + k / fps
    walk = threejs_positions(rigged, 0, walk_times)
    walk_in = threejs_positions(CESIUM, 0, walk_times)
    assert np.max(np.linalg.norm(walk - walk_in, axis=-1)) < 0.05 * diagonal  # the walk bends; twists a little
    baked_walk = bake(rigged, "anim:0", "lbs", tmp_path / "walk")
    n = min(len(baked_walk), len(walk))
    assert np.max(np.linalg.norm(baked_walk[:n] - walk[:n], axis=-1)) <= 1e-4 * diagonal


def test_an_anchored_rig_plays_alike_in_threejs_and_dwskin(tmp_path):
    """The parent-side helpers under an anchor node with ``matrix`` (a bind pose with a
    non-uniform scale, tests/test_rig_command.py): three.js and dwskin's lbs bake agree."""
    from tests.test_rig_command import _with_inverse_bind

    bind = np.diag([1.0, 1.5, 1.0, 1.0])
    bind[0, 3] = 1.0
    source = _with_inverse_bind(ARM, tmp_path / "scaled.glb", 1, np.linalg.inv(bind))
    rigged = rig(source, tmp_path / "scaled.rig.glb", "twist90")
    index = animation_index(rigged, "twist90")
    played = threejs_positions(rigged, index, times_of(2.0))
    baked = bake(rigged, f"anim:{index}", "lbs", tmp_path / "b")
    assert np.max(np.linalg.norm(baked - played, axis=-1)) <= 1e-4 * bbox_diagonal(played[0])
