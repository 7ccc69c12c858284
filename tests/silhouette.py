"""Widths of a rendered mask (``render(..., return_alpha=True)``'s coverage), for the tests that
measure a silhouette: how wide the tube is at a row, or along a segment across a bone."""

from __future__ import annotations

import numpy as np


def silhouette_width(alpha: np.ndarray, row: int, threshold: float = 0.5) -> int:
    """Pixels of image ``row`` (0 = top) covered by the mask: ``#{j : alpha[row, j] ≥ threshold}``.

    ``alpha`` is the (H, W) coverage from ``render(..., return_alpha=True)``.
    """
    a = np.asarray(alpha)
    if a.ndim != 2:
        raise ValueError(f"alpha must be (H, W), got {a.shape}")
    return int(np.count_nonzero(a[int(row)] >= threshold))


def silhouette_width_along(
    alpha: np.ndarray, p0_px, p1_px, threshold: float = 0.5, samples_per_px: int = 4
) -> float:
    """Length in pixels of the part of segment p0–p1 that lies inside the mask.

    ``p0_px``, ``p1_px`` are continuous (x, y) pixel coordinates (``Camera.project``'s
    form: pixel (i, j) has its centre at (j + 0.5, i + 0.5)). The coverage is sampled
    bilinearly every ``1 / samples_per_px`` pixel; width = covered fraction × length.
    """
    a = np.asarray(alpha, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"alpha must be (H, W), got {a.shape}")
    p0, p1 = np.asarray(p0_px, dtype=np.float64), np.asarray(p1_px, dtype=np.float64)
    length = float(np.linalg.norm(p1 - p0))
    if length == 0.0:
        return 0.0
    n = max(2, int(np.ceil(length * samples_per_px)))
    # midpoints of n equal pieces, so each sample stands for length / n
    t = (np.arange(n) + 0.5) / n
    xy = p0[None] + t[:, None] * (p1 - p0)[None] - 0.5  # to array index coordinates
    h, w = a.shape
    x = np.clip(xy[:, 0], 0.0, w - 1.0)
    y = np.clip(xy[:, 1], 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = x - x0, y - y0
    val = (a[y0, x0] * (1 - fx) * (1 - fy) + a[y0, x1] * fx * (1 - fy)
           + a[y1, x0] * (1 - fx) * fy + a[y1, x1] * fx * fy)
    inside = (xy[:, 0] >= -0.5) & (xy[:, 0] <= w - 0.5) & (xy[:, 1] >= -0.5) & (xy[:, 1] <= h - 0.5)
    return float(np.count_nonzero((val >= threshold) & inside)) * length / n
