"""`dwskin compare`: the collapse measured from pixels, determinism, and the written sheet."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dwskin.plan import plan_clip
from dwskin.compare import all_faces, cell_collapse, choose_frames, compare, skin_selected
from dwskin.errors import OptionError
from dwskin.gltf import load_asset
from dwskin.render import frame_camera, render
from tests.silhouette import silhouette_width_along

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"


def elbow_width(alpha: np.ndarray, camera, size: int, elbow: np.ndarray, axis: np.ndarray) -> float:
    """Covered length in pixels of the line through the projected elbow, across the projected bone."""
    a, b = camera.project(np.stack([elbow, elbow + axis * 0.1]), (size, size))
    along = (b - a) / np.linalg.norm(b - a)
    across = np.array([-along[1], along[0]])
    return silhouette_width_along(alpha, a - across * size / 2, a + across * size / 2)


def test_silhouette_at_the_elbow_shows_the_collapse():
    size = 256
    plan = plan_clip(load_asset(ARM), "twist180", fps=10)
    last = len(plan.times) - 1
    cells = skin_selected(plan, ["lbs", "dw-twist"], [0, last])
    faces = all_faces(plan)
    rest = cells.positions["lbs"][0]
    camera = frame_camera(rest, view="front")  # eye on +Z: the arm lies across the image
    elbow, axis = np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    widths = {}
    for method in ("lbs", "dw-twist"):
        for j, k in enumerate((0, last)):
            _, alpha = render(cells.positions[method][j], faces, camera, size=(size, size),
                              normals=cells.normals[method][j], return_alpha=True)
            widths[method, k] = elbow_width(alpha, camera, size, elbow, axis)
    rest_width = widths["lbs", 0]
    assert rest_width > 10  # the tube is clearly visible at rest
    assert widths["dw-twist", 0] == pytest.approx(rest_width, abs=0.5)
    assert widths["dw-twist", last] >= 0.8 * rest_width
    assert widths["lbs", last] < 0.3 * rest_width


def test_frames_by_angle_index_and_last():
    plan = plan_clip(load_asset(ARM), "twist180", fps=30)
    assert choose_frames("90,150,180", plan) == [30, 50, 60]
    assert choose_frames("f12,last,first", plan) == [12, 60, 0]
    assert choose_frames(None, plan) == [0, 30, 50, 60]
    with pytest.raises(OptionError, match="frames 0 to 60"):
        choose_frames("f61", plan)
    bend = plan_clip(load_asset(ARM), "bend90", fps=30)
    assert choose_frames("3,last", bend) == [3, 60]


def test_compare_writes_a_deterministic_sheet(tmp_path):
    import OpenImageIO as oiio

    a, b = tmp_path / "a.png", tmp_path / "b.png"
    ra = compare(ARM, "twist180", ["lbs", "dw-twist"], "0,180", a, size=96)
    compare(ARM, "twist180", ["lbs", "dw-twist"], "0,180", b, size=96)
    pa = oiio.ImageInput.open(str(a)).read_image()
    pb = oiio.ImageInput.open(str(b)).read_image()
    assert pa.shape == (ra["size"][1], ra["size"][0], 3)
    np.testing.assert_array_equal(pa, pb)
    assert ra["collapse"]["lbs"][1] < 0.1 and ra["collapse"]["dw-twist"][1] > 0.95


#: viridis at 0, ½ and 1 (its published sRGB stops #440154, #21918C, #FDE725)
VIRIDIS = {0.0: (68, 1, 84), 0.5: (33, 145, 140), 1.0: (253, 231, 37)}


def test_weights_heatmap_colours_each_vertex_by_its_weight_change(tmp_path, monkeypatch):
    # --heatmap weights: every vertex drawn in viridis of ½ Σ_j |w_rot(j) − w(j)| (computed
    # here on dense (n, J) weights), scaled from 0 to the largest change; into an EXR
    import dwskin.render

    drawn = []
    real = dwskin.render.render

    def spy(positions, faces, camera, **kw):
        drawn.append(kw["colors"])
        return real(positions, faces, camera, **kw)

    monkeypatch.setattr(dwskin.render, "render", spy)
    out = compare(ARM, "twist180", ["dw"], "0,180", tmp_path / "h.exr", size=64, heatmap="weights")
    assert Path(out["output"]).is_file() and out["heatmap"] == "weights"
    pr = plan_clip(load_asset(ARM), "twist180", fps=10).rig.primitives[0]
    n, rows = pr.prim.vertex_count, np.arange(pr.prim.vertex_count)[:, None]
    dense = [np.zeros((n, pr.n_joints)) for _ in range(2)]
    np.add.at(dense[0], (np.broadcast_to(rows, pr.prim.joints.shape), pr.prim.joints), pr.prim.weights)
    np.add.at(dense[1], (np.broadcast_to(rows, pr.rot_joints.shape), pr.rot_joints), pr.rot_weights)
    change = 0.5 * np.abs(dense[1] - dense[0]).sum(axis=1)
    assert change.max() > 0.1 and (change == 0).any()  # the arm has kept and changed weights
    assert len(drawn) == 2  # one cell per frame, both coloured the same (the weights do not move)
    for colors in drawn:
        srgb = colors * 255
        np.testing.assert_allclose(srgb[change == 0], np.broadcast_to(VIRIDIS[0.0], srgb[change == 0].shape), atol=1)
        np.testing.assert_allclose(srgb[np.argmax(change)], VIRIDIS[1.0], atol=1)
        half = np.argmin(np.abs(change - 0.5 * change.max()))
        if abs(change[half] - 0.5 * change.max()) < 0.01 * change.max():
            np.testing.assert_allclose(srgb[half], VIRIDIS[0.5], atol=3)
        order = np.argsort(change, kind="stable")  # viridis' green rises all the way from 0 to 1
        assert np.all(np.diff(srgb[order, 1]) >= -1e-9)


def test_unwritable_extension_is_refused_before_work(tmp_path):
    with pytest.raises(OptionError, match="xyz"):
        compare(ARM, "twist180", ["lbs"], None, tmp_path / "out.xyz")
    assert list(tmp_path.iterdir()) == []


def test_a_cell_collapse_that_is_not_a_number_is_none():
    plan = plan_clip(load_asset(ARM), "twist180", fps=10)
    joint = 0  # the first twist joint of the plan
    rest = plan.asset.primitives[0].positions
    assert cell_collapse(plan, rest, 0, joint) == pytest.approx(1.0)
    assert cell_collapse(plan, np.full_like(rest, np.nan), 0, joint) is None
    assert cell_collapse(plan, rest, 0, None) is None


def test_images_are_byte_identical_a_second_apart(tmp_path):
    # the EXR and TIFF writers stamp the time of writing (to the second) unless given a date
    import time

    from dwskin.sheet import write_image

    image = (np.arange(24 * 32 * 3) % 251).astype(np.uint8).reshape(24, 32, 3)
    exts = (".exr", ".tif", ".png")
    for ext in exts:
        write_image(tmp_path / f"a{ext}", image)
    time.sleep(1.05)
    for ext in exts:
        write_image(tmp_path / f"b{ext}", image)
        assert (tmp_path / f"a{ext}").read_bytes() == (tmp_path / f"b{ext}").read_bytes(), ext
