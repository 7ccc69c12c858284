"""The ``dwskin`` command group: --version, --debug, and the boundary where errors become one line."""

from __future__ import annotations

import os
import signal
import sys

from dwskin.signals import (Terminated, exit_now, hold_native_start_up, hold_start_up, install_handlers,
                            release_start_up)


def _is_the_command() -> bool:
    """Whether this process is the ``dwskin`` command (``dwskin …`` or ``python -m dwskin``), not
    a program importing the CLI, nor a batch worker (whose main module is ``__mp_main__``)."""
    main = sys.modules.get("__main__")
    if getattr(main, "__name__", None) != "__main__":
        return False
    spec = getattr(main, "__spec__", None)
    return (spec is not None and spec.name == "dwskin.__main__") or (
        os.path.basename(getattr(main, "__file__", "") or "") == "dwskin")


#: whether this process is the command, whose signals are held until its group runs
_COMMAND = _is_the_command()
if _COMMAND:
    # a Ctrl-C while click and the command's modules load and parse its arguments waits for
    # DwskinGroup.invoke, which says one line (click's own parsing would print "Aborted!");
    # one during numba's, OpenImageIO's or moderngl's native start-up waits for its end
    hold_start_up()
    hold_native_start_up()

import click  # noqa: E402 - after the hold

from dwskin import __version__
from dwskin.errors import DwskinError, printable
from dwskin.limits import LIMIT_OPTIONS, Limits, format_amount, parse_count, parse_size


def _forget_interrupt() -> None:
    """Clear CPython's record of an unhandled KeyboardInterrupt, so ``exit(130)`` is the exit.

    A Ctrl-C that lands inside code run by a string ``exec`` (dataclasses and numba build
    functions that way while they import) sets that record even though we catch the
    exception, and under ``python -m dwskin`` CPython then ends the process by SIGINT after
    our one line (status -2, not 130). Every string exec resets it first, and this one ends
    without an interrupt.
    """
    exec("pass", {})  # noqa: S102 - a constant string, for the side effect described above


class UsageLine(click.UsageError):
    """A usage error (exit status 2, SPEC §3) shown as one line, like the errors of status 1:
    ``dwskin bake: error: Invalid value for '--fps': -1: must be a positive number (see
    'dwskin bake --help')`` instead of click's usage, hint and message lines."""

    def __init__(self, error: click.UsageError):
        super().__init__(error.format_message(), error.ctx)

    def show(self, file=None) -> None:
        where = self.ctx.command_path if self.ctx is not None else "dwskin"
        click.echo(printable(f"{where}: error: {self.message.rstrip('.')} (see '{where} --help')"), file=file,
                   err=file is None)


def _one_line(error: click.UsageError) -> click.UsageError:
    """``error`` as a :class:`UsageLine`; the help a group prints when given nothing stays as it is."""
    if isinstance(error, (UsageLine, click.exceptions.NoArgsIsHelpError)):
        return error
    return UsageLine(error)


class DwskinGroup(click.Group):
    """Turns library errors into one line and exit status 1, usage errors into one line and exit
    status 2; a traceback only with --debug."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent, **extra)
        except click.UsageError as exc:  # the group's own options (--max-memory …)
            raise _one_line(exc) from None

    def invoke(self, ctx: click.Context):
        try:
            if _COMMAND:
                _handle_signals()
            return super().invoke(ctx)
        except click.UsageError as exc:  # a command's options, arguments or name
            raise _one_line(exc) from None
        except DwskinError as exc:
            if ctx.obj and ctx.obj.get("debug"):
                raise
            click.echo(f"dwskin: error: {exc.line()}", err=True)
            ctx.exit(1)
        except KeyboardInterrupt:
            click.echo("dwskin: interrupted; no partial output was left", err=True)
            _forget_interrupt()
            ctx.exit(130)
        except Terminated as exc:  # SIGTERM / SIGHUP, unwound through every cleanup like Ctrl-C
            click.echo(f"dwskin: terminated ({exc.name}); no partial output was left", err=True)
            ctx.exit(exc.exit_status)
        except (click.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except Exception as exc:  # noqa: BLE001 - the one place a bug becomes a clean line
            if ctx.obj and ctx.obj.get("debug"):
                raise
            click.echo(f"dwskin: internal error: {type(exc).__name__}: {printable(exc)} (rerun with --debug for "
                       "a traceback and report it)", err=True)
            ctx.exit(1)


COMMANDS = {
    "inspect": "dwskin.cli.inspect_cmd:inspect_command",
    "weights": "dwskin.cli.weights_cmd:weights_command",
    "rig": "dwskin.cli.rig_cmd:rig_command",
    "bake": "dwskin.cli.bake_cmd:bake_command",
    "compare": "dwskin.cli.compare_cmd:compare_command",
}


class LazyGroup(DwskinGroup):
    """Imports a command's module only when it runs, so ``dwskin --help`` stays instant."""

    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        target = COMMANDS.get(name)
        if target is None:
            return None
        module, attr = target.split(":")
        import importlib

        return getattr(importlib.import_module(module), attr)


def _set_limit(ctx: click.Context, param: click.Parameter, value: str | None) -> None:
    """Check a limit option and put it in its environment variable, which batch workers inherit."""
    if value is None:
        return
    name = param.name.removeprefix("max_")
    try:
        number = parse_size(value) if name == "memory" else parse_count(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    os.environ[LIMIT_OPTIONS[name][1]] = str(number)


def _limit_option(name: str, metavar: str, what: str):
    """A group option raising (or lowering) one limit of :mod:`dwskin.limits`; work over it is refused."""
    option, variable, _ = LIMIT_OPTIONS[name]
    default = format_amount(name, getattr(Limits, name))
    return click.option(option, metavar=metavar, default=None, expose_value=False, is_eager=True,
                        callback=_set_limit, help=f"{what} (default {default}; or ${variable}).")


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="dwskin")
@click.option("--debug", is_flag=True, help="Show Python tracebacks instead of one-line errors.")
@_limit_option("memory", "SIZE", "Most memory one input's arrays may take, e.g. 16GiB, 512M")
@_limit_option("frames", "N", "Most frames of one clip")
@_limit_option("nodes", "N", "Most nodes of one file")
@_limit_option("keys", "N", "Most keyframes of one clip or animation, all channels together")
@_limit_option("depth", "N", "Deepest node nesting")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """Double-weight skinning for skinned glTF 2.0 assets (Li et al. 2013).

    \b
    Examples:
      dwskin inspect model.glb
      dwskin weights model.glb -o model.dw.glb
      dwskin rig model.glb -o model.rig.glb --clip twist180
      dwskin bake model.dw.glb --clip twist180 --method lbs,dw,dw-twist,dqs
      dwskin compare model.glb --clip twist180 -o compare.png
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug


def _handle_signals() -> None:
    """End the start-up hold: SIGTERM and SIGHUP clean up like Ctrl-C from here on
    (:mod:`dwskin.signals`), and a signal held so far is raised now, where the group's handlers
    turn it into the one line."""
    pending = release_start_up()
    install_handlers()
    if pending is not None:
        signal.raise_signal(pending)


def main(argv: list[str] | None = None) -> None:
    """The ``dwskin`` entry point.

    The command's process ends as soon as the command has: streams flushed and exit handlers
    run, without the interpreter's teardown, which takes 0.2–0.35 s once numba's LLVM is loaded
    (a sixth of a small bake). A program that calls ``main`` keeps its interpreter.
    """
    try:
        try:
            cli.main(args=argv, prog_name="dwskin")
        except Terminated as exc:  # after the command, in click's last steps (it turns Ctrl-C there into "Aborted!")
            click.echo(f"dwskin: terminated ({exc.name}); no partial output was left", err=True)
            sys.exit(exc.exit_status)
    except SystemExit as exc:
        if not _COMMAND:
            raise
        for number in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(number, signal.SIG_IGN)  # the command is over: its outputs are in place
        code = exc.code
        if code is not None and not isinstance(code, int):
            click.echo(str(code), err=True)
            code = 1
        import atexit

        atexit._run_exitfuncs()  # multiprocessing's and tempfile's clean-ups, as a normal exit runs them
        exit_now(code or 0)


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
