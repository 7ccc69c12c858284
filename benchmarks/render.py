"""Speed of :func:`dwskin.render.render`: median milliseconds per 512×512 thumbnail.

Run as ``python -m benchmarks.render [TRIANGLES] [SIZE]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from dwskin import render as rd


def torus_mesh(triangles: int, major: float = 1.0, minor: float = 0.35) -> tuple[np.ndarray, np.ndarray]:
    """A closed torus grid with about ``triangles`` triangles: (n, 3) float64, (m, 3) int64.

    ``p(u, v) = ((R + r cos v) cos u, r sin v, (R + r cos v) sin u)`` on a ``nu × nv`` grid
    with ``2·nu·nv ≈ triangles`` and ``nu = 3 nv`` (the tube is three times longer around).
    """
    nv = max(3, int(round(np.sqrt(triangles / 6.0))))
    nu = max(3, int(round(triangles / (2.0 * nv))))
    u = np.linspace(0.0, 2.0 * np.pi, nu, endpoint=False)
    v = np.linspace(0.0, 2.0 * np.pi, nv, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    ring = major + minor * np.cos(vv)
    pos = np.stack([ring * np.cos(uu), minor * np.sin(vv), ring * np.sin(uu)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return pos, faces


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def bench_render(triangles: int = 50_000, size: int = 512, repeats: int = 15) -> dict:
    """Median timings (ms) of one render of a torus with ``triangles`` triangles.

    Returns
    -------
    dict
        ``triangles`` (actual count), ``size``, ``first_ms`` (context creation, shader
        compile and the first render), ``normals_ms`` (:func:`vertex_normals` alone),
        ``render_ms`` (normals given), ``render_auto_normals_ms`` (normals computed inside),
        ``render_no_msaa_ms``, ``repeats``.
    """
    pos, faces = torus_mesh(triangles)
    cam = rd.frame_camera(pos, "three-quarter")
    shape = (size, size)
    t0 = time.perf_counter()
    rd.render(pos, faces, cam, size=shape)
    first_ms = 1000.0 * (time.perf_counter() - t0)
    normals = rd.vertex_normals(pos, faces)
    rd.render(pos, faces, cam, size=shape, normals=normals)  # warm the driver's paths
    return {
        "triangles": int(len(faces)),
        "size": int(size),
        "first_ms": first_ms,
        "normals_ms": _median_ms(lambda: rd.vertex_normals(pos, faces), repeats),
        "render_ms": _median_ms(lambda: rd.render(pos, faces, cam, size=shape, normals=normals), repeats),
        "render_auto_normals_ms": _median_ms(lambda: rd.render(pos, faces, cam, size=shape), repeats),
        "render_no_msaa_ms": _median_ms(
            lambda: rd.render(pos, faces, cam, size=shape, normals=normals, msaa=0), repeats
        ),
        "repeats": int(repeats),
    }


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:3]]
    result = bench_render(*args)
    for key, value in result.items():
        print(f"{key:>24}: {value:.1f}" if isinstance(value, float) else f"{key:>24}: {value}")
