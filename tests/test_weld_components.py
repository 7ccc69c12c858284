"""The numpy weld's connected components (``dwskin.weld.component_minima``) against scipy's
``connected_components``: the same partition, each node labelled by its component's smallest node."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from dwskin.weld import component_minima


def _scipy_minima(a, b, n):
    comp = connected_components(coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n)), directed=False)[1]
    smallest = np.full(comp.max() + 1, n)
    np.minimum.at(smallest, comp, np.arange(n))
    return smallest[comp]


def _graphs():
    rng = np.random.default_rng(5)
    for n, e in ((1, 0), (10, 3), (500, 200), (500, 700), (3000, 2900)):
        yield f"random {n}/{e}", rng.integers(0, n, e), rng.integers(0, n, e), n
    # one long path numbered against the order hooking would like (largest to smallest), and a
    # path in random order: pointer jumping has to carry the minimum along thousands of nodes
    n = 4000
    yield "reversed path", np.arange(n - 1, 0, -1), np.arange(n - 2, -1, -1), n
    perm = rng.permutation(n)
    yield "shuffled path", perm[:-1], perm[1:], n
    yield "star on the largest node", np.full(n - 1, n - 1), np.arange(n - 1), n
    # the weld's own shape: each node linked to the first node of its cell in eight grids
    k = 2000
    cells = rng.integers(0, 900, (8, k))
    first = np.array([np.unique(c, return_index=True)[1][np.unique(c, return_inverse=True)[1]] for c in cells])
    yield "eight grids", np.tile(np.arange(k), 8), first.reshape(-1), k


@pytest.mark.parametrize("name, a, b, n", list(_graphs()), ids=lambda x: x if isinstance(x, str) else "")
def test_component_minima_equal_scipy_s_components(name, a, b, n):
    got = component_minima(a, b, n)
    assert got.dtype == np.int64 and got.shape == (n,)
    np.testing.assert_array_equal(got, _scipy_minima(np.asarray(a), np.asarray(b), n))
