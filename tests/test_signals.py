"""Signals that end a run (issue 12): SIGTERM and SIGHUP clean up like Ctrl-C, a killed run's
temporaries are removed by the next run, and Ctrl-C during ``compare``'s native start-up
(OpenImageIO's nanobind module, moderngl's EGL context) ends with the one line, never a
traceback or a crash.

Truths: exit status ``128 + signum`` (130 SIGINT, 143 SIGTERM, 129 SIGHUP), one line on
stderr, and the output's folder exactly as it was before the run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dwskin import signals
from dwskin.signals import Terminated, deferred_signals, install_handlers, raise_if_signalled

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
#: a bake long enough to be surely running when the signal comes (as in test_interrupt.py)
LONG_BAKE = ["bake", str(ARM), "--clip", "twist180", "--fps", "120", "--duration", "20",
             "--method", "lbs,dw,dw-twist"]


def start(args: list[str], cwd: Path) -> subprocess.Popen:
    # the default dispositions even when the suite itself was started in the background or
    # under nohup (a shell leaves SIGINT ignored there, nohup SIGHUP, and dwskin keeps an
    # ignored signal ignored, as the user asked)
    return subprocess.Popen([sys.executable, "-m", "dwskin", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals)


def _default_signals() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def wait_for_temporary(proc: subprocess.Popen, folder: Path, prefix: str) -> None:
    """Until the run has made its temporary in ``folder`` (it is writing)."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(p.name.startswith(prefix) for p in folder.iterdir()):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    time.sleep(0.3)
    assert proc.poll() is None, proc.communicate()


@pytest.mark.parametrize("sig, line", [
    (signal.SIGTERM, "dwskin: terminated (SIGTERM); no partial output was left"),
    (signal.SIGHUP, "dwskin: terminated (SIGHUP); no partial output was left"),
])
def test_sigterm_and_sighup_during_a_bake_leave_nothing(tmp_path, sig, line):
    proc = start([*LONG_BAKE, "-o", "arm.bake"], tmp_path)
    wait_for_temporary(proc, tmp_path, ".arm.bake.tmp-")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig
    assert err.strip().splitlines() == [line]
    assert list(tmp_path.iterdir()) == []


def test_a_bake_after_a_killed_one_removes_its_temporary(tmp_path):
    """SIGKILL cannot be caught: the next run into the folder removes what the dead one left."""
    proc = start([*LONG_BAKE, "-o", "arm.bake"], tmp_path)
    wait_for_temporary(proc, tmp_path, ".arm.bake.tmp-")
    proc.kill()
    proc.communicate(timeout=60)
    left = [p.name for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].startswith(f".arm.bake.tmp-{proc.pid}-")
    second = subprocess.run([sys.executable, "-m", "dwskin", "bake", str(ARM), "--clip", "twist90", "--fps", "10",
                             "--outputs", "positions", "-o", "arm.bake", "--quiet"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert second.returncode == 0, second.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.bake"]


def wait_until_dwskin_runs(proc: subprocess.Popen) -> None:
    """Until dwskin's own code holds SIGTERM (its first statement): before, the interpreter
    is still starting, where a Ctrl-C is Python's to report, not dwskin's."""
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and proc.poll() is None:
        with open(f"/proc/{proc.pid}/status") as fh:
            caught = next(int(line.split()[1], 16) for line in fh if line.startswith("SigCgt:"))
        if caught & (1 << (signal.SIGTERM - 1)):
            return
        time.sleep(0.005)
    raise AssertionError("dwskin never started")


def test_ctrl_c_during_compare_start_up_always_ends_cleanly(tmp_path):
    """SIGINT at ten moments of start-up from dwskin's first statement on (click, numba,
    OpenImageIO, the GL context, the first cells): each run exits 130 with the one line; none
    prints a traceback, crashes, or leaves a file."""
    # a sheet large enough to be drawing still at the last moment (start-up takes ~1 s now)
    args = ["compare", str(ARM), "--clip", "twist180", "--methods", "lbs,dw,dw-blend,dw-twist,dqs",
            "--size", "2048", "-o", "sheet.png"]
    outcomes = []
    for delay in (0.0, 0.1, 0.25, 0.4, 0.6, 0.85, 1.1, 1.4, 1.8, 2.3):
        folder = tmp_path / f"at-{delay}"
        folder.mkdir()
        proc = start(args, folder)
        wait_until_dwskin_runs(proc)
        time.sleep(delay)
        running = proc.poll() is None
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        outcomes.append((delay, running, proc.returncode, err.strip().splitlines(), os.listdir(folder)))
    for delay, running, code, lines, left in outcomes:
        assert running, f"compare finished before {delay} s: make it longer"
        assert (code, lines, left) == (130, ["dwskin: interrupted; no partial output was left"], []), (delay, lines)


# --------------------------------------------------------------------------- in this process


@pytest.fixture
def own_handlers():
    """Put this process's handlers back after a test that installs dwskin's."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGXFSZ)}
    hook = sys.unraisablehook
    yield
    for s, handler in saved.items():
        signal.signal(s, handler)
    sys.unraisablehook = hook
    signals._RECEIVED.clear()  # else every later write of this process would be refused


def test_deferred_signals_deliver_after_the_body(own_handlers):
    signal.signal(signal.SIGINT, signal.default_int_handler)
    done = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # a handler would run here, between bytecodes
            done.append("the body ran to its end")
    assert done == ["the body ran to its end"]


def test_installed_handlers_raise_terminated_once(own_handlers):
    install_handlers()
    assert signal.getsignal(signal.SIGXFSZ) is signal.SIG_IGN
    with pytest.raises(Terminated) as caught:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
    assert (caught.value.name, caught.value.exit_status) == ("SIGTERM", 143)
    # the cleanup that follows is not cut short by a second one
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    assert not isinstance(caught.value, Exception)  # `except Exception` in a batch cannot swallow it


def test_a_lost_interrupt_still_keeps_the_output_from_being_published(own_handlers, tmp_path, capsys):
    """A KeyboardInterrupt raised inside a weakref callback is printed and dropped by Python,
    and the run goes on (1 compare in 60 interrupted at start-up wrote its sheet and exited 0):
    the rename that would publish an output raises it again, and nothing is left."""
    import gc
    import weakref

    from dwskin.atomic import atomic_file

    sys.unraisablehook = sys.__unraisablehook__  # as in the dwskin command (pytest has its own)
    install_handlers()

    class Thing:
        pass

    thing = Thing()
    watch = weakref.ref(thing, lambda ref: (os.kill(os.getpid(), signal.SIGINT), time.sleep(0.05)))  # noqa: F841
    with pytest.raises(KeyboardInterrupt):
        with atomic_file(tmp_path / "out.glb", kind="glb") as out:
            out.write(b"glTF")
            del thing
            gc.collect()  # the callback runs, its KeyboardInterrupt is lost: the body goes on
            out.write(b"more")
    assert os.listdir(tmp_path) == []
    with pytest.raises(KeyboardInterrupt):
        raise_if_signalled()
    assert capsys.readouterr().err == ""  # Python's "Exception ignored in …" is not printed


def test_an_ignored_sighup_stays_ignored(own_handlers):
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # nohup
    install_handlers()
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL


def test_a_numba_kernel_compiles_whole_through_ctrl_c():
    """Ctrl-C while a kernel compiles (or loads from the cache) is delivered after it, and the
    kernel works: interrupted halfway, one segfaulted when called (1 start-up in 84)."""
    code = """if True:
        import os, signal, threading
        from dwskin.signals import hold_native_start_up
        hold_native_start_up()
        import numba

        @numba.njit
        def f(x):
            return x + 1

        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
        try:
            f(1)  # a first compile takes far longer than 0.05 s
            print("not interrupted")
        except KeyboardInterrupt:  # a kernel was made before the interrupt came through
            print("interrupted after the compile", len(f.signatures), f(2))
    """
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert (proc.returncode, proc.stdout.strip()) == (0, "interrupted after the compile 1 3"), proc.stderr
