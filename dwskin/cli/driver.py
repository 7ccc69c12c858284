"""One input or a batch: how ``weights``, ``bake`` and ``compare`` run their inputs and report.

One INPUT without glob characters keeps the single-input meaning: ``-o`` names that input's
output, the command's own report (or ``--json`` summary) is printed, an error is one line and
exit status 1. Several INPUTs, or any glob, make a batch: ``-o`` names a folder (default: the
current one) that receives each input's output under a name made from its stem, every input
runs (``--jobs N`` processes at once, or one task each on ``--scheduler``), and a summary ends
the run; the exit status is 1 when any input failed. In a batch every path is made absolute.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import click

from dwskin.batch import BatchInterrupted, Outcome, check_scheduler_address, expand_inputs, is_pattern, run_batch
from dwskin.cli.options import Progress, emit_json, show_progress
from dwskin.errors import OptionError, OutputError, printable
from dwskin.kernel_switch import set_compile_notice


@dataclass
class Command:
    """What the driver needs to know about one command."""

    #: the command's name, for the progress bar
    name: str
    #: top-level task of one item (see :mod:`dwskin.cli.tasks`)
    task: Callable
    #: the output's name for an input in a folder: ``STEM.dw.glb``, ``STEM.bake``…
    output_name: Callable[[Path], str]
    #: the text report of one result (first line: what was written)
    report: Callable[[dict], str]
    #: whether ``-o`` names a file (weights, compare) rather than a folder (bake)
    output_is_file: bool = True
    #: whether the task reports progress (a bar for a single input)
    progress: bool = False
    #: whether the command writes one GLB file: ``-o NAME.gltf`` is refused, since every other
    #: tool would read those bytes as glTF's JSON form
    writes_glb: bool = False


def is_batch(inputs: tuple[str, ...]) -> bool:
    """Several inputs, or a glob: the command line alone decides, so a pipeline's ``--json``
    schema does not depend on how many files a glob happens to match."""
    return len(inputs) > 1 or any(is_pattern(p) and not os.path.isfile(p) for p in inputs)


def run_inputs(ctx: click.Context, command: Command, inputs: tuple[str, ...], output: str | None, options: dict,
               jobs: int, scheduler: str | None, as_json: bool, quiet: bool) -> None:
    """Run ``command`` on ``inputs`` (one, or a batch), print the report, set the exit status."""
    set_compile_notice(not quiet)
    if scheduler is not None:
        # a malformed address is a usage error, found before any input is read
        try:
            scheduler = check_scheduler_address(scheduler)
        except OptionError as exc:
            raise click.BadParameter(exc.line().removeprefix("--scheduler "), param_hint="'--scheduler'") from None
    if is_batch(inputs):
        _batch(ctx, command, inputs, output, options, jobs, scheduler, as_json, quiet)
    else:
        _single(ctx, command, inputs[0], output, options, scheduler, as_json, quiet)


def _debug(ctx: click.Context) -> bool:
    return bool(ctx.find_root().obj and ctx.find_root().obj.get("debug"))


def _absolute(item: dict) -> dict:
    """The item with absolute paths: a Dask worker's current folder is not ours."""
    return {**item, "input": os.path.abspath(item["input"]), "output": os.path.abspath(item["output"])}


def _single(ctx, command: Command, input: str, output: str | None, options: dict, scheduler: str | None,
            as_json: bool, quiet: bool) -> None:
    if output is not None and command.output_is_file and Path(output).is_dir():
        raise click.BadParameter(f"'{output}' is a folder; with one input -o names the output file",
                                 param_hint="'-o' / '--output'")
    if output is not None and command.writes_glb and Path(output).suffix.lower() == ".gltf":
        raise click.BadParameter(f"'{output}': {command.name} writes binary glTF (.glb), not the JSON form "
                                 "a .gltf name says; name the output .glb", param_hint="'-o' / '--output'")
    target = Path(output) if output is not None else Path.cwd() / command.output_name(Path(input))
    item = {**options, "input": input, "output": str(target)}
    if scheduler:
        outcome = run_batch(command.task, [_absolute(item)], scheduler=scheduler)[0]
        if not outcome.ok:
            if _debug(ctx) and outcome.traceback:
                click.echo(outcome.traceback.rstrip(), err=True)
            click.echo(f"dwskin: error: {printable(outcome.error)}", err=True)
            ctx.exit(1)
        result = outcome.result
    else:
        # in this process: errors reach the group, which prints the one line (or, with --debug, raises)
        with Progress(command.name, enabled=command.progress and show_progress(quiet)) as progress:
            result = command.task(item, progress)
    if as_json:
        emit_json(result)
    elif not quiet:
        click.echo(printable(command.report(result), newlines=True), err=True)  # names from the file


def plan_outputs(paths: list[Path], folder: Path, output_name: Callable[[Path], str]) -> list[Path]:
    """Each input's output in ``folder``; OutputError before any work if two inputs would write
    the same output, or an output would be, replace or hold a file any input of the batch reads
    (the inputs, their external buffers and textures: :func:`dwskin.atomic.protected_files`)."""
    from bisect import bisect_left

    from dwskin.atomic import protected_files

    targets = [folder / output_name(p) for p in paths]
    seen: dict[str, Path] = {}
    # every file read, sorted, with the input that reads it: the files under a target folder
    # are then the run of entries that start with its path
    read = sorted((str(f), p) for p in paths for f in protected_files([p]))
    names = [f for f, _ in read]
    for path, target in zip(paths, targets):
        key = os.path.normcase(os.path.realpath(target))
        if key in seen:
            raise OutputError(f"has the same stem as {seen[key]}: both would write {target}", path=str(path),
                              hint="rename one, or run them in separate batches with different -o")
        seen[key] = path
        inside = key.rstrip(os.sep) + os.sep
        i, j = bisect_left(names, key), bisect_left(names, inside)
        if i < len(names) and names[i] == key:
            f, owner = read[i]
            what = "is another input of this batch" if f == os.path.realpath(owner) else f"is {f}, which {owner} reads"
        elif j < len(names) and names[j].startswith(inside):
            f, owner = read[j]
            what = f"would hold {f}, which {owner} reads"
        else:
            continue
        raise OutputError(f"its output {target} {what}", path=str(path), hint="choose another -o")
    return targets


def _batch(ctx, command: Command, patterns: tuple[str, ...], output: str | None, options: dict, jobs: int,
           scheduler: str | None, as_json: bool, quiet: bool) -> None:
    paths, unmatched = expand_inputs(list(patterns))
    folder = Path(output) if output is not None else Path.cwd()
    if folder.exists() and not folder.is_dir():
        raise OutputError("is a file, but with several inputs -o names a folder", path=str(folder),
                          hint="give a folder (it is created if missing)")
    targets = plan_outputs(paths, folder, command.output_name)
    created = bool(paths) and not folder.exists()
    if created:
        try:
            folder.mkdir(parents=True)
        except OSError as exc:
            raise OutputError(f"cannot create the output folder: {exc.strerror or exc}", path=str(folder)) from None
    # absolute paths: a Dask worker's current folder is not ours, and a local run and a
    # --scheduler run of the same batch then record the same paths (bake's manifest has outdir)
    items = [_absolute({**options, "input": str(p), "output": str(t)}) for p, t in zip(paths, targets)]
    done = 0
    with Progress(command.name, enabled=show_progress(quiet)) as progress:
        def advance(outcome: Outcome) -> None:
            nonlocal done
            done += 1
            if progress is not None:
                progress(done, len(items))

        try:
            outcomes = run_batch(command.task, items, jobs, scheduler, on_done=advance) + unmatched
        except BaseException as exc:
            # an unreachable scheduler or an interrupt: leave no empty folder we made
            if created and not any(folder.iterdir()):
                folder.rmdir()
            if isinstance(exc, BatchInterrupted) and (exc.finished or exc.leftovers):
                _report_interrupt(ctx, command, exc, quiet)
            raise
    _report_batch(ctx, command, outcomes, as_json, quiet)


def _report_interrupt(ctx, command: Command, exc: BatchInterrupted, quiet: bool) -> None:
    """What an interrupted batch leaves: the inputs that finished before it, and any temporary
    that could not be removed; exit status 130. (With neither, the group's line is true.)"""
    if not quiet:
        for o in exc.finished:
            if o.ok:
                click.echo(printable(f"dwskin: {o.input}: {command.report(o.result).splitlines()[0]}"), err=True)
    for o in exc.finished:
        if not o.ok:
            click.echo(f"dwskin: error: {printable(o.error)}", err=True)
    done = sum(o.ok for o in exc.finished)
    finished = f"{done} done, {len(exc.finished) - done} failed before it"
    if exc.leftovers:
        left = ", ".join(str(p) for p in exc.leftovers)
        click.echo(f"dwskin: interrupted; {finished}; partial output was left: {left} (remove it)", err=True)
    else:
        click.echo(f"dwskin: interrupted; {finished}; the other inputs left no partial output", err=True)
    ctx.exit(130)


def batch_json(outcomes: list[Outcome]) -> dict:
    """The ``--json`` document of a batch (docs/cli-json.md)."""
    ok = sum(o.ok for o in outcomes)
    return {"results": [o.to_json() for o in outcomes], "ok": ok, "failed": len(outcomes) - ok}


def _report_batch(ctx, command: Command, outcomes: list[Outcome], as_json: bool, quiet: bool) -> None:
    summary = batch_json(outcomes)
    if as_json:
        emit_json(summary)
    if not (quiet or as_json):
        for o in outcomes:
            if o.ok:
                click.echo(printable(f"dwskin: {o.input}: {command.report(o.result).splitlines()[0]}"), err=True)
    for o in outcomes:
        if not o.ok:
            if _debug(ctx) and o.traceback:
                click.echo(o.traceback.rstrip(), err=True)
            click.echo(f"dwskin: error: {printable(o.error)}", err=True)
    if summary["failed"] or not quiet:
        click.echo(f"dwskin: {summary['ok']} done, {summary['failed']} failed", err=True)
    if summary["failed"]:
        ctx.exit(1)
