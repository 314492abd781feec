"""The catalogue of candidate effects the discrepancy workflow may name.

Each `Candidate` is a named set of the fit core's terms (`rig.identify.fit.TERMS`, i.e.
slots of the plant's parameter vector; no equation is written here) with its physical
meaning, the bounds that keep it physical and the starting values to try. The workflow
fits the current model augmented by each candidate and compares them.

Bounds (on top of the fit core's `BOUNDS`):

- cubic >= 0: as a *missing effect* a cubic term means friction that grows faster than
  linearly at speed (e.g. air drag on a paddle). A negative cubic coefficient, the
  paper's cubic model, is a smooth stand-in for Coulomb friction (which has its own
  candidate) and makes friction negative above some speed, which no bearing does.
- stribeck_velocity in [1e-3 rad/s, the largest speed seen]: a Stribeck scale above
  every speed in the record is indistinguishable from Coulomb friction.
- coulomb, quadratic_drag, stribeck >= 0 and stiffness > 0 come from the fit core.

Failure modes: `UsageError` for an unknown candidate name (`candidate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping

from rig.errors import UsageError


@dataclass(frozen=True)
class Candidate:
    """One effect: ``name``, the fit ``terms`` it frees, what it means physically, a
    short ``signature`` (what it looks like in the data), and a function giving extra
    bounds and starting values from the largest speed seen (rad/s)."""

    name: str
    terms: tuple[str, ...]
    meaning: str
    signature: str
    bounds: Callable[[float], dict[str, tuple[float, float]]] = field(default=lambda speed: {})
    starts: Callable[[float], list[dict[str, float]]] = field(default=lambda speed: [{}])


def _stribeck_bounds(speed: float) -> dict[str, tuple[float, float]]:
    return {"stribeck_velocity": (1e-3, max(speed, 2e-3))}


def _stribeck_starts(speed: float) -> list[dict[str, float]]:
    return [{"stribeck": 0.01, "stribeck_velocity": f * max(speed, 1e-2)} for f in (0.05, 0.2)]


CATALOGUE: tuple[Candidate, ...] = (
    Candidate(
        "coulomb",
        ("coulomb",),
        "Coulomb (dry) friction: a torque of constant size opposing the motion, c sgn(w)",
        "the amplitude falls by a constant amount per cycle (linear envelope) and the bar may stick",
    ),
    Candidate(
        "quadratic_drag",
        ("quadratic_drag",),
        "quadratic (aerodynamic) drag: a torque c w|w| opposing the motion",
        "large swings decay fast, small ones slowly: 1/amplitude grows linearly in time",
    ),
    Candidate(
        "stribeck",
        ("stribeck", "stribeck_velocity"),
        "Stribeck friction: extra static friction c exp(-(w/v)^2) sgn(w) that fades with speed",
        "the disagreement concentrates at the turning points, where the bar moves slowly",
        bounds=_stribeck_bounds,
        starts=_stribeck_starts,
    ),
    Candidate(
        "cubic",
        ("cubic",),
        "friction growing faster than linearly with speed, c w^3",
        "the fastest parts of the swing are damped more than a linear law allows",
        bounds=lambda speed: {"cubic": (0.0, math.inf)},
    ),
    Candidate(
        "angle_offset",
        ("angle_offset",),
        "the encoder's zero is off: measured angle = true angle + offset",
        "the swing is centred away from zero; the residual is a constant",
    ),
    Candidate(
        "torque_bias",
        ("torque_bias",),
        "a constant torque on the bar (an unbalanced mass or a pulling cable)",
        "the rest position is away from zero and the swing is lopsided at large angles",
    ),
    Candidate(
        "natural_frequency",
        ("stiffness",),
        "the stiffness 3g/2l is wrong: the length or the inertia differs from the one assumed",
        "the phase of the model drifts steadily against the record: its period is wrong",
    ),
)
"""Every candidate effect, in the order they are reported when tied."""

OFFSET_LIKE = ("angle_offset", "torque_bias")
"""The pair that look alike at small amplitude (a constant residual)."""


def candidate(name: str) -> Candidate:
    """The catalogue entry called ``name``."""
    for c in CATALOGUE:
        if c.name == name:
            return c
    raise UsageError(f"unknown effect {name!r} (known: {', '.join(c.name for c in CATALOGUE)})")


def applicable(free_terms: tuple[str, ...]) -> list[Candidate]:
    """The candidates that add at least one term not already free.

    Stribeck friction is the rise of friction above the Coulomb level at low speed, so
    it is tried only once the model has a Coulomb term (else Coulomb is tried first:
    with a large Stribeck velocity the two are the same effect).
    """
    out = []
    for c in CATALOGUE:
        if set(c.terms) <= set(free_terms):
            continue
        if c.name == "stribeck" and "coulomb" not in free_terms:
            continue
        out.append(c)
    return out


def merged_bounds(candidates: list[Candidate], speed: float) -> dict[str, tuple[float, float]]:
    """The extra bounds of all ``candidates`` at largest speed ``speed`` (rad/s)."""
    out: dict[str, tuple[float, float]] = {}
    for c in candidates:
        out.update(c.bounds(speed))
    return out


def start_mappings(
    c: Candidate, current: Mapping[str, float], fixed: Mapping[str, float], speed: float
) -> list[dict[str, float]]:
    """Starting values for the model with ``c`` added: the current free values plus each
    of the candidate's starts (its new terms at their fixed value, e.g. zero friction or
    the assumed stiffness, unless the candidate has its own guesses)."""
    starts = []
    for extra in c.starts(speed):
        start = dict(current)
        for term in c.terms:
            if term not in start:
                start[term] = extra.get(term, fixed.get(term, 0.0))
        starts.append(start)
    return starts
