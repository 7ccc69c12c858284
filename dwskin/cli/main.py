"""The ``dwskin`` command group: --version, --debug, and the boundary where errors become one line."""

from __future__ import annotations

import os
import sys

import click

from dwskin import __version__
from dwskin.errors import DwskinError, printable
from dwskin.limits import LIMIT_OPTIONS, Limits, format_amount, parse_count, parse_size


class DwskinGroup(click.Group):
    """Turns library errors into one line and exit status 1; a traceback only with --debug."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except DwskinError as exc:
            if ctx.obj and ctx.obj.get("debug"):
                raise
            click.echo(f"dwskin: error: {exc.line()}", err=True)
            ctx.exit(1)
        except KeyboardInterrupt:
            click.echo("dwskin: interrupted; no partial output was left", err=True)
            ctx.exit(130)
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
      dwskin bake model.dw.glb --clip twist180 --method lbs,dw,dw-twist,dqs
      dwskin compare model.glb --clip twist180 -o compare.png
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug


def main(argv: list[str] | None = None) -> None:
    cli.main(args=argv, prog_name="dwskin")


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
