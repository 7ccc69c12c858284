"""Every stage's options: the one place for each default, each set of choices and each check.

Numpy-free (it imports only :mod:`dwskin.methods` and :mod:`dwskin.errors`), so the command
line builds its options, choices and ``--help`` from here without loading the numerical
stack, and the stages take their defaults from here too (glTF-Transform's DEFAULTS objects):

=================  ===================================  =========================================
stage              defaults / choices                    read by
=================  ===================================  =========================================
clips              :data:`CLIPS`, :data:`CLIP_DEFAULTS`  :mod:`dwskin.clips`, ``--clip/--duration/--keys``
sampling           :data:`DEFAULT_FPS`                   the bake's plan, ``--fps``
rotation weights   :data:`WEIGHT_DEFAULTS`, FALLOFFS     :class:`dwskin.weights.WeightParams`, ``--reach`` …
tuning             :data:`TUNE_GRID`, TUNE_SWEEP_DEG     :mod:`dwskin.tune`, ``--no-tune``'s help
motion test        BEND/TWIST_TOLERANCE_DEG              :mod:`dwskin.deform`, the manifest
methods            BAKE/COMPARE_METHODS                  ``--method(s)`` (choices: :mod:`dwskin.methods`)
bake               :data:`OUTPUTS`                       :mod:`dwskin.bake`, ``--outputs``
compare            VIEWS, HEATMAPS, SIZE, SIZE_RANGE     :mod:`dwskin.compare`, :mod:`dwskin.render`
=================  ===================================  =========================================

Each ``check_*`` / ``parse_*`` returns the value (converted) or raises
:class:`~dwskin.errors.OptionError` naming the option (what an in-process caller of
``bake()``, ``compare()`` or ``WeightParams.validate()`` gets); the CLI's option types call
the same functions and turn that error into click's usage error (exit status 2, SPEC §3).
"""

from __future__ import annotations

import math
import numbers
import re

from dwskin.errors import OptionError
from dwskin.methods import parse_choices

# --------------------------------------------------------------------------- clips and sampling

#: the procedural clips (SPEC §3): name -> (bend degrees, twist degrees) of each twist joint;
#: a clip with both bends first, then twists (the keys split between the halves)
CLIPS: dict[str, tuple[float, float]] = {
    "twist90": (0.0, 90.0),
    "twist150": (0.0, 150.0),
    "twist180": (0.0, 180.0),
    "bend45": (45.0, 0.0),
    "bend90": (90.0, 0.0),
    "bend135": (135.0, 0.0),
    "bend90-twist180": (90.0, 180.0),
}
CLIP_NAMES: tuple[str, ...] = tuple(CLIPS)
#: ``--duration`` (seconds) and ``--keys`` of a procedural clip
CLIP_DEFAULTS = {"duration": 2.0, "keys": 5}
#: the fewest keys of a clip (its two ends)
MIN_KEYS = 2
#: the largest rotation between two consecutive procedural keys, degrees (``--keys`` is raised to keep it)
MAX_SEGMENT_DEG = 90.0
#: ``--fps``: frames at ``start + k / fps``
DEFAULT_FPS = 30.0

# --------------------------------------------------------------------------- rotation weights (SPEC §1.3)

#: :class:`dwskin.weights.WeightParams`'s fields and their defaults, in its field order
WEIGHT_DEFAULTS = {
    "reach": 0.5,                   # region half-length along the parent bone, fraction of its length
    "strength": 0.8,                # share of the parent's weight handed over at the joint (β at s = 0)
    "curvature_percentile": 50.0,   # threshold = this percentile (0–100) of |K| in the region
    "curvature_threshold": None,    # absolute threshold on |K| (1/length²); overrides the percentile
    "smooth": 3,                    # neighbour-averaging steps of β inside the region
    "falloff": "smoothstep",        # β profile along the bone (:data:`FALLOFFS`)
}
#: β profiles along the bone, t = |s| / (reach · L): smoothstep 1 − (3t² − 2t³), linear 1 − t
FALLOFFS = ("smoothstep", "linear")

#: ``dwskin weights``' tuning: the twist angles (degrees) a candidate is measured at, and the
#: candidates (every combination of these; the defaults are one of them)
TUNE_SWEEP_DEG = (90.0, 150.0, 180.0)
TUNE_GRID = {"reach": (0.25, 0.5, 0.75, 1.0), "strength": (0.4, 0.6, 0.8, 1.0),
             "curvature_percentile": (0.0, 25.0, 50.0, 75.0, 90.0)}

# --------------------------------------------------------------------------- twist helper joints (``rig``)

#: ``dwskin rig --twist-bones``: helper fractions per twist joint (2N helper nodes: N on each side)
DEFAULT_TWIST_BONES = 3
#: the most ``--twist-bones`` takes (a joint's every two blended helpers then differ by θ/(N+1))
MAX_TWIST_BONES = 16

# --------------------------------------------------------------------------- the motion test (SPEC §1.4)

#: a bone whose direction changes by more than this between frames BENDS (paper §4)
BEND_TOLERANCE_DEG = 0.5
#: a change of twist angle above this, with no bend, is a TWIST
TWIST_TOLERANCE_DEG = 0.5

# --------------------------------------------------------------------------- methods and outputs

#: ``dwskin bake --method`` and ``dwskin compare --methods`` (the choices: :data:`dwskin.methods.NAMES`)
BAKE_METHODS = ("lbs",)
COMPARE_METHODS = ("lbs", "dw", "dw-twist")
#: what a bake writes (``--outputs``), in the order the manifest lists them
OUTPUTS = ("frames", "baked", "positions")

#: ``dwskin compare``: camera directions from the character's front, mesh colourings, the
#: thumbnail's longer side in pixels (and the range ``--size`` accepts), the default image type
VIEWS = ("front", "side", "top", "three-quarter")
HEATMAPS = ("curvature", "weights", "displacement")
SIZE = 320
SIZE_RANGE = (64, 2048)
EXT = "png"


# --------------------------------------------------------------------------- checks


def parse_outputs(text: str | list[str]) -> list[str]:
    """``"positions,frames"`` → ``["frames", "positions"]``, in :data:`OUTPUTS` order."""
    return parse_choices(text, OUTPUTS, "output")


def check_choice(value: str, choices: tuple[str, ...], option: str) -> str:
    """``value`` if it is one of ``choices``; else OptionError listing them."""
    if value not in choices:
        raise OptionError(f"{option} {value}: unknown", hint=f"{option.lstrip('-')}s: {', '.join(choices)}")
    return value


def _real(value) -> float | None:
    """``value`` as a float when it is a real number (numpy's too), else None: a string, a
    bool or None is not one (a hand-edited record's ``"0.5"`` must not pass for a number)."""
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return float(value)
    return None


def _float_or_none(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def check_positive(value, option: str) -> float:
    """A finite number above 0 (``--fps``, ``--duration``): nan, inf, 0 and negatives raise."""
    number = _real(value)
    if number is None or not (math.isfinite(number) and number > 0):
        raise OptionError(f"{option} {value}: must be a positive number")
    return number


def check_keys(value) -> int:
    """A whole number of at least :data:`MIN_KEYS` (``--keys``), also written ``1e3``; a whole
    number given in digits is taken exactly, however large (the keyframe limit then says how
    many, :mod:`dwskin.limits`)."""
    if isinstance(value, int) and not isinstance(value, bool):
        number = value
    else:
        try:
            number = int(str(value).strip())
        except ValueError:
            real = _real(value) if not isinstance(value, str) else _real(_float_or_none(value))
            if real is None or not math.isfinite(real) or real != int(real):
                raise OptionError(f"--keys {value}: must be a whole number of at least {MIN_KEYS}") from None
            number = int(real)
    if number < MIN_KEYS:
        raise OptionError(f"--keys {value}: must be a whole number of at least {MIN_KEYS}")
    return number


def check_reach(value) -> float:
    """``--reach``: a finite number above 0."""
    number = _real(value)
    if number is None or not math.isfinite(number) or number <= 0:
        raise OptionError(f"--reach {value}: must be a positive number")
    return value


def check_strength(value) -> float:
    """``--strength``: a share, 0 to 1."""
    number = _real(value)
    if number is None or not 0.0 <= number <= 1.0:
        raise OptionError(f"--strength {value}: must be between 0 and 1")
    return value


def check_percentile(value) -> float:
    """``--curvature-percentile``: 0 to 100."""
    number = _real(value)
    if number is None or not 0.0 <= number <= 100.0:
        raise OptionError(f"--curvature-percentile {value}: must be between 0 and 100")
    return value


def check_threshold(value) -> float | None:
    """``--curvature-threshold``: None (use the percentile) or a finite number."""
    if value is None:
        return None
    number = _real(value)
    if number is None or not math.isfinite(number):
        raise OptionError(f"--curvature-threshold {value}: must be a finite number")
    return value


def check_smooth(value) -> int:
    """``--smooth``: a whole number of steps, 0 or more."""
    number = _real(value)
    if number is None or not math.isfinite(number) or number != int(number) or number < 0:
        raise OptionError(f"--smooth {value}: must be a whole number >= 0")
    return value


def check_falloff(value) -> str:
    """``--falloff``: one of :data:`FALLOFFS`."""
    if value not in FALLOFFS:
        raise OptionError(f"falloff {value!r}: must be one of {', '.join(FALLOFFS)}")
    return value


#: the check of each of :data:`WEIGHT_DEFAULTS`' fields
WEIGHT_CHECKS = {"reach": check_reach, "strength": check_strength, "curvature_percentile": check_percentile,
                 "curvature_threshold": check_threshold, "smooth": check_smooth, "falloff": check_falloff}


def check_weights(values: dict) -> dict:
    """``values`` (WeightParams' fields) if every one passes its check; else the first OptionError."""
    for name, check in WEIGHT_CHECKS.items():
        if name in values:
            check(values[name])
    return values


#: one ``--frames`` item: ``first``, ``last``, ``f12`` (an index), or a number with an optional ``deg``/``°``
_FRAME_ITEM = re.compile(r"(first|last)|f(\d+)|(-?\d+(?:\.\d+)?)(deg|°)?")


def frame_items(spec: str | None) -> list[tuple[str, str, float | int | None]]:
    """``--frames`` parsed: ``(item, kind, value)`` per item (its text, lower case), kind
    ``first``, ``last``, ``index`` (``f12``: an int), ``angle`` (degrees, written with deg/°) or
    ``number`` (an angle for a procedural twist clip, else an index). What they mean needs the
    clip (:func:`dwskin.compare.choose_frames`); a malformed item raises OptionError here.
    None or blank: ``[]`` (the default columns)."""
    items = []
    for item in (s.strip().lower() for s in (spec or "").split(",") if s.strip()):
        m = _FRAME_ITEM.fullmatch(item)
        if m is None:
            raise OptionError(f"--frames {item}: not a frame", hint="use indices, first, last or angles like 150deg")
        if m.group(1):
            items.append((item, m.group(1), None))
        elif m.group(2):
            items.append((item, "index", int(m.group(2))))
        else:
            items.append((item, "angle" if m.group(4) else "number", float(m.group(3))))
    return items


def check_frames(spec: str | None) -> str | None:
    """``spec`` if every item of it is well formed (:func:`frame_items`)."""
    frame_items(spec)
    return spec


def check_twist_bones(value) -> int:
    """``--twist-bones``: a whole number from 1 to :data:`MAX_TWIST_BONES`."""
    number = _real(value)
    if number is None or not math.isfinite(number) or number != int(number) or not 1 <= number <= MAX_TWIST_BONES:
        raise OptionError(f"--twist-bones {value}: must be a whole number from 1 to {MAX_TWIST_BONES}")
    return int(number)


def check_size(value) -> int:
    """``--size``: whole pixels in :data:`SIZE_RANGE`."""
    number = _real(value)
    lo, hi = SIZE_RANGE
    if number is None or not math.isfinite(number) or number != int(number) or not lo <= number <= hi:
        raise OptionError(f"--size {value}: must be a whole number of pixels from {lo} to {hi}")
    return int(number)
