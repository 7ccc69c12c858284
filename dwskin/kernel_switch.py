"""The one switch for dwskin's numba kernels: ``DWSKIN_NO_NUMBA=1`` (or true / yes) turns them off.

Read at each call, so a test can flip it; the numpy code paths compute the same numbers.
Importing this module imports no numba.

Why each numba / numpy pair exists (the one place that says it). numba is a dependency; a
numpy twin is kept where a test needs it as the reference its kernel is checked against, or
where it is also the product's path:

* skinning: ``dwskin._kernels`` (fused loops over tiles of vertices in float32, writing the
  output once, with no per-influence temporaries) beside the vectorised numpy in ``dwskin.skinning``, the
  reference that ``tests/test_skinning.py`` runs every skinning test against (its ``backend``
  fixture, ``test_paths_agree``);
* metrics: ``dwskin.metrics._kernels`` (one pass per frame over the faces or vertices, no
  per-face or per-vertex temporaries) beside the numpy forms in ``dwskin.metrics.measures``, the reference
  every test of ``tests/test_metrics.py`` is run with as well (its ``kernels`` fixture);
* weld: ``dwskin._weld_kernels.grid_labels`` (hash tables and union-find) beside
  ``dwskin.weld._grid_labels`` (sorts and connected components), which ``tests/test_curvature.py``
  checks it against merge for merge, and which welds the meshes whose cells do not fit the
  kernel's 21-bit keys;
* loading: ``dwskin.gltf.read``'s fused check and normalisation of large meshes' influences
  (``dwskin._kernels.checked_influences``) beside the numpy checks, which read the small meshes
  and word every error (a large mesh with a bad weight goes on to them for the message);
  ``tests/test_gltf_read.py`` checks that both give the same arrays.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager


def kernels_allowed() -> bool:
    """False when the environment sets ``DWSKIN_NO_NUMBA`` to 1, true or yes."""
    return os.environ.get("DWSKIN_NO_NUMBA", "").strip().lower() not in ("1", "true", "yes")


@contextmanager
def one_kernel_thread() -> Iterator[None]:
    """Within the block, parallel numba kernels called from this thread run on one thread.

    For work beside a thread that keeps a core busy (the bake's file writer): a parallel
    region waits for its slowest thread, and one sharing its core with the writer makes the
    whole pass wait for it, several times longer than the work on one thread. numba's thread
    count is per calling thread, so other threads keep theirs.
    """
    if not kernels_allowed():
        yield
        return
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)
