"""Timing of `dwskin.curvature.gaussian_curvature` against libigl on a ~1M-triangle mesh."""

from __future__ import annotations

import time

import numpy as np

from dwskin.curvature import gaussian_curvature


def torus_mesh(n_faces=1_000_000, big_r=2.0, small_r=0.7):
    """Closed torus with about ``n_faces`` triangles.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        ``m = 2·k²`` with ``k = round(sqrt(n_faces / 2))``.
    """
    k = max(3, int(round(np.sqrt(n_faces / 2))))
    t = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    u, w = np.meshgrid(t, t, indexing="ij")
    rad = big_r + small_r * np.cos(w)
    v = np.stack([rad * np.cos(u), rad * np.sin(u), small_r * np.sin(w)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    a, b = i * k + j, ((i + 1) % k) * k + j
    c, d = ((i + 1) % k) * k + (j + 1) % k, i * k + (j + 1) % k
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    return v, f.astype(np.int64)


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def bench_curvature(n_faces=1_000_000, repeats=5):
    """Median wall times (seconds) of our curvature and libigl's on the same mesh.

    libigl's time is ``igl.gaussian_curvature(V, F)`` (the angle defect) plus
    ``igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI).diagonal()`` (the mixed area):
    together the inputs of ``K = defect / area``. Runs alternate between the two so
    machine load hits both alike.

    Returns
    -------
    dict
        ``faces``, ``vertices``, ``repeats``; ``ours_s`` (``weld=True``),
        ``ours_noweld_s``; ``igl_s``, ``igl_curvature_s``, ``igl_massmatrix_s`` and the
        ratios ``ratio`` = ours_s / igl_s, ``ratio_noweld``; the libigl fields are None
        when libigl is not installed.
    """
    v, f = torus_mesh(n_faces)
    try:
        import igl
    except ImportError:
        igl = None
    gaussian_curvature(v, f)  # warm caches and page in the arrays
    ours, ours_noweld, igl_k, igl_m = [], [], [], []
    for _ in range(repeats):
        ours.append(_median_time(lambda: gaussian_curvature(v, f), 1))
        ours_noweld.append(_median_time(lambda: gaussian_curvature(v, f, weld=False), 1))
        if igl is not None:
            igl_k.append(_median_time(lambda: igl.gaussian_curvature(v, f), 1))
            igl_m.append(_median_time(
                lambda: igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_VORONOI).diagonal(), 1))
    result = {
        "faces": len(f),
        "vertices": len(v),
        "repeats": repeats,
        "ours_s": float(np.median(ours)),
        "ours_noweld_s": float(np.median(ours_noweld)),
        "igl_s": None,
        "igl_curvature_s": None,
        "igl_massmatrix_s": None,
        "ratio": None,
        "ratio_noweld": None,
    }
    if igl is not None:
        total = np.median(np.add(igl_k, igl_m))
        result.update(
            igl_s=float(total),
            igl_curvature_s=float(np.median(igl_k)),
            igl_massmatrix_s=float(np.median(igl_m)),
            ratio=result["ours_s"] / float(total),
            ratio_noweld=result["ours_noweld_s"] / float(total),
        )
    return result
