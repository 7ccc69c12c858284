"""Test-only batch tasks (top-level, so spawned workers and Dask workers import them by name).

Each writes its item's ``output`` the way dwskin's writers do: first a temporary
``.{name}.tmp-{pid}-test`` beside it (what a killed worker leaves behind), renamed over the
output when complete. Every start is appended to the item's ``log`` (one ``input pid`` line;
O_APPEND lines from several processes do not interleave), so a test knows what ran, where,
and how often.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path


def log_start(item: dict) -> None:
    if item.get("log"):
        with open(item["log"], "a") as fh:
            fh.write(f"{item['input']} {os.getpid()}\n")


def starts(log: Path) -> list[tuple[str, int]]:
    """The ``(input, pid)`` of every start recorded in ``log``, in order."""
    if not log.exists():
        return []
    return [(line.split()[0], int(line.split()[1])) for line in log.read_text().splitlines()]


def work(item: dict) -> dict:
    """Make a temporary, then: ``crash`` kills this process with SIGKILL (an OOM kill),
    ``exit`` ends it with that status, ``interrupt`` raises KeyboardInterrupt; otherwise sleep
    ``sleep`` seconds and put the output in place."""
    log_start(item)
    target = Path(item["output"])
    tmp = target.parent / f".{target.name}.tmp-{os.getpid()}-test"
    tmp.write_bytes(b"partial")
    try:
        if item.get("crash"):
            os.kill(os.getpid(), signal.SIGKILL)
            time.sleep(60)  # SIGKILL is not instant: never return before it lands
        if item.get("exit") is not None:
            os._exit(item["exit"])
        if item.get("interrupt"):
            raise KeyboardInterrupt
        time.sleep(item.get("sleep", 0.2))
    except BaseException:
        tmp.unlink()
        raise
    os.replace(tmp, target)
    return {"pid": os.getpid()}


def crash_on_marker(item: dict) -> dict:
    """``dwskin weights`` for one input, except that an input whose name holds ``crash``
    kills its worker (SIGKILL) after leaving a temporary beside its output."""
    from dwskin.cli.tasks import weights_task

    if "crash" in Path(item["input"]).name:
        return work({**item, "crash": True})
    log_start(item)
    return weights_task(item)
