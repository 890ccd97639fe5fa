# SPDX-License-Identifier: GPL-3.0-or-later
"""Every option of the solve in one place: its default, range, unit, label and help (the front ends read them).

The API the front ends use (the core CLI builds its ``solve`` arguments from it; the Blender properties and the
batch CLI are to be generated from it the same way):

* ``SolveOptions.specs()`` -> ``{name: OptionSpec}`` in field order (``OptionSpec.name``, ``kind``,
  ``default``, ``unit``, ``min`` / ``max`` (+ ``min_open``), ``soft_min`` / ``soft_max``, ``label``, ``help``,
  ``choices`` as ``(id, label, help)`` triples, ``optional``: None means "not set").
* ``SolveOptions.from_mapping(values)`` -> checked SolveOptions from plain values (numbers, strings, lists, the
  limits as a ``{limb: [[lo, hi] x 3]}`` degrees dict); a value None means "not set" (the default applies);
  an unknown name raises InputError naming it.
* ``options.to_mapping()`` -> the plain values back (JSON-ready; ``limits`` as the degrees dict).
* ``options.check()`` -> raises InputError with ``option=<name>`` for the first value out of its spec.
* ``default(name)`` -> the default of one option (what the stage algorithms use as their own defaults).

Errors name the option as ``{opt:<name>}`` in their message (core.errors): each front end words it (a CLI
flag, a panel label).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import InputError, option_ref
from .kinematics import JointLimits

KINDS = ("float", "bool", "choice", "vector3", "limits")
"""The value kinds an option can have (a front end maps each to a widget or an argument type)."""


@dataclass(frozen=True)
class OptionSpec:
    """What a front end needs to offer one option.

    Attributes
    ----------
    kind : str, one of KINDS
        "float" (a number), "bool", "choice" (one of ``choices``), "vector3" (three numbers), "limits"
        (core.solver.kinematics.JointLimits; plain form: ``{limb: [[lo, hi] x 3]}`` degrees).
    label : str
        A short title ("Error Bound").
    help : str
        One sentence: what it does (a tooltip, a ``--help`` line).
    default : object
        The value when not set (None for an optional option without a default, e.g. ``fps``).
    unit : str
        "m", "px", "frames/s", "deg" or "" (a plain number or fraction).
    min, max : float or None
        Accepted range, inclusive (``min_open``: the lower bound excluded).
    soft_min, soft_max : float or None
        The range a slider should offer (defaults to min/max).
    choices : tuple of (id, label, help)
        For kind "choice".
    optional : bool
        None is accepted and means "not set".
    name : str
        The field name (filled by SolveOptions.specs()).
    """

    kind: str
    label: str
    help: str
    default: Any = None
    unit: str = ""
    min: float | None = None
    max: float | None = None
    min_open: bool = False
    soft_min: float | None = None
    soft_max: float | None = None
    choices: tuple = ()
    optional: bool = False
    name: str = ""

    @property
    def choice_ids(self) -> tuple:
        """The ids of ``choices``."""
        return tuple(c[0] for c in self.choices)

    def range_text(self) -> str:
        """The accepted range in words: ``"0.0005..0.5 m"``, ``"(0, 10000] frames/s"``, ``""``."""
        if self.min is None and self.max is None:
            return ""
        unit = f" {self.unit}" if self.unit else ""
        if self.min_open:
            return f"({self.min:g}, {self.max:g}]{unit}"
        return f"{self.min:g}..{self.max:g}{unit}"

    def check(self, value) -> None:
        """Raise InputError(option=name) when ``value`` is not acceptable for this option."""
        if value is None:
            if self.optional:
                return
            raise self._bad("must be set", value)
        getattr(self, f"_check_{self.kind}")(value)

    def _bad(self, what: str, value) -> InputError:
        return InputError(f"{option_ref(self.name)} {what}, got {value!r}", option=self.name)

    def _check_float(self, value) -> None:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not math.isfinite(value):
            raise self._bad("must be a finite number", value)
        low_ok = self.min is None or (value > self.min if self.min_open else value >= self.min)
        if not (low_ok and (self.max is None or value <= self.max)):
            raise self._bad(f"must be in {self.range_text()}", value)

    def _check_bool(self, value) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise self._bad("must be true or false", value)

    def _check_choice(self, value) -> None:
        if value not in self.choice_ids:
            raise self._bad(f"must be one of {', '.join(self.choice_ids)}", value)

    def _check_vector3(self, value) -> None:
        try:
            v = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self._bad("must be three numbers", value) from None
        if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.any(v != 0):
            raise self._bad("must be three finite numbers, not all zero", value)

    def _check_limits(self, value) -> None:
        if not isinstance(value, JointLimits):
            raise self._bad("must be a core.solver.kinematics.JointLimits", type(value).__name__)


def _option(kind: str, label: str, help: str, default=None, *, factory=None, **spec) -> Any:
    """A dataclass field whose metadata holds its OptionSpec (the default is given once, here)."""
    s = OptionSpec(kind, label, help, default=factory() if factory else default, **spec)
    if factory is not None:
        return field(default_factory=factory, metadata={"spec": s})
    return field(default=default, metadata={"spec": s})


@dataclass
class SolveOptions:
    """Every knob of the pipeline, with the defaults the product ships (see :meth:`specs` for units and ranges).

    Attributes
    ----------
    fps : float or None
        Frame rate, used when the input has none; the input's own rate wins when both exist (it was recorded
        with the data) and ``Motion.info`` then says so (``fps_source`` "input", ``fps_option_unused``).
    error_bound : float, metres
        Keyframe density: per span between keys the fit of the targets stays within this bound of the
        de-noised data (docs/spline.md). Smaller = more keys.
    filter_strength : float, 0..1
        Exponent 2 s on the paper's robust weights (0 = plain least squares, 0.5 = the paper, 1 = squared).
    ik_every_frame : bool
        Solve the IK at every frame instead of at the keyframes (plus two in-between samples per span).
    limits : JointLimits
    reach_tolerance : float
        Fraction of a limb's length a target may lie past full reach before the sample is dropped.
    max_reprojection_px : float, pixels
        Reprojection error above which a triangulated sample is a large error.
    align : str
        "auto" (keep an upright calibration world, estimate otherwise), "keep", or "estimate".
    up : tuple or None
        Override of the capture's up direction (in the calibration's world).
    scale_mode : str
        "head_height" (the paper) or "none" (the character gets the actor's positions unchanged).
    """

    fps: float | None = _option(
        "float", "Frame Rate", "frame rate of the take, used when the input has none (the input's own rate wins)",
        None, unit="frames/s", min=0.0, max=10000.0, min_open=True, soft_min=1.0, soft_max=240.0, optional=True)
    error_bound: float = _option(
        "float", "Error Bound", "keyframe density: the fitted targets stay within this distance of the de-noised "
        "data between keys (smaller = more keys)", 0.005, unit="m", min=0.0005, max=0.5, soft_max=0.05)
    filter_strength: float = _option(
        "float", "Filter Strength", "robust weighting of the fits: 0 = plain least squares, 0.5 = the paper's "
        "weights, 1 = the weights squared", 0.5, min=0.0, max=1.0)
    ik_every_frame: bool = _option(
        "bool", "IK Every Frame", "solve the IK at every frame instead of at the keyframes (slower, the same "
        "curves within the error bound)", False)
    limits: JointLimits = _option(
        "limits", "Joint Limits", "per limb [low, high] of the three joint angles (the paper's table by default)",
        factory=JointLimits.paper, unit="deg")
    reach_tolerance: float = _option(
        "float", "Reach Tolerance", "how far past a limb's full reach (fraction of its length) a target may lie "
        "before the sample is dropped", 0.15, min=0.0, max=2.0, soft_max=0.5)
    max_reprojection_px: float = _option(
        "float", "Max Reprojection Error", "reprojection error above which a triangulated sample is a large error "
        "(removed before the fit)", 15.0, unit="px", min=0.5, max=1000.0, soft_min=2.0, soft_max=50.0)
    align: str = _option(
        "choice", "World Alignment", "how the capture's world becomes the model frame (Z up, floor at 0, facing "
        "-Y)", "auto", choices=(
            ("auto", "Auto", "keep an upright calibration world (Z up, feet near z = 0), estimate it otherwise"),
            ("keep", "Keep", "the calibration defined the world: only the heading is estimated"),
            ("estimate", "Estimate", "estimate up, floor and heading from the take")))
    up: tuple | None = _option(
        "vector3", "Up Direction", "override of the capture's up direction, in the calibration's world", None,
        optional=True)
    scale_mode: str = _option(
        "choice", "Scale", "how the actor's positions are scaled to the character", "head_height", choices=(
            ("head_height", "Head Height", "divide by actor head height / character head height (the paper)"),
            ("none", "None", "the character gets the actor's positions unchanged")))

    @classmethod
    def specs(cls) -> dict[str, OptionSpec]:
        """``{name: OptionSpec}`` of every option, in field order."""
        return {f.name: dataclasses.replace(f.metadata["spec"], name=f.name) for f in dataclasses.fields(cls)}

    @classmethod
    def from_mapping(cls, values: Mapping) -> "SolveOptions":
        """Checked options from plain values; None = not set (the default applies); unknown names are refused."""
        specs = cls.specs()
        kw = {}
        for name, value in dict(values).items():
            if name not in specs:
                raise InputError(f"unknown solve option {name!r} (options: {', '.join(specs)})", option=name)
            if value is None:
                continue
            kw[name] = _from_plain(specs[name], value)
        opt = cls(**kw)
        opt.check()
        return opt

    def to_mapping(self) -> dict:
        """The options as plain values (JSON-ready): ``limits`` as its degrees dict, ``up`` as a list."""
        out = {}
        for name in self.specs():
            v = getattr(self, name)
            out[name] = v.to_dict() if isinstance(v, JointLimits) else list(v) if isinstance(v, tuple) else v
        return out

    def check(self) -> None:
        """Raise InputError(option=name) for the first value outside its OptionSpec."""
        for name, spec in self.specs().items():
            spec.check(getattr(self, name))


def _from_plain(spec: OptionSpec, value):
    """A plain value (as JSON, a CLI or a UI gives it) -> the option's Python value (checked later)."""
    if spec.kind == "limits" and isinstance(value, Mapping):
        try:
            return JointLimits.from_dict(value)
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{option_ref(spec.name)} must be {{limb: [[low, high] x 3]}} in degrees for the four "
                             f"limbs: {e}", option=spec.name) from None
    if spec.kind == "vector3" and isinstance(value, (list, tuple, np.ndarray)):
        return tuple(float(x) for x in value) if len(value) == 3 else tuple(value)
    if spec.kind == "float" and isinstance(value, np.generic):
        return value.item()
    return value


def default(name: str):
    """The default of option ``name`` (a fresh value for ``limits``)."""
    return SolveOptions.specs()[name].default if name != "limits" else JointLimits.paper()
