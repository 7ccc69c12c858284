"""Random corruptions of valid GLB files: every outcome is an Asset or one clean InputError.

Sources: samples/arm.glb and the small Khronos assets (SimpleSkin, RiggedSimple,
RiggedFigure). Mutations, each on the exact bytes of the GLB container (parsed by
tests/make_corpus.py, not by dwskin): flipped bytes in the JSON chunk or in the BIN chunk,
a cut at a random length, rewritten header / chunk length fields, and JSON edits (a random
path's value made negative, huge, NaN, infinite, of another type, or dropped) re-serialised
into a GLB with the original BIN chunk.

Property: ``load_asset`` returns an Asset or raises InputError — any other exception fails —
within 5 s and under a memory cap; a loaded Asset then goes through ``dwskin.rig.build_rig``
(when that module exists), which must return or raise a DwskinError. Deterministic
(``derandomize=True``) and bounded so the file runs in well under a minute.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import signal
import struct
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dwskin.asset import Asset
from dwskin.errors import DwskinError, InputError
from dwskin.gltf_io import load_asset

from tests import make_corpus

ROOT = Path(__file__).resolve().parents[1]
from tests.paths import ASSETS  # noqa: E402
SOURCE_PATHS = [ROOT / "samples" / "arm.glb", ASSETS / "SimpleSkin" / "SimpleSkin.glb",
                ASSETS / "RiggedSimple" / "RiggedSimple.glb", ASSETS / "RiggedFigure" / "RiggedFigure.glb"]
SOURCES = {p.stem: p.read_bytes() for p in SOURCE_PATHS if p.is_file()}
SECONDS = 5.0
HAS_RIG = importlib.util.find_spec("dwskin.rig") is not None

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

pytestmark = pytest.mark.skipif("arm" not in SOURCES, reason="samples/arm.glb is missing")


class Hang(BaseException):
    """Raised by the alarm; a BaseException so the loader's catch-all cannot hide it."""


def _alarm(signum, frame):
    raise Hang(f"took longer than {SECONDS} s")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("mutants") / "mutant.glb"


def check_outcome(path: Path, data: bytes) -> str:
    """Load ``data`` (written to ``path``); 'asset' or 'error'. Anything else fails the test."""
    path.write_bytes(data)
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, SECONDS)
    start = time.perf_counter()
    try:
        with make_corpus.memory_cap():
            try:
                asset = load_asset(path)
            except InputError as exc:
                line = exc.line()
                assert "\n" not in line and line.startswith(f"{path}: "), line
                return "error"
            assert isinstance(asset, Asset)
            if HAS_RIG:
                from dwskin.rig import build_rig

                try:
                    build_rig(asset)
                except DwskinError as exc:
                    assert "\n" not in exc.line()
        return "asset"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        assert time.perf_counter() - start < SECONDS


def layout(data: bytes) -> dict[str, tuple[int, int]]:
    """Byte ranges (start, end) of the JSON and BIN chunk payloads of a GLB."""
    out = {}
    for offset, name in zip(make_corpus.chunk_offsets(data), ("json", "bin")):
        length = struct.unpack_from("<I", data, offset)[0]
        out[name] = (offset + 8, offset + 8 + length)
    return out


sources = st.sampled_from(sorted(SOURCES))


@st.composite
def flipped_bytes(draw, chunk: str) -> bytes:
    data = bytearray(SOURCES[draw(sources)])
    start, end = layout(bytes(data))[chunk]
    for _ in range(draw(st.integers(1, 8))):
        at = draw(st.integers(start, end - 1))
        data[at] ^= draw(st.integers(1, 255))
    return bytes(data)


@st.composite
def truncated(draw) -> bytes:
    data = SOURCES[draw(sources)]
    return data[: draw(st.integers(0, len(data) - 1))]


@st.composite
def relengthed(draw) -> bytes:
    """The header's total length or a chunk's length field set to another value."""
    data = bytearray(SOURCES[draw(sources)])
    fields = [8] + make_corpus.chunk_offsets(bytes(data))
    at = draw(st.sampled_from(fields))
    old = struct.unpack_from("<I", data, at)[0]
    new = draw(st.one_of(
        st.sampled_from([0, 1, 3, 4, 7, 8, 12, 2**31 - 1, 2**31, 2**32 - 1]),
        st.integers(max(old - 64, 0), old + 64),
        st.integers(0, 2**32 - 1),
    ))
    struct.pack_into("<I", data, at, new)
    return bytes(data)


def json_paths(value, prefix=()) -> list[tuple]:
    """Every path (tuple of keys / indices) into a JSON value, containers included."""
    paths = [prefix]
    if isinstance(value, dict):
        for k, v in value.items():
            paths += json_paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            paths += json_paths(v, prefix + (i,))
    return paths


REPLACEMENTS = st.one_of(
    st.sampled_from([-1, -2**31, 0, 2**31, 2**32 + 3, 2**53, 2**64, 1e308, -1e308, 0.5, -0.0,
                     math.nan, math.inf, -math.inf, "NaN", "", "x", True, False, None, [], {},
                     [0], [-1], {"a": 1}]),
    st.integers(-10, 10_000),
)


@st.composite
def json_edited(draw) -> bytes:
    """1–3 edits of random paths in the JSON, re-serialised with the original BIN chunk."""
    doc, blob = make_corpus.split_glb(SOURCES[draw(sources)])
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = json_paths(doc)[1:]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        old = parent[key]
        kind = draw(st.sampled_from(["replace", "drop", "negate", "scale", "swap"]))
        if kind == "drop":
            del parent[key]  # a list loses an element, a dict its key
        elif kind == "negate" and isinstance(old, (int, float)) and not isinstance(old, bool):
            parent[key] = -old - 1
        elif kind == "scale" and isinstance(old, (int, float)) and not isinstance(old, bool):
            parent[key] = old * draw(st.sampled_from([2, 16, 1000, 2**20]))
        elif kind == "swap":
            parent[key] = ({"v": old} if isinstance(old, list) else list(old.values())
                           if isinstance(old, dict) else [old] if not isinstance(old, str) else 7)
        else:
            parent[key] = copy.deepcopy(draw(REPLACEMENTS))  # why: sampled lists are shared
    return make_corpus.pack_glb(json.dumps(doc).encode("utf-8"), blob)


def test_sources_load_cleanly(scratch):
    for name, data in SOURCES.items():
        assert check_outcome(scratch, data) == "asset", name


@SETTINGS
@given(data=st.one_of(flipped_bytes("json"), flipped_bytes("bin")))
def test_flipped_bytes(scratch, data):
    check_outcome(scratch, data)


@SETTINGS
@given(data=truncated())
def test_truncated(scratch, data):
    assert check_outcome(scratch, data) == "error"


@SETTINGS
@given(data=relengthed())
def test_chunk_lengths(scratch, data):
    check_outcome(scratch, data)


@SETTINGS
@given(data=json_edited())
def test_json_values(scratch, data):
    check_outcome(scratch, data)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict:
    return make_corpus.build_corpus(tmp_path_factory.mktemp("corpus"))


@pytest.mark.parametrize("name", [n for n in make_corpus.CASES if n.endswith(".glb")])
def test_corpus_glb_through_loader_and_rig(scratch, corpus, name):
    """The hand-made corruptions (tests/make_corpus.py) satisfy the same property."""
    check_outcome(scratch, corpus[name][0].read_bytes())
