"""Meshes without a skin (issue 13 item 2): a robot's rigid parts on joint nodes are in every output.

The fixture is the robot's rig shape: a skinned body tube on a four-joint chain
(Root > Upper > Lower > Hand), plus rigid box meshes on nodes without a skin: one mesh used by
two joint nodes (Upper, Hand), boxes on nodes that are not joints but children of one (Head below
Upper, morphed; Prop below Hand, with a non-uniform scale), and a mesh node outside the default
scene (never drawn). Every expected position is computed here from the
node TRS by hand (SPEC §3: an unskinned mesh moves by its node's global matrix).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dwskin.bake import bake
from dwskin.cli.main import cli
from dwskin.gltf import load_asset
from tests.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_SHORT, GltfBuilder
from tests.test_bake import float_accessor, read_raw_glb
from tests.validator import assert_valid

METHODS = ["lbs", "dw", "dw-blend", "dw-twist", "dqs"]
FPS = 4.0
#: node indices of the fixture
ROOT, UPPER, LOWER, HAND, PROP, HEAD, BODY, HIDDEN = range(8)
ROOT_T = np.array([0.1, 0.0, 0.0])
PROP_T, PROP_S = np.array([0.2, 0.3, 0.0]), np.array([1.5, 0.5, 2.0])
HEAD_T = np.array([0.4, 0.2, 0.0])
#: the drawn mesh nodes in node-index order (SPEC order) and their meshes
DRAWN = [(UPPER, 1), (HAND, 1), (PROP, 3), (HEAD, 2), (BODY, 0)]
BOX_VERTICES = 8
HEAD_DELTA = 0.1
HEAD_DEFAULT_WEIGHT = 0.25
WAVE_UPPER_DEG, WAVE_LOWER_DEG = 60.0, 90.0


def translation(t) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m


def rotation(axis: int, degrees: float) -> np.ndarray:
    """4×4 right-handed rotation about the x, y or z axis."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(4)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def quaternion(axis: int, degrees: float) -> list[float]:
    q = [0.0, 0.0, 0.0, np.cos(np.radians(degrees) / 2)]
    q[axis] = np.sin(np.radians(degrees) / 2)
    return q


def globals_by_hand(upper_deg: float = 0.0, lower_twist_deg: float = 0.0) -> dict[int, np.ndarray]:
    """Global matrices of the fixture's nodes with Upper turned about z and Lower about its bone (y)."""
    root = translation(ROOT_T)
    upper = root @ translation([0, 1, 0]) @ rotation(2, upper_deg)
    lower = upper @ translation([0, 1, 0]) @ rotation(1, lower_twist_deg)
    hand = lower @ translation([0, 1, 0])
    prop = hand @ translation(PROP_T) @ np.diag([*PROP_S, 1.0])
    head = upper @ translation(HEAD_T)
    return {ROOT: root, UPPER: upper, LOWER: lower, HAND: hand, PROP: prop, HEAD: head}


def box(size: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed box: positions (8, 3), unit corner normals (8, 3), outward triangles (12, 3)."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return corners * size / 2, corners / np.sqrt(3.0), faces


def tube(rings: int = 13, around: int = 10, radius: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """A capped tube along +y from 0 to 3 about x = ROOT_T[0]: positions, triangles."""
    y = np.linspace(0.0, 3.0, rings)
    a = np.arange(around) * 2 * np.pi / around
    side = np.stack([ROOT_T[0] + radius * np.cos(a)[None].repeat(rings, 0), y[:, None].repeat(around, 1),
                     radius * np.sin(a)[None].repeat(rings, 0)], axis=-1).reshape(-1, 3)
    positions = np.concatenate([side, [[ROOT_T[0], 0.0, 0.0], [ROOT_T[0], 3.0, 0.0]]])
    r, k = np.meshgrid(np.arange(rings - 1), np.arange(around), indexing="ij")
    v0, v1 = r * around + k, r * around + (k + 1) % around
    quads = np.stack([v0, v1, v1 + around, v0 + around], axis=-1).reshape(-1, 4)
    faces = [quads[:, [0, 2, 1]], quads[:, [0, 3, 2]]]
    bottom, top = rings * around, rings * around + 1
    ring0, ringn = np.arange(around), (rings - 1) * around + np.arange(around)
    faces.append(np.stack([np.full(around, bottom), ring0, np.roll(ring0, -1)], axis=1))
    faces.append(np.stack([np.full(around, top), np.roll(ringn, -1), ringn], axis=1))
    return positions, np.concatenate(faces)


def robot(rigid: bool = True, joints_on_head: bool = False) -> GltfBuilder:
    """The robot fixture (module docstring); ``rigid=False``: the same rig with no rigid mesh
    drawn (the mesh nodes lose their ``mesh``); ``joints_on_head``: the Head mesh also carries a
    JOINTS_0/WEIGHTS_0 pointing past the skin (ignored: its node has no skin)."""
    b = GltfBuilder()
    positions, faces = tube()
    y = positions[:, 1]
    seg = np.minimum(np.floor(y), 2).astype(int)
    t = y - seg
    joints = np.zeros((len(y), 4), dtype=np.int64)
    weights = np.zeros((len(y), 4))
    joints[:, 0], joints[:, 1] = seg, seg + 1
    weights[:, 0], weights[:, 1] = 1 - t, t
    body = {"attributes": {"POSITION": b.add_accessor(positions, FLOAT, min_max=True, target=ARRAY_BUFFER),
                           "JOINTS_0": b.add_accessor(joints, UNSIGNED_SHORT, target=ARRAY_BUFFER),
                           "WEIGHTS_0": b.add_accessor(weights, FLOAT, target=ARRAY_BUFFER)},
            "indices": b.add_accessor(faces.reshape(-1), UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)}
    b.add("meshes", {"name": "Body", "primitives": [body]})
    for name, morph in (("Plate", False), ("HeadBox", True), ("PropBox", False)):
        p, n, f = box()
        prim = {"attributes": {"POSITION": b.add_accessor(p, FLOAT, min_max=True, target=ARRAY_BUFFER),
                               "NORMAL": b.add_accessor(n, FLOAT, target=ARRAY_BUFFER)},
                "indices": b.add_accessor(f.reshape(-1), UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)}
        mesh = {"name": name, "primitives": [prim]}
        if morph:
            delta = np.zeros((BOX_VERTICES, 3))
            delta[p[:, 1] > 0, 1] = HEAD_DELTA
            prim["targets"] = [{"POSITION": b.add_accessor(delta, FLOAT, min_max=True, target=ARRAY_BUFFER)}]
            mesh["weights"] = [HEAD_DEFAULT_WEIGHT]
            if joints_on_head:
                prim["attributes"]["JOINTS_0"] = b.add_accessor(np.full((BOX_VERTICES, 4), 9), UNSIGNED_SHORT)
                prim["attributes"]["WEIGHTS_0"] = b.add_accessor(np.tile([1.0, 0, 0, 0], (BOX_VERTICES, 1)), FLOAT)
        b.add("meshes", mesh)
    rest = globals_by_hand()
    inverse_bind = np.stack([np.linalg.inv(rest[j]) for j in (ROOT, UPPER, LOWER, HAND)])
    b.add("nodes", {"name": "Root", "translation": ROOT_T.tolist(), "children": [UPPER]})
    b.add("nodes", {"name": "Upper", "translation": [0, 1, 0], "children": [LOWER, HEAD], "mesh": 1})
    b.add("nodes", {"name": "Lower", "translation": [0, 1, 0], "children": [HAND]})
    b.add("nodes", {"name": "Hand", "translation": [0, 1, 0], "children": [PROP], "mesh": 1})
    b.add("nodes", {"name": "Prop", "translation": PROP_T.tolist(), "scale": PROP_S.tolist(), "mesh": 3})
    b.add("nodes", {"name": "Head", "translation": HEAD_T.tolist(), "mesh": 2})
    b.add("nodes", {"name": "Body", "mesh": 0, "skin": 0})
    b.add("nodes", {"name": "Hidden", "mesh": 1})
    b.add("skins", {"joints": [ROOT, UPPER, LOWER, HAND],
                    "inverseBindMatrices": b.add_accessor(inverse_bind, FLOAT)})
    b.gltf["scenes"] = [{"nodes": [ROOT, BODY]}]
    b.gltf["scene"] = 0
    # "Wave": Upper turns 0 → 60° about z, Lower 0 → 90° about its bone, Head's morph 0 → 1, in 1 s
    b.add_animation([
        {"node": UPPER, "path": "rotation", "times": [0.0, 1.0],
         "values": np.array([quaternion(2, 0.0), quaternion(2, WAVE_UPPER_DEG)])},
        {"node": LOWER, "path": "rotation", "times": [0.0, 1.0],
         "values": np.array([quaternion(1, 0.0), quaternion(1, WAVE_LOWER_DEG)])},
        {"node": HEAD, "path": "weights", "times": [0.0, 1.0], "values": np.array([[0.0], [1.0]])},
    ], name="Wave")
    if not rigid:
        for node in (UPPER, HAND, PROP, HEAD, HIDDEN):
            del b.gltf["nodes"][node]["mesh"]
        b.gltf["animations"][0]["channels"].pop()  # Head's morph weights: no mesh to morph
    return b


def box_rest(mesh: int, morph_weight: float) -> np.ndarray:
    """(8, 3) the rest positions of a box mesh with its morph target at ``morph_weight``."""
    p = box()[0].copy()
    if mesh == 2:
        p[p[:, 1] > 0, 1] += HEAD_DELTA * morph_weight
    return p


def expected_rigid(frame_globals: dict[int, np.ndarray], node: int, mesh: int, morph_weight: float) -> np.ndarray:
    """(8, 3) node global matrix · rest position (morphed first), by hand."""
    p = box_rest(mesh, morph_weight)
    g = frame_globals[node]
    return p @ g[:3, :3].T + g[:3, 3]


@pytest.fixture(scope="module")
def robot_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robot")
    return robot().save(folder, "robot"), robot(rigid=False).save(folder, "bare")


@pytest.fixture(scope="module")
def bakes(robot_file, tmp_path_factory):
    """Both clips with every method, for the robot and the same rig without its rigid meshes."""
    full, bare = robot_file
    out = tmp_path_factory.mktemp("bakes")
    made = {}
    for clip in ("twist180", "Wave"):
        for name, path in (("robot", full), ("bare", bare)):
            folder = out / f"{name}-{clip}"
            made[name, clip] = (folder, bake(path, clip, METHODS, fps=FPS, outdir=folder, joints=["Lower"]))
    return made


def test_the_loader_reads_every_drawn_mesh_in_node_order(robot_file):
    asset = load_asset(robot_file[0])
    assert [(p.node, p.mesh, p.skinned) for p in asset.primitives] == [(n, m, m == 0) for n, m in DRAWN]
    assert HIDDEN not in [p.node for p in asset.primitives]  # not under a scene root: not drawn
    rigid = asset.primitives[0]
    assert rigid.skin == -1 and rigid.joints.shape == (BOX_VERTICES, 1)
    np.testing.assert_array_equal(rigid.joints, 0)
    np.testing.assert_array_equal(rigid.weights, 1.0)
    head = asset.primitives[3]
    assert len(head.targets) == 1 and head.morph_weights.tolist() == [HEAD_DEFAULT_WEIGHT]
    assert asset.vertex_count == 4 * BOX_VERTICES + asset.primitives[-1].vertex_count


def test_a_joints_attribute_on_an_unskinned_node_is_ignored(tmp_path):
    # JOINTS_0 = 9 would be refused on a skinned node (the skin has 4 joints)
    asset = load_asset(robot(joints_on_head=True).save(tmp_path, "robot"))
    head = asset.primitives[3]
    assert not head.skinned and head.joints.shape == (BOX_VERTICES, 1)


def test_an_asset_with_only_unskinned_meshes_is_still_refused(tmp_path):
    b = robot()
    del b.gltf["nodes"][BODY]["skin"]
    result = _run(["inspect", b.save(tmp_path, "rigid")])
    assert result.exit_code == 1 and "has no skinned mesh" in result.stderr
    assert "Traceback" not in result.stderr


def _rows(manifest: dict) -> list[tuple[int, int, int, int, bool]]:
    return [(r["node"], r["mesh"], r["vertex_offset"], r["vertex_count"], r["skinned"]) for r in manifest["primitives"]]


def test_manifest_rows_are_in_spec_order_with_skinned_flags(bakes):
    _, manifest = bakes["robot", "twist180"]
    body = manifest["primitives"][-1]["vertex_count"]
    counts = [BOX_VERTICES] * 4 + [body]
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    assert _rows(manifest) == [(n, m, int(o), c, m == 0) for (n, m), o, c in zip(DRAWN, offsets, counts)]


@pytest.mark.parametrize("method", METHODS)
def test_rigid_rows_follow_their_node_under_a_twist(bakes, method):
    folder, manifest = bakes["robot", "twist180"]
    positions = np.load(folder / method / "positions.npy")
    angles = [r["clip_twist_deg"] for r in manifest["frames"]]
    assert len(angles) == positions.shape[0] and max(angles) == pytest.approx(180.0)
    for k, angle in enumerate(angles):
        g = globals_by_hand(lower_twist_deg=angle)
        for row, (node, mesh) in zip(manifest["primitives"][:4], DRAWN[:4]):
            a, n = row["vertex_offset"], row["vertex_count"]
            # Hand and Prop lie below the twisting Lower: they turn with it, by the full twist
            np.testing.assert_allclose(positions[k, a:a + n], expected_rigid(g, node, mesh, HEAD_DEFAULT_WEIGHT),
                                       atol=2e-6, err_msg=f"{method} frame {k} node {node}")


@pytest.mark.parametrize("method", METHODS)
def test_rigid_rows_follow_their_node_in_an_animation_with_morph_weights(bakes, method):
    folder, manifest = bakes["robot", "Wave"]
    positions = np.load(folder / method / "positions.npy")
    times = np.array([r["time"] for r in manifest["frames"]])
    np.testing.assert_allclose(times, np.arange(len(times)) / FPS)
    assert times[-1] == pytest.approx(1.0)
    for k, t in enumerate(times):
        # slerp between the identity and one rotation turns by a share t of its angle
        g = globals_by_hand(upper_deg=WAVE_UPPER_DEG * t, lower_twist_deg=WAVE_LOWER_DEG * t)
        for row, (node, mesh) in zip(manifest["primitives"][:4], DRAWN[:4]):
            a, n = row["vertex_offset"], row["vertex_count"]
            np.testing.assert_allclose(positions[k, a:a + n], expected_rigid(g, node, mesh, t),
                                       atol=2e-6, err_msg=f"{method} frame {k} node {node}")


def test_metrics_are_those_of_the_rig_without_its_rigid_meshes(bakes):
    for clip in ("twist180", "Wave"):
        (robot_dir, full), (bare_dir, bare) = bakes["robot", clip], bakes["bare", clip]
        assert full["metrics"] == bare["metrics"], clip
        assert full["regions"] == bare["regions"] and full["twist_joints"] == bare["twist_joints"]
        assert [r["joints"] for r in full["frames"]] == [r["joints"] for r in bare["frames"]]
        # and the skinned rows themselves are the bare rig's
        offset = full["primitives"][-1]["vertex_offset"]
        for method in METHODS:
            np.testing.assert_array_equal(np.load(robot_dir / method / "positions.npy")[:, offset:],
                                          np.load(bare_dir / method / "positions.npy"))
    assert full["metrics"]["lbs"]["volume_ratio"].get("reason") is None  # the body is closed: a real ratio
    # the Wave's first frame is the bind pose: the skinned body at its rest positions
    body = np.load(bakes["robot", "Wave"][0] / "lbs" / "positions.npy")[0, offset:]
    np.testing.assert_allclose(body, tube()[0], atol=1e-6)


def _node_positions(doc: dict, blob: bytes) -> dict[str, list[np.ndarray]]:
    """Per written node name, its mesh's primitives' POSITION (rest + each morph target's delta
    weighted by ``weights`` when given)."""
    out = {}
    for node in doc["nodes"]:
        out[node["name"]] = [float_accessor(doc, blob, p["attributes"]["POSITION"])
                             for p in doc["meshes"][node["mesh"]]["primitives"]]
    return out


def test_frames_hold_every_mesh_and_pass_the_validator(bakes):
    folder, manifest = bakes["robot", "Wave"]
    names = {UPPER: "Upper", HAND: "Hand", PROP: "Prop", HEAD: "Head", BODY: "Body"}
    for method in ("lbs", "dw-twist"):
        positions = np.load(folder / method / "positions.npy")
        for k in (0, len(positions) - 1):
            path = folder / method / "frames" / f"frame_{k:04d}.glb"
            doc, blob = read_raw_glb(path)
            written = _node_positions(doc, blob)
            assert list(written) == [names[n] for n, _ in DRAWN] and "skins" not in doc
            for row in manifest["primitives"]:
                a, n = row["vertex_offset"], row["vertex_count"]
                np.testing.assert_array_equal(written[names[row["node"]]][0], positions[k, a:a + n])
            # the scaled Prop's normals stay unit: written as (G⁻ᵀ n) normalized
            prop = doc["meshes"][doc["nodes"][2]["mesh"]]["primitives"][0]
            g = globals_by_hand(WAVE_UPPER_DEG * k / FPS, WAVE_LOWER_DEG * k / FPS)[PROP]
            want = box()[1] @ np.linalg.inv(g[:3, :3])
            want /= np.linalg.norm(want, axis=1, keepdims=True)
            np.testing.assert_allclose(float_accessor(doc, blob, prop["attributes"]["NORMAL"]), want, atol=1e-5)
        assert_valid(folder / method / "frames" / "frame_0001.glb")


def test_baked_glb_plays_every_mesh_and_passes_the_validator(bakes):
    folder, manifest = bakes["robot", "twist180"]
    for method in ("dw", "dqs"):
        positions = np.load(folder / method / "positions.npy")
        doc, blob = read_raw_glb(folder / method / "baked.glb")
        assert len(doc["nodes"]) == len(DRAWN)
        for node, row in zip(doc["nodes"], manifest["primitives"]):
            prim = doc["meshes"][node["mesh"]]["primitives"][0]
            rest = float_accessor(doc, blob, prim["attributes"]["POSITION"])
            a, n = row["vertex_offset"], row["vertex_count"]
            for k in range(len(positions)):
                played = rest + float_accessor(doc, blob, prim["targets"][k]["POSITION"])
                np.testing.assert_allclose(played, positions[k, a:a + n], atol=1e-5)
        assert_valid(folder / method / "baked.glb")


def _run(args):
    from click.testing import CliRunner

    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def test_inspect_lists_the_unskinned_meshes(robot_file):
    result = _run(["inspect", robot_file[0], "--joint", "Lower"])
    assert result.exit_code == 0, result.stderr
    text = result.stdout
    assert "1 skinned primitive(s), 4 unskinned mesh(es)" in text
    assert "mesh 'Plate' on node 1 'Upper' follows node 1 (rigid): 8 vertices" in text
    assert "mesh 'PropBox' on node 4 'Prop' follows node 4 (rigid, below joint 3 'Hand')" in text
    assert "Hidden" not in text
    data = json.loads(_run(["inspect", robot_file[0], "--json"]).stdout)
    assert [p["node"] for p in data["primitives"]] == [BODY]
    assert [(u["node"], u["mesh_name"], u["follows"], u["joint"], u["vertices"], u["morph_targets"])
            for u in data["unskinned_meshes"]] == [(UPPER, "Plate", UPPER, UPPER, 8, 0), (HAND, "Plate", HAND, HAND, 8, 0),
                                                   (PROP, "PropBox", PROP, HAND, 8, 0), (HEAD, "HeadBox", HEAD, UPPER, 8, 1)]


def test_weights_output_keeps_the_rigid_meshes_and_annotates_only_the_skinned(robot_file, tmp_path):
    out = tmp_path / "robot.dw.glb"
    result = _run(["weights", robot_file[0], "-o", out, "--joint", "Lower"])
    assert result.exit_code == 0, result.stderr
    source, source_blob = read_raw_glb(robot_file[0])
    doc, blob = read_raw_glb(out)
    assert [n.get("mesh") for n in doc["nodes"]] == [n.get("mesh") for n in source["nodes"]]
    for m, mesh in enumerate(doc["meshes"]):
        attrs = mesh["primitives"][0]["attributes"]
        added = {"_JOINTS_TWIST_0", "_WEIGHTS_TWIST_0", "_CURVATURE"} & set(attrs)
        assert added == (set() if m else {"_JOINTS_TWIST_0", "_WEIGHTS_TWIST_0", "_CURVATURE"}), m
        before = source["meshes"][m]["primitives"][0]["attributes"]["POSITION"]
        np.testing.assert_array_equal(float_accessor(doc, blob, attrs["POSITION"]),
                                      float_accessor(source, source_blob, before))
    assert_valid(out)
    # the copy bakes with the weights it carries (the rigid meshes carry none and need none)
    manifest = bake(out, "twist90", ["dw"], fps=FPS, outdir=tmp_path / "again", outputs=["positions"])
    assert manifest["parameters"]["rotation_weights"] == "file"
    assert [r["skinned"] for r in manifest["primitives"]] == [False] * 4 + [True]


def test_the_sheet_gathers_every_mesh_with_neutral_heat_on_the_rigid_ones(robot_file, tmp_path):
    from dwskin.plan import plan_clip
    from dwskin.compare import all_faces, compare, heat_values, skin_selected

    asset = load_asset(robot_file[0])
    plan = plan_clip(asset, "twist180", fps=FPS, joints=["Lower"])
    last = len(plan.times) - 1
    cells = skin_selected(plan, ["lbs", "dw-twist"], [0, last])
    rigid = 4 * BOX_VERTICES
    g = globals_by_hand(lower_twist_deg=180.0)
    for method in ("lbs", "dw-twist"):
        drawn = cells.positions[method][1]
        assert drawn.shape == (asset.vertex_count, 3)
        # the Hand's box sits on the hand in the cell, not where it was at rest
        np.testing.assert_allclose(drawn[BOX_VERTICES:2 * BOX_VERTICES], expected_rigid(g, HAND, 1, 0), atol=2e-6)
    faces = all_faces(plan)
    offsets = asset.vertex_offsets()
    assert len(faces) == 4 * 12 + len(asset.primitives[-1].faces)
    for k in range(4):  # each box's 12 triangles index its own 8 vertices
        np.testing.assert_array_equal(np.unique(faces[12 * k:12 * (k + 1)]), offsets[k] + np.arange(BOX_VERTICES))
    rest = np.concatenate(plan.rest).astype(np.float64)
    for kind in ("curvature", "weights"):
        values = heat_values(kind, plan, cells.positions["dw-twist"][1], rest)
        assert values.shape == (asset.vertex_count,) and np.all(values[:rigid] == 0)
    assert np.any(heat_values("curvature", plan, rest, rest)[rigid:] != 0)  # the body's own K
    drawn = compare(robot_file[0], "twist180", ["lbs", "dw-twist"], "0,180", tmp_path / "robot.png", size=64, fps=FPS,
                    joints=["Lower"], heatmap="curvature")
    assert (tmp_path / "robot.png").is_file() and drawn["frames"] == [0, last]


@pytest.mark.parametrize("clip", ["twist180", "bend90-twist180"])
def test_rigid_meshes_below_nested_twist_joints_follow_their_node(robot_file, clip):
    """Upper and Lower both twist (one below the other): Hand and Prop lie below both, Head below
    Upper only; each box still moves by its node's global matrix (the pose's, which
    test_threejs_reference checks against three.js) under every method."""
    from dwskin.plan import plan_clip
    from dwskin.deform import morphed, skin_chunk

    asset = load_asset(robot_file[0])
    plan = plan_clip(asset, clip, fps=FPS, joints=["Upper", "Lower"])
    assert [tj.name for tj in plan.rig.twist_joints] == ["Upper", "Lower"]
    world = plan.pose.world
    for method in METHODS:
        chunk = skin_chunk(plan.rig, plan.pose, plan.motion, method, slice(0, len(plan.times)), with_normals=False)
        for i, (node, _) in enumerate(DRAWN[:4]):
            rest, _ = morphed(asset.primitives[i], plan.pose.morph_weights[i])
            want = np.einsum("fij,fnj->fni", world[:, node, :3, :3], rest) + world[:, node, None, :3, 3]
            np.testing.assert_allclose(chunk[i][0], want, atol=2e-6, err_msg=f"{method} node {node}")


def test_an_unskinned_mesh_counts_against_the_memory_limit(tmp_path, monkeypatch):
    from dwskin.errors import LimitError

    b = robot()
    # the Prop's box declares 2^24 positions (zeros without a bufferView): 200 MB from a few bytes
    b.gltf["meshes"][3]["primitives"][0]["attributes"]["POSITION"] = b.add_accessor(None, FLOAT, type="VEC3",
                                                                                     count=2 ** 24)
    path = b.save(tmp_path, "huge")
    monkeypatch.setenv("DWSKIN_MAX_MEMORY", "64MiB")
    with pytest.raises(LimitError, match="mesh 3 primitive 0"):
        load_asset(path)
