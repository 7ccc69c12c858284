"""The skinning methods (SPEC §2): one record each, the one place that says what a method is.

Numpy-free, so the CLI's choices and help read it without loading the numerical stack.
Every stage asks a :class:`Method` what it needs instead of comparing names:

* ``weights``: which weight sets it reads — ``"original"`` (the asset's own) or ``"both"``
  (original and the rotation weights of SPEC §1.3); only the latter make a bake compute
  curvature and rotation weights.
* ``bend_fidelity``: the method promises to equal ``lbs`` in frames classified as bends, so the
  bake measures how far it is from ``lbs`` there (SPEC §4).
* ``skin``: ``"module:function"`` of the function that skins a primitive's frames with it
  (:mod:`dwskin.deform`), resolved when first called.

Adding a method is one record here and its skinning function (same signature as
:func:`dwskin.deform.skin_lbs`); the CLI's choices and help, the bake's weight sets and its
bend-fidelity metric follow from the record.
"""

from __future__ import annotations

from dataclasses import dataclass

from dwskin.errors import OptionError


@dataclass(frozen=True)
class Method:
    """One skinning method.

    name : str            the CLI's and the manifest's name
    summary : str         one line for ``--help`` and the README
    weights : str         "original" or "both" (original and rotation weights)
    bend_fidelity : bool  measured against ``lbs`` in bend frames (must be 0 there)
    skin : str            ``"module:function"`` that skins a primitive with it
    volume_form : str     the metrics' fast volume, a fact of the skinning function: "lbs" (LBS
                          of the file's weights: a cubic form in the joint matrices), "patterns"
                          (LBS of one weight-set pattern per frame: one cubic form per pattern),
                          or "" (the faces are summed; right for any method)
    nested_exact : bool   a vertex on one joint alone moves by exactly that joint's matrix also
                          when twist joints are nested (False for ``dw-twist``, which applies the
                          nested twists one after another: the same motion, not the same bits),
                          so the metrics may treat it as rigid
    """

    name: str
    summary: str
    weights: str = "original"
    bend_fidelity: bool = False
    skin: str = ""
    volume_form: str = ""
    nested_exact: bool = True

    @property
    def uses_rotation_weights(self) -> bool:
        return self.weights == "both"


#: every method, in the order outputs and tables list them
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("lbs", "linear blend skinning with the asset's weights (glTF 2.0 §3.7.3)",
           skin="dwskin.deform:skin_lbs", volume_form="lbs"),
    Method("dw", "the paper: LBS with the weights switched per frame by the bend/twist test",
           weights="both", bend_fidelity=True, skin="dwskin.deform:skin_dw", volume_form="patterns"),
    Method("dw-blend", "the two weight sets blended by the pose's twist share from the bind pose",
           weights="both", bend_fidelity=True, skin="dwskin.deform:skin_dw_blend"),
    Method("dw-twist", "the swing by LBS, the twist as a rotation about the bone by τ(v)·θ",
           weights="both", bend_fidelity=True, skin="dwskin.deform:skin_dw_twist", nested_exact=False),
    Method("dqs", "dual quaternion skinning (Kavan et al. 2007)", skin="dwskin.deform:skin_dqs"),
)}

#: the method names, in :data:`METHODS` order
NAMES: tuple[str, ...] = tuple(METHODS)


def method(name: str) -> Method:
    """The record of ``name``; KeyError for an unknown one (:func:`parse_methods` checks names first)."""
    return METHODS[name]


def parse_choices(text: str | list[str], choices: tuple[str, ...], what: str) -> list[str]:
    """``"a,b"`` (or a list) → the names in ``choices`` order; an unknown one raises OptionError listing them."""
    names = [m.strip() for m in (text.split(",") if isinstance(text, str) else text) if m.strip()]
    bad = [m for m in names if m not in choices]
    if bad or not names:
        raise OptionError(f"unknown {what} {', '.join(bad) or '(none)'}", hint=f"{what}s: {', '.join(choices)}")
    return [c for c in choices if c in names]


def parse_methods(text: str | list[str]) -> list[str]:
    """``"dw,lbs"`` (or a list) → ``["lbs", "dw"]`` in :data:`NAMES` order; OptionError for an unknown name."""
    return parse_choices(text, NAMES, "method")


def uses_rotation_weights(names) -> bool:
    """Whether any of ``names`` reads rotation weights (a bake then computes them)."""
    return any(METHODS[n].uses_rotation_weights for n in names)
