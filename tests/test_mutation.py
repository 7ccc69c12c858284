"""Random corruptions of valid GLB files: every outcome is an Asset or one clean InputError.

Sources: samples/arm.glb and the small Khronos assets (SimpleSkin, RiggedSimple,
RiggedFigure). Mutations, each on the exact bytes of the GLB container (parsed by
tests/make_corpus.py, not by dwskin): flipped bytes in the JSON chunk or in the BIN chunk,
a cut at a random length, rewritten header / chunk length fields, and JSON edits (a random
path's value made negative, huge, NaN, infinite, of another type, or dropped) re-serialised
into a GLB with the original BIN chunk.

Property: ``load_asset`` returns an Asset or raises InputError (LimitError for a file that
declares more than a limit) — any other exception fails —
within 5 s and under a memory cap; a loaded Asset then goes through ``dwskin.rig.build_rig``
(when that module exists), which must return or raise a DwskinError.

Then the threats of issue 12, each its own test:

* URIs of every kind (tests/fuzz_strategies.py: absolute, ``../``, percent-encoded, ``file://``,
  symlinks out of the folder, broken or long data URIs, short / long / 8 GiB sparse files, a
  folder, a missing file) as buffer 0, as a buffer nothing references, and as a texture
  image declared ``image/png``, one at a time and mixed in one file. Property: a secret file
  beside the asset's folder is never read (the kernel's inotify says so, for any path to it),
  its marker reaches neither the error line nor the ``weights`` copy nor a bake's frames, its
  size is not disclosed, nothing is created outside the outputs; a buffer that is not the
  asset's own bytes in a regular file inside the folder is refused with one line naming the
  file. ``/dev/zero``, ``/dev/urandom`` and a FIFO go through ``dwskin weights`` in a
  subprocess with a timeout and an address-space cap: one line or success, never a hang.
* Structure: deep chains, 10^4–10^5 joints, cycles, one 2^24-element zero accessor shared by
  8 skins or 30 channels, huge key counts, degenerate numbers. Property: an Asset (through
  the rig and inspect's description) or one DwskinError line naming the file, within 5 s and
  under the memory cap, with ``DWSKIN_MAX_MEMORY=512MiB`` so a refusal comes before the cap.

Deterministic (``derandomize=True``) and bounded in the suite; ``make fuzz`` (``DWSKIN_FUZZ=1``)
runs the same properties on random examples for ``FUZZ_SECONDS``.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import struct
import warnings
from pathlib import Path

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from dwskin.asset import Asset
from dwskin.errors import DwskinError, InputError, LimitError
from dwskin.gltf import load_asset

from tests import fuzz_strategies as fs
from tests import make_corpus
from tests.fuzz_strategies import budgeted, fuzz_settings

ROOT = Path(__file__).resolve().parents[1]
from tests.paths import ASSETS  # noqa: E402
SOURCE_PATHS = [ROOT / "samples" / "arm.glb", ASSETS / "SimpleSkin" / "SimpleSkin.glb",
                ASSETS / "RiggedSimple" / "RiggedSimple.glb", ASSETS / "RiggedFigure" / "RiggedFigure.glb"]
SOURCES = {p.stem: p.read_bytes() for p in SOURCE_PATHS if p.is_file()}
SECONDS = 5.0
HAS_RIG = importlib.util.find_spec("dwskin.rig") is not None

SETTINGS = fuzz_settings(150)

pytestmark = pytest.mark.skipif("arm" not in SOURCES, reason="samples/arm.glb is missing")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("mutants") / "mutant.glb"


def check_outcome(path: Path, data: bytes) -> str:
    """Load ``data`` (written to ``path``); 'asset' or 'error'. Anything else fails the test."""
    path.write_bytes(data)
    with fs.capped(fs.Caps(seconds=SECONDS), path.name), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            asset = load_asset(path)
        except (InputError, LimitError) as exc:  # a file past a limit is refused by the limit's line
            line = exc.line()
            assert "\n" not in line and line.startswith(f"{path}: "), line
            return "error"
        finally:
            # why: a numpy warning reaches the user's stderr as lines beside the one error line
            runtime = [f"{w.filename}:{w.lineno}: {w.message}" for w in caught
                       if issubclass(w.category, RuntimeWarning)]
            assert not runtime, f"numpy warnings while loading: {runtime[:3]}"
        assert isinstance(asset, Asset)
        if HAS_RIG:
            from dwskin.rig import build_rig

            try:
                build_rig(asset)
            except DwskinError as exc:
                assert "\n" not in exc.line()
    return "asset"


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
@budgeted
def test_flipped_bytes(scratch, data):
    check_outcome(scratch, data)


@SETTINGS
@given(data=truncated())
@budgeted
def test_truncated(scratch, data):
    assert check_outcome(scratch, data) == "error"


@SETTINGS
@given(data=relengthed())
@budgeted
def test_chunk_lengths(scratch, data):
    check_outcome(scratch, data)


def misaligned_weights() -> bytes:
    """The arm with its weights' bufferView moved to byte 1 (found by make fuzz, seed
    3935946155): the floats read are garbage, NaN among them."""
    if "arm" not in SOURCES:
        return b""  # the module is skipped
    doc, blob = make_corpus.split_glb(SOURCES["arm"])
    doc = copy.deepcopy(doc)
    doc["bufferViews"][doc["accessors"][make_corpus.attribute(doc, "WEIGHTS_0")]["bufferView"]]["byteOffset"] = 1
    return make_corpus.pack_glb(json.dumps(doc).encode("utf-8"), blob)


@SETTINGS
@given(data=json_edited())
@example(data=misaligned_weights())
@budgeted
def test_json_values(scratch, data):
    check_outcome(scratch, data)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict:
    return make_corpus.build_corpus(tmp_path_factory.mktemp("corpus"))


@pytest.mark.parametrize("name", [n for n in make_corpus.CASES if n.endswith(".glb")])
def test_corpus_glb_through_loader_and_rig(scratch, corpus, name):
    """The hand-made corruptions (tests/make_corpus.py) satisfy the same property."""
    check_outcome(scratch, corpus[name][0].read_bytes())


# --------------------------------------------------------------------------- URIs of every kind


def _uri_outcome(case: fs.UriCase) -> str:
    """Load ``case`` in-process; when it loads, write its ``weights`` copy, read what a bake's
    frames embed and bake two frames. 'asset' or 'error'; anything else fails the test."""
    from dwskin.annotate import write_rotation_weights
    from dwskin.bake import bake
    from dwskin.gltf import frame_source

    with fs.capped(fs.Caps(seconds=10), f"{case.kind} as {case.target}"):
        try:
            load_asset(case.path)
        except (InputError, LimitError) as exc:
            fs.assert_one_line(exc.line(), case.path, case.secret)
            return "error"
        finally:
            _no_reads(case, "load_asset")
        steps = {
            "weights (write_rotation_weights)": lambda: write_rotation_weights(case.path, case.out / "model.dw.glb"),
            "a bake's frame source (frame_source)": lambda: frame_source(load_asset(case.path)),
            "bake --outputs frames,baked": lambda: bake(case.path, "twist90", "lbs", fps=1.0, duration=1.0,
                                                        outdir=case.out / "model.bake", outputs="frames,baked"),
        }
        for what, step in steps.items():
            try:
                got = step()
            except DwskinError as exc:
                fs.assert_one_line(exc.line(), case.path, case.secret)
                continue
            finally:
                _no_reads(case, what)
            for _, data, _ in getattr(got, "images", []):
                assert not case.secret.leaked_into(data), f"{what} would embed the secret in every frame"
    return "asset"


def _no_reads(case: fs.UriCase, what: str) -> None:
    reads = case.secret.reads()
    assert reads == 0, (f"uri {case.uri!r} ({case.target}): {what} read the secret outside the folder "
                        f"({reads} reads)")


@pytest.mark.parametrize("target", fs.TARGETS)
@pytest.mark.parametrize("kind", fs.OUTSIDE_KINDS + fs.LOCAL_KINDS)
def test_uri_kinds(tmp_path, monkeypatch, kind, target):
    """Nothing outside the asset's folder is read; a buffer not held inside it is refused."""
    monkeypatch.chdir(tmp_path)
    case = fs.write_uri_case(tmp_path, kind, target)
    before = fs.files_under(tmp_path)
    try:
        outcome = _uri_outcome(case)
        stray = [n for n in set(fs.files_under(tmp_path)) - set(before) if not n.startswith("out/")]
        assert not stray, f"created outside the outputs: {stray}"
        leaks = fs.leaks_in_tree(case.secret, case.out)
        assert not leaks, f"uri {case.uri!r} ({target}): the secret's marker is in {leaks}"
        if case.must_fail:
            assert outcome == "error", f"buffer uri {case.uri!r} ({kind}) was loaded instead of refused"
    finally:
        case.secret.close()


@pytest.fixture(scope="module")
def uri_sites(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("uri-mixes")


@fs.fuzz_settings(8)
@given(kinds=fs.uri_mixes())
@budgeted
def test_uri_mixes(uri_sites, kinds):
    """Several URI kinds in one file: the same property as test_uri_kinds."""
    import shutil
    import tempfile

    site = Path(tempfile.mkdtemp(dir=uri_sites))
    case = fs.write_uri_mix(site, kinds)
    before = fs.files_under(site)
    try:
        outcome = _uri_outcome(case)
        stray = [n for n in set(fs.files_under(site)) - set(before) if not n.startswith("out/")]
        assert not stray, f"{case.notes}: created outside the outputs: {stray}"
        leaks = fs.leaks_in_tree(case.secret, case.out)
        assert not leaks, f"{case.notes}: the secret's marker is in {leaks}"
        if case.must_fail:
            assert outcome == "error", f"{case.notes}: the buffer was loaded instead of refused"
    finally:
        case.secret.close()
        shutil.rmtree(site, ignore_errors=True)


#: a buffer of each kind, and a FIFO or a device where nothing needs it (unreferenced, an image)
SPECIAL_CASES = [(kind, "buffer") for kind in fs.SPECIAL_KINDS] + [
    ("fifo", "extra_buffer"), ("dev_zero", "extra_buffer"), ("fifo", "image"), ("dev_urandom", "image")]


@pytest.mark.parametrize("kind,target", SPECIAL_CASES, ids=[f"{k}-{t}" for k, t in SPECIAL_CASES])
def test_uri_special_files(tmp_path, kind, target):
    """/dev/zero, /dev/urandom and a FIFO: ``dwskin weights`` ends within seconds, under an
    address-space cap, with the copy written or one line naming the file; never a hang."""
    case = fs.write_uri_case(tmp_path, kind, target)
    try:
        ran = fs.run_cli(["weights", case.path, "-o", case.out / "model.dw.glb", "-q"], cwd=tmp_path,
                         timeout=8, memory=5 << 29)
        outcome = fs.assert_cli_outcome(ran, case.path, case.secret)
        if target == "buffer":
            assert outcome == "error", f"buffer uri {case.uri!r} was read as the asset's data"
        assert case.secret.reads() == 0
    finally:
        case.secret.close()


# --------------------------------------------------------------------------- structure


def _structure_outcome(path: Path, data: bytes, seconds: float = 5.0) -> str:
    """Load, rig and describe (what ``inspect`` prints) ``data``: 'asset' or 'error'."""
    from dwskin.describe import describe_asset
    from dwskin.rig import build_rig

    path.write_bytes(data)
    with fs.capped(fs.Caps(seconds=seconds), path.name), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            asset = load_asset(path)
            build_rig(asset)
            describe_asset(asset)
        except DwskinError as exc:  # InputError, LimitError, or an OptionError of the rig
            fs.assert_one_line(exc.line(), path)
            return "error"
        finally:
            runtime = [f"{w.filename}:{w.lineno}: {w.message}" for w in caught
                       if issubclass(w.category, RuntimeWarning)]
            assert not runtime, f"numpy warnings (they reach stderr): {runtime[:3]}"
    return "asset"


NAMED_STRUCTURES = {
    "ibm_2^24_shared_by_8_skins": [("shared_huge_accessor", 2**24, 8, 0)],
    "keys_2^24_shared_by_30_channels": [("shared_huge_accessor", 2**24, 0, 30)],
    "keys_2^24": [("huge_keys", 2**24)],
    "chain_495_joints": [("deep_chain", 495, True)],
    "chain_5000_nodes": [("deep_chain", 5000, False)],
    "joints_10^4": [("many_joints", 10_000)],
    "joints_10^5": [("many_joints", 100_000)],
    "cycle_of_300": [("cycle", 300)],
    "self_parent": [("cycle", 1)],
    **{f"numbers_{k}": [("numbers", k)] for k in fs.NUMBER_KINDS},
}


@pytest.fixture
def small_memory_limit(monkeypatch):
    # why: the default limit fits a 24 GiB machine; under this test's 2 GiB cap a refusal
    # must come from dwskin's estimate, not from a MemoryError
    monkeypatch.setenv("DWSKIN_MAX_MEMORY", "512MiB")


@pytest.mark.parametrize("name", sorted(NAMED_STRUCTURES))
def test_structure_named(scratch, small_memory_limit, name):
    """The sizes and shapes issue 12 names: an Asset or one line, in 5 s, under the cap."""
    data, _, _ = fs.apply_edits(NAMED_STRUCTURES[name])
    _structure_outcome(scratch, data)


@fs.fuzz_settings(20)
@given(edits=fs.structure_edits())
@budgeted
def test_structure_random(scratch, edits):
    import os

    os.environ["DWSKIN_MAX_MEMORY"] = "512MiB"  # see small_memory_limit (a fixture would be per test)
    try:
        data, _, _ = fs.apply_edits(edits)
        _structure_outcome(scratch, data)
    finally:
        os.environ.pop("DWSKIN_MAX_MEMORY", None)
