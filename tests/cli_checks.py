"""Checks of a CLI run shared by the test files (click's CliRunner results)."""

from __future__ import annotations


def one_line(result) -> str:
    """The one error line of a failed run (exit 1): no traceback, no internal error."""
    assert result.exit_code == 1, (result.exit_code, result.output, result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dwskin: error: "), result.stderr
    assert "internal error" not in lines[0] and "Traceback" not in result.output
    return lines[0]
