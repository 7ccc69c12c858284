"""The one switch for dwskin's numba kernels: ``DWSKIN_NO_NUMBA=1`` (or true / yes) turns them off.

Read at each call, so a test can flip it; the numpy code paths compute the same numbers.
Importing this module imports no numba.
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
    region waits for its slowest thread, and one sharing its core with the writer turns a
    6 ms metric pass into 25-35 ms. numba's thread count is per calling thread, so other
    threads keep theirs.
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
