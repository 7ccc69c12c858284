"""Batches: several inputs and globs, ``--jobs`` processes, a real Dask cluster, one bad file.

Truths: the samples' sizes from samples/README.md (arm 3,986 vertices, leg 4,946), SPEC §3's
frame rule (twist90 at 10 fps: k = 0 … ⌊2 · 10⌋, 21 frames), the rule that a batch writes
what a single run writes (the single-input CLI's bytes), and, for the runner, tasks defined
here whose results and failures are known in advance.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.batch import expand_inputs, run_batch
from dwskin.cli.main import cli
from dwskin.errors import InputError, OptionError

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
LEG = ROOT / "samples" / "leg.glb"
VERTICES = {"arm": 3986, "leg": 4946}
FRAMES = 21
BAKE_FAST = ["--clip", "twist90", "--fps", "10", "--outputs", "positions"]


def run(args: list):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


@pytest.fixture
def bad(tmp_path) -> Path:
    """A text file renamed .glb."""
    path = tmp_path / "bad.glb"
    path.write_text("a text file, not a binary glTF\n")
    return path


def by_stem(data: dict) -> dict[str, dict]:
    return {Path(o["input"]).stem: o for o in data["results"]}


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def check_two_good_one_bad(result, bad: Path) -> dict[str, dict]:
    assert result.exit_code == 1, (result.stderr, result.exception)
    assert "Traceback" not in result.stderr
    data = json.loads(result.stdout)
    assert (data["ok"], data["failed"]) == (2, 1)
    outcomes = by_stem(data)
    assert outcomes["arm"]["ok"] and outcomes["leg"]["ok"] and not outcomes["bad"]["ok"]
    assert outcomes["bad"]["error"].startswith(str(bad)) and "GLB" in outcomes["bad"]["error"]
    lines = result.stderr.splitlines()
    assert f"dwskin: error: {outcomes['bad']['error']}" in lines
    assert lines[-1] == "dwskin: 2 done, 1 failed"
    return outcomes


# --------------------------------------------------------------------------- the runner


def double(item: dict) -> dict:
    return {"twice": 2 * item["n"], "pid": os.getpid()}


def fail_some(item: dict) -> dict:
    if item["n"] == 1:
        raise InputError("is broken", path=item["input"], hint="fix it")
    if item["n"] == 2:
        raise ZeroDivisionError("division by zero")
    return {"n": item["n"]}


def items(n: int) -> list[dict]:
    return [{"input": f"in{i}.glb", "n": i} for i in range(n)]


@pytest.mark.parametrize("jobs", [1, 2])
def test_run_batch_keeps_order_and_every_failure(jobs):
    outcomes = run_batch(fail_some, items(4), jobs=jobs)
    assert [o.input for o in outcomes] == ["in0.glb", "in1.glb", "in2.glb", "in3.glb"]
    assert [o.ok for o in outcomes] == [True, False, False, True]
    assert outcomes[0].result == {"n": 0} and outcomes[3].result == {"n": 3}
    assert outcomes[1].error == "in1.glb: is broken (fix it)"
    assert outcomes[2].error.startswith("in2.glb: internal error: ZeroDivisionError: division by zero")
    assert "Traceback" in outcomes[2].traceback and outcomes[1].to_json() == {
        "input": "in1.glb", "ok": False, "result": None, "error": "in1.glb: is broken (fix it)"}


def test_jobs_run_in_other_processes():
    outcomes = run_batch(double, items(3), jobs=2)
    assert [o.result["twice"] for o in outcomes] == [0, 2, 4]
    assert os.getpid() not in {o.result["pid"] for o in outcomes}


def interrupt(item: dict) -> dict:
    if item["n"] == 1:
        raise KeyboardInterrupt
    return {}


def test_keyboard_interrupt_stops_the_batch():
    seen = []
    with pytest.raises(KeyboardInterrupt):
        run_batch(interrupt, items(4), on_done=seen.append)
    assert [o.input for o in seen] == ["in0.glb"]


def test_missing_dask_is_one_clear_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # what `import distributed` sees when not installed
    with pytest.raises(OptionError) as info:
        run_batch(double, items(1), scheduler="tcp://127.0.0.1:8786")
    assert "install dwskin[distributed] for --scheduler" in info.value.line()


def test_expand_inputs_sorts_dedupes_and_reports_empty_globs(tmp_path):
    for name in ("b.glb", "a.glb", "sub/c.glb"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    paths, unmatched = expand_inputs([str(tmp_path / "*.glb"), str(tmp_path / "a.glb"),
                                      str(tmp_path / "sub" / ".." / "b.glb"), str(tmp_path / "*.gltf"),
                                      str(tmp_path / "missing.glb")])
    assert [p.name for p in paths] == ["a.glb", "b.glb", "missing.glb"]  # a literal path is kept as written
    assert [o.input for o in unmatched] == [str(tmp_path / "*.gltf")]
    assert not unmatched[0].ok and "matches no file" in unmatched[0].error
    recursive, _ = expand_inputs([str(tmp_path / "**" / "*.glb")])
    assert [p.name for p in recursive] == ["a.glb", "b.glb", "c.glb"]


# --------------------------------------------------------------------------- the CLI, --jobs


def test_weights_batch_with_jobs_completes_the_good_ones(tmp_path, bad):
    out = tmp_path / "out"
    outcomes = check_two_good_one_bad(run(["weights", ARM, LEG, bad, "-o", out, "--jobs", "2", "--json"]), bad)
    assert listing(out) == ["arm.dw.glb", "leg.dw.glb"]  # nothing for the bad one, no temporary left
    assert outcomes["arm"]["result"]["output"] == str(out / "arm.dw.glb")
    # a batch writes what a single run writes
    single = run(["weights", ARM, "-o", tmp_path / "single.glb", "--quiet"])
    assert single.exit_code == 0
    assert (tmp_path / "single.glb").read_bytes() == (out / "arm.dw.glb").read_bytes()


def test_bake_batch_with_jobs(tmp_path, bad):
    out = tmp_path / "bakes"
    check_two_good_one_bad(run(["bake", ARM, LEG, bad, *BAKE_FAST, "-o", out, "--jobs", "2", "--json"]), bad)
    assert listing(out) == ["arm.bake", "arm.bake/lbs", "arm.bake/lbs/positions.npy", "arm.bake/manifest.json",
                            "leg.bake", "leg.bake/lbs", "leg.bake/lbs/positions.npy", "leg.bake/manifest.json"]
    for stem, n in VERTICES.items():
        assert np.load(out / f"{stem}.bake" / "lbs" / "positions.npy").shape == (FRAMES, n, 3)
    # a worker (fewer threads, another process) writes the bytes a single run writes here
    single = run(["bake", LEG, *BAKE_FAST, "-o", tmp_path / "leg.bake", "--quiet"])
    assert single.exit_code == 0
    assert ((tmp_path / "leg.bake" / "lbs" / "positions.npy").read_bytes()
            == (out / "leg.bake" / "lbs" / "positions.npy").read_bytes())


def worker_threads(item: dict) -> dict:
    import numba

    return {"numba": numba.config.NUMBA_NUM_THREADS}


def test_jobs_share_the_cores(monkeypatch):
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 4)  # the parent's count decides each worker's share
    outcomes = run_batch(worker_threads, items(2), jobs=2)
    assert [o.result for o in outcomes] == [{"numba": 2}, {"numba": 2}]


def test_compare_batch_with_jobs_renders_in_each_process(tmp_path, bad):
    out = tmp_path / "sheets"
    args = ["compare", ARM, LEG, bad, "--clip", "twist90", "--fps", "10", "--frames", "first,last",
            "--methods", "lbs,dw-twist", "--size", "64", "-o", out, "--jobs", "2", "--json"]
    check_two_good_one_bad(run(args), bad)
    assert listing(out) == ["arm.compare.png", "leg.compare.png"]
    for name in listing(out):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_glob_input(tmp_path):
    out = tmp_path / "out"
    result = run(["weights", ROOT / "samples" / "*.glb", "-o", out, "--json"])
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert [Path(o["input"]).name for o in data["results"]] == ["arm.glb", "leg.glb"]
    assert listing(out) == ["arm.dw.glb", "leg.dw.glb"]
    assert result.stderr.splitlines()[-1] == "dwskin: 2 done, 0 failed"


def test_a_glob_matching_nothing_fails_alone(tmp_path):
    pattern = str(tmp_path / "*.nothing")
    result = run(["weights", ARM, pattern, "-o", tmp_path / "out", "--json"])
    assert result.exit_code == 1
    data = json.loads(result.stdout)
    assert (data["ok"], data["failed"]) == (1, 1)
    assert data["results"][-1]["input"] == pattern and "matches no file" in data["results"][-1]["error"]
    assert (tmp_path / "out" / "arm.dw.glb").is_file()


def test_duplicate_stems_are_refused_before_any_work(tmp_path):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        shutil.copy(ARM, tmp_path / sub / "arm.glb")
    out = tmp_path / "out"
    result = run(["weights", tmp_path / "a" / "arm.glb", tmp_path / "b" / "arm.glb", "-o", out])
    assert result.exit_code == 1 and result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dwskin: error: ") and "same stem" in lines[0]
    assert not out.exists()


def test_quiet_batch_prints_only_failures(tmp_path, bad):
    ok = run(["weights", ARM, LEG, "-o", tmp_path / "ok", "--quiet"])
    assert ok.exit_code == 0 and ok.stderr == "" and ok.stdout == ""
    failed = run(["weights", ARM, bad, "-o", tmp_path / "failed", "--quiet"])
    assert failed.exit_code == 1
    assert failed.stderr.splitlines() == [f"dwskin: error: {bad}: " + failed.stderr.split(f"{bad}: ", 1)[1]
                                          .splitlines()[0], "dwskin: 1 done, 1 failed"]


# --------------------------------------------------------------------------- a real Dask cluster


@pytest.fixture(scope="module")
def scheduler():
    """A dask.distributed scheduler and two worker processes on loopback."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                                       dashboard_address=None)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def test_weights_batch_on_a_dask_cluster(tmp_path, bad, scheduler):
    out = tmp_path / "out"
    outcomes = check_two_good_one_bad(run(["weights", ARM, LEG, bad, "-o", out, "--scheduler", scheduler,
                                           "--json"]), bad)
    assert listing(out) == ["arm.dw.glb", "leg.dw.glb"]
    local = run(["weights", ARM, LEG, bad, "-o", out, "--force", "--json"])
    assert by_stem(json.loads(local.stdout)) == outcomes  # gathered the same way as a local batch


def test_bake_batch_on_a_dask_cluster(tmp_path, bad, scheduler):
    out = tmp_path / "bakes"
    check_two_good_one_bad(run(["bake", ARM, LEG, bad, *BAKE_FAST, "-o", out, "--scheduler", scheduler, "--json"]),
                           bad)
    for stem, n in VERTICES.items():
        positions = np.load(out / f"{stem}.bake" / "lbs" / "positions.npy")
        assert positions.shape == (FRAMES, n, 3)
    # the same bake in this process writes the same bytes (same folder, --force)
    before = {p: (out / p).read_bytes() for p in listing(out) if (out / p).is_file()}
    assert run(["bake", ARM, LEG, *BAKE_FAST, "-o", out, "--force", "--quiet"]).exit_code == 0
    assert {p: (out / p).read_bytes() for p in before} == before


def test_one_input_on_a_dask_cluster_keeps_the_single_input_report(tmp_path, bad, scheduler):
    ok = run(["weights", ARM, "-o", tmp_path / "arm.dw.glb", "--scheduler", scheduler, "--json"])
    assert ok.exit_code == 0 and json.loads(ok.stdout)["output"] == str(tmp_path / "arm.dw.glb")
    failed = run(["weights", bad, "-o", tmp_path / "bad.dw.glb", "--scheduler", scheduler])
    assert failed.exit_code == 1 and failed.stdout == ""
    lines = failed.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"dwskin: error: {bad}: ")


def test_unreachable_scheduler_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr("dwskin.batch.CONNECT_TIMEOUT", 1)
    result = run(["weights", ARM, LEG, "-o", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9"])
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler" in lines[0], result.stderr
    assert not (tmp_path / "out").exists()  # the folder it would have made is not left behind
