"""Run the Khronos glTF-Validator (npm ``gltf-validator``, via ``tests/validate.mjs``) from tests.

``validate_glb(path) -> dict`` returns the validator's report; ``assert_valid(path)`` fails
with every error (severity 0) listed. A missing ``node`` or a missing validator package is an
error, never a skip: every .glb dwskin writes must be checked in CI.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
SCRIPT = TESTS / "validate.mjs"
PACKAGE = ROOT / "node_modules" / "gltf-validator"

#: validator severities
ERROR, WARNING, INFO, HINT = 0, 1, 2, 3


class ValidatorUnavailable(RuntimeError):
    """node or the gltf-validator npm package is missing: the test setup is broken."""


def _node() -> str:
    node = os.environ.get("NODE") or shutil.which("node")
    if not node:
        raise ValidatorUnavailable(
            "node (Node.js 18+) is not on PATH; the glTF-Validator checks need it "
            "(install Node.js, then run `make validator`)"
        )
    if not PACKAGE.is_dir():
        raise ValidatorUnavailable(
            f"{PACKAGE} is missing; run `make validator` (npm install) in {ROOT}"
        )
    return node


def validate_glb(path, max_issues: int = 100) -> dict:
    """The validator's report on one .glb or .gltf file.

    Parameters
    ----------
    path : str or Path
        The file; external resources are read relative to it.
    max_issues : int
        Most messages reported (0 = unlimited).

    Returns
    -------
    dict
        The report: ``report["issues"]`` has ``numErrors``, ``numWarnings``, ``numInfos``,
        ``numHints`` and ``messages`` (each ``code``, ``message``, ``severity``, ``pointer``).
    """
    node = _node()
    run = subprocess.run(
        [node, str(SCRIPT), str(path), str(max_issues)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    if run.returncode != 0:
        raise ValidatorUnavailable(
            f"validate.mjs failed on {path} (exit {run.returncode}): {run.stderr.strip()}"
        )
    return json.loads(run.stdout)


def errors(report: dict) -> list[dict]:
    """The messages of severity 0 (errors) in a report."""
    return [m for m in report["issues"]["messages"] if m["severity"] == ERROR]


def assert_valid(path, max_issues: int = 100) -> dict:
    """Validate ``path``; raise AssertionError listing every error. Returns the report."""
    report = validate_glb(path, max_issues)
    found = errors(report)
    if found or report["issues"]["numErrors"]:
        lines = [f"{m['code']} at {m.get('pointer', '?')}: {m['message']}" for m in found]
        raise AssertionError(
            f"glTF-Validator: {report['issues']['numErrors']} error(s) in {path}:\n  "
            + "\n  ".join(lines)
        )
    return report
