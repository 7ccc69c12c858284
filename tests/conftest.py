"""Suite-wide settings.

A kernel that misses numba's cache prints one notice line on stderr (``dwskin.kernel_switch``);
many tests assert a command's stderr exactly, and which test first meets a kernel the warm step
did not compile depends on the order they run in. The notice's own tests
(``tests/test_startup.py``) clear the variable where they need it.
"""

import os

import pytest

os.environ.setdefault("DWSKIN_QUIET_COMPILE", "1")


@pytest.fixture(params=["numba", "numpy"])
def kernels(request, monkeypatch):
    """The test runs twice: with dwskin's numba kernels and with their numpy twins (the reference)."""
    if request.param == "numpy":
        monkeypatch.setenv("DWSKIN_NO_NUMBA", "1")
    else:
        monkeypatch.delenv("DWSKIN_NO_NUMBA", raising=False)
    return request.param
