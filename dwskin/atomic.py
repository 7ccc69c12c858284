"""What dwskin may write, and how: checked, synced files built under exclusive temporaries.

An output is judged before any work is done (:func:`check_output`):

* a symbolic link is judged by what it points to, and the file it points to is what gets
  replaced (the link stays a link); a link to nothing is refused;
* an existing output that is not a regular file or folder (``/dev/null``, a FIFO, a socket, a
  device) is refused, ``--force`` or not; ``-`` and ``/dev/stdout`` mean standard output, a
  stream, where the format allows one (:func:`is_stream`);
* ``--force`` replaces only what dwskin wrote: a file of the kind the command writes (a GLB by
  its magic, an image by its format's magic bytes) or a bake folder recognised by its
  ``manifest.json`` and holding nothing a bake does not write (:func:`is_bake_folder`);
* no output may be, contain or replace a file an input reads (``protect``: every input's
  :func:`protected_files`, its external buffers and textures included).

Every file is written through a temporary created exclusively (``mkstemp``/``mkdtemp``, so a
planted symbolic link is never followed) in the output's own folder, named
``.{target}.tmp-{pid}-{random}``; every write is checked (an OSError becomes one OutputError
line naming the output), the file is synced, renamed over the target only when complete, and
the folder synced. A replaced folder is first moved aside as ``.{target}.old-{pid}-{random}``.
A failed or interrupted run removes its temporaries; those of a killed run (SIGKILL, an OOM
kill) are removed by the next run that writes into the folder (:func:`remove_stale_temporaries`).

Example
-------
>>> with atomic_file("out.glb", force=False, kind="glb") as out:   # doctest: +SKIP
...     out.write(data)
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import BinaryIO

from dwskin.errors import OutputError
from dwskin.signals import raise_if_signalled

#: the names that mean standard output
_STDOUT_PATHS = ("/dev/stdout", "/dev/fd/1", "/proc/self/fd/1")

#: image formats by their leading bytes (what ``compare`` may replace with ``--force``)
IMAGE_MAGIC = (
    (b"\x89PNG\r\n\x1a\n", "PNG"), (b"\xff\xd8\xff", "JPEG"), (b"v/1\x01", "OpenEXR"),
    (b"II*\x00", "TIFF"), (b"MM\x00*", "TIFF"), (b"II+\x00", "BigTIFF"), (b"MM\x00+", "BigTIFF"),
    (b"BM", "BMP"), (b"GIF87a", "GIF"), (b"GIF89a", "GIF"), (b"#?RADIANCE", "HDR"), (b"#?RGBE", "HDR"),
    (b"SDPX", "DPX"), (b"XPDS", "DPX"), (b"SIMPLE  =", "FITS"), (b"\x00\x00\x01\x00", "ICO"),
    (b"FORM", "IFF"), (b"\x00\x00\x00\x0cjP  \r\n\x87\n", "JPEG 2000"), (b"\xffO\xffQ", "JPEG 2000"),
    (b"\xff\n", "JPEG XL"), (b"\x00\x00\x00\x0cJXL \r\n\x87\n", "JPEG XL"), (b"\x01\xda", "SGI"),
    (b"P1", "PNM"), (b"P2", "PNM"), (b"P3", "PNM"), (b"P4", "PNM"), (b"P5", "PNM"), (b"P6", "PNM"),
    (b"P7", "PNM"), (b"Pf", "PFM"), (b"PF", "PFM"),
)

#: output kinds: what the file or folder must be for ``--force`` to replace it
KINDS = ("file", "glb", "image", "folder", "bake")
_FOLDER_KINDS = ("folder", "bake")
_KIND_NAMES = {"glb": "a GLB", "image": "an image", "bake": "a dwskin bake folder"}

#: a temporary of :func:`temporary_file` / :func:`temporary_folder` (and the fixed
#: ``.NAME.tmp-PID`` / ``.NAME.bin-PID`` names of earlier versions)
_TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?P<kind>tmp|old|bin)-(?P<pid>[0-9]{1,10})(?:-[a-z0-9_]+)?")
_FRAME_FILE = re.compile(r"frame_[0-9]{4,}\.glb")
#: the frames' images, written once per method into frames/textures/ (dwskin.gltf.write.external_images)
_TEXTURE_FILE = re.compile(r"image[0-9]+\.(png|jpg|webp|ktx2)")
#: what a bake writes into each METHOD/ folder
_METHOD_ENTRIES = {"baked.glb": "file", "positions.npy": "file", "frames": "folder"}
#: a manifest larger than this is not one dwskin wrote (it holds a few records per frame)
_MANIFEST_BYTES = 1 << 30


# --------------------------------------------------------------------------- what may be written


def is_stream(path) -> bool:
    """Whether ``path`` names standard output: ``-``, ``/dev/stdout``, ``/dev/fd/1``."""
    text = os.fspath(path)
    return text == "-" or os.path.abspath(text) in _STDOUT_PATHS


def protected_files(inputs: Iterable) -> list[Path]:
    """Real paths of every file the ``inputs`` read: each input and its external buffers and images.

    From :func:`dwskin.gltf.container.referenced_files`; an input whose references are refused (it
    will fail to load with its own error line) or missing protects just itself.
    """
    from dwskin.gltf.container import referenced_files  # why: the loader's side; not needed to import atomic

    out: list[Path] = []
    for source in inputs:
        try:
            files = referenced_files(source)
        except Exception:  # noqa: BLE001 - the loader reports the input's own problem
            files = []
        out.extend(Path(os.path.realpath(f)) for f in [source, *files])
    return out


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _conflict(target: Path, protect: Iterable) -> None:
    """OutputError if ``target`` (a real path) is, contains or replaces a protected file."""
    for source in protect:
        real = Path(os.path.realpath(source))
        if real == target or _same_file(target, real):
            raise OutputError(f"the output would replace {real}, which an input reads", path=str(target),
                              hint="choose another -o")
        if target in real.parents:
            raise OutputError(f"the output folder holds {real}, which an input reads", path=str(target),
                              hint="choose another -o")


def _describe(mode: int) -> str:
    for test, name in ((stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISFIFO, "named pipe"), (stat.S_ISSOCK, "socket")):
        if test(mode):
            return name
    return "special file"


def file_kind_matches(path: Path, kind: str) -> bool:
    """Whether the regular file ``path`` is of ``kind``: ``glb`` (starts with ``glTF``),
    ``image`` (a format's magic bytes, :data:`IMAGE_MAGIC`) or ``file`` (anything)."""
    if kind == "file":
        return True
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError:
        return False
    if kind == "glb":
        return head[:4] == b"glTF"
    if kind == "image":
        return any(head.startswith(magic) for magic, _ in IMAGE_MAGIC) or (
            head[:4] == b"RIFF" and head[8:12] == b"WEBP")
    return False


def is_bake_folder(folder: Path) -> bool:
    """Whether ``folder`` is a bake dwskin wrote: a ``manifest.json`` object with its ``"dwskin"``
    version and ``"methods"``, and nothing else but those METHOD/ folders, each holding only
    ``baked.glb``, ``positions.npy``, ``frames/frame_NNNN.glb`` and ``frames/textures/imageN.EXT``
    (no symbolic link anywhere)."""
    folder = Path(folder)
    try:
        info = os.lstat(folder / "manifest.json")
        if not stat.S_ISREG(info.st_mode) or info.st_size > _MANIFEST_BYTES:
            return False
        manifest = json.loads((folder / "manifest.json").read_bytes())
        if not (isinstance(manifest, dict) and isinstance(manifest.get("dwskin"), str)
                and isinstance(manifest.get("methods"), list)):
            return False
        methods = {m for m in manifest["methods"] if isinstance(m, str)}
        for entry in os.scandir(folder):
            if entry.name == "manifest.json":
                continue
            if entry.name not in methods or not entry.is_dir(follow_symlinks=False):
                return False
            for part in os.scandir(entry.path):
                want = _METHOD_ENTRIES.get(part.name)
                if want == "file" and part.is_file(follow_symlinks=False):
                    continue
                if want != "folder" or not part.is_dir(follow_symlinks=False):
                    return False
                for frame in os.scandir(part.path):
                    if frame.name == "textures" and frame.is_dir(follow_symlinks=False):
                        if not all(_TEXTURE_FILE.fullmatch(image.name) and image.is_file(follow_symlinks=False)
                                   for image in os.scandir(frame.path)):
                            return False
                        continue
                    if not (_FRAME_FILE.fullmatch(frame.name) and frame.is_file(follow_symlinks=False)):
                        return False
    except (OSError, ValueError):  # unreadable, or not JSON
        return False
    return True


def check_output(path, force: bool = False, protect: Iterable = (), kind: str = "file") -> Path:
    """Raise OutputError unless ``path`` may be written; return the real path to write.

    Parameters
    ----------
    path : str or Path
        The output; ``-`` or ``/dev/stdout`` is standard output (returned as ``Path("-")``;
        refused for folder kinds).
    force : bool
        Replace an existing output, if it is of ``kind``.
    protect : iterable of str or Path
        Files the run reads: the output may not be, contain or replace one (force or not).
    kind : one of :data:`KINDS`
        ``file`` / ``folder`` replace any regular file / folder with ``force`` (library use);
        ``glb``, ``image`` and ``bake`` only a file or folder dwskin would have written.

    Returns
    -------
    Path
        The output with every symbolic link resolved (what the writers replace).
    """
    if kind not in KINDS:
        raise ValueError(f"kind: {kind!r} is not one of {KINDS}")
    folder = kind in _FOLDER_KINDS
    if is_stream(path):
        if folder:
            raise OutputError("a folder cannot be written to standard output", path=str(path),
                              hint="give a folder with -o")
        return Path("-")
    path = Path(path)
    if path.is_symlink() and not path.exists():
        raise OutputError("is a symbolic link to nothing", path=str(path),
                          hint="remove the link or choose another -o")
    target = Path(os.path.realpath(path))
    existing = _existing_ancestor(target.parent, path)
    _conflict(target, protect)
    try:
        info = os.stat(target)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise OutputError(f"cannot check the output: {exc.strerror or exc}", path=str(path)) from None
    if info is not None:
        if stat.S_ISDIR(info.st_mode):
            if not folder:
                raise OutputError("is a folder, not a file", path=str(path), hint="choose another -o")
            if kind == "bake" and not is_bake_folder(target):
                raise OutputError("is not a dwskin bake folder; --force replaces only those", path=str(path),
                                  hint="choose another -o")
        elif stat.S_ISREG(info.st_mode):
            if folder:
                raise OutputError("is a file, not a folder", path=str(path), hint="choose another -o")
            if not file_kind_matches(target, kind):
                raise OutputError(f"is not {_KIND_NAMES[kind]} file; --force replaces only those",
                                  path=str(path), hint="choose another -o")
        else:
            raise OutputError(f"is a {_describe(info.st_mode)}, not a regular file or folder", path=str(path),
                              hint="choose another -o, or -o - for standard output" if not folder
                              else "choose another -o")
        if not force:
            raise OutputError("already exists", path=str(path), hint="use --force to replace it")
    if not os.access(existing, os.W_OK):
        raise OutputError("the output's folder is not writable", path=str(path), hint="choose another -o")
    return target


def _existing_ancestor(folder: Path, path) -> Path:
    """The nearest folder of ``folder`` and its ancestors that exists (``folder`` itself when it
    does); the missing ones below it are made by the writer (:func:`make_folders`). An
    ancestor that exists but is not a folder is an OutputError."""
    here = folder
    while not os.path.lexists(here):
        if here.parent == here:
            break
        here = here.parent
    if not here.is_dir():
        raise OutputError(f"cannot create its folder: {here} is not a folder", path=str(path),
                          hint="choose another -o")
    return here


def make_folders(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing ancestors (``-o some/new/dir`` as in a batch); return the
    folders made, top first, for :func:`remove_made_folders` to take back on failure. Each new
    folder's parent is synced, so the new entry lasts as the output will."""
    missing = []
    here = Path(folder)
    while not os.path.lexists(here) and here.parent != here:
        missing.append(here)
        here = here.parent
    made = []
    for f in reversed(missing):
        try:
            os.mkdir(f)
        except FileExistsError:
            if not f.is_dir():
                raise
            continue
        made.append(f)
        sync_folder(f.parent)
    return made


def remove_made_folders(made: list[Path]) -> None:
    """Remove the folders :func:`make_folders` made (deepest first), where still empty."""
    for f in reversed(made):
        try:
            os.rmdir(f)
        except OSError:
            break  # something else was put there meanwhile: keep it and what holds it


def check_stream_use(output, as_json: bool, batch: bool, folder: bool = False, remote: bool = False) -> None:
    """OutputError for a standard-output ``-o`` that cannot work: with ``--json`` (both would
    write to standard output), in a batch (``-o`` names a folder), for a folder output, or on
    a cluster (``remote``: the worker's standard output is not ours)."""
    if output is None or not is_stream(output):
        return
    if folder:
        raise OutputError("the output is a folder, which cannot be written to standard output", path=str(output),
                          hint="give a folder with -o")
    if batch:
        raise OutputError("with several inputs -o names a folder, not standard output", path=str(output),
                          hint="give a folder with -o")
    if remote:
        raise OutputError("a --scheduler worker cannot write to this standard output", path=str(output),
                          hint="give a file with -o")
    if as_json:
        raise OutputError("--json and an output on standard output both write to standard output",
                          path=str(output), hint="drop --json or give a file with -o")


# --------------------------------------------------------------------------- temporaries


def temporary_prefix(name: str, kind: str = "tmp") -> str:
    """``.{name}.{kind}-{pid}-``: the start of every temporary of output ``name`` (``kind`` tmp or old)."""
    return f".{name}.{kind}-{os.getpid()}-"


def temporary_file(target: Path) -> tuple[int, Path]:
    """A new empty file beside ``target``, created exclusively (O_EXCL, mode 0600): (fd, path)."""
    fd, name = tempfile.mkstemp(prefix=temporary_prefix(target.name), dir=target.parent)
    return fd, Path(name)


def temporary_folder(target: Path, kind: str = "tmp") -> Path:
    """A new empty folder beside ``target``, created exclusively (mode 0700)."""
    return Path(tempfile.mkdtemp(prefix=temporary_prefix(target.name, kind), dir=target.parent))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    except (OverflowError, ValueError):
        return False
    return True


def remove_stale_temporaries(folder: Path, name: str | None = None) -> int:
    """Remove the temporaries in ``folder`` (of output ``name``, or of any) whose process is dead.

    A temporary is a name ``.{name}.tmp-{pid}-…`` or ``.{name}.old-{pid}-…`` owned by this user,
    whose ``pid`` is no live process (``os.kill(pid, 0)`` raises ProcessLookupError): what a run
    killed by SIGKILL or the OOM killer left. A stale ``old`` folder (the previous output, moved
    aside by a run killed before it put the new one in place) is put back when ``name`` is
    missing. A process id reused by an unrelated live process keeps its temporary, a safe miss.

    Returns
    -------
    int
        How many were removed or put back.
    """
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    uid = os.geteuid()
    removed = 0
    for entry in entries:
        match = _TEMPORARY.fullmatch(entry.name)
        if not match or (name is not None and match["name"] != name) or _alive(int(match["pid"])):
            continue
        try:
            info = entry.stat(follow_symlinks=False)
            if info.st_uid != uid:
                continue
            original = Path(folder) / match["name"]
            if match["kind"] == "old" and stat.S_ISDIR(info.st_mode) and not os.path.lexists(original):
                os.rename(entry.path, original)
            elif stat.S_ISDIR(info.st_mode):
                shutil.rmtree(entry.path)
            else:
                os.unlink(entry.path)
            removed += 1
        except OSError:  # gone already (another run cleaned it), or not ours to remove
            continue
    return removed


#: folders this process has already cleaned of stale temporaries (a bake writes thousands of
#: frames into one folder; scanning it before each would cost the square of their number)
_CLEANED: set[str] = set()


def clean_folder_once(folder: Path) -> None:
    """:func:`remove_stale_temporaries` of every output in ``folder``, the first time this
    process writes there."""
    key = os.path.realpath(folder)
    if key not in _CLEANED:
        _CLEANED.add(key)
        remove_stale_temporaries(Path(key))


def remove_path(path) -> None:
    """Delete a file or a folder tree (never following a link); no error when it is already gone."""
    path = Path(path)
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    except FileNotFoundError:
        pass


#: threads unlinking the files of a replaced output: ext4 frees a large file's blocks in the
#: unlink itself (with ``discard``, its extents too), and unlinks of different files overlap
#: (a 1.9 GB bake: 0.7 s on one thread, 0.4 s on four)
REMOVE_THREADS = 4


def remove_tree(folder) -> None:
    """Delete the folder tree ``folder`` (never following a link), its files unlinked on
    :data:`REMOVE_THREADS` threads; no error when it is already gone.

    Walked as :func:`shutil.rmtree` walks, by folder descriptors (``os.fwalk``), so a folder
    swapped for a link meanwhile is never followed; what is left once the files are gone
    (the folders, anything that appeared meanwhile) goes through :func:`remove_path`.
    """
    from concurrent.futures import ThreadPoolExecutor

    def unlink(fd: int, name: str) -> None:
        try:
            os.unlink(name, dir_fd=fd)
        except FileNotFoundError:
            pass

    held: list[int] = []
    try:
        with ThreadPoolExecutor(max_workers=REMOVE_THREADS, thread_name_prefix="dwskin-remove") as pool:
            jobs = []
            for _, dirs, files, fd in os.fwalk(folder, follow_symlinks=False):
                fd = os.dup(fd)  # why: fwalk closes its own once it moves on; the unlinks still need it
                held.append(fd)
                links = [d for d in dirs if stat.S_ISLNK(os.stat(d, dir_fd=fd, follow_symlinks=False).st_mode)]
                jobs += [pool.submit(unlink, fd, name) for name in files + links]
            for job in jobs:
                job.result()
    except FileNotFoundError:
        pass
    finally:
        for fd in held:
            os.close(fd)
    remove_path(folder)


def sync_folder(folder: Path) -> None:
    """fsync ``folder`` itself, so a rename in it is on disk."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@lru_cache(maxsize=1)
def _sync_file_range():
    """libc's ``sync_file_range`` (Linux), or None."""
    try:
        import ctypes

        fn = ctypes.CDLL(None, use_errno=True).sync_file_range
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int64, ctypes.c_int64, ctypes.c_uint]
    return fn


def start_writeback(fd: int, offset: int, length: int) -> None:
    """Start writing ``length`` bytes at ``offset`` of ``fd`` to disk, without waiting.

    A bake appends hundreds of MB; started chunk by chunk while the next is skinned, the
    writeback overlaps the work, and the fsync before the folder is renamed waits only for the
    last chunk (it took as long as the whole bake otherwise). Best effort: nothing on failure.
    """
    fn = _sync_file_range()
    if fn is not None:
        fn(fd, offset, length, 2)  # SYNC_FILE_RANGE_WRITE


def sync_tree(folder: Path) -> None:
    """fsync every file and folder under ``folder`` (a bake, before it is renamed into place)."""
    for root, dirs, files in os.walk(folder):
        for name in files:
            fd = os.open(os.path.join(root, name), os.O_RDONLY | os.O_NOFOLLOW)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        sync_folder(Path(root))


@lru_cache(maxsize=1)
def _umask() -> int:
    """The process's umask, read without changing it (``os.umask`` sets it, racing other threads)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    return 0o022


@contextmanager
def cleanup_on_failure(path, cleanup: Callable[[], None]) -> Iterator[None]:
    """Run ``cleanup`` if the body raises anything (Ctrl-C and signals included); an OSError
    becomes an OutputError naming ``path``.

    The one place where a failed write of ``path`` turns into the user's one-line error.
    """
    try:
        yield
    except OSError as exc:
        cleanup()
        raise OutputError(f"cannot write: {exc.strerror or exc}", path=str(path)) from exc
    except BaseException:
        cleanup()
        raise


# --------------------------------------------------------------------------- writers


class _Stream:
    """Standard output as the file a writer writes (bytes), flushed at the end; never closed."""

    def __init__(self):
        self.raw = sys.stdout.buffer

    def write(self, data) -> int:
        return self.raw.write(data)


class _Scratch:
    """What a writer makes on its way to one output: the temporary and the folders it created
    (``-o some/new/dir/...``); :meth:`remove` takes both back when the output fails."""

    def __init__(self):
        self.tmp: Path | None = None
        self.made: list[Path] = []

    def prepare(self, target: Path) -> None:
        """Create the output's missing folders and clear stale temporaries beside it."""
        self.made.extend(make_folders(target.parent))
        clean_folder_once(target.parent)

    def remove(self) -> None:
        if self.tmp is not None:
            remove_path(self.tmp)
        remove_made_folders(self.made)


@contextmanager
def atomic_file(path, force: bool = False, protect: Iterable = (), kind: str = "file",
                sync: bool = True) -> Iterator[BinaryIO]:
    """Yield a binary file for one output; it replaces ``path`` only once completely written.

    Parameters
    ----------
    path : str or Path
        The output file (see :func:`check_output`; ``-`` writes to standard output, unbuffered
        by us: the writer should build its bytes first).
    force, protect, kind
        As for :func:`check_output`, checked before the body runs.
    sync : bool
        fsync the file before the rename and the folder after it (False where a caller syncs a
        whole tree itself, as a bake does).

    Yields
    ------
    file object
        Writes go to a temporary created exclusively beside the target; every write is
        checked. On any exception (Ctrl-C and signals included) the temporary is removed and an
        OSError becomes an OutputError naming ``path``.
    """
    if kind in _FOLDER_KINDS:
        raise ValueError(f"kind: {kind!r} is a folder kind")
    target = check_output(path, force, protect, kind)
    if target == Path("-"):
        stream = _Stream()
        with cleanup_on_failure(path, lambda: None):
            yield stream
            stream.raw.flush()
        return
    scratch = _Scratch()
    out = None

    def cleanup():
        if out is not None:
            out.close()
        scratch.remove()

    with cleanup_on_failure(path, cleanup):
        scratch.prepare(target)
        fd, scratch.tmp = temporary_file(target)
        out = os.fdopen(fd, "wb")
        yield out
        out.flush()
        _finish(out.fileno(), sync)
        out.close()
        _publish(scratch.tmp, target, sync)
        scratch.tmp = None


def _finish(fd: int, sync: bool) -> None:
    """A complete temporary file's mode as a plain new file's (mkstemp makes it 0600), synced."""
    os.fchmod(fd, 0o666 & ~_umask())
    if sync:
        os.fsync(fd)


def _publish(tmp: Path, target: Path, sync: bool) -> None:
    """Rename a complete temporary over ``target``; the folder synced so the rename lasts."""
    raise_if_signalled()  # an interrupt whose exception was lost: still no output
    os.replace(tmp, target)
    if sync:
        sync_folder(target.parent)


@contextmanager
def atomic_output(path, force: bool = False, protect: Iterable = (), kind: str = "file",
                  sync: bool = True) -> Iterator[Path]:
    """Yield a temporary path for one output file that a writer opens by name (OpenImageIO,
    numpy); rename it over ``path`` on success.

    The temporary is created exclusively, empty, beside ``path``; before the rename it must
    still be the file created (a name swapped under us is refused). Prefer :func:`atomic_file`,
    which never reopens a name.

    Parameters
    ----------
    path, force, protect, kind, sync
        As for :func:`atomic_file` (no stream: a path is needed).

    Yields
    ------
    Path
        ``DIR/.NAME.tmp-PID-RANDOM``; the body writes the complete file there.

    Raises
    ------
    OutputError
        ``path`` may not be written (:func:`check_output`), or writing failed (an OSError in
        the body). On any exception the temporary is removed.
    """
    if is_stream(path):
        raise OutputError("cannot be written to standard output", path=str(path), hint="give a file with -o")
    if kind in _FOLDER_KINDS:
        raise ValueError(f"kind: {kind!r} is a folder kind")
    target = check_output(path, force, protect, kind)
    scratch = _Scratch()
    with cleanup_on_failure(path, scratch.remove):
        scratch.prepare(target)
        fd, tmp = temporary_file(target)
        scratch.tmp = tmp
        try:
            created = os.fstat(fd)
            yield tmp
            now = os.lstat(tmp)
            if (now.st_dev, now.st_ino) != (created.st_dev, created.st_ino) or not stat.S_ISREG(now.st_mode):
                raise OutputError("its temporary file was replaced while it was written", path=str(path))
            if now.st_size == 0:
                raise OutputError("nothing was written", path=str(path))
            _finish(fd, sync)
        finally:
            os.close(fd)
        _publish(tmp, target, sync)
        scratch.tmp = None


@contextmanager
def atomic_directory(path, force: bool = False, protect: Iterable = (), kind: str = "folder",
                     sync: bool = True) -> Iterator[Path]:
    """Yield a temporary folder for one output folder; put it at ``path`` on success.

    With ``force`` an existing ``path`` (of ``kind``) is moved aside only once the new folder is
    complete, then deleted; if the final rename fails the old one is put back.

    Parameters
    ----------
    path : str or Path
        The final output folder.
    force : bool
        Replace an existing ``path`` (checked before the body runs).
    protect : iterable of str or Path
        Files the run reads: none may lie inside ``path``.
    kind : "folder" (any folder, library use) or "bake" (only a bake dwskin wrote)
    sync : bool
        fsync every file and folder of the new tree before it is renamed into place.

    Yields
    ------
    Path
        ``PARENT/.NAME.tmp-PID-RANDOM``, an empty folder created exclusively.
    """
    if kind not in _FOLDER_KINDS:
        raise ValueError(f"kind: {kind!r} is not a folder kind")
    target = check_output(path, force, protect, kind)
    scratch = _Scratch()
    with cleanup_on_failure(path, scratch.remove):
        scratch.prepare(target)
        tmp = scratch.tmp = temporary_folder(target)
        try:
            yield tmp
        except OutputError as exc:
            # a file of the folder failed: name it where the user will look for it
            inner = exc.path or ""
            if inner == str(tmp) or inner.startswith(str(tmp) + os.sep):
                raise OutputError(exc.message, path=str(path) + inner[len(str(tmp)):], hint=exc.hint) from exc
            raise
        os.chmod(tmp, 0o777 & ~_umask())
        if sync:
            sync_tree(tmp)
        raise_if_signalled()  # an interrupt whose exception was lost: still no output
        if os.path.lexists(target):
            # an empty folder made exclusively: rename(2) replaces it atomically, and no link
            # planted at a predictable name can be followed
            old = temporary_folder(target, "old")
            os.rename(target, old)
            try:
                os.rename(tmp, target)
            except BaseException:
                os.rename(old, target)
                raise
            scratch.tmp = None
            remove_tree(old)
        else:
            os.rename(tmp, target)
            scratch.tmp = None
        if sync:
            sync_folder(target.parent)
