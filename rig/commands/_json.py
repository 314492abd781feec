"""What the subcommands' ``--json`` output shares: JSON has no NaN or infinity."""

from __future__ import annotations

import math


def json_safe(value):
    """``value`` with every non-finite float (NaN, an R^2 of -inf) replaced by None, recursively."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
