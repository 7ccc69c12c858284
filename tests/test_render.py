"""Offscreen rendering (dwskin.render) and comparison sheets (dwskin.sheet).

Truths used: the projected radius of a sphere / half-width of a cylinder under a pinhole
camera (tan(asin(r/D)) / tan(fov/2) · H/2), the shading formula with the documented light
constants, hand-built masks, the layout formula in compose_sheet's docstring, and
matplotlib's published viridis values.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from dwskin import render as rd
from dwskin import sheet as sh
from dwskin.errors import OutputError, RenderError
from tests.silhouette import silhouette_width, silhouette_width_along

oiio = pytest.importorskip("OpenImageIO")


# ---------------------------------------------------------------- meshes built here
def uv_sphere(radius=1.0, centre=(0.0, 0.0, 0.0), n_lat=48, n_lon=96):
    """Closed UV sphere: (n, 3) positions, (m, 3) faces, exact radial normals."""
    theta = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]
    phi = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(tt) * np.cos(pp), np.cos(tt), np.sin(tt) * np.sin(pp)], -1).reshape(-1, 3)
    unit = np.vstack([[0.0, 1.0, 0.0], ring, [0.0, -1.0, 0.0]])
    faces = []
    top, bottom = 0, len(unit) - 1
    idx = 1 + np.arange(len(theta) * n_lon).reshape(len(theta), n_lon)
    nxt = np.roll(idx, -1, axis=1)
    faces.append(np.stack([np.full(n_lon, top), nxt[0], idx[0]], -1))
    for i in range(len(theta) - 1):
        a, b, c, d = idx[i], nxt[i], nxt[i + 1], idx[i + 1]
        faces.append(np.stack([a, b, c], -1))
        faces.append(np.stack([a, c, d], -1))
    faces.append(np.stack([np.full(n_lon, bottom), idx[-1], nxt[-1]], -1))
    return radius * unit + np.asarray(centre), np.concatenate(faces), unit


def tube(radius_of_y, length=2.0, n_around=96, n_along=121):
    """Open tube along +Y, y in [−L/2, L/2], with radius ``radius_of_y(y)``."""
    y = np.linspace(-length / 2, length / 2, n_along)
    a = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    yy, aa = np.meshgrid(y, a, indexing="ij")
    r = radius_of_y(yy)
    pos = np.stack([r * np.cos(aa), yy, r * np.sin(aa)], -1).reshape(-1, 3)
    idx = np.arange(n_along * n_around).reshape(n_along, n_around)
    nxt = np.roll(idx, -1, axis=1)
    a0, b0, c0, d0 = idx[:-1], nxt[:-1], nxt[1:], idx[1:]
    faces = np.concatenate([np.stack([a0, b0, c0], -1).reshape(-1, 3), np.stack([a0, c0, d0], -1).reshape(-1, 3)])
    return pos, faces


def projected_half_width_px(r, dist, fov_y_deg, height):
    """Pinhole image of a sphere (or a cylinder seen across): ``tan(asin(r/D)) / tan(fov/2) · H/2``."""
    return np.tan(np.arcsin(r / dist)) / np.tan(np.radians(fov_y_deg) / 2.0) * height / 2.0


def alpha_centroid(alpha):
    """(x, y) in continuous pixel coordinates (pixel centres at +0.5)."""
    ys, xs = np.mgrid[0 : alpha.shape[0], 0 : alpha.shape[1]]
    total = alpha.sum()
    return np.array([(alpha * (xs + 0.5)).sum() / total, (alpha * (ys + 0.5)).sum() / total])


# ---------------------------------------------------------------- render
def test_render_is_deterministic_and_shaped():
    rng = np.random.default_rng(7)
    pos, faces, _ = uv_sphere(n_lat=24, n_lon=48)
    pos = pos + rng.normal(scale=0.02, size=pos.shape)
    cam = rd.frame_camera(pos, "three-quarter")
    a = rd.render(pos, faces, cam, size=(200, 120))
    b = rd.render(pos, faces, cam, size=(200, 120))
    assert a.shape == (120, 200, 3) and a.dtype == np.uint8
    assert a.tobytes() == b.tobytes()
    f = rd.render(pos, faces, cam, size=(200, 120), dtype=np.float32)
    assert f.dtype == np.float32 and 0.0 <= f.min() and f.max() <= 1.0
    np.testing.assert_allclose(f * 255.0, a, atol=1.01)


def test_sphere_front_fills_image_centred_with_analytic_radius():
    size = 256
    pos, faces, normals = uv_sphere(n_lat=96, n_lon=192)
    cam = rd.frame_camera(pos, "front", margin=1.15)
    np.testing.assert_allclose(cam.eye, [0.0, 0.0, cam.eye[2]], atol=1e-9)
    assert cam.eye[2] > 1.0
    image, alpha = rd.render(pos, faces, cam, size=(size, size), normals=normals, return_alpha=True)
    assert image.shape == (size, size, 3) and alpha.shape == (size, size)
    np.testing.assert_allclose(alpha_centroid(alpha), [size / 2, size / 2], atol=0.25)
    dist = np.linalg.norm(cam.eye - cam.target)
    expected = projected_half_width_px(1.0, dist, cam.fov_y, size)
    # frame_camera's contract: silhouette half-angle asin(sin(fov/2) / margin)
    half = np.radians(cam.fov_y) / 2
    np.testing.assert_allclose(expected, np.tan(np.arcsin(np.sin(half) / 1.15)) / np.tan(half) * size / 2)
    area_radius = np.sqrt(alpha.sum() / np.pi)
    np.testing.assert_allclose(area_radius, expected, atol=1.0)
    assert abs(silhouette_width(alpha, size // 2) - 2 * expected) <= 2.0
    # background stays the background colour
    assert (image[0, 0] == 255).all() and alpha[0, 0] == 0.0


def test_project_matches_rendered_position_and_orientation():
    size = 200
    pos, faces, _ = uv_sphere(radius=0.1, centre=(0.5, 0.4, 0.0), n_lat=24, n_lon=48)
    cam = rd.Camera(eye=(0.0, 0.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=40.0, near=0.5, far=10.0)
    _, alpha = rd.render(pos, faces, cam, size=(size, size), return_alpha=True)
    expect = cam.project([[0.5, 0.4, 0.0]], (size, size))[0]
    got = alpha_centroid(alpha)
    np.testing.assert_allclose(got, expect, atol=0.5)
    # +X is right and +Y is up in a front view: the sphere sits top right
    assert got[0] > size / 2 and got[1] < size / 2


def test_frame_camera_views_and_depth_range():
    pts = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    for view, direction in [("front", [0, 0, 1]), ("side", [1, 0, 0]), ("top", [0, 1, 0])]:
        cam = rd.frame_camera(pts, view)
        d = (cam.eye - cam.target) / np.linalg.norm(cam.eye - cam.target)
        np.testing.assert_allclose(d, direction, atol=1e-12)
    top = rd.frame_camera(pts, "top")
    # top view: image up is −Z, so +X still points right: s = f × up
    np.testing.assert_allclose(top.view_matrix()[0, :3], [1.0, 0.0, 0.0], atol=1e-12)
    tq = rd.frame_camera(pts, "three-quarter")
    d = tq.eye - tq.target
    assert d[0] > 0 and d[2] > 0 and d[1] > 0 and d[1] < d[0]
    far_pts = np.array([[0.0, 0.0, -30.0], [0.0, 0.0, 1.5]])
    cam = rd.frame_camera(pts, "front", all_points=far_pts)
    depth = (np.vstack([pts, far_pts]) - cam.eye) @ np.array([0.0, 0.0, -1.0])
    assert cam.near < depth.min() and cam.far > depth.max()


def test_vertex_normals_area_weighted_by_hand():
    # triangle A in the XY plane (area 1/2, normal +Z) and triangle B in the XZ plane
    # (area 2, winding gives normal +Y) share vertex 0
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 2], [2, 0, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 3, 4]])
    n = rd.vertex_normals(pos, faces)
    np.testing.assert_allclose(n[0], np.array([0.0, 4.0, 1.0]) / np.sqrt(17.0))
    np.testing.assert_allclose(n[1], [0, 0, 1])
    np.testing.assert_allclose(n[3], [0, 1, 0])
    sphere, sfaces, radial = uv_sphere(n_lat=24, n_lon=48)
    got = rd.vertex_normals(sphere, sfaces)
    # next to the poles the fan triangles and the quads differ in area, so weighting leans
    band = np.abs(radial[:, 1]) < 0.9
    np.testing.assert_allclose(got[band], radial[band], atol=0.01)
    np.testing.assert_allclose(got, radial, atol=0.03)


def test_tube_silhouette_width_is_projected_diameter():
    size, r, dist = 256, 0.3, 5.0
    pos, faces = tube(lambda y: np.full_like(y, r), length=6.0)
    cam = rd.Camera(eye=(0, 0, dist), target=(0, 0, 0), fov_y=30.0, near=1.0, far=20.0)
    _, alpha = rd.render(pos, faces, cam, size=(size, size), return_alpha=True)
    expected = 2 * projected_half_width_px(r, dist, 30.0, size)
    for row in (size // 4, size // 2, 3 * size // 4):
        assert abs(silhouette_width(alpha, row) - expected) <= 2.0
    p0, p1 = cam.project([[-2 * r, 0.0, 0.0], [2 * r, 0.0, 0.0]], (size, size))
    assert abs(silhouette_width_along(alpha, p0, p1) - expected) <= 1.5


def test_pinched_tube_shows_narrow_silhouette():
    size, r0, half_len = 256, 0.25, 1.0
    # the candy-wrapper profile: ring radius × |cos(θ/2)| with θ going 0 → 180° → 0 ... here
    # θ(y) = π (1 − |y| / L/2), so the middle collapses to the axis and the ends are intact
    pos, faces = tube(lambda y: r0 * np.abs(np.cos(np.pi * (1 - np.abs(y) / half_len) / 2)) + 1e-4,
                      length=2 * half_len)
    cam = rd.frame_camera(pos, "front", margin=1.1)
    _, alpha = rd.render(pos, faces, cam, size=(size, size), return_alpha=True)
    end_y, mid_y = 0.9 * half_len, 0.0
    ends = [cam.project([[-2 * r0, y, 0.0], [2 * r0, y, 0.0]], (size, size)) for y in (end_y, -end_y)]
    mid = cam.project([[-2 * r0, mid_y, 0.0], [2 * r0, mid_y, 0.0]], (size, size))
    end_w = np.mean([silhouette_width_along(alpha, *e) for e in ends])
    mid_w = silhouette_width_along(alpha, *mid)
    r_end = r0 * abs(np.cos(np.pi * 0.1 / 2))
    dist = np.linalg.norm(cam.eye - cam.target)
    assert abs(end_w - 2 * projected_half_width_px(r_end, dist, cam.fov_y, size)) <= 3.0
    assert mid_w < 0.3 * end_w
    mid_row = int(mid[0, 1])
    assert silhouette_width(alpha, mid_row) < 0.3 * end_w


def test_key_light_side_is_brighter():
    size = 256
    pos, faces, normals = uv_sphere(n_lat=64, n_lon=128)
    cam = rd.frame_camera(pos, "front")
    image = rd.render(pos, faces, cam, size=(size, size), normals=normals).astype(float)
    # front view: view axes are world axes, so the key's view-space direction is a normal
    key = rd.KEY_LIGHT_DIR
    mirror = np.array([-key[0], -key[1], key[2]])  # same angle to the eye, other side
    (kx, ky), (mx, my) = cam.project(np.vstack([key, mirror]), (size, size))
    lum_key = image[int(ky), int(kx)].mean()
    lum_mirror = image[int(my), int(mx)].mean()
    assert lum_key > lum_mirror + 40


def test_shading_formula_on_a_quad_facing_the_eye():
    size = 64
    pos = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    cam = rd.Camera(eye=(0, 0, 3), target=(0, 0, 0), fov_y=30.0, near=0.5, far=10.0)
    base = np.array([0.6, 0.5, 0.4])
    img = rd.render(pos, faces, cam, size=(size, size), base_color=base, dtype=np.float32)
    # at the image centre n = V = +Z: c = base (ambient + k·(L_z + w)/(1 + w) + f·max(F_z, 0)) + spec
    key, fill = rd.KEY_LIGHT_DIR, rd.FILL_LIGHT_DIR
    half = (key + [0, 0, 1]) / np.linalg.norm(key + [0, 0, 1])
    expect = base * (rd.AMBIENT + rd.KEY_INTENSITY * (key[2] + rd.KEY_WRAP) / (1 + rd.KEY_WRAP)
                     + rd.FILL_INTENSITY * max(fill[2], 0.0)) + 0.06 * half[2] ** 24
    centre = img[size // 2 - 1 : size // 2 + 1, size // 2 - 1 : size // 2 + 1].reshape(-1, 3)
    np.testing.assert_allclose(centre, np.broadcast_to(expect, centre.shape), atol=0.01)


def test_two_sided_triangle_facing_away_is_lit():
    size = 64
    pos = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], dtype=float)
    cam = rd.Camera(eye=(0, 0, 3), target=(0, 0, 0), fov_y=40.0, near=0.5, far=10.0)
    facing = rd.render(pos, np.array([[0, 1, 2]]), cam, size=(size, size), background=(0, 0, 0))
    away = rd.render(pos, np.array([[0, 2, 1]]), cam, size=(size, size), background=(0, 0, 0))
    np.testing.assert_allclose(rd.vertex_normals(pos, np.array([[0, 2, 1]]))[0], [0, 0, -1])
    c = away[size // 2, size // 2].astype(int)
    assert c.min() > 60
    np.testing.assert_array_equal(away, facing)


def _rss_bytes():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc")
def test_many_renders_do_not_grow_memory():
    pos, faces, _ = uv_sphere(n_lat=32, n_lon=64)
    cam = rd.frame_camera(pos, "front")
    for _ in range(20):
        rd.render(pos, faces, cam, size=(128, 128))
    before = _rss_bytes()
    for _ in range(200):
        rd.render(pos, faces, cam, size=(128, 128))
    assert _rss_bytes() - before < 5 * 2**20


def test_no_context_says_what_to_install(monkeypatch):
    moderngl = pytest.importorskip("moderngl")

    def fail(*args, **kwargs):
        raise Exception("eglGetDisplay failed")

    monkeypatch.setattr(rd, "_GL", {})
    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    cam = rd.Camera(eye=(0, 0, 3), target=(0, 0, 0))
    with pytest.raises(RenderError) as err:
        rd.render(np.zeros((3, 3)), np.array([[0, 1, 2]]), cam, size=(8, 8))
    assert err.value.line() == (
        "no OpenGL context (install Mesa's EGL: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)"
    )


def test_empty_mesh_renders_background():
    cam = rd.Camera(eye=(0, 0, 3), target=(0, 0, 0))
    img, alpha = rd.render(np.zeros((0, 3)), np.zeros((0, 3), int), cam, size=(16, 8),
                           background=(0.0, 0.5, 1.0), return_alpha=True)
    assert img.shape == (8, 16, 3) and alpha.max() == 0.0
    np.testing.assert_array_equal(img[3, 3], [0, 128, 255])


# ---------------------------------------------------------------- sheet
def test_silhouette_width_on_hand_masks():
    alpha = np.zeros((40, 50))
    alpha[10:20, 5:25] = 1.0
    assert silhouette_width(alpha, 15) == 20
    assert silhouette_width(alpha, 30) == 0
    np.testing.assert_allclose(silhouette_width_along(alpha, (0.0, 15.0), (40.0, 15.0)), 20.0, atol=0.5)
    # a disk of radius 12 centred at (25, 20): a chord through the centre is its diameter
    ys, xs = np.mgrid[0:40, 0:50] + 0.5
    disk = ((xs - 25) ** 2 + (ys - 20) ** 2 <= 12**2).astype(float)
    d = np.array([1.0, 1.0]) / np.sqrt(2.0)
    width = silhouette_width_along(disk, np.array([25.0, 20.0]) - 18 * d, np.array([25.0, 20.0]) + 18 * d)
    np.testing.assert_allclose(width, 24.0, atol=1.0)


def _solid_tiles(rows, cols, w, h):
    colours = np.arange(rows * cols * 3).reshape(rows, cols, 3) * 7 + 20
    return [[np.full((h, w, 3), colours[i, j], dtype=np.uint8) for j in range(cols)] for i in range(rows)], colours


def test_sheet_size_and_tile_places():
    rows, cols, w, h = 2, 3, 40, 30
    cells, colours = _solid_tiles(rows, cols, w, h)
    # min_caption_size 0: the captions shrink into the 40-pixel tiles, columns stay tile-wide
    layout = sh.SheetLayout(row_label_width=50, min_caption_size=0)
    labels = [[f"frame {j}  {90 * j}°\ncollapse 0.{j}" for j in range(cols)] for _ in range(rows)]
    img = sh.compose_sheet(cells, ["lbs", "dw-twist"], labels, title="arm twist180", layout=layout)
    # the docstring's formula, with margin 16, gap 8, title 22, caption 14:
    # caption block 8//2 + 2·round(1.3·14) = 40, title band round(1.6·22) = 35
    assert img.shape == (2 * 16 + 35 + 2 * (30 + 40) + 8, 2 * 16 + 50 + 3 * 40 + 2 * 8, 3)
    for i in range(rows):
        for j in range(cols):
            x, y = 16 + 50 + j * (w + 8), 16 + 35 + i * (h + 40 + 8)
            np.testing.assert_array_equal(img[y : y + h, x : x + w], cells[i][j])
            caption = img[y + h : y + h + 40, x : x + w]
            assert caption.min() < 100  # text was drawn under the tile
    assert img[16:51, :].min() < 100  # the title
    assert img[51 : 51 + h, 16:66].min() < 100  # a row label


def test_sheet_colorbar_shows_the_map():
    cells, _ = _solid_tiles(1, 2, 64, 32)
    plain = sh.compose_sheet(cells, ["lbs"], None, title="")
    img = sh.compose_sheet(cells, ["lbs"], None, title="", colorbar=("curvature", -2.0, 2.0, "viridis"))
    band = sh.DEFAULT_LAYOUT.colorbar_band()
    assert img.shape[0] == plain.shape[0] + band and img.shape[1] == plain.shape[1]
    bar_y = img.shape[0] - 16 - band + 8 + 4
    x0 = 16 + (img.shape[1] - 2 * 16 - (2 * 64 + 8))
    left, right = img[bar_y, x0].astype(float) / 255, img[bar_y, x0 + 2 * 64 + 8 - 1].astype(float) / 255
    np.testing.assert_allclose(left, sh.colormap(np.array([-2.0]), -2, 2)[0], atol=0.01)
    np.testing.assert_allclose(right, sh.colormap(np.array([2.0]), -2, 2)[0], atol=0.01)


def test_colormap_matches_viridis_and_clips():
    # matplotlib's viridis at 0, 0.5 and 1
    expect = np.array([[0.267004, 0.004874, 0.329415], [0.127568, 0.566949, 0.550556], [0.993248, 0.906157, 0.143936]])
    got = sh.colormap(np.array([10.0, 15.0, 20.0]), 10.0, 20.0, "viridis")
    np.testing.assert_allclose(got, expect, atol=0.01)
    clipped = sh.colormap(np.array([-5.0, 99.0, np.nan]), 10.0, 20.0)
    np.testing.assert_allclose(clipped[:2], expect[[0, 2]], atol=0.01)
    np.testing.assert_allclose(clipped[2], sh.NAN_COLOR)
    for name in ("inferno", "turbo"):
        out = sh.colormap(np.linspace(0, 1, 1000), 0, 1, name)
        assert out.shape == (1000, 3) and out.min() >= 0 and out.max() <= 1
    from dwskin.errors import OptionError

    with pytest.raises(OptionError):
        sh.colormap(np.zeros(3), 0, 1, "jet-ish")


@pytest.mark.parametrize("ext", [".png", ".exr", ".tif", ".jpg"])
def test_write_image_formats_read_back(tmp_path, ext):
    rng = np.random.default_rng(3)
    img = np.zeros((37, 53, 3), dtype=np.uint8)
    img[:, :, 0] = np.linspace(0, 255, 53).astype(np.uint8)[None]
    img[:, :, 1] = 128
    img[10:20, 10:30, 2] = rng.integers(0, 255)
    path = tmp_path / f"sheet{ext}"
    assert sh.write_image(path, img) == path
    buf = oiio.ImageBuf(str(path))
    assert (buf.spec().width, buf.spec().height, buf.spec().nchannels) == (53, 37, 3)
    back = buf.get_pixels(oiio.FLOAT)
    if ext in (".png", ".tif"):
        np.testing.assert_array_equal(np.round(back * 255), img)
    elif ext == ".exr":
        np.testing.assert_allclose(back, img / 255.0, atol=1e-3)
    else:
        assert np.abs(back * 255 - img).mean() < 4.0
    assert sorted(os.listdir(tmp_path)) == [path.name]


def test_write_image_refuses_unknown_extension_and_existing(tmp_path):
    img = np.zeros((4, 4, 3), dtype=np.uint8)
    with pytest.raises(OutputError) as err:
        sh.write_image(tmp_path / "out.xyz", img)
    line = err.value.line()
    assert "'.xyz'" in line and ".png" in line and ".exr" in line and "\n" not in line
    assert os.listdir(tmp_path) == []
    target = tmp_path / "out.png"
    sh.write_image(target, img)
    with pytest.raises(OutputError, match="--force"):
        sh.write_image(target, img + 1)
    sh.write_image(target, img + 9, force=True)
    assert oiio.ImageBuf(str(target)).get_pixels(oiio.UINT8)[0, 0, 0] == 9
    bare = tmp_path / "noext"
    sh.write_image(bare, img)
    assert oiio.ImageInput.open(str(bare)).format_name() == "png"
