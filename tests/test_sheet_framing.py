"""The comparison sheet on characters: its front, the whole limb in every cell, cells the shape
of their content, and captions that say only what applies.

The fixture is a small Mixamo-style humanoid in centimetres (hips, spine, shoulders, arms of
tube meshes) built with tests/gltf_builder.py, facing +Z or −Z; its truth (where it faces,
where its joints are, which vertices are the marker on the front of the right upper arm) comes
from its construction, not from dwskin.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dwskin.plan import plan_clip
from dwskin.compare import (COLLAPSE_NOTE, MIN_TWIST_DEG, all_faces, compare, frame_cells, limb_vertices,
                            skin_selected)
from dwskin.framing import FOCUS_MARGIN, MAX_TILE_ASPECT, character_front, side_of
from dwskin.gltf import load_asset
from dwskin.render import camera_basis, content_aspect, fit_camera, render, tile_size
from dwskin.sheet import SheetLayout, compose_sheet, degrees_label
from tests.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_INT, UNSIGNED_SHORT, GltfBuilder

RING = 24  # vertices around a tube
PREFIX = "mixamorig:"


def tube(a, b, radius: float, rings: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An open tube from ``a`` to ``b``: positions (rings·RING, 3), faces, and t (rings·RING,)
    in [0, 1] along it."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = (b - a) / np.linalg.norm(b - a)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    t = np.repeat(np.linspace(0.0, 1.0, rings), RING)
    phi = np.tile(np.linspace(0.0, 2 * np.pi, RING, endpoint=False), rings)
    pos = a + t[:, None] * (b - a) + radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    i, j = np.meshgrid(np.arange(rings - 1), np.arange(RING), indexing="ij")
    v0, v1 = i * RING + j, i * RING + (j + 1) % RING
    v2, v3 = v0 + RING, v1 + RING
    faces = np.concatenate([np.stack([v0, v1, v2], -1).reshape(-1, 3), np.stack([v1, v3, v2], -1).reshape(-1, 3)])
    return pos, faces, t


def box(centre, half: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed axis-aligned cube: 8 corners and 12 triangles."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return np.asarray(centre, float) + half * corners, faces


def humanoid(facing: int = 1, forearm: float = 26.0, radius: float = 5.0, animation_twist_deg: float | None = None):
    """A T-posed humanoid, centimetres, +Y up, facing ``facing``·Z.

    Built facing +Z (its left arm along +X, its right arm along −X, glTF's convention) and
    turned 180° about Y for ``facing = −1``. Nodes carry translations only, so a joint's world
    position is the sum down its chain and its inverse bind matrix the opposite translation.
    Meshes (one skinned primitive, two influences per vertex): a torso tube from the hips to
    the neck on Hips/Spine, each arm a tube from the shoulder joint ``Arm`` to ``Hand`` with
    the weight on ``ForeArm`` rising by a smoothstep over ±15% of the forearm around the
    elbow, a hand (an 8 cm cube 2 to 10 cm past the ``Hand`` joint, on it) and a 1.5 cm cube
    on the front of the right upper arm (the marker), on ``RightArm``.
    ``animation_twist_deg``: an animation "Idle" holding the right forearm turned that much
    about its bone (a static pose).

    Returns the builder and the truth: ``joints`` {name: world (3,)}, ``front`` (3,),
    ``marker`` (vertex indices of the cube), ``hand`` (the right hand's vertex indices),
    ``names`` in node order.
    """
    turn = np.diag([float(facing), 1.0, float(facing)])  # 180° about Y, or the identity
    upper = 28.0
    layout = [  # (name, parent, world position facing +Z)
        ("Hips", None, (0.0, 100.0, 0.0)),
        ("Spine", "Hips", (0.0, 120.0, 0.0)),
        ("RightShoulder", "Spine", (-8.0, 140.0, 0.0)),
        ("RightArm", "RightShoulder", (-18.0, 140.0, 0.0)),
        ("RightForeArm", "RightArm", (-18.0 - upper, 140.0, 0.0)),
        ("RightHand", "RightForeArm", (-18.0 - upper - forearm, 140.0, 0.0)),
        ("LeftShoulder", "Spine", (8.0, 140.0, 0.0)),
        ("LeftArm", "LeftShoulder", (18.0, 140.0, 0.0)),
        ("LeftForeArm", "LeftArm", (18.0 + upper, 140.0, 0.0)),
        ("LeftHand", "LeftForeArm", (18.0 + upper + forearm, 140.0, 0.0)),
    ]
    names = [n for n, _, _ in layout]
    world = {n: turn @ np.array(p) for n, _, p in layout}
    index = {n: i for i, n in enumerate(names)}

    parts_pos, parts_faces, parts_joints, parts_weights = [], [], [], []

    def add(pos, faces, j0, j1, w1):
        offset = sum(len(p) for p in parts_pos)
        parts_pos.append(pos @ turn.T)
        parts_faces.append(faces + offset)
        joints = np.zeros((len(pos), 4), dtype=np.int64)
        joints[:, 0], joints[:, 1] = index[j0], index[j1]
        weights = np.zeros((len(pos), 4))
        weights[:, 0], weights[:, 1] = 1.0 - w1, w1
        parts_joints.append(joints)
        parts_weights.append(weights)
        return np.arange(offset, offset + len(pos))

    # built facing +Z, then turned: positions below are before the turn
    pos, faces, t = tube((0.0, 95.0, 0.0), (0.0, 145.0, 0.0), 10.0, 11)
    add(pos, faces, "Hips", "Spine", np.clip((t - 0.2) / 0.3, 0.0, 1.0))
    marker = hand = None
    for side, sign in (("Right", -1.0), ("Left", 1.0)):
        start, elbow = 18.0 * sign, (18.0 + upper) * sign
        end = (18.0 + upper + forearm) * sign
        pos, faces, t = tube((start, 140.0, 0.0), (end, 140.0, 0.0), radius, 61)
        x = np.abs(pos[:, 0]) - abs(elbow)
        s = np.clip((x + 0.15 * forearm) / (0.3 * forearm), 0.0, 1.0)
        add(pos, faces, f"{side}Arm", f"{side}ForeArm", s * s * (3 - 2 * s))
        cube, cube_faces = box((end + 6.0 * sign, 140.0, 0.0), 4.0)
        palm = add(cube, cube_faces, f"{side}Hand", f"{side}Hand", np.zeros(8))
        hand = palm if side == "Right" else hand
        if side == "Right":
            cube, cube_faces = box((start + 0.6 * (elbow - start), 140.0, radius + 1.6), 1.5)
            marker = add(cube, cube_faces, "RightArm", "RightArm", np.zeros(8))
    positions = np.concatenate(parts_pos)
    faces = np.concatenate(parts_faces)
    joints = np.concatenate(parts_joints)
    weights = np.concatenate(parts_weights)

    b = GltfBuilder()
    attrs = {"POSITION": b.add_accessor(positions, FLOAT, min_max=True, target=ARRAY_BUFFER),
             "JOINTS_0": b.add_accessor(joints, UNSIGNED_SHORT, target=ARRAY_BUFFER),
             "WEIGHTS_0": b.add_accessor(weights.astype(np.float32), FLOAT, target=ARRAY_BUFFER)}
    indices = b.add_accessor(faces.reshape(-1), UNSIGNED_INT, target=ELEMENT_ARRAY_BUFFER)
    b.add("meshes", {"primitives": [{"attributes": attrs, "indices": indices}]})
    for name, parent, _ in layout:
        local = world[name] - (world[parent] if parent else 0.0)
        node = {"name": PREFIX + name, "translation": [float(v) for v in local]}
        kids = [index[n] for n, p, _ in layout if p == name]
        if kids:
            node["children"] = kids
        b.add("nodes", node)
    mesh_node = b.add("nodes", {"name": "Body", "mesh": 0, "skin": 0})
    inverse_bind = np.stack([np.eye(4) for _ in names])
    inverse_bind[:, :3, 3] = -np.array([world[n] for n in names])
    b.add("skins", {"joints": list(range(len(names))), "inverseBindMatrices": b.add_accessor(inverse_bind, FLOAT)})
    b.gltf["scenes"] = [{"nodes": [0, mesh_node]}]
    b.gltf["scene"] = 0
    if animation_twist_deg is not None:
        # the forearm's bone runs along its world ∓X (its local X: no node rotations)
        axis = turn @ np.array([-1.0, 0.0, 0.0])
        half = np.radians(animation_twist_deg) / 2
        q = np.r_[axis * np.sin(half), np.cos(half)]
        b.add_animation([{"node": index["RightForeArm"], "path": "rotation", "times": [0.0, 1.0],
                          "values": np.stack([q, q])}], name="Idle")
    truth = {"joints": world, "front": turn @ np.array([0.0, 0.0, 1.0]), "marker": marker, "hand": hand,
             "names": [PREFIX + n for n in names]}
    return b, truth


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    folder = tmp_path_factory.mktemp("figures")
    out = {}
    for facing in (1, -1):
        b, truth = humanoid(facing)
        out[facing] = (b.save(folder, f"facing{facing:+d}"), truth)
    b, truth = humanoid(1, forearm=90.0)
    out["long"] = (b.save(folder, "long-forearm"), truth)
    b, truth = humanoid(-1, animation_twist_deg=-0.2)
    out["idle"] = (b.save(folder, "idle"), truth)
    return out


def w_h(shot) -> float:
    return shot.size[0] / shot.size[1]


def _camera_for(path, clip="twist180", joints=None, view="front", size=160, frames=(0, 20)):
    plan = plan_clip(load_asset(path), clip, fps=10, joints=joints)
    cells = skin_selected(plan, ["lbs", "dw-twist"], list(frames))
    return plan, cells, frame_cells(plan, cells, list(frames), view, size)


# ---------------------------------------------------------------- the character's front
@pytest.mark.parametrize("facing", [1, -1])
def test_front_view_looks_at_the_front_the_character_faces(figures, facing):
    path, truth = figures[facing]
    plan, cells, shot = _camera_for(path)
    assert plan.rig.twist_joints[0].name == PREFIX + "RightForeArm"
    np.testing.assert_allclose(shot.front, truth["front"], atol=1e-9)
    assert shot.front_from == "joint names"
    cam = shot.camera
    to_eye = (cam.eye - cam.target) / np.linalg.norm(cam.eye - cam.target)
    np.testing.assert_allclose(to_eye, truth["front"], atol=1e-9)
    # the marker on the front of the upper arm is seen, not hidden behind the arm's tube
    colours = np.full((len(cells.positions["lbs"][0]), 3), 0.7)
    colours[truth["marker"]] = (1.0, 0.0, 0.0)
    image = render(cells.positions["lbs"][0], all_faces(plan), cam, size=shot.size, colors=colours, msaa=0)
    red = (image[:, :, 0] > 150) & (image[:, :, 1] < 60) & (image[:, :, 2] < 60)
    assert red.sum() >= 4
    # and from the back (the view the old fixed +Z gave the −Z figure) the arm hides it
    rest = cells.positions["lbs"][0]
    back = fit_camera(rest[plan.limbs[0].slabs.vertices], -truth["front"], (0, 1, 0), w_h(shot), all_points=rest)
    back_image = render(rest, all_faces(plan), back, size=shot.size, colors=colours, msaa=0)
    assert not ((back_image[:, :, 0] > 150) & (back_image[:, :, 1] < 60)).any()


def test_front_from_left_and_right_joint_names():
    left, right = np.array([10.0, 0.0, 0.0]), np.array([-10.0, 0.0, 0.0])
    np.testing.assert_allclose(character_front(["LeftArm", "RightArm", "Hips"], [left, right, [0, 0, 0]]),
                               [0.0, 0.0, 1.0])
    # a character turned to face +X has its left on −Z: X = (−Z) × Y
    np.testing.assert_allclose(character_front(["arm.L", "arm.R"], [[0, 0, -5.0], [0, 0, 5.0]]), [1.0, 0.0, 0.0])
    assert character_front(["UpperArm", "ForeArm"], [left, right]) is None  # no side in the names
    assert character_front(["LeftArm", "RightArm"], [[0, 1.0, 0], [0, -1.0, 0]]) is None  # apart along up only
    assert character_front(["LeftArm", "RightArm"], np.full((2, 3), np.nan)) is None  # a frame that is not finite
    cases = {"mixamorig:LeftForeArm": 1, "b_RightForeArm_07": -1, "leg_joint_L_2": 1, "calf_r": -1,
             "Bip01 L Forearm": 1, "LArm": 1, "Leg": 0, "LOWERARM": 0, "ROOT": 0, "b_Root_00": 0, "Hips": 0}
    assert {n: side_of(n) for n in cases} == cases


def test_camera_basis_front_and_limb_side():
    d, u = camera_basis("front", front=(0.0, 0.0, -1.0))
    np.testing.assert_allclose(d, [0, 0, -1])
    np.testing.assert_allclose(u, [0, 1, 0])
    # a side view looks from the character's left (up × front), or from the side asked for
    np.testing.assert_allclose(camera_basis("side", front=(0.0, 0.0, -1.0))[0], [-1, 0, 0])
    np.testing.assert_allclose(camera_basis("side", front=(0.0, 0.0, -1.0), side=(3.0, 0, 0))[0], [1, 0, 0])
    # a front along up says nothing: glTF's +Z
    np.testing.assert_allclose(camera_basis("front", front=(0.0, 2.0, 0.0))[0], [0, 0, 1])


# ---------------------------------------------------------------- the whole limb in the cell
def test_a_long_forearm_projects_inside_the_cell_with_the_margin(figures):
    path, truth = figures["long"]
    frames = (0, 10, 20)
    plan, cells, shot = _camera_for(path, frames=frames)
    w, h = shot.size
    limb = plan.limbs[0]
    # the parent bone and the child bone: RightArm, RightForeArm, RightHand in every frame shown
    np.testing.assert_allclose(limb.chain[0], [truth["joints"][n] for n in ("RightArm", "RightForeArm", "RightHand")],
                               atol=1e-4)
    region = np.concatenate([pr.regions[:, 0] for pr in plan.rig.primitives])
    pts = [limb.chain[list(frames)].reshape(-1, 3)]
    pts += [p[region] for rows in cells.positions.values() for p in rows]
    pts += [p[limb.slabs.vertices] for rows in cells.positions.values() for p in rows]
    px = shot.camera.project(np.concatenate(pts), (w, h))
    ndc = np.c_[2 * px[:, 0] / w - 1, 1 - 2 * px[:, 1] / h]
    limit = 1.0 / FOCUS_MARGIN
    assert np.abs(ndc).max() <= limit + 1e-9
    # as large as the margin allows, and centred along the arm
    assert np.abs(ndc[:, 0]).max() == pytest.approx(limit, abs=1e-6)
    assert ndc[:, 0].max() == pytest.approx(-ndc[:, 0].min(), abs=1e-6)
    # the hand past the forearm's end (90 cm out) is in the cell too, inside the margin
    hand = np.concatenate([p[truth["hand"]] for rows in cells.positions.values() for p in rows])
    hand_px = shot.camera.project(hand, (w, h))
    assert np.abs(2 * hand_px[:, 0] / w - 1).max() <= limit + 1e-9
    assert np.abs(1 - 2 * hand_px[:, 1] / h).max() <= limit + 1e-9


# ---------------------------------------------------------------- the cell's aspect
def test_cell_aspect_follows_the_content_with_even_borders(figures):
    path, truth = figures[1]
    size = 240
    plan, cells, shot = _camera_for(path, size=size, frames=(0,))
    w, h = shot.size
    # the arm lies across a front view: a wide cell, its long side the thumbnail size
    assert w == size and h < size / 2
    # the right arm alone (its tube from x = −18 to −72 cm, radius 5, the marker, the hand)
    arm = limb_vertices(plan, 0)
    assert arm[truth["hand"]].all() and arm[truth["marker"]].all()
    faces = all_faces(plan)
    faces = faces[arm[faces].all(axis=1)]
    _, alpha = render(cells.positions["lbs"][0], faces, shot.camera, size=(w, h), return_alpha=True)
    ys, xs = np.nonzero(alpha > 0.5)
    # fills the cell with the same blank border on every side, (1 − 1/margin)·w/2
    left, right = xs.min(), w - 1 - xs.max()
    top, bottom = ys.min(), h - 1 - ys.max()
    expected = (1 - 1 / FOCUS_MARGIN) * w / 2
    for border in (left, right, top, bottom):
        assert abs(border - expected) <= 2.0, (left, right, top, bottom, expected)
    # a standing limb gives a tall cell, a point cloud wider than 4:1 a clamped one
    d, u = camera_basis("front")
    column = np.array([[0, 0, 0], [2.0, 0, 0], [0, 10, 0], [2.0, 10, 0]], float)
    a = content_aspect(column, d, u, 1.1)
    np.testing.assert_allclose(a, (2.0 + 1.0) / (10 + 1.0))  # each side padded by 0.1 · 10
    assert tile_size(300, a, MAX_TILE_ASPECT) == (82, 300)
    assert tile_size(300, 0.05, MAX_TILE_ASPECT) == (75, 300)
    assert tile_size(300, 50.0, MAX_TILE_ASPECT) == (300, 75)


def test_fit_camera_is_tight_and_centred_in_both_axes():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(200, 3)) * [4.0, 1.0, 2.0] + [10.0, -3.0, 5.0]
    for aspect in (0.5, 1.0, 3.0):
        d, u = camera_basis("three-quarter")
        cam = fit_camera(pts, d, u, aspect, margin=1.2)
        w, h = int(200 * aspect), 200
        px = cam.project(pts, (w, h))
        ndc = np.c_[2 * px[:, 0] / w - 1, 1 - 2 * px[:, 1] / h]
        assert np.abs(ndc).max() == pytest.approx(1 / 1.2, abs=1e-9)  # tight on one axis
        np.testing.assert_allclose(ndc.max(axis=0), -ndc.min(axis=0), atol=1e-9)  # centred on both
        depth = (pts - cam.eye) @ (cam.target - cam.eye) / np.linalg.norm(cam.target - cam.eye)
        assert cam.near < depth.min() and cam.far > depth.max()


# ---------------------------------------------------------------- captions
def test_degrees_label_never_reads_minus_zero():
    assert [degrees_label(v) for v in (-0.0, 0.0, -0.2, -0.49, -0.5, 0.4)] == ["0°"] * 6
    assert degrees_label(-0.6) == "-1°" and degrees_label(150.0) == "150°" and degrees_label(-179.6) == "-180°"
    assert degrees_label(-0.04, 1) == "0.0°" and degrees_label(-0.06, 1) == "-0.1°"
    assert degrees_label(float("nan")) == "-"


def test_collapse_captions_only_where_the_joint_twists(figures, tmp_path):
    path, truth = figures[-1]
    report = compare(path, "twist180", ["lbs", "dw-twist"], "0,5,90,180", tmp_path / "s.png", size=96)
    # the report says where the camera stands: in front of the −Z-facing figure
    eye, target = np.array(report["camera"]["eye"]), np.array(report["camera"]["target"])
    np.testing.assert_allclose((eye - target) / np.linalg.norm(eye - target), truth["front"], atol=1e-9)
    assert report["front"] == pytest.approx(list(truth["front"])) and report["cell_size"][0] == 96
    angles = [90.0 * t for t in report["times"]]  # twist180 turns 0° to 180° in 2 s
    assert angles[1] < MIN_TWIST_DEG and angles[2] == pytest.approx(90.0)
    assert report["note"] == COLLAPSE_NOTE and "radius" in COLLAPSE_NOTE and "rest" in COLLAPSE_NOTE
    for method in ("lbs", "dw-twist"):
        for (first, second), angle, value in zip(report["captions"][method], angles, report["collapse"][method]):
            assert first.endswith(degrees_label(angle))
            if angle < MIN_TWIST_DEG:
                assert second == ""
            else:
                assert second == f"collapse {value:.2f}"
    # LBS at 180°: the region's thinnest slab keeps about nothing of its radius
    assert report["collapse"]["lbs"][3] < 0.1


def test_a_static_pose_and_a_spine_joint_get_no_collapse(figures, tmp_path):
    path, _ = figures["idle"]
    # a pose held still, the forearm turned −0.2°: "0° twist", no collapse number
    idle = compare(path, "Idle", ["lbs"], "first,last", tmp_path / "idle.png", size=96)
    assert [c[0] for c in idle["captions"]["lbs"]] == ["frame 0  0° twist", f"frame {idle['frames'][1]}  0° twist"]
    assert all(c[1] == "" for c in idle["captions"]["lbs"])
    assert "twists less than" in idle["note"]
    # the spine twisted by --joint is not a limb's twist joint: nothing to measure there
    spine = compare(path, "twist180", ["lbs"], "0,180", tmp_path / "spine.png", size=96,
                    joints=[PREFIX + "Spine"])
    assert all(c[1] == "" for c in spine["captions"]["lbs"])
    assert "not a limb's twist joint" in spine["note"]


# ---------------------------------------------------------------- the grid
def test_narrow_tiles_get_columns_their_captions_fit_and_a_note_wraps():
    lay = SheetLayout(row_label_width=40)
    tiles = [[np.zeros((120, 20, 3), np.uint8) for _ in range(3)]]
    labels = [["frame 30  150°\ncollapse 0.26"] * 3]
    plain = compose_sheet(tiles, ["lbs"], None, layout=lay)
    assert plain.shape[1] == 2 * 16 + 40 + 3 * 20 + 2 * 8  # no captions: tile-wide columns
    sheet = compose_sheet(tiles, ["lbs"], labels, layout=lay)
    slot = (sheet.shape[1] - 2 * 16 - 40 - 2 * 8) / 3
    assert slot > 60  # wide enough for "frame 30  150°" at 11 px
    # each tile centred in its column: the black tile's columns
    dark = np.flatnonzero((sheet[16 + 60] < 30).all(axis=1))
    centres = [dark[(dark >= 56 + k * (slot + 8)) & (dark < 56 + (k + 1) * (slot + 8))].mean() for k in range(3)]
    np.testing.assert_allclose(centres, [56 + k * (slot + 8) + slot / 2 - 0.5 for k in range(3)], atol=1.0)
    one = compose_sheet(tiles, ["lbs"], labels, title="t", layout=lay, note="a short note")
    two = compose_sheet(tiles, ["lbs"], labels, title="t", layout=lay, note=COLLAPSE_NOTE)
    assert one.shape[0] - sheet.shape[0] == lay.title_height("t", 1) == 35 + 17 + 4
    assert two.shape[0] - one.shape[0] == lay.line_height(lay.note_size)


def test_a_bend_clip_is_captioned_by_its_bend_and_shows_no_collapse(figures, tmp_path):
    path, _ = figures[1]
    report = compare(path, "bend90", ["lbs"], "first,last", tmp_path / "bend.png", size=96)
    last = report["frames"][1]
    assert report["captions"]["lbs"] == [["frame 0  0° bend", ""], [f"frame {last}  90° bend", ""]]


def test_the_text_summary_shows_the_collapse_the_sheet_shows(tmp_path):
    from click.testing import CliRunner

    from dwskin.cli.main import cli

    arm = Path(__file__).resolve().parents[1] / "samples" / "arm.glb"
    out = CliRunner().invoke(cli, ["compare", str(arm), "--clip", "bend90", "--methods", "lbs",
                                   "--size", "64", "-o", str(tmp_path / "b.png")])
    assert out.exit_code == 0, out.output
    # a bend: the sheet shows no collapse, and neither does the summary (it says why)
    assert "collapse at frames [0, 20, 40, 60]: -, -, -, -" in out.stderr
    assert "twists less than 10°" in out.stderr
    out = CliRunner().invoke(cli, ["compare", str(arm), "--clip", "twist180", "--methods", "lbs",
                                   "--size", "64", "-o", str(tmp_path / "t.png")])
    assert "collapse at frames [0, 30, 50, 60]: -, 0.71, 0.26, 0.00" in out.stderr, out.stderr
