"""Offscreen thumbnails of triangle meshes in (n, 3) float / (m, 3) int form.

Arrays in, images out; no glTF here. Rasterised with moderngl on a standalone EGL
context (Mesa llvmpipe works headless), one context per process, created on first use.
Every render allocates its own framebuffer and buffers and releases them before it
returns, so thousands of renders do not grow memory.

Conventions: column vectors, ``clip = P @ V @ [x, y, z, 1]``; images are (H, W, 3) with
row 0 at the top; pixel coordinates are continuous (x, y) with the image spanning
[0, W] × [0, H], so pixel (row i, column j) has its centre at (j + 0.5, i + 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dwskin.errors import RenderError
from dwskin.params import VIEWS  # the views :func:`frame_camera` understands

#: the hint shown when no OpenGL context can be created
INSTALL_HINT = "install Mesa's EGL: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri"


#: lights in view space (camera looks along -Z, +Y up, +X right): direction TO the light
KEY_LIGHT_DIR = np.array([-0.45, 0.55, 0.70]) / np.linalg.norm([-0.45, 0.55, 0.70])
FILL_LIGHT_DIR = np.array([0.60, -0.15, 0.55]) / np.linalg.norm([0.60, -0.15, 0.55])
#: intensities of the key, the fill and the ambient term (shading is in display space,
#: like a viewer's, so shape reads with clear contrast)
KEY_INTENSITY = 0.78
FILL_INTENSITY = 0.22
AMBIENT = 0.16
#: half-Lambert-style wrap of the key light, so the terminator is soft
KEY_WRAP = 0.1

DEFAULTS = {
    "size": (512, 512),
    "base_color": (0.75, 0.72, 0.68),
    "background": (1.0, 1.0, 1.0),
    "msaa": 4,
    "fov_y": 30.0,
    "margin": 1.15,
}

_VERTEX_SHADER = """
#version 330
uniform mat4 u_mvp;
uniform mat4 u_view;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_color;
out vec3 v_pos;
out vec3 v_normal;
out vec3 v_color;
void main() {
    v_pos = (u_view * vec4(in_pos, 1.0)).xyz;
    // the view matrix is rigid, so its rotation part is the normal matrix
    v_normal = mat3(u_view) * in_normal;
    v_color = in_color;
    gl_Position = u_mvp * vec4(in_pos, 1.0);
}
"""

_FRAGMENT_SHADER = """
#version 330
uniform vec3 u_key_dir;
uniform vec3 u_fill_dir;
uniform vec3 u_light;   // key, fill, ambient
uniform float u_wrap;
in vec3 v_pos;
in vec3 v_normal;
in vec3 v_color;
out vec4 f_color;
void main() {
    vec3 V = normalize(-v_pos);
    float len = length(v_normal);
    vec3 n = len > 1e-12 ? v_normal / len : V;
    // two-sided: a surface seen from behind is lit as its front
    if (dot(n, V) < 0.0) n = -n;
    float key = max((dot(n, u_key_dir) + u_wrap) / (1.0 + u_wrap), 0.0);
    float fill = max(dot(n, u_fill_dir), 0.0);
    vec3 H = normalize(u_key_dir + V);
    float spec = 0.06 * pow(max(dot(n, H), 0.0), 24.0);
    vec3 albedo = clamp(v_color, 0.0, 1.0);
    vec3 c = albedo * (u_light.z + u_light.x * key + u_light.y * fill) + spec;
    f_color = vec4(clamp(c, 0.0, 1.0), 1.0);
}
"""

# the process's GL state: {"ctx": moderngl.Context, "prog": moderngl.Program}
_GL: dict = {}


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n < 1e-300:
        raise ValueError(f"cannot normalise vector {v}")
    return v / n


@dataclass
class Camera:
    """A pinhole camera.

    eye : (3,) float      camera position, world units
    target : (3,) float   the point looked at
    up : (3,) float       the world direction that is up in the image
    fov_y : float         vertical field of view, degrees
    near, far : float     clip distances along the view direction, world units
    """

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    fov_y: float = DEFAULTS["fov_y"]
    near: float = 0.01
    far: float = 100.0

    def __post_init__(self):
        self.eye = np.asarray(self.eye, dtype=np.float64).reshape(3)
        self.target = np.asarray(self.target, dtype=np.float64).reshape(3)
        self.up = np.asarray(self.up, dtype=np.float64).reshape(3)
        self.fov_y = float(self.fov_y)
        self.near = float(self.near)
        self.far = float(self.far)

    def view_matrix(self) -> np.ndarray:
        """World → view (4, 4) float64, the gluLookAt matrix.

        ``f = normalize(target − eye)``, ``s = normalize(f × up)``, ``u = s × f``;
        rows ``[s, −s·eye]``, ``[u, −u·eye]``, ``[−f, f·eye]``, ``[0, 0, 0, 1]``.
        """
        f = _unit(self.target - self.eye)
        s = _unit(np.cross(f, self.up))
        u = np.cross(s, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ self.eye
        return m

    def projection(self, aspect: float) -> np.ndarray:
        """View → clip (4, 4) float64, the gluPerspective matrix; ``aspect = W / H``.

        ``c = 1 / tan(fov_y / 2)``; diagonal ``c / aspect, c, (f + n)/(n − f)``,
        ``[2, 3] = 2fn/(n − f)``, ``[3, 2] = −1``.
        """
        c = 1.0 / np.tan(np.radians(self.fov_y) / 2.0)
        n, f = self.near, self.far
        p = np.zeros((4, 4))
        p[0, 0] = c / aspect
        p[1, 1] = c
        p[2, 2] = (f + n) / (n - f)
        p[2, 3] = 2.0 * f * n / (n - f)
        p[3, 2] = -1.0
        return p

    def project(self, points: np.ndarray, size: tuple[int, int] = DEFAULTS["size"]) -> np.ndarray:
        """World points (p, 3) → continuous pixel coordinates (p, 2) float64 (x right, y down).

        ``size`` is (width, height); ``x = (ndc_x + 1) W / 2``, ``y = (1 − ndc_y) H / 2``.
        """
        w, h = size
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        clip = np.c_[pts, np.ones(len(pts))] @ (self.projection(w / h) @ self.view_matrix()).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1.0) * 0.5 * w, (1.0 - ndc[:, 1]) * 0.5 * h]


def camera_basis(view, up=(0.0, 1.0, 0.0), front=None, side=None) -> tuple[np.ndarray, np.ndarray]:
    """(direction from the target to the eye, camera up), both unit (3,), for a named view.

    Parameters
    ----------
    view : str or (3,) float
        ``"front"`` (eye on the ``front`` side), ``"side"`` (eye on the ``side`` side),
        ``"top"`` (eye above, image up = −front, so the front is at the bottom),
        ``"three-quarter"`` (between front and side, a little above), or a direction.
    up : (3,) float
        World up.
    front : (3,) float or None
        The side the model faces; its part across ``up`` is used. None: glTF's +Z (an
        asset's front faces +Z), or −Y (Blender's front) when ``up`` is ±Z.
    side : (3,) float or None
        The side a ``"side"`` view looks from; its part across ``up`` and ``front``, sign
        kept. None: ``up × front`` (+X for +Y up and +Z front: the model's left).
    """
    u = _unit(np.asarray(up, dtype=np.float64).reshape(3))
    f = np.array([0.0, 0.0, 1.0]) if front is None else np.asarray(front, dtype=np.float64).reshape(3)
    f = f - u * (f @ u)
    if np.linalg.norm(f) < 1e-6:
        # a front along up says nothing: the convention's front, and Blender's when up is ±Z
        f = np.array([0.0, 0.0, 1.0]) - u * u[2]
        if np.linalg.norm(f) < 1e-6:
            f = np.array([0.0, -1.0, 0.0]) - u * (-u[1])
    f = _unit(f)
    left = np.cross(u, f)  # +X when up is +Y and front is +Z
    if side is not None and float(np.asarray(side, dtype=np.float64).reshape(3) @ left) < 0.0:
        left = -left
    if isinstance(view, str):
        if view == "front":
            return f, u
        if view == "side":
            return left, u
        if view == "top":
            return u, -f
        if view == "three-quarter":
            return _unit(f + left + 0.5 * u), u
        raise ValueError(f"view must be one of {', '.join(VIEWS)} or a (3,) direction, not {view!r}")
    d = _unit(np.asarray(view, dtype=np.float64).reshape(3))
    cam_up = u if abs(d @ u) < 0.999 else -f
    return d, cam_up


def frame_camera(
    focus_points: np.ndarray,
    view="front",
    margin: float = DEFAULTS["margin"],
    up=(0.0, 1.0, 0.0),
    all_points: np.ndarray | None = None,
    fov_y: float = DEFAULTS["fov_y"],
    aspect: float = 1.0,
) -> Camera:
    """A camera that looks at the bounding sphere of ``focus_points`` and fits it.

    Parameters
    ----------
    focus_points : (p, 3) float
        The points to frame (e.g. the vertices near a twist joint).
    view : str or (3,) float
        ``"front"`` (eye on +Z looking along −Z), ``"side"`` (eye on +X), ``"top"`` (eye on
        +Y, image up −Z), ``"three-quarter"`` (between front and side, a little above), or
        a direction from the target to the eye. Named for +Y up; another ``up`` turns them.
    margin : float
        The sphere's radius is multiplied by this before fitting (1 = touching the edges).
    up : (3,) float
        World up.
    all_points : (q, 3) float or None
        Everything that will be drawn; near and far are set so none of it is clipped in
        depth (points behind the eye are still clipped).
    fov_y : float
        Vertical field of view, degrees.
    aspect : float
        Image width / height; the sphere fits the narrower of the two fields of view.

    Returns
    -------
    Camera
        Sphere centre ``c`` (bounding-box centre), radius ``R`` (largest distance from c);
        eye at ``c + d·dir`` with ``d = margin·R / sin(θ)``, ``θ`` the narrower half fov,
        so the sphere's silhouette cone has half-angle ``asin(sin θ / margin)``.
    """
    pts = np.asarray(focus_points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        raise ValueError("focus_points has no finite point")
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    radius = float(np.linalg.norm(pts - centre, axis=1).max())
    if radius <= 1e-9 * max(1.0, float(np.abs(centre).max())):
        radius = 1e-3 * max(1.0, float(np.abs(centre).max()))
    direction, cam_up = camera_basis(view, up)
    half_y = np.radians(fov_y) / 2.0
    half = min(half_y, np.arctan(np.tan(half_y) * aspect))
    dist = margin * radius / np.sin(half)
    eye = centre + dist * direction

    depth_pts = pts if all_points is None else np.asarray(all_points, dtype=np.float64).reshape(-1, 3)
    depth_pts = depth_pts[np.isfinite(depth_pts).all(axis=1)]
    depth = (depth_pts - eye) @ (-direction)
    near_min = 0.01 * dist
    near = max(float(depth.min()) * 0.95, near_min) if len(depth) else dist - radius
    far = max(float(depth.max()) * 1.05, dist + margin * radius) if len(depth) else dist + radius
    near = min(near, max(dist - margin * radius, near_min))
    return Camera(eye=eye, target=centre, up=cam_up, fov_y=fov_y, near=near, far=far)


def content_aspect(points: np.ndarray, direction, cam_up, margin: float = DEFAULTS["margin"]) -> float:
    """Width / height of ``points`` (p, 3) seen along ``direction`` with image up ``cam_up``.

    Measured orthographically in the image plane (``s = cam_up × direction`` right, ``u``
    up), each extent padded by ``(margin − 1)·`` the larger one, so a thin limb keeps a
    border above and below it like the one at its ends.
    """
    pts = _finite_points(points)
    s, u = _image_axes(direction, cam_up)
    ex, ey = float(np.ptp(pts @ s)), float(np.ptp(pts @ u))
    pad = (float(margin) - 1.0) * max(ex, ey)
    if ex + pad <= 0.0 or ey + pad <= 0.0:
        return 1.0
    return (ex + pad) / (ey + pad)


def tile_size(long_side: int, aspect: float, max_aspect: float) -> tuple[int, int]:
    """(width, height) pixels: the longer side ``long_side``, the other ``long_side / aspect``
    (or ``· aspect``), the ratio clamped to [1 / max_aspect, max_aspect]."""
    a = float(np.clip(aspect, 1.0 / max_aspect, max_aspect)) if np.isfinite(aspect) else 1.0
    n = int(long_side)
    if a >= 1.0:
        return n, max(1, int(round(n / a)))
    return max(1, int(round(n * a))), n


def fit_camera(
    points: np.ndarray,
    direction,
    cam_up,
    aspect: float,
    margin: float = DEFAULTS["margin"],
    fov: float = DEFAULTS["fov_y"],
    all_points: np.ndarray | None = None,
) -> Camera:
    """The nearest perspective camera looking along ``−direction`` that shows every point.

    Parameters
    ----------
    points : (p, 3) float
        What must be in the image (a limb's vertices and joints over the frames shown).
    direction, cam_up : (3,) float
        From the target to the eye, and the image's up (:func:`camera_basis`).
    aspect : float
        Image width / height.
    margin : float
        Every point lies within ``1 / margin`` of the half-width and half-height in tangent
        units: ``|x| ≤ z·tan(hx) / margin``, ``|y| ≤ z·tan(hy) / margin`` in view space (z the
        depth, hx and hy the half fields of view).
    fov : float
        Field of view of the image's longer side, degrees (the vertical one of a tall or
        square image; a wide image's vertical field is narrower, so a wide cell is not a
        wide-angle lens that enlarges what is near the eye).
    all_points : (q, 3) float or None
        Everything that will be drawn; near and far are set so none of it in front of the eye
        is clipped in depth.

    Returns
    -------
    Camera
        With the eye at ``a·s + b·u + c·d`` (``s``, ``u``, ``d`` the image right, up and
        ``direction``), each point ``p`` needs ``c ≥ p_d ± (p_s − a) / tx`` (and the same in
        ``u``, ``ty``); with ``A = max(p_d + p_s/tx)``, ``B = max(p_d − p_s/tx)`` the smallest
        ``c`` is ``(A + B) / 2`` at ``a = tx·(A − B) / 2``: the extreme points touch the narrowed
        frustum on opposite sides at equal angles, so the content is centred and as large as
        the margin allows. The other axis has room to spare and is centred on its projected
        extremes (:func:`_centred`). The target is on the view line at the points' mean depth.
    """
    pts = _finite_points(points)
    s, u = _image_axes(direction, cam_up)
    d = np.cross(s, u)
    half_long = np.radians(fov) / 2.0
    half_y = np.arctan(np.tan(half_long) / max(float(aspect), 1.0))
    ty = np.tan(half_y) / float(margin)
    tx = np.tan(half_y) * float(aspect) / float(margin)
    ps, pu, pd = pts @ s, pts @ u, pts @ d
    ax, bx = float(np.max(pd + ps / tx)), float(np.max(pd - ps / tx))
    ay, by = float(np.max(pd + pu / ty)), float(np.max(pd - pu / ty))
    c = max((ax + bx) / 2.0, (ay + by) / 2.0)
    # one point (or a point-like cluster): stand off by its size, or a unit, not on top of it
    extent = float(np.linalg.norm(np.ptp(pts, axis=0)))
    scale = extent if extent > 0.0 else max(1.0, float(np.abs(pts).max()))
    c = max(c, float(pd.max()) + 1e-3 * scale)
    # the axis that sets c is centred by the closed form; the other one has room, and a shift
    # that centres its projected extremes keeps them inside
    z = c - pd
    eye = _centred(ps, z) * s + _centred(pu, z) * u + c * d
    dist = c - float(pd.mean())
    target = eye - dist * d

    depth_pts = pts if all_points is None else _finite_points(all_points, allow_empty=True)
    depth = c - depth_pts @ d
    # what is closer than 1% of the distance to the content would fill the image anyway, and
    # a nearer near plane spends the depth buffer's precision on nothing
    near_min = 0.01 * dist
    ahead = depth[depth > near_min]
    near = max(float(ahead.min()) * 0.95, near_min) if len(ahead) else near_min
    far = max(float(depth.max()) * 1.05, 2.0 * near) if len(depth) else 2.0 * dist
    near = min(near, max(c - float(pd.max()), near_min) * 0.95)
    return Camera(eye=eye, target=target, up=u, fov_y=float(np.degrees(2.0 * half_y)), near=near, far=far)


def _centred(coord: np.ndarray, depth: np.ndarray, steps: int = 64) -> float:
    """The eye's offset ``b`` along one image axis that centres points ``coord`` (p,) at
    ``depth`` (p,) > 0: ``max((coord − b) / depth) = −min((coord − b) / depth)``.

    Both sides fall as ``b`` grows, so bisection on [min coord, max coord] finds it.
    """
    lo, hi = float(coord.min()), float(coord.max())
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        t = (coord - mid) / depth
        if t.max() + t.min() > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _finite_points(points: np.ndarray, allow_empty: bool = False) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0 and not allow_empty:
        raise ValueError("points has no finite point")
    return pts


def _image_axes(direction, cam_up) -> tuple[np.ndarray, np.ndarray]:
    """(right, up) unit (3,) of an image seen along ``−direction``: the view matrix's rows."""
    d = _unit(np.asarray(direction, dtype=np.float64).reshape(3))
    s = _unit(np.cross(np.asarray(cam_up, dtype=np.float64).reshape(3), d))
    return s, np.cross(d, s)


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3) float64.

    ``n_v = normalize(Σ_{f ∋ v} (p1 − p0) × (p2 − p0))`` — each face's cross product is
    twice its area times its unit normal, so the sum weights faces by area. A vertex in no
    face (or only degenerate ones) gets the zero vector.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = len(pos)
    if len(tri) == 0:
        return np.zeros((n, 3))
    p0, p1, p2 = pos[tri[:, 0]], pos[tri[:, 1]], pos[tri[:, 2]]
    fn = np.cross(p1 - p0, p2 - p0)
    idx = tri.reshape(-1)
    w = np.repeat(fn, 3, axis=0)
    out = np.stack([np.bincount(idx, weights=w[:, k], minlength=n) for k in range(3)], axis=1)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 1e-300)


def _context():
    """The process's (moderngl.Context, Program), created on first use."""
    if _GL:
        return _GL["ctx"], _GL["prog"]
    from dwskin.signals import deferred_signals

    # a signal raised halfway through the native set-up crashed the process: it waits till the end
    with deferred_signals():
        try:
            import moderngl
        except ImportError as exc:  # pragma: no cover - moderngl is a dependency
            raise RenderError("moderngl is not installed", hint="pip install moderngl") from exc
        try:
            ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as exc:
            raise RenderError("no OpenGL context", hint=INSTALL_HINT) from exc
    try:
        prog = ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_FRAGMENT_SHADER)
    except Exception as exc:
        ctx.release()
        raise RenderError(f"the OpenGL driver cannot compile dwskin's shaders: {exc}") from exc
    prog["u_key_dir"].value = tuple(KEY_LIGHT_DIR)
    prog["u_fill_dir"].value = tuple(FILL_LIGHT_DIR)
    prog["u_light"].value = (KEY_INTENSITY, FILL_INTENSITY, AMBIENT)
    prog["u_wrap"].value = KEY_WRAP
    _GL.update(ctx=ctx, prog=prog)
    return ctx, prog


def _check_inputs(positions, faces, normals, colors, base_color):
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must be (n, 3), got {pos.shape}")
    if not np.isfinite(pos).all():
        raise RenderError("positions contain NaN or infinity; nothing to render")
    tri = np.asarray(faces)
    if tri.size == 0:
        tri = np.zeros((0, 3), dtype=np.int64)
    if tri.ndim != 2 or tri.shape[1] != 3 or not np.issubdtype(tri.dtype, np.integer):
        raise ValueError(f"faces must be (m, 3) int, got {tri.shape} {tri.dtype}")
    if len(tri) and (tri.min() < 0 or tri.max() >= len(pos)):
        raise ValueError(f"faces index vertices outside 0..{len(pos) - 1}")
    if normals is None:
        nrm = vertex_normals(pos, tri)
    else:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != pos.shape:
            raise ValueError(f"normals must be {pos.shape} like positions, got {nrm.shape}")
        nrm = np.nan_to_num(nrm)
    if colors is None:
        col = np.broadcast_to(np.asarray(base_color, dtype=np.float64).reshape(1, 3), pos.shape)
    else:
        col = np.asarray(colors, dtype=np.float64)
        if col.shape != pos.shape:
            raise ValueError(f"colors must be {pos.shape} like positions, got {col.shape}")
        col = np.nan_to_num(col)
    return pos, tri, nrm, col


def render(
    positions: np.ndarray,
    faces: np.ndarray,
    camera: Camera,
    size: tuple[int, int] = DEFAULTS["size"],
    normals: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    base_color=DEFAULTS["base_color"],
    background=DEFAULTS["background"],
    msaa: int = DEFAULTS["msaa"],
    dtype=np.uint8,
    return_alpha: bool = False,
):
    """Rasterise a triangle mesh to an RGB image.

    Parameters
    ----------
    positions : (n, 3) float
        Vertex positions, world units.
    faces : (m, 3) int
        Triangles (any winding: lighting is two-sided).
    camera : Camera
    size : (int, int)
        (width, height) in pixels.
    normals : (n, 3) float or None
        Per-vertex normals; None computes area-weighted ones (:func:`vertex_normals`).
    colors : (n, 3) float in [0, 1] or None
        Per-vertex display colours (e.g. a heatmap from ``sheet.colormap``); None uses
        ``base_color`` everywhere.
    base_color, background : (3,) float in [0, 1]
        Display (sRGB) colours.
    msaa : int
        Samples per pixel (4 = 4× MSAA; 0 or 1 = aliased).
    dtype : numpy.uint8 or numpy.float32
        uint8 in 0..255, or float32 in [0, 1].
    return_alpha : bool
        Also return the coverage (H, W) float32 in [0, 1]: the fraction of each pixel's
        samples the mesh covers.

    Returns
    -------
    image : (H, W, 3) uint8 or float32
        Row 0 at the top. Shading: per-vertex normals interpolated, flipped towards the
        eye when they face away; ``c = albedo·(ambient + k·wrap(n·L_key) + f·max(n·L_fill, 0))
        + spec`` in display space, clamped to [0, 1]. Same input, same pixels.
    alpha : (H, W) float32, only with ``return_alpha``
    """
    width, height = int(size[0]), int(size[1])
    if width < 1 or height < 1:
        raise ValueError(f"size must be positive (width, height), got {size}")
    float_out = np.dtype(dtype) == np.float32
    if not float_out and np.dtype(dtype) != np.uint8:
        raise ValueError(f"dtype must be uint8 or float32, got {dtype}")
    pos, tri, nrm, col = _check_inputs(positions, faces, normals, colors, base_color)
    ctx, prog = _context()

    samples = int(msaa) if msaa and msaa > 1 else 0
    samples = min(samples, ctx.max_samples)
    gl_dtype = "f4" if float_out else "f1"
    made = []  # everything allocated, released in reverse order whatever happens
    try:
        color_rb = ctx.renderbuffer((width, height), 4, samples=samples, dtype=gl_dtype)
        made.append(color_rb)
        depth_rb = ctx.depth_renderbuffer((width, height), samples=samples)
        made.append(depth_rb)
        fbo = ctx.framebuffer(color_attachments=[color_rb], depth_attachment=depth_rb)
        made.append(fbo)
        fbo.use()
        ctx.enable_only(ctx.DEPTH_TEST)
        bg = np.clip(np.asarray(background, dtype=np.float64).reshape(3), 0.0, 1.0)
        # alpha 0 where nothing is drawn, 1 under the mesh; resolved, it is the coverage
        fbo.clear(float(bg[0]), float(bg[1]), float(bg[2]), 0.0, depth=1.0)
        if len(tri):
            view = camera.view_matrix()
            mvp = camera.projection(width / height) @ view
            # GLSL reads matrices column-major
            prog["u_mvp"].write(mvp.T.astype("f4").tobytes())
            prog["u_view"].write(view.T.astype("f4").tobytes())
            interleaved = np.empty((len(pos), 9), dtype="f4")
            interleaved[:, 0:3], interleaved[:, 3:6], interleaved[:, 6:9] = pos, nrm, col
            vbo = ctx.buffer(interleaved.tobytes())
            made.append(vbo)
            ibo = ctx.buffer(tri.astype("u4").tobytes())
            made.append(ibo)
            vao = ctx.vertex_array(
                prog, [(vbo, "3f 3f 3f", "in_pos", "in_normal", "in_color")], index_buffer=ibo
            )
            made.append(vao)
            vao.render()
        if samples:
            resolved_rb = ctx.renderbuffer((width, height), 4, dtype=gl_dtype)
            made.append(resolved_rb)
            resolved = ctx.framebuffer(color_attachments=[resolved_rb])
            made.append(resolved)
            ctx.copy_framebuffer(resolved, fbo)
        else:
            resolved = fbo
        raw = resolved.read(components=4, dtype=gl_dtype)
    except RenderError:
        raise
    except Exception as exc:
        raise RenderError(f"rendering failed: {exc}") from exc
    finally:
        for obj in reversed(made):
            obj.release()

    rgba = np.frombuffer(raw, dtype=np.float32 if float_out else np.uint8)
    rgba = rgba.reshape(height, width, 4)[::-1]
    image = np.ascontiguousarray(rgba[:, :, :3])
    if not return_alpha:
        return image
    alpha = rgba[:, :, 3].astype(np.float32)
    if not float_out:
        alpha /= 255.0
    return image, np.ascontiguousarray(alpha)
