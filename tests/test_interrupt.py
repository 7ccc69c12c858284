"""Ctrl-C in the middle of a bake leaves no partial output and no temporary file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default disposition."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_during_bake_leaves_nothing(tmp_path):
    out = tmp_path / "arm.bake"
    # enough frames that the bake is surely still running when the signal comes
    cmd = [sys.executable, "-m", "dwskin", "bake", str(ARM), "--clip", "twist180", "--fps", "120",
           "--duration", "20", "--method", "lbs,dw,dw-twist", "-o", str(out)]
    # the child gets Ctrl-C as a terminal delivers it even when this process ignores SIGINT (a
    # background job, nohup): an ignored SIGINT is inherited, and dwskin keeps it ignored
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    # wait until the temporary folder exists: the bake is writing frames
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(p.name.startswith(".arm.bake") for p in tmp_path.iterdir()):
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "Traceback" not in err
    assert err.strip().splitlines() == ["dwskin: interrupted; no partial output was left"]
    assert list(tmp_path.iterdir()) == []
    assert ARM.stat().st_size > 0 and os.access(ARM, os.R_OK)
