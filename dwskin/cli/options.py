"""Shared click options, stacked as decorators (rasterio's ``rio`` style).

Defaults come from the library (``dwskin.weights.DEFAULTS``, ``dwskin.clips.DEFAULTS``), so a
default lives in one place.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import click

from dwskin.clips import CLIP_NAMES
from dwskin.clips import DEFAULTS as CLIP_DEFAULTS
from dwskin.jsonio import readable_json
from dwskin.weights import DEFAULTS as WEIGHT_DEFAULTS


def _stack(*decorators):
    def apply(f):
        for d in reversed(decorators):
            f = d(f)
        return f

    return apply


input_arg = click.argument("input", type=click.Path(dir_okay=False))
inputs_arg = click.argument("inputs", nargs=-1, required=True, type=click.Path(dir_okay=False), metavar="INPUT...")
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


class PositiveNumber(click.ParamType):
    """A finite number above 0 (``--fps``, ``--duration``): nan, inf, 0 and negatives are usage errors."""

    name = "number"

    def convert(self, value, param, ctx):
        if isinstance(value, float) and math.isfinite(value) and value > 0:
            return value
        try:
            number = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not (math.isfinite(number) and number > 0):
            self.fail(f"{value!r} is not a positive finite number", param, ctx)
        return number


class KeyCount(click.ParamType):
    """A whole number of at least 2 (``--keys``), also written ``1e3``; how many the keyframe
    limit allows is checked with the clip (:mod:`dwskin.limits`)."""

    name = "integer"

    def convert(self, value, param, ctx):
        if isinstance(value, int) and not isinstance(value, bool) and value >= 2:
            return value
        text = str(value).strip()
        try:
            number = int(text)
        except ValueError:
            try:
                real = float(text)
            except ValueError:
                self.fail(f"{value!r} is not a whole number", param, ctx)
            if not (math.isfinite(real) and real == int(real)):
                self.fail(f"{value!r} is not a whole number", param, ctx)
            number = int(real)
        if number < 2:
            self.fail(f"{value!r} is fewer than 2 keys", param, ctx)
        return number


def _complete_clip(ctx, param, incomplete: str) -> list[str]:
    """Shell completion of --clip: the procedural clips (animation names need the asset)."""
    return [name for name in CLIP_NAMES if name.startswith(incomplete)]


weight_opts = _stack(
    click.option("--reach", type=float, default=WEIGHT_DEFAULTS.reach, show_default=True,
                 help="Region half-length along the parent bone, as a fraction of its length."),
    click.option("--strength", type=float, default=WEIGHT_DEFAULTS.strength, show_default=True,
                 help="Share of the parent's weight handed to the twist joint at the joint."),
    click.option("--curvature-threshold", type=float, default=None,
                 help="Absolute threshold on |K| (1/length²); overrides the percentile."),
    click.option("--curvature-percentile", type=float, default=WEIGHT_DEFAULTS.curvature_percentile,
                 show_default=True, help="Threshold = this percentile of |K| in the region."),
    click.option("--smooth", type=int, default=WEIGHT_DEFAULTS.smooth, show_default=True,
                 help="Smoothing steps over mesh neighbours inside the region."),
    click.option("--falloff", type=click.Choice(["smoothstep", "linear"]), default=WEIGHT_DEFAULTS.falloff,
                 show_default=True, help="Profile of the weight transfer from the joint to the region's end."),
)

clip_opts = _stack(
    click.option("--clip", required=True, metavar="CLIP", shell_complete=_complete_clip,
                 help="twist90|twist150|twist180|bend45|bend90|bend135|bend90-twist180, an animation "
                      "name, anim:INDEX, or a clip .json file."),
    click.option("--fps", type=PositiveNumber(), default=30.0, show_default=True, help="Frames per second."),
    click.option("--duration", type=PositiveNumber(), default=CLIP_DEFAULTS["duration"], show_default=True,
                 help="Seconds, for procedural clips."),
    click.option("--keys", type=KeyCount(), default=CLIP_DEFAULTS["keys"], show_default=True,
                 help="Keyframes, for procedural clips (raised so no segment exceeds 90°)."),
)


#: ``weights`` only: tuning is on unless this is given or any weight option is (:func:`weights_given`)
no_tune_opt = click.option("--no-tune", is_flag=True,
                           help="Use the weight options as given (default: the defaults) instead of tuning each "
                                "twist joint's reach, strength and curvature percentile by measuring dw under twists "
                                "of 90°, 150° and 180°. Any weight option given also turns tuning off.")


def weight_params(reach, strength, curvature_threshold, curvature_percentile, smooth, falloff):
    """The WeightParams the options describe (validated; a bad value is an OptionError)."""
    return replace(WEIGHT_DEFAULTS, reach=reach, strength=strength, curvature_threshold=curvature_threshold,
                   curvature_percentile=curvature_percentile, smooth=smooth, falloff=falloff).validate()


def weights_given(ctx: click.Context) -> bool:
    """Whether any rotation-weight option was given on the command line (not just defaulted)."""
    names = ("reach", "strength", "curvature_threshold", "curvature_percentile", "smooth", "falloff")
    return any(ctx.get_parameter_source(n) == click.core.ParameterSource.COMMANDLINE for n in names)


def show_progress(quiet: bool) -> bool:
    """Progress bars only on a terminal and never with --quiet."""
    return not quiet and sys.stderr.isatty()


def emit_json(data) -> None:
    """The one JSON document of a run, on stdout (docs/cli-json.md)."""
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
pipeline_opts = _stack(joint_opt, weight_opts, batch_opts, force_opt, json_opt, quiet_opt)
