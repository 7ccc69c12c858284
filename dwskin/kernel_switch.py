"""The one switch for dwskin's numba kernels: ``DWSKIN_NO_NUMBA=1`` (or true / yes) turns them off.

Read at each call, so a test can flip it; the numpy code paths compute the same numbers.
Importing this module imports no numba.
"""

from __future__ import annotations

import os


def kernels_allowed() -> bool:
    """False when the environment sets ``DWSKIN_NO_NUMBA`` to 1, true or yes."""
    return os.environ.get("DWSKIN_NO_NUMBA", "").strip().lower() not in ("1", "true", "yes")
