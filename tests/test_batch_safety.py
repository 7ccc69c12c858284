"""Batches survive an input that kills its worker, Ctrl-C, and Dask clusters that misbehave.

Truths: the tasks of tests/batch_safety_tasks.py, whose effects are known in advance (which
item kills its process and how, what each writes, a log of every start), and the contract of
issue 12: each input's result stands alone, a dead worker fails only the input it was running
("worker process died (killed by SIGKILL; out of memory?) while working on it") and leaves no
temporary, Ctrl-C returns in seconds with nothing started after it and nothing partial left,
and a scheduler address that is malformed, silent or workerless fails in seconds with one line.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from dwskin.batch import BatchInterrupted, run_batch
from dwskin.cli.main import cli
from tests.batch_safety_tasks import crash_on_marker, starts, work

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
LEG = ROOT / "samples" / "leg.glb"
KILLED = "worker process died (killed by SIGKILL; out of memory?) while working on it (the other inputs ran on)"


def run(args: list):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def make_items(folder: Path, n: int, **special) -> list[dict]:
    """``n`` items writing ``folder/in{i}.out``; ``special`` maps an index to extra keys."""
    out = []
    for i in range(n):
        out.append({"input": f"in{i}", "output": str(folder / f"in{i}.out"), "log": str(folder / "log"),
                    "sleep": 0.3, **special.get(f"i{i}", {})})
    return out


def temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*") if ".tmp-" in p.name or ".old-" in p.name)


# --------------------------------------------------------------------------- a worker that dies


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_dead_worker_fails_only_its_input(tmp_path, jobs):
    items = make_items(tmp_path, 5, i1={"crash": True, "sleep": 0}, i3={"exit": 3, "sleep": 0})
    seen = []
    outcomes = run_batch(work, items, jobs=jobs, on_done=seen.append)
    assert [o.ok for o in outcomes] == [True, False, True, False, True]
    assert outcomes[1].error == f"in1: {KILLED}"
    assert outcomes[3].error == "in3: worker process died (exit status 3) while working on it (the other inputs ran on)"
    assert sorted(o.input for o in seen) == [f"in{i}" for i in range(5)]  # every outcome reported once
    # the others wrote their outputs; the dead workers' temporaries are gone
    assert sorted(p.name for p in tmp_path.glob("*.out")) == ["in0.out", "in2.out", "in4.out"]
    assert temporaries(tmp_path) == []
    # each input ran exactly once: an innocent in flight beside a crash was not lost
    log = starts(tmp_path / "log")
    assert sorted(name for name, _ in log) == [f"in{i}" for i in range(5)]
    pids = dict(log)
    assert os.getpid() not in pids.values()  # a batch never runs in this process
    if jobs == 1:
        # one worker at a time, reused until it dies
        assert pids["in0"] == pids["in1"] and pids["in2"] == pids["in3"] and len(set(pids.values())) == 3


def test_a_task_interrupt_stops_the_batch_and_says_what_finished(tmp_path):
    items = make_items(tmp_path, 4, i1={"interrupt": True})
    with pytest.raises(BatchInterrupted) as info:
        run_batch(work, items, jobs=1)
    assert [o.input for o in info.value.finished] == ["in0"] and info.value.leftovers == []
    assert [name for name, _ in starts(tmp_path / "log")] == ["in0", "in1"]  # nothing started after it
    assert temporaries(tmp_path) == []


def test_cli_batch_with_a_crashing_input_and_a_bad_file(tmp_path, monkeypatch):
    """End to end with --jobs 1 (which ran in this process, so the crash took the summary with
    it): the real weights task, one input that kills its worker, one that is not a GLB."""
    from dwskin.cli import weights_cmd

    monkeypatch.setattr(weights_cmd.COMMAND, "task", crash_on_marker)
    crash = tmp_path / "crash.glb"
    shutil.copy(ARM, crash)
    bad = tmp_path / "bad.glb"
    bad.write_text("not a GLB\n")
    out = tmp_path / "out"
    result = run(["weights", ARM, crash, bad, LEG, "-o", out, "--jobs", "1", "--json"])
    assert result.exit_code == 1, result.stderr
    data = json.loads(result.stdout)
    assert (data["ok"], data["failed"]) == (2, 2)
    failed = {Path(o["input"]).name: o["error"] for o in data["results"] if not o["ok"]}
    assert failed["crash.glb"] == f"{crash}: {KILLED}" and failed["bad.glb"].startswith(f"{bad}: ")
    lines = result.stderr.splitlines()
    assert sorted(line for line in lines if line.startswith("dwskin: error: ")) == sorted(
        f"dwskin: error: {error}" for error in failed.values())
    assert lines[-1] == "dwskin: 2 done, 2 failed" and "Traceback" not in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["arm.dw.glb", "leg.dw.glb"]  # no temporary left


# --------------------------------------------------------------------------- Ctrl-C


def wait_for(condition, timeout: float, proc=None) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting"
        assert proc is None or proc.poll() is None, proc.communicate()
        time.sleep(0.05)


def group_members(pgid: int) -> list[str]:
    """Command lines of the live processes in process group ``pgid``."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                found.append((stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode())
        except (OSError, IndexError, ValueError):
            continue
    return found


@pytest.mark.parametrize("target", ["group", "parent"])
def test_ctrl_c_on_a_jobs_2_bake(tmp_path, target):
    """SIGINT as a terminal sends it (to the process group), or to the dwskin process alone."""
    inputs = []
    for i in range(1, 5):
        inputs.append(tmp_path / f"in{i}.glb")
        shutil.copy(ARM, inputs[-1])
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "dwskin", "bake", *map(str, inputs), "--clip", "twist180", "--fps", "120",
           "--duration", "20", "--method", "lbs,dw", "-o", str(out), "--jobs", "2"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        wait_for(lambda: out.is_dir() and temporaries(out), 90, proc)
        if target == "group":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGINT)
        sent = time.monotonic()
        _, err = proc.communicate(timeout=30)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert took < 10, (took, err)
    assert err.splitlines() == ["dwskin: interrupted; no partial output was left"]
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert left == [], left  # no output, no temporary: inputs 3 and 4 never started
    # no worker outlived the batch (multiprocessing's resource tracker may take a moment to go)
    wait_for(lambda: group_members(proc.pid) == [], 5)


def test_ctrl_c_says_which_inputs_finished_before_it(tmp_path):
    """A bad file fails at once; Ctrl-C while the next two bake: the line names what finished."""
    bad = tmp_path / "a-bad.glb"
    bad.write_text("not a GLB\n")
    inputs = [bad]
    for i in range(1, 4):
        inputs.append(tmp_path / f"in{i}.glb")
        shutil.copy(ARM, inputs[-1])
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "dwskin", "bake", *map(str, inputs), "--clip", "twist180", "--fps", "120",
           "--duration", "20", "-o", str(out), "--jobs", "2"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        # in1 and in2 are baking (the bad file has failed, so its worker took in2)
        wait_for(lambda: out.is_dir() and len({name.split(".bake.")[0] for name in temporaries(out)}) == 2, 90, proc)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    lines = err.splitlines()
    assert len(lines) == 2 and lines[0].startswith(f"dwskin: error: {bad}: "), err
    assert lines[1] == "dwskin: interrupted; 0 done, 1 failed before it; the other inputs left no partial output"
    assert not out.exists()  # in3 never started, in1 and in2 left nothing (and the folder made for them went)


def test_ctrl_c_lists_what_finished_and_starts_nothing_after(tmp_path):
    """run_batch itself: one input finished before the interrupt, two were running, one waited."""
    script = textwrap.dedent(f"""
        import json, sys
        from pathlib import Path
        from dwskin.batch import BatchInterrupted, run_batch
        from tests.batch_safety_tasks import work
        folder = Path({str(tmp_path)!r})
        items = [{{"input": f"in{{i}}", "output": str(folder / f"in{{i}}.out"), "log": str(folder / "log"),
                   "sleep": 0.1 if i == 0 else 60}} for i in range(4)]
        try:
            run_batch(work, items, jobs=2)
        except BatchInterrupted as exc:
            print(json.dumps([o.input for o in exc.finished]), json.dumps([str(p) for p in exc.leftovers]))
            sys.exit(130)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        # in0 done, in1 and in2 running (each has made its temporary)
        wait_for(lambda: len(starts(tmp_path / "log")) == 3 and len(temporaries(tmp_path)) == 2, 60, proc)
        os.killpg(proc.pid, signal.SIGINT)
        sent = time.monotonic()
        out, err = proc.communicate(timeout=30)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and took < 5, (took, err)
    assert "Traceback" not in err, err
    assert out.split() == ['["in0"]', "[]"]
    assert sorted(name for name, _ in starts(tmp_path / "log")) == ["in0", "in1", "in2"]  # in3 never started
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in0.out", "log"]


# --------------------------------------------------------------------------- Dask


def test_a_malformed_scheduler_address_is_a_usage_error(tmp_path):
    start = time.monotonic()
    result = run(["weights", ARM, LEG, "-o", tmp_path / "out", "--scheduler", "notaurl"])
    assert time.monotonic() - start < 3
    assert result.exit_code == 2
    assert "Invalid value for '--scheduler': notaurl: not a Dask scheduler address" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "out").exists()


@pytest.fixture
def silent_server():
    """A TCP server on loopback that accepts connections and never says anything."""
    server = socket.create_server(("127.0.0.1", 0))
    held = []

    def accept():
        while True:
            try:
                held.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        server.close()
        for conn in held:
            conn.close()


def test_a_silent_service_is_not_waited_on_forever(tmp_path, silent_server, monkeypatch):
    pytest.importorskip("distributed")  # imported before the clock starts
    monkeypatch.setattr("dwskin.batch.CONNECT_TIMEOUT", 2)
    start = time.monotonic()
    result = run(["weights", ARM, LEG, "-o", tmp_path / "out", "--scheduler", silent_server])
    assert time.monotonic() - start < 5
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"dwskin: error: --scheduler {silent_server}: cannot reach "
                                                   "the Dask scheduler (no answer in 2 s"), result.stderr


def test_an_http_server_is_one_line(tmp_path, monkeypatch):
    """An HTTP server waits for a request line that Dask's binary handshake never ends."""
    from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

    pytest.importorskip("distributed")
    monkeypatch.setattr("dwskin.batch.CONNECT_TIMEOUT", 2)
    server = ThreadingHTTPServer(("127.0.0.1", 0), SimpleHTTPRequestHandler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        start = time.monotonic()
        result = run(["weights", ARM, LEG, "-o", tmp_path / "out", "--scheduler",
                      f"127.0.0.1:{server.server_address[1]}"])
        assert time.monotonic() - start < 5
    finally:
        server.shutdown()
        server.server_close()
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler" in lines[0], result.stderr


def test_a_scheduler_without_workers_fails_in_seconds(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr("dwskin.batch.NO_WORKERS_TIMEOUT", 2)
    with distributed.LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        start = time.monotonic()
        result = run(["weights", ARM, LEG, "-o", tmp_path / "out", "--scheduler", cluster.scheduler_address])
        assert time.monotonic() - start < 8
    assert result.exit_code == 1
    assert result.stderr.splitlines() == [
        f"dwskin: error: the Dask scheduler at {cluster.scheduler_address} has no workers "
        f"(start some with `dask worker {cluster.scheduler_address}`)"]


def test_on_dask_only_the_input_that_kills_its_worker_fails(tmp_path):
    """One worker with two threads: every death blames every task the worker holds."""
    distributed = pytest.importorskip("distributed")
    import dask

    items = make_items(tmp_path, 4, i1={"crash": True, "sleep": 0})
    for item in items:
        item["sleep"] = item["sleep"] and 1.5  # the innocents are running when the worker dies
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):  # KilledWorker at the first death
        with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                                      dashboard_address=None) as cluster:
            outcomes = run_batch(work, items, scheduler=cluster.scheduler_address)
    assert [o.ok for o in outcomes] == [True, False, True, True], [o.error for o in outcomes]
    assert outcomes[1].error.startswith("in1: worker process died (")
    assert outcomes[1].error.endswith(") while working on it (the other inputs ran on)")
    assert sorted(p.name for p in tmp_path.glob("*.out")) == ["in0.out", "in2.out", "in3.out"]
    assert temporaries(tmp_path) == []  # neither the killed attempts' nor the retries'
