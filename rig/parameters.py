"""One record per plant parameter: the single source of its names, unit, bounds and meaning.

Every part of rig that handles a plant parameter reads it from `PARAMETERS`, in the
manner of lmfit's ``Parameter``: the plant's parameter vector (its order is the order
here; `rig.plant`'s index constants come from it), `rig.plant.PlantParameters` (its
fields are the ``field`` names), the fit core (`rig.identify.fit`: term names, units,
bounds, finite-difference scales), the diagnosis catalogue, and the plant sections of
configs/sim.yaml, configs/balance.yaml and the results file (keys are ``field``,
checked against the bounds when read).

A parameter has two spellings, both here and nowhere else: ``name``, the short name the
fits and `rig diagnose --json` use ("viscous"), and ``field``, the SI-suffixed one of
`PlantParameters`, the configs and the results file ("viscous_per_s"). ``symbol`` is its
letter in rig.plant's equations; the paper's c1/c2 are per model (`rig.identify.models`).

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
