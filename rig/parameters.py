"""One record per plant parameter: the single source of its names, unit, bounds and meaning.

Every part of rig that handles a plant parameter reads it from `PARAMETERS`, in the
manner of lmfit's ``Parameter``: the plant's parameter vector (its order is the order
here; `rig.plant`'s index constants come from it), `rig.plant.PlantParameters` (its
fields are the ``field`` names), the fit core (`rig.identify.fit`: term names, units,
bounds, finite-difference scales), the diagnosis catalogue, and the plant sections of
configs/sim.yaml, configs/balance.yaml and the results file (keys are ``field``,
checked against the bounds when read).

A parameter has two spellings, both here and nowhere else: ``name``, the key every fit
result, report, ``--json`` object and results file's ``fits:`` section uses ("viscous"),
and ``field``, the SI-suffixed one of `PlantParameters` and the plant sections of the
configs and the results file ("viscous_per_s"). ``symbol`` is its letter in rig.plant's
equations. The paper's c1/c2 are symbols of a model (`PAPER_MODELS`: c1 is the viscous
term of each, c2 Coulomb's or the cubic's), shown beside the names in reports, never keys;
`model_entry` still reads the fits that results files wrote under c1/c2 (and k) before.

`rig._jit` hashes this file with rig/plant.py, so reordering it rebuilds the compiled plant.

Failure modes: `parameter` raises `UsageError` for an unknown name; `check_value` raises
`ValueError` naming the key and the allowed range (the config loader turns it into a
`ConfigError` naming the file).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from rig.errors import OutOfRange, UsageError


@dataclass(frozen=True)
class Parameter:
    """A plant parameter (see the module docstring).

    lower/upper: the physical range, also the fit's bounds; ``positive`` ranges exclude
    zero (then lower is the smallest value a fit may take). typical: a magnitude for
    finite-difference steps near zero. default: the value when nothing sets it (None:
    it must be given).
    """

    name: str
    field: str
    symbol: str
    unit: str
    lower: float
    upper: float
    typical: float
    meaning: str
    default: float | None = 0.0
    positive: bool = False

    @property
    def index(self) -> int:
        """Its position in the plant's parameter vector."""
        return _INDEX[self.name]

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.lower, self.upper)

    def allowed(self) -> str:
        """The range in words: 'positive', 'at least 0', 'any finite value', ..."""
        if self.positive:
            return "positive" if math.isinf(self.upper) else f"positive and at most {self.upper:g}"
        if math.isinf(self.lower) and math.isinf(self.upper):
            return "any finite value"
        if math.isinf(self.upper):
            return f"at least {self.lower:g}"
        if math.isinf(self.lower):
            return f"at most {self.upper:g}"
        return f"in [{self.lower:g}, {self.upper:g}]"

    def impossible(self, value: float) -> str | None:
        """Why ``value`` cannot be physical (outside the range), in words; None when it can.

        A fit that is not held to the bounds (the paper's procedure) can end there, e.g. a
        negative Coulomb friction: 'coulomb = -0.273 rad/s^2 is impossible: Coulomb (dry)
        friction must be at least 0'."""
        if not math.isfinite(value):
            return f"{self.name} = {value} is not a finite number"
        low_ok = value > 0 if self.positive else value >= self.lower
        if low_ok and value <= self.upper:
            return None
        return f"{self.name} = {value:.4g} {self.unit} is impossible: {self.meaning} must be {self.allowed()}"

    def label(self) -> str:
        """The axis and column label: 'symbol, name (unit)', e.g. 'c_v, viscous (1/s)'."""
        return f"{self.symbol}, {self.name.replace('_', ' ')} ({self.unit})"

    def check_value(self, value: float, key: str | None = None) -> float:
        """``value`` if it is finite and in range, else `ValueError` naming ``key``."""
        where = key or self.field
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise OutOfRange(where, f"{value!r} is not a finite number: it must be a finite number of {self.unit}, {self.allowed()}")
        low_ok = value > 0 if self.positive else value >= self.lower
        if not (low_ok and value <= self.upper):
            raise OutOfRange(where, f"{value:g} {self.unit} is out of range: {self.meaning} must be {self.allowed()}")
        return float(value)


PARAMETERS: tuple[Parameter, ...] = (
    Parameter("stiffness", "stiffness_per_s2", "k", "1/s^2", 1e-6, math.inf, 1.0,
              "the stiffness k = m g d / J (3g/2l for a uniform bar)", default=None, positive=True),
    Parameter("drive", "drive_per_s", "a", "1/s", 1e-6, math.inf, 1.0,
              "the drive constant a of eq. (1)", default=20.0, positive=True),
    Parameter("viscous", "viscous_per_s", "c_v", "1/s", 0.0, math.inf, 1e-2,
              "viscous friction (a passive bearing dissipates)"),
    Parameter("coulomb", "coulomb_rad_s2", "c_c", "rad/s^2", 0.0, math.inf, 1e-2,
              "Coulomb (dry) friction"),
    Parameter("cubic", "cubic_s_rad2", "c_3", "s/rad^2", -math.inf, math.inf, 1e-2,
              "the cubic friction coefficient (the paper's cubic model needs it negative)"),
    Parameter("quadratic_drag", "quadratic_per_rad", "c_q", "1/rad", 0.0, math.inf, 1e-2,
              "quadratic (aerodynamic) drag"),
    Parameter("stribeck", "stribeck_rad_s2", "c_s", "rad/s^2", 0.0, math.inf, 1e-2,
              "Stribeck (static) friction above the Coulomb level"),
    Parameter("stribeck_velocity", "stribeck_velocity_rad_s", "v_s", "rad/s", 1e-4, math.inf, 1e-2,
              "the speed over which Stribeck friction fades", default=0.1, positive=True),
    Parameter("torque_bias", "torque_bias_rad_s2", "b", "rad/s^2", -math.inf, math.inf, 1e-2,
              "a constant torque per inertia"),
    Parameter("angle_offset", "angle_offset_rad", "theta_e", "rad", -math.inf, math.inf, 1e-3,
              "the encoder's zero error (measured = true + offset)"),
)  # fmt: skip

_INDEX = {p.name: i for i, p in enumerate(PARAMETERS)}
BY_NAME = {p.name: p for p in PARAMETERS}
BY_FIELD = {p.field: p for p in PARAMETERS}
FIT_TERMS = tuple(p.name for p in PARAMETERS if p.name != "drive")
"""The terms a free-vibration fit can adjust (the drive constant has its own fit)."""


PAPER_MODELS: dict[str, tuple[str, ...]] = {
    "linear": ("viscous",),
    "coulomb": ("viscous", "coulomb"),
    "cubic": ("viscous", "cubic"),
}
"""The paper's friction models, eqs. (5)-(7): model -> its terms, in the order of its
symbols c1 (and c2)."""

PAPER_SYMBOLS = ("c1", "c2")
"""The paper's symbols of a model's coefficients, in the order of `PAPER_MODELS`."""


def paper_symbol(model: str, name: str) -> str | None:
    """The paper's symbol (c1, c2) of parameter ``name`` in ``model``; None if it has none."""
    terms = PAPER_MODELS.get(model, ())
    return PAPER_SYMBOLS[terms.index(name)] if name in terms else None


def model_entry(model: str, entry) -> tuple[dict[str, float], dict[str, float | None], dict[str, bool | None]]:
    """(values, standard errors, reliable) of a paper model's fit, keyed by parameter name.

    ``entry`` is a model object of ``rig identify --json`` or of a results file's ``fits:``
    section, in either spelling: the names (``params: {stiffness, viscous, coulomb}``,
    written now) or the paper's symbols of earlier files (``params: {c1, c2}``, ``k``,
    ``stderr: {c1, c2, k}``). The stiffness is among the values whenever the entry has
    it, and among the standard errors only when it was fitted. `ValueError` (naming the
    key) when a coefficient of the model is missing or not a number."""
    terms = PAPER_MODELS[model]
    params = entry.get("params") or {}
    stderr_in = entry.get("stderr") or {}
    reliable_in = entry.get("reliable") or {}

    def key_of(name: str, mapping) -> str | None:
        if name in mapping:
            return name
        old = "k" if name == "stiffness" else paper_symbol(model, name)
        return old if old in mapping else None

    values: dict[str, float] = {}
    stderr: dict[str, float | None] = {}
    reliable: dict[str, bool | None] = {}
    stiffness = params.get("stiffness", entry.get("k"))
    for name in ("stiffness", *terms):
        key = key_of(name, params)
        value = stiffness if name == "stiffness" else (params.get(key) if key else None)
        if value is None:
            if name == "stiffness":
                continue
            raise ValueError(f"fits.{model}.params: no {name} (nor {paper_symbol(model, name)}) in {sorted(params)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"fits.{model}.params.{key or name}: {value!r} is not a number")
        values[name] = float(value)
        err_key = key_of(name, stderr_in)
        if err_key is not None:
            err = stderr_in[err_key]
            stderr[name] = None if err is None else float(err)
            rel_key = key_of(name, reliable_in)
            reliable[name] = None if rel_key is None else bool(reliable_in[rel_key])
    return values, stderr, reliable


def parameter(name: str) -> Parameter:
    """The record of ``name`` (short name or field name); `UsageError` if there is none."""
    found = BY_NAME.get(name) or BY_FIELD.get(name)
    if found is None:
        raise UsageError(f"unknown plant parameter {name!r} (known: {', '.join(BY_NAME)})")
    return found


def with_parameter_fields(cls):
    """Class decorator: a frozen dataclass with one float field per parameter, in
    `PARAMETERS` order, after the fields the class declares itself (which may take a
    parameter's field, e.g. to make it optional). A parameter without a default is
    required; so the records are the only list of the fields."""
    annotations = dict(cls.__dict__.get("__annotations__", {}))
    for p in PARAMETERS:
        if p.field not in annotations:
            annotations[p.field] = "float"
            if p.default is not None:
                setattr(cls, p.field, p.default)
    cls.__annotations__ = annotations
    return dataclasses.dataclass(frozen=True)(cls)


def check_fields(obj, prefix: str = "") -> None:
    """Check every parameter field ``obj`` (a dataclass) has against its range;
    ``ValueError`` naming ``prefix + field`` for the first that is not finite or in range.
    Fields that are None (not given) are skipped."""
    for p in PARAMETERS:
        value = getattr(obj, p.field, None)
        if value is not None:
            p.check_value(value, f"{prefix}{p.field}")
