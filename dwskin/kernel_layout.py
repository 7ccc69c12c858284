"""How the skinning kernels lay out their work, without numba: tile sizes and the frame blocks.

``dwskin._kernels`` compiles these numbers into its loops; the callers in ``dwskin.skinning``
arrange their inputs by them, and need no numba to do so when the kernels come compiled ahead
of time (``dwskin.aot``).
"""

from __future__ import annotations

import numpy as np

TILE = 512  # lbs kernels: longer contiguous runs of output per frame
TILE_DQS = 256  # dqs: its extra per-frame buffers stay in cache
FB = 64  # frames per block: the kernels' SIMD lanes run over the frames of one block


def arrange_frames(data: np.ndarray) -> np.ndarray:
    """(F, J, R) per-frame per-joint rows -> (ceil(F / FB), J, R, FB) float32, zero-padded frames."""
    nframes, njoints, nrows = data.shape
    nblocks = max(1, -(-nframes // FB))
    padded = np.zeros((nblocks * FB, njoints, nrows), dtype=np.float32)
    padded[:nframes] = data
    return np.ascontiguousarray(padded.reshape(nblocks, FB, njoints, nrows).transpose(0, 2, 3, 1))
