"""Speed of the skinning kernels as rates relative to a numpy copy of the same output size, timed side by side.

``python -m benchmarks.skinning [--n N] [--frames F] [--k K] [--worst]`` prints the JSON of
``bench_kernels``. A ratio is ``copy_time / kernel_time``: 1.0 means the kernel fills its
(frames, n, 3) float32 output as fast as ``np.copyto`` copies an array of that size.

The case is a limb-like tube: ``joints`` joints in a chain, vertices in mesh order along it
(as real meshes store them), each vertex on its ``k`` nearest joints with smooth weights, a
random rigid pose per joint and frame. ``region_fraction`` of the vertices get a second
weight set, mixed by ``skinning.lbs_blend`` (switched, s in {0, 1} per frame, for
``lbs_chosen``; blended with s in [0, 1]: one factor per frame for ``lbs_region_blend``, per set
of two overlapping regions for ``lbs_region_sets``, per vertex for ``lbs_switched``) and a
nonzero twist weight τ on each of two twist joints (``dw_twist``); the others use the
original weights only, as outside the paper's regions. ``worst=True`` gives every vertex random joints, a second weight set
and τ > 0.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from dwskin import skinning
from dwskin import transforms as tf


def make_case(n: int = 100_000, frames: int = 240, k: int = 4, joints: int = 64,
              region_fraction: float = 0.25, worst: bool = False, seed: int = 0) -> dict:
    """Arrays for every kernel: positions (n, 3), joints/weights (n, k), joint_mats (frames, J, 4, 4), ..."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, joints - 1.0, n)
    ang = rng.uniform(0.0, 2.0 * np.pi, n)
    pos = np.stack([x, 0.2 * np.cos(ang), 0.2 * np.sin(ang)], axis=1)
    nrm = np.stack([np.zeros(n), np.cos(ang), np.sin(ang)], axis=1)
    if worst:
        jnt = rng.integers(0, joints, (n, k))
    else:
        first = np.clip(np.floor(x).astype(np.int64) - (k - 1) // 2, 0, joints - k)
        jnt = first[:, None] + np.arange(k)
    w = np.maximum(1.0 - np.abs(x[:, None] - jnt) / k, 0.0) + 1e-3
    w /= w.sum(axis=1, keepdims=True)
    q = tf.quat_normalize(rng.normal(size=(frames, joints, 4)))
    mats = tf.trs_to_matrix(rng.normal(scale=0.5, size=(frames, joints, 3)), q, np.ones((frames, joints, 3)))
    region = np.ones(n, bool) if worst else (np.arange(n) % int(round(1 / region_fraction)) == 0)
    wb = w.copy()
    wb[region] = np.roll(w[region], 1, axis=1)
    # a factor per vertex: each region vertex its own group (Fortran order: lbs_blend reads it as is)
    own_group = np.where(region, np.cumsum(region) - 1, -1)
    own_factors = np.asfortranarray(rng.random((frames, int(region.sum()))).astype(np.float32))
    tau = np.zeros((n, 2))
    tau[region] = rng.random((int(region.sum()), 2))
    # two overlapping twist regions: the region's vertices in the first, the second, or both
    # (dw-blend's factor sets: its own factor each, the larger of the two where they overlap)
    two = rng.random((frames, 2))
    region_set = np.where(region, np.arange(n) % 3, -1)
    return dict(positions=pos, normals=nrm, joints=jnt, weights=w, joint_mats=mats, joints_b=jnt, weights_b=wb,
                region=region, factors=rng.random((frames, 1)), region_set=region_set,
                set_factors=np.concatenate([two, two.max(axis=1, keepdims=True)], axis=1),
                own_group=own_group, own_factors=own_factors, tau=tau, axis_origin=rng.normal(size=(frames, 2, 3)),
                axis_dir=rng.normal(size=(frames, 2, 3)), theta=rng.uniform(-np.pi, np.pi, (frames, 2)))


def alternating_medians(runs: dict, repeats: int) -> dict:
    """Median seconds per callable; one warm-up call each, then ``repeats`` rounds of all.

    Rounds (one of each per round) make a change of machine load hit every entry alike.
    """
    for fn in runs.values():
        fn()
    times = {name: [] for name in runs}
    for _ in range(repeats):
        for name, fn in runs.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: float(np.median(ts)) for name, ts in times.items()}


def bench_kernels(n: int = 100_000, frames: int = 240, k: int = 4, repeats: int = 7,
                  worst: bool = False, seed: int = 0) -> dict:
    """Median seconds of copy and each kernel (lbs, lbs_chosen, lbs_region_blend, lbs_region_sets,
    lbs_switched, dqs, dw_twist) and the ratios copy / kernel.

    The kernels run in rounds (one of each per round) so that a change of machine load hits
    them all alike; outputs are preallocated and touched before timing; the numba kernels are
    compiled by a warm-up call first.
    """
    c = make_case(n, frames, k, worst=worst, seed=seed)
    out = np.ones((frames, n, 3), np.float32)
    src = np.ones((frames, n, 3), np.float32)
    runs = {
        "copy": lambda: np.copyto(out, src),
        "lbs": lambda: skinning.lbs(c["positions"], c["joints"], c["weights"], c["joint_mats"], out=out),
        # dw: the first half of the frames bends (set A), the second half twists (set B in the region)
        "lbs_chosen": lambda: skinning.lbs_blend(c["positions"], c["joints"], c["weights"], c["joints_b"],
                                                 c["weights_b"], np.where(c["region"], 0, -1),
                                                 (np.arange(frames) >= frames // 2)[:, None].astype(float),
                                                 c["joint_mats"], out=out),
        # dw-blend: one factor per frame for the twist region
        "lbs_region_blend": lambda: skinning.lbs_blend(c["positions"], c["joints"], c["weights"],
                                                       c["joints_b"], c["weights_b"],
                                                       np.where(c["region"], 0, -1), c["factors"],
                                                       c["joint_mats"], out=out),
        # dw-blend with vertices in two regions: one factor per frame and set of regions
        "lbs_region_sets": lambda: skinning.lbs_blend(c["positions"], c["joints"], c["weights"],
                                                      c["joints_b"], c["weights_b"], c["region_set"],
                                                      c["set_factors"], c["joint_mats"], out=out),
        # a blend factor per vertex and frame (each vertex its own group), which no method needs
        "lbs_switched": lambda: skinning.lbs_blend(c["positions"], c["joints"], c["weights"], c["joints_b"],
                                                   c["weights_b"], c["own_group"], c["own_factors"],
                                                   c["joint_mats"], out=out),
        "dqs": lambda: skinning.dqs(c["positions"], c["joints"], c["weights"], c["joint_mats"], out=out),
        "dw_twist": lambda: skinning.dw_twist(c["positions"], c["joints"], c["weights"], c["joint_mats"], c["tau"],
                                              c["axis_origin"], c["axis_dir"], c["theta"], out=out),
    }
    med = alternating_medians(runs, repeats)
    return {
        "n": n, "frames": frames, "k": k, "worst": worst, "numba": skinning.numba_enabled(),
        "seconds": med,
        "ratio": {name: med["copy"] / t for name, t in med.items() if name != "copy"},
    }


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--frames", type=int, default=240)
    parser.add_argument("--k", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--worst", action="store_true")
    a = parser.parse_args(argv)
    print(json.dumps(bench_kernels(a.n, a.frames, a.k, a.repeats, a.worst), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
