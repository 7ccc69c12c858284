"""Shared click options, stacked as decorators (rasterio's ``rio`` style).

Defaults, choices and checks come from :mod:`dwskin.params` (and the method names from
:mod:`dwskin.methods`), both numpy-free, so a default lives in one place and ``--help`` loads
no numerical code. A bad value is click's usage error (exit status 2), in the words of the
check in :mod:`dwskin.params`.
"""

from __future__ import annotations

import sys

import click

from dwskin import params
from dwskin.errors import OptionError
from dwskin.methods import NAMES, parse_methods


def _stack(*decorators):
    def apply(f):
        for d in reversed(decorators):
            f = d(f)
        return f

    return apply


input_arg = click.argument("input", type=click.Path(dir_okay=False))
inputs_arg = click.argument("inputs", nargs=-1, required=True, type=click.Path(dir_okay=False), metavar="INPUT...")


def glb_output_opt(suffix: str):
    """``-o/--output`` of a command that writes one STEM``suffix`` .glb per input (weights, rig)."""
    return click.option("-o", "--output", type=click.Path(), default=None,
                        help=f"One input: the output .glb (default: INPUT-stem{suffix} in the current folder). "
                             f"Several inputs: the folder that receives each STEM{suffix} (default: the current "
                             "folder).")
force_opt = click.option("--force", is_flag=True, help="Replace existing outputs.")
json_opt = click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
quiet_opt = click.option("--quiet", "-q", is_flag=True, help="No progress bars and no report on stderr.")
joint_opt = click.option("--joint", "joints", multiple=True, metavar="NAME",
                         help="A twist joint by node name (repeatable); default: detect them.")

batch_opts = _stack(
    click.option("--jobs", "-j", type=click.IntRange(min=1), default=1, show_default=True,
                 help="With several inputs: how many run at once, each in its own process."),
    click.option("--scheduler", metavar="ADDRESS", default=None,
                 help="Run each input as one task on this Dask distributed scheduler (tcp://HOST:8786); "
                      "needs dwskin[distributed], and the paths must be the same on every worker."),
)


class Checked(click.ParamType):
    """A value read by ``read`` (click's FLOAT, INT or STRING) and passed through a check of
    :mod:`dwskin.params`, whose OptionError becomes click's usage error in the same words.

    ``"--reach -1.0: must be a positive number"`` is shown as ``Invalid value for '--reach':
    -1.0: must be a positive number`` (the option's name is said once).
    """

    def __init__(self, check, name: str = "text", read: click.ParamType = click.STRING):
        self.check = check
        self.name = name
        self.read = read

    def convert(self, value, param, ctx):
        value = self.read.convert(value, param, ctx)
        try:
            return self.check(value)
        except OptionError as exc:
            line = exc.line()
            for opt in (param.opts if param is not None else []):
                line = line.removeprefix(f"{opt} ")
            self.fail(line, param, ctx)


def positive(option: str) -> Checked:
    """A finite number above 0 (``--fps``, ``--duration``): nan, inf, 0 and negatives are usage errors."""
    return Checked(lambda v: params.check_positive(v, option), "number", click.FLOAT)


def methods_opt(flag: str, default: tuple[str, ...], what: str):
    """``--method`` / ``--methods``: comma-separated names of :mod:`dwskin.methods`, parsed into
    the registry's order."""
    return click.option(flag, "methods", type=Checked(parse_methods), default=",".join(default), show_default=True,
                        help=f"{what}: {', '.join(NAMES)}.")


def _complete_clip(ctx, param, incomplete: str) -> list[str]:
    """Shell completion of --clip: the procedural clips (animation names need the asset)."""
    return [name for name in params.CLIP_NAMES if name.startswith(incomplete)]


def _said(words) -> str:
    """``a, b and c``."""
    words = [str(w) for w in words]
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"


def weight_opts(recorded: bool):
    """The rotation-weight options (SPEC §1.3). ``recorded``: the command reads a file that
    ``dwskin weights`` may have annotated (bake, compare), whose recorded parameters are the
    default when no weight option is given; otherwise (``weights``) the options' defaults are
    tuned per twist joint unless ``--no-tune``."""
    d = params.WEIGHT_DEFAULTS

    def shown(name: str):
        value = "none" if d[name] is None else format(d[name], "g") if not isinstance(d[name], str) else d[name]
        if recorded:
            return f"as recorded in the file, else {value}"
        if name in params.TUNE_GRID:
            return f"tuned, or {value} with --no-tune"
        return d[name] is not None

    return _stack(
        click.option("--reach", type=Checked(params.check_reach, "float", click.FLOAT), default=d["reach"],
                     show_default=shown("reach"),
                     help="Region half-length along the parent bone, as a fraction of its length."),
        click.option("--strength", type=Checked(params.check_strength, "float", click.FLOAT),
                     default=d["strength"], show_default=shown("strength"),
                     help="Share of the parent's weight handed to the twist joint at the joint."),
        click.option("--curvature-threshold", type=Checked(params.check_threshold, "float", click.FLOAT),
                     default=d["curvature_threshold"], show_default=shown("curvature_threshold"),
                     help="Absolute threshold on |K| (1/length²); overrides the percentile."),
        click.option("--curvature-percentile", type=Checked(params.check_percentile, "float", click.FLOAT),
                     default=d["curvature_percentile"], show_default=shown("curvature_percentile"),
                     help="Threshold = this percentile of |K| in the region."),
        click.option("--smooth", type=Checked(params.check_smooth, "integer", click.INT), default=d["smooth"],
                     show_default=shown("smooth"), help="Smoothing steps over mesh neighbours inside the region."),
        click.option("--falloff", type=click.Choice(params.FALLOFFS), default=d["falloff"],
                     show_default=shown("falloff"),
                     help="Profile of the weight transfer from the joint to the region's end."),
    )


clip_opts = _stack(
    click.option("--clip", required=True, metavar="CLIP", shell_complete=_complete_clip,
                 help=f"{'|'.join(params.CLIP_NAMES)}, an animation name, anim:INDEX, or a clip .json file."),
    click.option("--fps", type=positive("--fps"), default=params.DEFAULT_FPS, show_default=True,
                 help="Frames per second."),
    click.option("--duration", type=positive("--duration"), default=params.CLIP_DEFAULTS["duration"],
                 show_default=True, help="Seconds, for procedural clips."),
    click.option("--keys", type=Checked(params.check_keys, "integer"), default=params.CLIP_DEFAULTS["keys"],
                 show_default=True,
                 help=f"Keyframes, for procedural clips (raised so no segment exceeds {params.MAX_SEGMENT_DEG:g}°)."),
)


#: ``weights`` only: tuning is on unless this is given or any weight option is (:func:`weights_given`)
no_tune_opt = click.option(
    "--no-tune", is_flag=True,
    help=f"Use the weight options as given (default: the defaults) instead of tuning each twist joint's "
         f"{_said(n.replace('_', ' ') for n in params.TUNE_GRID)} by measuring dw under twists of "
         f"{_said(f'{a:g}°' for a in params.TUNE_SWEEP_DEG)}. Any weight option given also turns tuning off.")


def weight_values(reach, strength, curvature_threshold, curvature_percentile, smooth, falloff) -> dict:
    """The rotation-weight options as WeightParams' plain dict (checked by their types already)."""
    given = {"reach": reach, "strength": strength, "curvature_threshold": curvature_threshold,
             "curvature_percentile": curvature_percentile, "smooth": smooth, "falloff": falloff}
    return {name: given[name] for name in params.WEIGHT_DEFAULTS}


def weights_given(ctx: click.Context) -> bool:
    """Whether any rotation-weight option was given on the command line (not just defaulted)."""
    return any(ctx.get_parameter_source(n) == click.core.ParameterSource.COMMANDLINE for n in params.WEIGHT_DEFAULTS)


def show_progress(quiet: bool) -> bool:
    """Progress bars only on a terminal and never with --quiet."""
    return not quiet and sys.stderr.isatty()


def emit_json(data) -> None:
    """The one JSON document of a run, on stdout (docs/cli-json.md)."""
    from dwskin.jsonio import readable_json  # it imports numpy: not at --help time

    click.echo(readable_json(data))


class Progress:
    """A click progress bar on stderr, made on the first ``(done, total)`` call; a no-op when disabled."""

    def __init__(self, label: str, enabled: bool):
        self.label = label
        self.enabled = enabled
        self.bar = None

    def __enter__(self):
        return self if self.enabled else None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            self.bar = click.progressbar(length=total, label=self.label, file=click.get_text_stream("stderr"))
            self.bar.__enter__()
        self.bar.update(done - self.bar.pos)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)
        return False


#: what every command that runs the pipeline over inputs takes after its own options
def pipeline_opts(recorded: bool = True):
    """What every command that runs the pipeline over inputs takes after its own options
    (``recorded``: see :func:`weight_opts`)."""
    return _stack(joint_opt, weight_opts(recorded), batch_opts, force_opt, json_opt, quiet_opt)
