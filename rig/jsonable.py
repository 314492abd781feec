"""Numbers for JSON, which has no NaN or infinity: what every ``--json`` object and
``to_json`` method shares. Failure modes: none."""

from __future__ import annotations

import math


def finite_or_none(value: float) -> float | None:
    """``value`` as a float, or None when it is NaN or infinite."""
    return float(value) if math.isfinite(value) else None


def json_safe(value):
    """``value`` with every non-finite float (NaN, an R^2 of -inf) replaced by None, recursively."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
