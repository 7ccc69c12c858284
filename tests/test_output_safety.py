"""What dwskin may write, replace or delete (issue 12, "It destroys what is not its own").

Truths: a file dwskin did not write (a text file, a project folder with ``.git``) is never
replaced, ``--force`` or not; no output is, contains or replaces a file an input reads (its
``.bin`` and textures included); ``/dev/null`` stays a character device as root; ``-o -``
streams a GLB or PNG; temporaries are created exclusively, so a planted link is never written
through, and those of dead processes are removed; on a full disk, under ``ulimit -f`` and in a
read-only folder every command fails with one line and leaves no file and no temporary.
Each refusal is checked by the input's bytes and mtime, before and after.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import shutil
import stat
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
from click.testing import CliRunner

from dwskin.atomic import (atomic_file, check_output, is_bake_folder, remove_stale_temporaries,
                           temporary_prefix)
from dwskin.cli.main import cli
from dwskin.errors import OutputError
from tests.gltf_builder import two_joint_strip

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
FAST_CLIP = ["--clip", "twist90", "--fps", "10"]
SMALL_COMPARE = [*FAST_CLIP, "--frames", "first,last", "--size", "64"]


def run(args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def one_error_line(result) -> str:
    """The single ``dwskin: error:`` line of a run that failed with exit status 1."""
    assert result.exit_code == 1, (result.exit_code, result.output, result.exception)
    text = result.stderr
    assert "Traceback" not in text, text
    lines = text.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dwskin: error: "), text
    return lines[0]


def snapshot(*roots: Path) -> dict:
    """Every path under ``roots`` with its kind, bytes and mtime: what a refusal must not change."""
    out = {}
    for root in roots:
        for path in [root, *sorted(root.rglob("*"))] if root.is_dir() else [root]:
            info = path.lstat()
            data = path.read_bytes() if stat.S_ISREG(info.st_mode) else None
            out[str(path)] = (stat.S_IFMT(info.st_mode), data, info.st_mtime_ns)
    return out


def tiny_png() -> bytes:
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(b"\x00\xff\x80\x00"))
            + chunk(b"IEND", b""))


def gltf_with_files(folder: Path, bin_name: str = "m.bin") -> Path:
    """``folder/m.gltf`` reading ``folder/BIN_NAME`` and the texture ``folder/textures/skin.png``."""
    builder, _ = two_joint_strip()
    (folder / bin_name).parent.mkdir(parents=True, exist_ok=True)
    path = builder.save(folder, "m", "separate", bin_name=bin_name)
    doc = json.loads(path.read_text())
    (folder / "textures").mkdir(exist_ok=True)
    (folder / "textures" / "skin.png").write_bytes(tiny_png())
    doc["images"] = [{"uri": "textures/skin.png", "mimeType": "image/png"}]
    doc["textures"] = [{"source": 0}]
    doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    for prim in doc["meshes"][0]["primitives"]:
        prim["material"] = 0
    path.write_text(json.dumps(doc))
    return path


def make_bake_folder(folder: Path, methods=("lbs",)) -> Path:
    """A folder laid out as a bake writes it (what ``--force`` may replace)."""
    folder.mkdir()
    (folder / "manifest.json").write_text(json.dumps({"dwskin": "0.1.0", "methods": list(methods)}))
    for m in methods:
        (folder / m / "frames").mkdir(parents=True)
        (folder / m / "frames" / "frame_0000.glb").write_bytes(b"glTF")
        (folder / m / "positions.npy").write_bytes(b"\x93NUMPY")
        (folder / m / "baked.glb").write_bytes(b"glTF")
    return folder


# --------------------------------------------------------------------------- --force replaces only ours


def test_bake_force_refuses_a_project_folder(tmp_path):
    project = tmp_path / "project"
    (project / ".git").mkdir(parents=True)
    (project / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (project / "main.c").write_text("int main(void) { return 0; }\n")
    before = snapshot(project, ARM)
    line = one_error_line(run(["bake", ARM, *FAST_CLIP, "--outputs", "positions", "-o", project, "--force"]))
    assert "is not a dwskin bake folder; --force replaces only those" in line and str(project) in line
    assert snapshot(project, ARM) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["project"]  # no temporary either


def test_bake_force_replaces_a_bake_folder(tmp_path):
    out = tmp_path / "arm.bake"
    args = ["bake", ARM, *FAST_CLIP, "--outputs", "positions", "-o", out]
    assert run(args).exit_code == 0 and is_bake_folder(out)
    first = (out / "lbs" / "positions.npy").stat().st_ino
    assert run(args + ["--force"]).exit_code == 0
    assert (out / "lbs" / "positions.npy").stat().st_ino != first and is_bake_folder(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.bake"]


def test_is_bake_folder_recognises_only_what_a_bake_writes(tmp_path):
    assert is_bake_folder(make_bake_folder(tmp_path / "good", ("lbs", "dw")))
    extra = make_bake_folder(tmp_path / "extra")
    (extra / "notes.txt").write_text("mine")
    inner = make_bake_folder(tmp_path / "inner")
    (inner / "lbs" / "frames" / "thesis.tex").write_text("mine")
    unlisted = make_bake_folder(tmp_path / "unlisted")
    (unlisted / "dqs").mkdir()  # a method the manifest does not list
    linked = make_bake_folder(tmp_path / "linked")
    (linked / "lbs" / "baked.glb").unlink()
    (linked / "lbs" / "baked.glb").symlink_to(ARM)
    no_version = make_bake_folder(tmp_path / "no_version")
    (no_version / "manifest.json").write_text(json.dumps({"methods": ["lbs"]}))
    not_json = make_bake_folder(tmp_path / "not_json")
    (not_json / "manifest.json").write_text("{")
    empty = tmp_path / "empty"
    empty.mkdir()
    for folder in (extra, inner, unlisted, linked, no_version, not_json, empty):
        assert not is_bake_folder(folder), folder.name


@pytest.mark.parametrize("command", ["weights", "compare"])
def test_force_refuses_a_file_of_another_kind(tmp_path, command):
    notes = tmp_path / ("notes.glb" if command == "weights" else "notes.png")
    notes.write_text("my notes\n")
    before = snapshot(notes)
    extra = SMALL_COMPARE if command == "compare" else []
    line = one_error_line(run([command, ARM, *extra, "-o", notes, "--force"]))
    kind = "a GLB" if command == "weights" else "an image"
    assert f"is not {kind} file; --force replaces only those" in line
    assert snapshot(notes) == before and sorted(os.listdir(tmp_path)) == [notes.name]


def test_weights_force_replaces_a_glb(tmp_path):
    out = tmp_path / "arm.dw.glb"
    out.write_bytes(ARM.read_bytes())
    assert run(["weights", ARM, "-o", out, "--force"]).exit_code == 0
    assert out.read_bytes()[:4] == b"glTF" and out.read_bytes() != ARM.read_bytes()
    assert sorted(os.listdir(tmp_path)) == ["arm.dw.glb"]


def test_file_outputs_refuse_a_folder_in_the_library(tmp_path):
    folder = tmp_path / "out.png"
    folder.mkdir()
    with pytest.raises(OutputError, match="is a folder, not a file"):
        check_output(folder, force=True, kind="image")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output(ARM, force=True, kind="bake")


# --------------------------------------------------------------------------- inputs are never replaced


def test_weights_refuses_to_replace_the_inputs_bin(tmp_path):
    model = gltf_with_files(tmp_path)
    before = snapshot(tmp_path)
    line = one_error_line(run(["weights", model, "-o", tmp_path / "m.bin", "--force"]))
    assert "m.bin, which an input reads" in line
    assert snapshot(tmp_path) == before


def test_compare_refuses_to_replace_the_inputs_texture(tmp_path):
    model = gltf_with_files(tmp_path)
    before = snapshot(tmp_path)
    # the texture is a PNG, the kind compare writes: only the protection refuses it
    line = one_error_line(run(["compare", model, *SMALL_COMPARE, "-o", tmp_path / "textures" / "skin.png",
                               "--force"]))
    assert "skin.png, which an input reads" in line
    assert snapshot(tmp_path) == before


def test_bake_refuses_a_folder_holding_the_inputs_bin(tmp_path):
    model = gltf_with_files(tmp_path, bin_name="data/m.bin")
    before = snapshot(tmp_path)
    line = one_error_line(run(["bake", model, *FAST_CLIP, "-o", tmp_path / "data", "--force"]))
    assert "the output folder holds" in line and "m.bin, which an input reads" in line
    assert snapshot(tmp_path) == before


def test_a_symlinked_output_is_judged_by_its_target(tmp_path):
    """A link to the input is the input: refused. A link to a GLB of ours: the GLB is replaced
    and the link stays a link. A link to nothing: refused."""
    model = tmp_path / "arm.glb"
    shutil.copy(ARM, model)
    link = tmp_path / "link.glb"
    link.symlink_to(model)
    before = snapshot(model)
    assert "which an input reads" in one_error_line(run(["weights", model, "-o", link, "--force"]))
    assert snapshot(model) == before
    real = tmp_path / "real.glb"
    real.write_bytes(b"glTF")
    link.unlink()
    link.symlink_to(real)
    assert run(["weights", model, "-o", link, "--force"]).exit_code == 0
    assert link.is_symlink() and os.readlink(link) == str(real) and real.stat().st_size > 4
    dangling = tmp_path / "dangling.glb"
    dangling.symlink_to(tmp_path / "nowhere.glb")
    assert "symbolic link to nothing" in one_error_line(run(["weights", model, "-o", dangling]))
    assert not (tmp_path / "nowhere.glb").exists()


def test_batch_refuses_an_input_inside_another_inputs_output_folder(tmp_path):
    """``a.glb`` bakes into ``out/a.bake``, where ``b.glb`` lies: the batch stops before any work."""
    shutil.copy(ARM, tmp_path / "a.glb")
    out = tmp_path / "out"
    (out / "a.bake").mkdir(parents=True)
    shutil.copy(ARM, out / "a.bake" / "b.glb")
    before = snapshot(tmp_path)
    line = one_error_line(run(["bake", tmp_path / "a.glb", out / "a.bake" / "b.glb", *FAST_CLIP,
                               "--outputs", "positions", "-o", out, "--force"]))
    assert "would hold" in line and "b.glb" in line
    assert snapshot(tmp_path) == before


def test_batch_refuses_an_output_replacing_another_inputs_bin(tmp_path):
    """``m.gltf`` reads ``x.dw.glb`` (a GLB by name only), the output of input ``x.glb``."""
    builder, _ = two_joint_strip()
    model = builder.save(tmp_path, "m", "separate", bin_name="x.dw.glb")
    shutil.copy(ARM, tmp_path / "x.glb")
    before = snapshot(tmp_path)
    line = one_error_line(run(["weights", model, tmp_path / "x.glb", "-o", tmp_path, "--force"]))
    assert "x.dw.glb, which" in line and "m.gltf reads" in line
    assert snapshot(tmp_path) == before


# --------------------------------------------------------------------------- special files and streams


@contextlib.contextmanager
def restored_devices():
    """Put ``/dev/null`` and ``/dev/stdout`` back if a regression replaced them (as root the bug
    did, for every process on the machine); the test has failed by then."""
    try:
        yield
    finally:
        if os.geteuid() == 0:
            if not stat.S_ISCHR(os.lstat("/dev/null").st_mode):
                remove_any("/dev/null")
                os.mknod("/dev/null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
                os.chmod("/dev/null", 0o666)
            if not os.path.islink("/dev/stdout"):
                remove_any("/dev/stdout")
                os.symlink("/proc/self/fd/1", "/dev/stdout")


def remove_any(path: str) -> None:
    shutil.rmtree(path) if os.path.isdir(path) and not os.path.islink(path) else os.unlink(path)


@pytest.mark.parametrize("command", ["weights", "compare", "bake"])
def test_dev_null_stays_a_device(command):
    extra = {"weights": [], "compare": SMALL_COMPARE, "bake": [*FAST_CLIP, "--outputs", "positions"]}[command]
    with restored_devices():
        result = run([command, ARM, *extra, "-o", "/dev/null", "--force"])
        assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)
    assert "/dev/null: is a character device, not a regular file or folder" in one_error_line(result)
    assert not [n for n in os.listdir("/dev") if n.startswith(".null.")]


def test_a_fifo_output_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "out.glb"
    os.mkfifo(fifo)
    line = one_error_line(run(["weights", ARM, "-o", fifo, "--force"]))
    assert "is a named pipe, not a regular file or folder" in line
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


@pytest.mark.parametrize("name", ["-", "/dev/stdout"])
def test_weights_streams_a_glb_to_standard_output(tmp_path, name):
    file_out = tmp_path / "arm.dw.glb"
    assert run(["weights", ARM, "-o", file_out]).exit_code == 0
    with restored_devices():
        result = run(["weights", ARM, "-o", name, "--force"])
        assert os.path.islink("/dev/stdout")
    assert result.exit_code == 0, result.output
    assert result.stdout_bytes == file_out.read_bytes()


def test_compare_streams_a_png_to_standard_output():
    result = run(["compare", ARM, *SMALL_COMPARE, "-o", "-"])
    assert result.exit_code == 0, result.output
    assert result.stdout_bytes.startswith(b"\x89PNG\r\n\x1a\n") and len(result.stdout_bytes) > 1000


@pytest.mark.parametrize("args, message", [
    (["weights", ARM, "-o", "-", "--json"], "--json and an output on standard output"),
    (["compare", ARM, *SMALL_COMPARE, "-o", "/dev/stdout", "--json"], "--json and an output on standard output"),
    (["bake", ARM, *FAST_CLIP, "-o", "-"], "is a folder, which cannot be written to standard output"),
    (["weights", ARM, ROOT / "samples" / "leg.glb", "-o", "-"], "with several inputs -o names a folder"),
])
def test_impossible_stream_outputs_are_refused(args, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = run(args)
    assert message in one_error_line(result) and result.stdout_bytes == b""
    assert os.listdir(tmp_path) == []  # no file named "-" either


# --------------------------------------------------------------------------- temporaries


def test_planted_links_at_predictable_names_are_never_written_through(tmp_path):
    """Every name a temporary of ``out.glb`` could be predicted to have, in this process, is a
    link to a victim file; the weights copy is written and the victim is untouched."""
    from dwskin.annotate import write_rotation_weights

    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "out.glb"
    pid = os.getpid()
    names = [f".out.glb.{kind}-{pid}{tail}" for kind in ("tmp", "old", "bin") for tail in ("", "-")]
    names = sorted({*names, *(f"{temporary_prefix('out.glb')}{s}" for s in ("", "tmp", "0", "a"))})
    for name in names:
        (tmp_path / name).symlink_to(victim)
    before = snapshot(victim)
    write_rotation_weights(ARM, out)
    assert out.read_bytes()[:4] == b"glTF" and not out.is_symlink()
    assert snapshot(victim) == before
    assert all((tmp_path / n).is_symlink() for n in names)  # a live process's names: left alone


def test_remove_stale_temporaries_removes_only_dead_processes_own(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    me = os.getpid()
    (tmp_path / f".a.glb.tmp-{dead.pid}-x1y2").write_bytes(b"partial")
    (tmp_path / f".a.bake.tmp-{dead.pid}-abc").mkdir()
    (tmp_path / f".a.bake.tmp-{dead.pid}-abc" / "manifest.json").write_text("{}")
    (tmp_path / f".a.glb.tmp-{dead.pid}").write_bytes(b"an earlier version's fixed name")
    (tmp_path / f".a.glb.tmp-{me}-live").write_bytes(b"ours, running")
    (tmp_path / f".b.bake.old-{dead.pid}-q").mkdir()  # moved aside by a run killed before its rename
    (tmp_path / f".b.bake.old-{dead.pid}-q" / "manifest.json").write_text("old")
    (tmp_path / "a.glb.tmp-1-x").write_bytes(b"not hidden: not ours")
    (tmp_path / ".notes.tmp").write_bytes(b"not ours")
    assert remove_stale_temporaries(tmp_path, "a.glb") == 2
    assert remove_stale_temporaries(tmp_path) == 2
    assert sorted(os.listdir(tmp_path)) == sorted([f".a.glb.tmp-{me}-live", "b.bake", "a.glb.tmp-1-x",
                                                   ".notes.tmp"])
    assert (tmp_path / "b.bake" / "manifest.json").read_text() == "old"  # put back, not deleted


def test_a_run_removes_the_stale_temporaries_in_its_folder(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".arm.dw.glb.tmp-{dead.pid}-k9"
    stale.write_bytes(b"x" * 1000)
    assert run(["weights", ARM, "-o", tmp_path / "arm.dw.glb"]).exit_code == 0
    assert sorted(os.listdir(tmp_path)) == ["arm.dw.glb"]


def test_atomic_file_writes_through_no_name_and_keeps_the_umask(tmp_path):
    target = tmp_path / "out.glb"
    with atomic_file(target, kind="glb") as out:
        out.write(b"glTF....")
        temps = [p for p in tmp_path.iterdir()]
        assert len(temps) == 1 and temps[0].name.startswith(temporary_prefix("out.glb"))
        assert stat.S_IMODE(temps[0].stat().st_mode) == 0o600  # mkstemp: nobody else reads it half-made
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert sorted(os.listdir(tmp_path)) == ["out.glb"]


# --------------------------------------------------------------------------- full disk, ulimit -f, read-only


@contextlib.contextmanager
def small_disk(tmp_path: Path, free: int):
    """A tmpfs with about ``free`` bytes left, or None where mounting is not permitted."""
    mount = tmp_path / "disk"
    mount.mkdir()
    size = 1 << 20
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount)],
                      capture_output=True).returncode != 0:
        yield None
        return
    try:
        filler = mount / "filler"
        filler.write_bytes(b"\0" * (size - free))
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


@pytest.mark.parametrize("name", ["sheet.png", "sheet.jpg"])
def test_compare_on_a_full_disk_fails_with_one_line_and_leaves_nothing(tmp_path, name, monkeypatch):
    """libpng left a 0-byte PNG and "wrote …", exit 0; libjpeg ended the process with its own
    message and left a temporary. Run in a process of its own, so that cannot end the suite."""
    with small_disk(tmp_path, free=8 << 10) as disk:
        if disk is not None:
            out = disk / name
            proc = subprocess.run([sys.executable, "-m", "dwskin", "compare", str(ARM), *SMALL_COMPARE,
                                   "--size", "160", "-o", str(out)], capture_output=True, text=True, timeout=120)
            assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
            assert proc.stderr.splitlines() == [f"dwskin: error: {out}: cannot write: No space left on device"]
            assert sorted(os.listdir(disk)) == ["filler"]
            return
    # mounting is not permitted here: ENOSPC simulated, the temporary being /dev/full
    import dwskin.atomic as atomic

    real = atomic.temporary_file

    def full(target):
        fd, path = real(target)
        os.dup2(os.open("/dev/full", os.O_WRONLY), fd)
        return fd, path

    monkeypatch.setattr(atomic, "temporary_file", full)
    out = tmp_path / name
    line = one_error_line(run(["compare", ARM, *SMALL_COMPARE, "--size", "160", "-o", out]))
    assert line == f"dwskin: error: {out}: cannot write: No space left on device"
    assert sorted(os.listdir(tmp_path)) == ["disk"]


def _limited(limit: int):
    def preexec():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


@pytest.mark.parametrize("args, output", [
    (["weights", ARM], "arm.dw.glb"),
    (["bake", ARM, *FAST_CLIP, "--outputs", "positions,baked"], "arm.bake"),
    (["compare", ARM, *SMALL_COMPARE], "arm.png"),
])
def test_a_file_size_limit_leaves_no_cut_short_file(tmp_path, args, output):
    """Under ``ulimit -f`` 8 KiB (below each output's size: the sheet's PNG is ~12 KB, which
    libpng cut short and OpenImageIO reported written) a write fails with EFBIG (SIGXFSZ is
    ignored), or the image is refused before it is encoded: one line, exit 1, nothing left."""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.run([sys.executable, "-m", "dwskin", *map(str, args), "-o", output], cwd=tmp_path,
                          capture_output=True, text=True, env=env, preexec_fn=_limited(8 << 10), timeout=120)
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"dwskin: error: {output}"), proc.stderr
    assert "File too large" in lines[0] or "file size limit" in lines[0]
    assert os.listdir(tmp_path) == []


@contextlib.contextmanager
def read_only_folder(tmp_path: Path):
    """A read-only bind mount of a fresh folder (root writes anywhere chmod allows), or None."""
    folder = tmp_path / "ro"
    folder.mkdir()
    ok = subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True).returncode == 0
    ok = ok and subprocess.run(["mount", "-o", "remount,ro,bind", str(folder)],
                               capture_output=True).returncode == 0
    try:
        yield folder if ok else None
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


@pytest.mark.parametrize("command", ["weights", "compare", "bake"])
def test_a_read_only_folder_gives_one_output_error_line(tmp_path, command, monkeypatch):
    extra = {"weights": [], "compare": SMALL_COMPARE, "bake": [*FAST_CLIP, "--outputs", "positions"]}[command]
    with read_only_folder(tmp_path) as folder:
        if folder is None:  # simulate it: the folder refuses writes
            folder = tmp_path / "ro"
            monkeypatch.setattr(os, "access", lambda path, mode, **kw: False)
        out = folder / {"weights": "a.glb", "compare": "a.png", "bake": "a.bake"}[command]
        line = one_error_line(run([command, ARM, *extra, "-o", out]))
        assert line == f"dwskin: error: {out}: the output's folder is not writable (choose another -o)"
        assert "internal error" not in line and os.listdir(folder) == []


def test_an_oserror_while_writing_becomes_an_output_error_naming_the_output(tmp_path, monkeypatch):
    import dwskin.atomic as atomic

    def refuse(target):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(atomic, "temporary_file", refuse)
    out = tmp_path / "a.glb"
    line = one_error_line(run(["weights", ARM, "-o", out]))
    assert line == f"dwskin: error: {out}: cannot write: Permission denied"
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- -o into new folders


@pytest.mark.parametrize("command, output", [
    (["weights"], "new/dir/arm.dw.glb"),
    (["bake", *FAST_CLIP, "--outputs", "positions"], "new/dir/arm.bake"),
    (["compare", *SMALL_COMPARE], "new/dir/arm.png"),
])
def test_a_single_output_into_missing_folders_creates_them(tmp_path, command, output):
    # the rule a batch follows (its -o folder is created): one input's -o creates its folders too
    result = run([command[0], ARM, *command[1:], "-o", tmp_path / output])
    assert result.exit_code == 0, result.output
    assert (tmp_path / output).exists()
    assert sorted(p.name for p in (tmp_path / "new" / "dir").iterdir()) == [Path(output).name]


def test_folders_made_for_a_failed_output_are_removed(tmp_path):
    target = tmp_path / "a" / "b" / "c" / "out.glb"
    with pytest.raises(OutputError):
        with atomic_file(target, kind="glb") as out:
            out.write(b"glTF")
            raise OSError(28, "No space left on device")
    assert list(tmp_path.iterdir()) == []
    # a folder that existed before, or that something else filled meanwhile, stays
    (tmp_path / "a").mkdir()
    with pytest.raises(KeyboardInterrupt):
        with atomic_file(target, kind="glb") as out:
            (tmp_path / "a" / "b").mkdir(exist_ok=True)
            (tmp_path / "a" / "b" / "note.txt").write_text("keep")
            raise KeyboardInterrupt
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == ["a", "a/b", "a/b/note.txt"]


def test_a_missing_folder_under_a_file_is_one_line(tmp_path):
    (tmp_path / "file").write_text("x")
    line = one_error_line(run(["weights", ARM, "-o", tmp_path / "file" / "x" / "arm.glb"]))
    assert "is not a folder" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
