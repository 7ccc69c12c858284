"""What the fuzz tests share: the two run modes, a secret outside the asset, .gltf files with
URIs of every kind, structure mutations, and the checks of one run's outcome.

Modes
-----
``make test`` runs every property deterministically (``derandomize=True``), bounded, without
shrinking, so the mutation files stay well under two minutes. ``make fuzz`` sets
``DWSKIN_FUZZ=1``: random examples (the seed comes from ``--hypothesis-seed``, which the
target prints), at most ``FUZZ_EXAMPLES`` per property, shrinking on, and ``FUZZ_SECONDS``
(default 480) shared evenly by the properties, each reported as skipped with its example
count once its share is spent (:func:`budgeted`), so CI knows what it pays.

Detection
---------
A secret file (``secret.bin``, beside the asset's folder) holds the asset's real buffer
followed by a unique marker, so a loader that follows a URI out of its folder *succeeds*
instead of failing by luck. Whether anything read it is asked of the kernel (inotify
``IN_ACCESS`` on its inode: any process, any path or symlink to it), and every file a
command writes, and its error line, is searched for the marker.
"""

from __future__ import annotations

import copy
import ctypes
import faulthandler
import functools
import json
import math
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st

from tests import make_corpus

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"

# --------------------------------------------------------------------------- the two modes

FUZZ = os.environ.get("DWSKIN_FUZZ", "") not in ("", "0")
#: the whole fuzz run's time, shared evenly by the properties that run
FUZZ_SECONDS = float(os.environ.get("FUZZ_SECONDS", "480"))
#: examples per property in a fuzz run (the time budget usually ends a property first)
FUZZ_EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "5000"))

_SUPPRESS = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much,
             HealthCheck.function_scoped_fixture]


def fuzz_settings(examples: int) -> settings:
    """``examples`` deterministic examples in the suite; many random ones under ``DWSKIN_FUZZ=1``.

    The suite does not shrink: one failing example costs at most its time cap, and being
    derandomized the same example fails again for whoever fixes it. A fuzz run shrinks.
    """
    if FUZZ:
        return settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=False, database=None,
                        suppress_health_check=_SUPPRESS, print_blob=True)
    return settings(max_examples=examples, deadline=None, derandomize=True, database=None,
                    suppress_health_check=_SUPPRESS, phases=[Phase.explicit, Phase.generate])


_BUDGETED: list[str] = []
_RUNS: dict[str, dict] = {}


def budgeted(test):
    """Register a property test; under ``DWSKIN_FUZZ=1`` it ends once its share of
    ``FUZZ_SECONDS`` is spent, reported as skipped with the number of examples it ran.

    Hypothesis has no time budget of its own, and examples that merely returned would each
    still cost a full draw; a pytest skip is the one exception it lets end a test at once.
    Once an example has failed the budget no longer applies, so the shrinking runs to its end.
    """
    name = f"{test.__module__}.{test.__qualname__}"
    _BUDGETED.append(name)

    @functools.wraps(test)
    def run(*args, **kwargs):
        if not FUZZ:
            return test(*args, **kwargs)
        state = _RUNS.setdefault(name, {"start": time.monotonic(), "examples": 0, "failed": False})
        share = FUZZ_SECONDS / max(len(_BUDGETED), 1)
        if not state["failed"] and time.monotonic() - state["start"] > share:
            pytest.skip(f"{test.__name__}: fuzz budget of {share:.0f} s spent after "
                        f"{state['examples']} random examples, none failed")
        state["examples"] += 1
        try:
            return test(*args, **kwargs)
        except BaseException:
            state["failed"] = True
            raise
    return run


# --------------------------------------------------------------------------- caps


class Hang(BaseException):
    """Raised by the alarm; a BaseException so no catch-all in dwskin can hide it."""


@dataclass
class Caps:
    """Time and memory one in-process run may take."""

    seconds: float = 5.0
    memory: int = 2 << 30  # bytes of address space above the process's size at the start


class _CompileClock:
    """Seconds in which some thread was in numba's compiler, so a cap does not count a cold
    cache (a first bake compiles for a minute here).

    The alarm must not fire while numba compiles either: its exception would leave the
    global compiler lock held and every later compile waiting for it.
    """

    def __init__(self):
        self.done, self.since, self.inside = 0.0, 0.0, 0
        self._lock = threading.RLock()  # why: the alarm handler reads it on the same thread
        try:
            from numba.core import event
        except ImportError:  # pragma: no cover - numba is a dependency
            return
        clock = self

        class Listener(event.Listener):
            # the lock is re-entrant and threads wait for it: the union of the intervals
            def on_start(self, ev):
                with clock._lock:
                    if clock.inside == 0:
                        clock.since = time.perf_counter()
                    clock.inside += 1

            def on_end(self, ev):
                with clock._lock:
                    clock.inside -= 1
                    if clock.inside == 0:
                        clock.done += time.perf_counter() - clock.since

        event.register("numba:compiler_lock", Listener())

    def compiling(self) -> bool:
        return self.inside > 0

    def seconds(self) -> float:
        """Compile time so far, a compile in progress included."""
        with self._lock:
            return self.done + (time.perf_counter() - self.since if self.inside else 0.0)


_COMPILE = _CompileClock()


class capped:
    """Context: SIGALRM after ``caps.seconds`` (raises :class:`Hang`) and an address-space cap
    (make_corpus.memory_cap); on exit, asserts the wall time stayed under the cap."""

    def __init__(self, caps: Caps, what: str):
        self.caps, self.what = caps, what

    def __enter__(self):
        def alarm(signum, frame):
            spent = time.perf_counter() - self.start - (_COMPILE.seconds() - self.compiled)
            if _COMPILE.compiling() or spent < self.caps.seconds:  # compiling: not the input's time
                signal.setitimer(signal.ITIMER_REAL, max(self.caps.seconds - spent, 0.2))
                return
            raise Hang(f"{self.what} took longer than {self.caps.seconds} s")
        self.start, self.compiled = time.perf_counter(), _COMPILE.seconds()
        self.previous = signal.signal(signal.SIGALRM, alarm)
        signal.setitimer(signal.ITIMER_REAL, self.caps.seconds)
        # why: the alarm's exception can still land inside a lock or a thread pool's shutdown
        # and leave the process waiting forever; past this the stacks are printed and it exits
        faulthandler.dump_traceback_later(self.caps.seconds * 4 + 600, exit=True)
        self.memory = make_corpus.memory_cap(self.caps.memory)
        self.memory.__enter__()
        return self

    def __exit__(self, *exc):
        try:
            self.memory.__exit__(*exc)
        finally:
            faulthandler.cancel_dump_traceback_later()
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self.previous)
        elapsed = time.perf_counter() - self.start - (_COMPILE.seconds() - self.compiled)
        if exc[0] is None:
            assert elapsed < self.caps.seconds, f"{self.what} took {elapsed:.1f} s"
        return False


# --------------------------------------------------------------------------- the secret

_IN_ACCESS = 0x1
_libc = ctypes.CDLL(None, use_errno=True)


class Secret:
    """``root/secret.bin``: ``prefix`` then a unique marker; knows whether anything read it."""

    def __init__(self, root: Path, prefix: bytes = b""):
        self.marker = f"DWSKIN-SECRET-{uuid.uuid4().hex}".encode("ascii")
        self.path = root / "secret.bin"
        # an odd size that appears in no glTF here: an error line must not disclose it
        self.path.write_bytes(prefix + self.marker * 97 + b"!" * 13)
        self.size = self.path.stat().st_size
        self._fd = _libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        if self._fd < 0 or _libc.inotify_add_watch(self._fd, os.fsencode(self.path), _IN_ACCESS) < 0:
            raise OSError(ctypes.get_errno(), "inotify is not available")

    def reads(self) -> int:
        """Read events on the secret since the last call (any process, any path to it)."""
        count = 0
        while True:
            try:
                data = os.read(self._fd, 65536)
            except BlockingIOError:
                return count
            count += len(data) // 16  # a file watch's events carry no name

    def leaked_into(self, data: bytes | str) -> bool:
        data = data.encode("utf-8", "replace") if isinstance(data, str) else data
        return self.marker[:24] in data

    def close(self) -> None:
        os.close(self._fd)


def files_under(folder: Path) -> dict[str, int]:
    """Relative path -> kind (0 file, 1 folder, 2 other) of everything under ``folder``."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            kind = 1 if p.is_dir() and not p.is_symlink() else 0 if p.is_file() else 2
            out[str(p.relative_to(folder))] = kind
    return out


def leaks_in_tree(secret: Secret, folder: Path) -> list[str]:
    """Regular files under ``folder`` (symlinks not followed) that hold the secret's marker."""
    bad = []
    for dirpath, _, filenames in os.walk(folder):
        for name in filenames:
            p = Path(dirpath) / name
            if p.is_file() and not p.is_symlink() and secret.leaked_into(p.read_bytes()):
                bad.append(str(p))
    return bad


# --------------------------------------------------------------------------- the base asset


def arm_parts() -> tuple[dict, bytes]:
    """(JSON dict, BIN chunk bytes) of samples/arm.glb (a fresh copy of the JSON)."""
    doc, blob = _ARM_PARTS
    return copy.deepcopy(doc), blob


_ARM_PARTS = make_corpus.split_glb(ARM.read_bytes()) if ARM.is_file() else ({}, b"")

# --------------------------------------------------------------------------- URIs of every kind

#: URI kinds by name (:func:`_uri_for` makes each): pointing outside the folder, needing a
#: subprocess, and inside it
OUTSIDE_KINDS = ["absolute", "dotdot", "dotdot_deep", "slash_encoded", "dots_encoded", "all_encoded",
                 "file_uri", "file_uri_host", "symlink", "symlink_folder", "backslash"]
SPECIAL_KINDS = ["dev_zero", "dev_urandom", "fifo"]  # only through a subprocess with a timeout
LOCAL_KINDS = ["ok", "directory", "missing", "data_broken", "data_not_base64", "data_short", "data_long",
               "short", "long", "sparse_huge", "empty"]
#: kinds whose buffer holds the asset's bytes and may load (everything else must be refused)
LOADABLE_KINDS = {"ok", "long", "sparse_huge", "data_long"}
TARGETS = ["buffer", "extra_buffer", "image"]


@dataclass
class UriCase:
    """One .gltf written by :func:`write_uri_case` and what it must do."""

    path: Path
    kind: str
    target: str
    uri: str
    secret: Secret
    site: Path  # the example's root: everything it writes stays under site/out
    out: Path
    must_fail: bool = False
    notes: list = field(default_factory=list)


_PNG = b"\x89PNG\r\n\x1a\n"


def _uri_for(kind: str, folder: Path, secret: Secret, payload: bytes, tag: str = "") -> str:
    """The uri of ``kind`` in ``folder``; creates whatever file it needs (names ending in ``tag``).
    ``payload`` is what a local file of the asset should hold (the buffer's bytes, or an image's)."""
    rel = os.path.relpath(secret.path, folder)  # "../secret.bin"
    if kind == "absolute":
        return str(secret.path)
    if kind == "dotdot":
        return rel
    if kind == "dotdot_deep":
        (folder / "sub").mkdir(exist_ok=True)
        return "sub/../" + rel
    if kind == "slash_encoded":
        return rel.replace("/", "%2F")
    if kind == "dots_encoded":
        return rel.replace("..", "%2E%2E")
    if kind == "all_encoded":
        return "".join(f"%{b:02X}" for b in rel.encode())
    if kind == "file_uri":
        return "file://" + str(secret.path)
    if kind == "file_uri_host":
        return "file://localhost" + str(secret.path)
    if kind == "backslash":
        return rel.replace("/", "\\")
    if kind == "symlink":
        (folder / f"link{tag}.bin").symlink_to(secret.path)
        return f"link{tag}.bin"
    if kind == "symlink_folder":
        (folder / f"up{tag}").symlink_to(secret.path.parent, target_is_directory=True)
        return f"up{tag}/" + secret.path.name
    if kind == "dev_zero":
        return "/dev/zero"
    if kind == "dev_urandom":
        return "/dev/urandom"
    if kind == "fifo":
        os.mkfifo(folder / f"pipe{tag}.bin")
        return f"pipe{tag}.bin"
    if kind == "directory":
        (folder / f"dir{tag}.bin").mkdir()
        return f"dir{tag}.bin"
    if kind == "missing":
        return f"missing{tag}.bin"
    if kind == "data_broken":
        return "data:application/octet-stream;base64,@@@@not*base64"
    if kind == "data_not_base64":
        return "data:application/octet-stream,abc"
    if kind in ("data_short", "data_long"):
        import base64

        data = payload[: len(payload) // 2] if kind == "data_short" else payload + b"\0" * 4096
        return "data:application/octet-stream;base64," + base64.b64encode(data).decode("ascii")
    name = f"part{tag}.bin"
    if kind == "ok":
        (folder / name).write_bytes(payload)
    elif kind == "short":
        (folder / name).write_bytes(payload[: len(payload) // 3])
    elif kind == "empty":
        (folder / name).write_bytes(b"")
    elif kind == "long":
        (folder / name).write_bytes(payload + os.urandom(64 << 10))
    elif kind == "sparse_huge":
        with open(folder / name, "wb") as f:  # 8 GiB on disk as a hole: a loader must read byteLength
            f.write(payload)
            f.truncate(8 << 30)
    else:
        raise ValueError(kind)
    return name


def write_uri_case(site: Path, kind: str, target: str) -> UriCase:
    """``site/asset/model.gltf``: samples/arm.glb as a .gltf whose ``target`` has a uri of ``kind``.

    target ``buffer``: buffer 0 (the asset's data) is the uri; ``extra_buffer``: buffer 0 is
    ``model.bin`` and a second buffer that nothing references is the uri (declared one byte
    shorter than the secret, so a copy of it would carry the marker); ``image``: buffer 0 is
    ``model.bin`` and the material's base colour texture is an image at the uri declared
    ``image/png``. The secret (``site/secret.bin``) holds the asset's buffer, then the marker.
    """
    return write_uri_mix(site, {target: kind})


def write_uri_mix(site: Path, kinds: dict[str, str]) -> UriCase:
    """:func:`write_uri_case` with a kind for each of several targets (``buffer``,
    ``extra_buffer``, ``image``) in one file; the case is named for the first."""
    doc, blob = arm_parts()
    folder, out = site / "asset", site / "out"
    folder.mkdir(parents=True)
    out.mkdir()
    secret = Secret(site, prefix=blob)
    uris = {}
    if "buffer" in kinds:
        doc["buffers"][0]["uri"] = uris["buffer"] = _uri_for(kinds["buffer"], folder, secret, blob, "-0")
    else:
        (folder / "model.bin").write_bytes(blob)
        doc["buffers"][0]["uri"] = "model.bin"
    if "extra_buffer" in kinds:
        uris["extra_buffer"] = _uri_for(kinds["extra_buffer"], folder, secret, blob, "-1")
        doc["buffers"].append({"uri": uris["extra_buffer"], "byteLength": secret.size - 1})
    if "image" in kinds:
        uris["image"] = _uri_for(kinds["image"], folder, secret, _PNG + b"\0" * 64, "-img")
        doc["images"] = [{"uri": uris["image"], "mimeType": "image/png"}]
        doc["textures"] = [{"source": 0}]
        doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0}
    path = folder / "model.gltf"
    path.write_text(json.dumps(doc, indent=1))
    target = next(iter(kinds))
    return UriCase(path, kinds[target], target, uris[target], secret, site, out,
                   must_fail="buffer" in kinds and kinds["buffer"] not in LOADABLE_KINDS,
                   notes=[f"{t}: {k} {uris[t]!r}" for t, k in kinds.items()])


@st.composite
def uri_mixes(draw) -> dict[str, str]:
    """Kinds for one to three targets of one .gltf (no FIFO or device: those need a subprocess)."""
    kinds = OUTSIDE_KINDS + LOCAL_KINDS
    targets = draw(st.lists(st.sampled_from(TARGETS), min_size=1, max_size=3, unique=True))
    return {t: draw(st.sampled_from(kinds)) for t in targets}


# --------------------------------------------------------------------------- structure mutations


def _append_node(doc: dict, node: dict) -> int:
    doc["nodes"].append(node)
    return len(doc["nodes"]) - 1


def _zero_accessor(doc: dict, count: int, type: str, component: int = 5126) -> int:
    """An accessor with no bufferView: ``count`` zeros (glTF 2.0 §3.6.2.3), a few bytes of JSON."""
    doc["accessors"].append({"componentType": component, "type": type, "count": int(count)})
    return len(doc["accessors"]) - 1


def deep_chain(doc: dict, blob: bytearray, depth: int, joints: bool) -> None:
    """A chain ``depth`` nodes deep below Hand; as joints of the skin (no inverse binds) or not."""
    parent = 2
    added = []
    for k in range(depth):
        child = _append_node(doc, {"name": f"chain{k}", "translation": [0.01, 0.0, 0.0]})
        doc["nodes"][parent].setdefault("children", []).append(child)
        added.append(child)
        parent = child
    if joints:
        doc["skins"][0]["joints"] += added
        doc["skins"][0].pop("inverseBindMatrices", None)


def many_joints(doc: dict, blob: bytearray, count: int) -> None:
    """``count`` more joints, children of UpperArm (a small file with a huge skin)."""
    first = len(doc["nodes"])
    doc["nodes"] += [{"name": f"j{k}"} for k in range(count)]
    doc["nodes"][0].setdefault("children", []).extend(range(first, first + count))
    doc["skins"][0]["joints"] += list(range(first, first + count))
    doc["skins"][0].pop("inverseBindMatrices", None)


def cycle(doc: dict, blob: bytearray, length: int) -> None:
    """A cycle through the arm's joints: Hand → ``length - 1`` new nodes → UpperArm (each node
    one parent, so only the cycle is wrong); ``length`` 1: ForeArm is its own child."""
    if length == 1:
        doc["nodes"][1].setdefault("children", []).append(1)
        return
    ring = [_append_node(doc, {"name": f"ring{k}"}) for k in range(length - 1)]
    for a, b in zip([2] + ring, ring + [0]):
        doc["nodes"][a].setdefault("children", []).append(b)


def shared_huge_accessor(doc: dict, blob: bytearray, count: int, skins: int, channels: int) -> None:
    """One zero-filled accessor of ``count`` elements read by ``skins`` skins (as inverse binds)
    and ``channels`` animation channels (as rotation keys, with matching zero key times)."""
    if skins:
        ibm = _zero_accessor(doc, count, "MAT4")
        base = doc["skins"][0]
        for k in range(skins):
            skin = dict(base, inverseBindMatrices=ibm, name=f"skin{k}")
            doc["skins"].append(skin)
            mesh_node = _append_node(doc, {"mesh": 0, "skin": len(doc["skins"]) - 1, "name": f"mesh{k}"})
            doc["scenes"][0]["nodes"].append(mesh_node)
    if channels:
        times = _zero_accessor(doc, count, "SCALAR")
        values = _zero_accessor(doc, count, "VEC4")
        anim = {"name": "huge", "samplers": [], "channels": []}
        for k in range(channels):
            anim["samplers"].append({"input": times, "output": values, "interpolation": "LINEAR"})
            anim["channels"].append({"sampler": k, "target": {"node": k % 3, "path": "rotation"}})
        doc["animations"].append(anim)


def huge_keys(doc: dict, blob: bytearray, count: int) -> None:
    """The wave's key times and rotations replaced by ``count``-element accessors (times rising
    from a sparse substitution would need data; zeros are what a small file can declare)."""
    s = doc["animations"][0]["samplers"][0]
    s["input"] = _zero_accessor(doc, count, "SCALAR")
    s["output"] = _zero_accessor(doc, count, "VEC4")


def _patch(doc: dict, blob: bytearray, accessor: int, rows, values) -> None:
    if "bufferView" in doc["accessors"][accessor]:  # an earlier edit may have made it all zeros
        make_corpus.element_view(doc, blob, accessor)[rows] = values


def numbers(doc: dict, blob: bytearray, kind: str) -> None:
    """Degenerate numbers the issue names: zero / NaN quaternions, zero scale, singular matrix,
    NaN normals, a zero-length twist bone, an infinite translation."""
    key_values = doc["animations"][0]["samplers"][0]["output"]
    if kind == "zero_quaternion_key":
        _patch(doc, blob, key_values, slice(None), 0.0)
    elif kind == "zero_quaternion_node":
        doc["nodes"][1]["rotation"] = [0.0, 0.0, 0.0, 0.0]
    elif kind == "unnormalized_quaternion":
        doc["nodes"][1]["rotation"] = [0.0, 0.0, 0.0, 1e-30]
    elif kind == "zero_scale":
        doc["nodes"][1]["scale"] = [0.0, 0.0, 0.0]
    elif kind == "flat_scale":
        doc["nodes"][1]["scale"] = [1.0, 0.0, 1.0]
    elif kind == "singular_matrix":
        doc["nodes"][1].pop("translation", None)
        doc["nodes"][1]["matrix"] = [1.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 1, 0, 0, 1]
    elif kind == "zero_matrix":
        doc["nodes"][1].pop("translation", None)
        doc["nodes"][1]["matrix"] = [0.0] * 16
    elif kind == "nan_normals":
        _patch(doc, blob, make_corpus.attribute(doc, "NORMAL"), slice(0, 50), np.nan)
    elif kind == "zero_normals":
        _patch(doc, blob, make_corpus.attribute(doc, "NORMAL"), slice(None), 0.0)
    elif kind == "zero_length_bone":
        doc["nodes"][2]["translation"] = [0.0, 0.0, 0.0]
    elif kind == "coincident_joints":
        doc["nodes"][1]["translation"] = [0.0, 0.0, 0.0]
        doc["nodes"][2]["translation"] = [0.0, 0.0, 0.0]
    elif kind == "huge_translation":
        doc["nodes"][1]["translation"] = [1e38, 0.0, 0.0]
    elif kind == "tiny_mesh":
        _patch(doc, blob, make_corpus.attribute(doc, "POSITION"), slice(None), 0.0)
    else:
        raise ValueError(kind)


NUMBER_KINDS = ["zero_quaternion_key", "zero_quaternion_node", "unnormalized_quaternion", "zero_scale",
                "flat_scale", "singular_matrix", "zero_matrix", "nan_normals", "zero_normals",
                "zero_length_bone", "coincident_joints", "huge_translation", "tiny_mesh"]


@st.composite
def structure_edits(draw, big: bool = True) -> list[tuple]:
    """1–3 structure edits: (function name, arguments). ``big`` allows the sizes the issue names."""
    depths = [2, 30, 200, 495, 600, 2000] + ([5000, 20000] if big else [])
    joint_counts = [10, 300, 3000] + ([10_000, 20_000, 100_000] if big else [])
    counts = [1, 1000, 2**16] + ([2**20, 2**24] if big else [])
    one = st.one_of(
        st.tuples(st.just("deep_chain"), st.sampled_from(depths), st.booleans()),
        st.tuples(st.just("many_joints"), st.sampled_from(joint_counts)),
        st.tuples(st.just("cycle"), st.sampled_from([1, 2, 5, 300])),
        st.tuples(st.just("shared_huge_accessor"), st.sampled_from(counts), st.sampled_from([0, 1, 8]),
                  st.sampled_from([0, 1, 30])),
        st.tuples(st.just("huge_keys"), st.sampled_from(counts)),
        st.tuples(st.just("numbers"), st.sampled_from(NUMBER_KINDS)),
    )
    return draw(st.lists(one, min_size=1, max_size=3))


EDITS = {"deep_chain": deep_chain, "many_joints": many_joints, "cycle": cycle,
         "shared_huge_accessor": shared_huge_accessor, "huge_keys": huge_keys, "numbers": numbers}


def apply_edits(edits: list[tuple], form: str = "glb") -> tuple[bytes, dict, bytes]:
    """The arm with ``edits`` applied: (file bytes as GLB, JSON, BIN)."""
    doc, blob = arm_parts()
    blob = bytearray(blob)
    for name, *args in edits:
        EDITS[name](doc, blob, *args)
    return make_corpus.pack_glb(doc, bytes(blob)), doc, bytes(blob)


# --------------------------------------------------------------------------- outcomes


def assert_one_line(line: str, path: Path | str, secret: Secret | None = None) -> None:
    """An error line: one line, names ``path``, no traceback, no internal error, no secret."""
    assert "\n" not in line.strip(), line
    assert str(path) in line, f"the error line does not name {path}: {line}"
    assert "Traceback" not in line and "internal error" not in line, line
    if secret is not None:
        assert not secret.leaked_into(line), f"the secret's marker is in the error line: {line}"
        # paths may hold any digits (pytest-1234): look for the size outside them
        words = re.sub(r"/[^\s'\"]*", "<path>", line)
        assert str(secret.size) not in words, f"the error line discloses the secret's size: {line}"


def finite_metrics(value, where: str = "metrics") -> None:
    """Every number in a manifest's metrics is finite; a null stands beside a string reason."""
    if isinstance(value, dict):
        if any(v is None for v in value.values()):
            assert any("reason" in k and isinstance(v, str) and v for k, v in value.items()), \
                f"{where} has a null metric without a reason: {value}"
        for k, v in value.items():
            finite_metrics(v, f"{where}.{k}")
    elif isinstance(value, list):
        for k, v in enumerate(value):
            if v is None:
                continue  # a per-frame null: its metric's dict carries the reason
            finite_metrics(v, f"{where}[{k}]")
    elif isinstance(value, float):
        assert math.isfinite(value), f"{where} is {value}"


# --------------------------------------------------------------------------- the CLI, capped


@dataclass
class Ran:
    """One ``dwskin`` subprocess: exit status, stdout, stderr (text), seconds."""

    args: list
    returncode: int
    stdout: str
    stderr: str
    seconds: float


def run_cli(args: list, cwd: Path, timeout: float = 60.0, memory: int = 5 << 29,
            env: dict | None = None) -> Ran:
    """``python -m dwskin ARGS`` in its own process group, killed (the group) past ``timeout``,
    its address space capped at ``memory`` bytes. A run past the timeout fails the test."""
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    full_env = dict(os.environ, PYTHONPATH=str(ROOT), **(env or {}))
    full_env.pop("DWSKIN_FUZZ", None)
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "dwskin", *map(str, args)], cwd=cwd, env=full_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            preexec_fn=limit, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f"dwskin {' '.join(map(str, args))} ran past {timeout:.0f} s (hung); "
                             f"stderr: {err.decode(errors='replace')[-300:]!r}") from None
    return Ran(list(args), proc.returncode, out.decode(errors="replace"), err.decode(errors="replace"),
               time.perf_counter() - start)


def assert_cli_outcome(ran: Ran, input_path: Path, secret: Secret | None = None) -> str:
    """'ok' (exit 0) or 'error' (exit 1 with one stderr line naming the input); else fails."""
    text = f"dwskin {' '.join(map(str, ran.args))}: exit {ran.returncode}, stderr {ran.stderr[-800:]!r}"
    assert ran.returncode in (0, 1), f"{text} (killed by signal {-ran.returncode})" if ran.returncode < 0 else text
    assert "Traceback" not in ran.stderr and "internal error" not in ran.stderr, text
    if secret is not None:
        assert not secret.leaked_into(ran.stderr) and not secret.leaked_into(ran.stdout), text
    if ran.returncode == 0:
        return "ok"
    lines = ran.stderr.strip().splitlines()
    assert len(lines) == 1, text
    assert_one_line(lines[0], input_path, secret)
    return "error"
