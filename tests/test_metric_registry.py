"""Adding a metric is one object: registered, it reaches the manifest, ``--json`` and the text
table with no other edit; unregistered, it is gone from all three.

The toy metric is each frame's farthest vertex from the origin. Its truth is read back from the
bake's own ``positions.npy`` with numpy (independent of the metric's code); the registry's four
metrics are checked against the manifest keys SPEC §4 names and the method records.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.bake import bake
from dwskin.cli.bake_cmd import text_report
from dwskin.cli.main import cli
from dwskin.jsonio import rounded
from dwskin.manifest import json_summary, summary_table
from dwskin.methods import METHODS as METHOD_RECORDS
from dwskin.metrics import METRICS, Metric, metric_named, register, unregister

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"


class FarthestVertex(Metric):
    """Per frame the largest distance of a skinned vertex from the origin (a toy metric)."""

    name = "farthest"
    header = f"{'farthest':>9}"

    def start(self, plan, method, measures):
        return np.zeros(len(plan.times))

    def add(self, state, chunk):
        state[chunk.frames] = np.linalg.norm(chunk.positions.astype(np.float64), axis=-1).max(axis=1)

    def summary(self, state):
        return {"max": rounded(state.max()), "frame": int(np.argmax(state)), "per_frame": [rounded(x) for x in state]}

    def cell(self, entry):
        return f"{entry['max']:9.4f}"


@pytest.fixture
def farthest():
    metric = register(FarthestVertex())
    try:
        yield metric
    finally:
        unregister(metric.name)


def cli_json(tmp_path: Path, name: str) -> dict:
    result = CliRunner().invoke(cli, ["bake", str(ARM), "--clip", "twist90", "--fps", "5", "--method", "lbs,dw",
                                      "--outputs", "positions", "-o", str(tmp_path / name), "--json"],
                                prog_name="dwskin")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_the_registry_lists_the_four_metrics_of_spec_4_in_the_manifests_order():
    assert [m.name for m in METRICS] == ["collapse", "volume_ratio", "pop", "bend_fidelity"]
    bend = metric_named("bend_fidelity")
    # bend fidelity is reported exactly for the methods whose record promises to equal lbs in bends
    assert {n for n in METHOD_RECORDS if bend.applies(n)} == {n for n, m in METHOD_RECORDS.items() if m.bend_fidelity}
    assert all(metric_named(n).applies(m) for n in ("collapse", "volume_ratio", "pop") for m in METHOD_RECORDS)


def test_a_registered_metric_reaches_the_manifest_json_and_table_and_leaves_when_unregistered(tmp_path, farthest):
    with pytest.raises(ValueError, match="registered already"):
        register(FarthestVertex())
    manifest = bake(ARM, "twist90", ["lbs", "dw"], fps=5, outdir=tmp_path / "with", outputs=["positions"])
    on_disk = json.loads((tmp_path / "with" / "manifest.json").read_text())
    for method in ("lbs", "dw"):
        truth = np.linalg.norm(np.load(tmp_path / "with" / method / "positions.npy").astype(np.float64), axis=-1).max(axis=1)
        entry = on_disk["metrics"][method]["farthest"]
        assert list(on_disk["metrics"][method]) == [m.name for m in METRICS if m.applies(method)]
        assert entry["max"] == pytest.approx(truth.max(), abs=1e-6)
        np.testing.assert_allclose(entry["per_frame"], truth, atol=1e-6)  # rounded to 6 places
        assert entry["frame"] == int(np.argmax(truth))
        # the arm's twist turns it about its own axis: the farthest vertex keeps its distance
        assert entry["max"] == pytest.approx(truth[0], rel=1e-5)
    # --json: the brief form (no per-frame rows), in process and from the CLI
    brief = json_summary(manifest)["metrics"]["lbs"]["farthest"]
    assert brief == {"max": manifest["metrics"]["lbs"]["farthest"]["max"],
                     "frame": manifest["metrics"]["lbs"]["farthest"]["frame"]}
    assert cli_json(tmp_path, "cli-with")["metrics"]["dw"]["farthest"].keys() == {"max", "frame"}
    # the text table: its header and each method's cell
    table = summary_table(json_summary(manifest))
    assert table[0].endswith(f"{'bend fid.':>10} {'farthest':>9}")
    for line, method in zip(table[1:], ("lbs", "dw")):
        assert line.endswith(f" {manifest['metrics'][method]['farthest']['max']:9.4f}")
    assert "farthest" in text_report(json_summary(manifest))

    unregister("farthest")
    without = bake(ARM, "twist90", ["lbs", "dw"], fps=5, outdir=tmp_path / "without", outputs=["positions"])
    assert all("farthest" not in m for m in without["metrics"].values())
    assert all("farthest" not in m for m in cli_json(tmp_path, "cli-without")["metrics"].values())
    table_without = summary_table(json_summary(without))
    assert "farthest" not in "\n".join(table_without)
    # the other columns are what they were
    assert [line[:len(row)] for line, row in zip(table, table_without)] == table_without
    # and the four metrics themselves did not move
    for method in ("lbs", "dw"):
        assert without["metrics"][method] == {k: v for k, v in manifest["metrics"][method].items() if k != "farthest"}


def test_a_metric_that_does_not_apply_to_a_method_shows_a_dash():
    """``-`` as wide as the header, as bend fidelity shows for lbs."""
    summary = {"metrics": {"lbs": {"collapse": {}, "volume_ratio": {"min": 1.0, "max": 1.0}, "pop": {"max": 1.5}}}}
    header, row = summary_table(summary)
    assert row.endswith(f" {'-':>10}") and header.endswith(f" {'bend fid.':>10}")
    assert row == f"  {'lbs':<9} {'-':>12} {'-':>8}   1.000-1.000      1.50          -"


def test_each_metric_names_its_formula_and_its_numba_form():
    """``measure`` is a formula of :mod:`dwskin.metrics.measures`, ``fast`` a kernel of
    :mod:`dwskin.metrics._kernels` (the pair the numpy reference and the fast path share)."""
    from dwskin.metrics import _kernels, measures

    for metric in METRICS:
        assert getattr(measures, metric.measure.__name__) is metric.measure
        assert callable(getattr(_kernels, metric.fast))
