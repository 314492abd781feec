"""How rig draws its figures: one label style, the data marked, PNG files, no display.

Every axis label is "symbol, name (unit)" (`label`, and `LABEL` for the quantities
every plot shares): the pendulum angle is theta from hanging or alpha from upright
(alpha = theta - pi), as rig/plant.py and the protocol name them. The artist that holds
what a reader came to see is marked with `mark_data` (its gid is ``"data"``), so that
the axis limits are set to it (`fit_to_data`) and the tests can check that it fills the
axes. Figures use matplotlib's Agg backend: nothing needs a display.

Failure modes: `save` raises `UsageError` naming the option and file when the file
cannot be written; the figure is closed either way.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rig.errors import UsageError

DATA_GID = "data"

LABEL = {
    "t": "t, time (s)",
    "theta": "θ, angle from hanging (rad)",
    "alpha": "α, angle from upright (rad)",
    "omega": "ω, angular velocity (rad/s)",
    "x": "x, cart position (m)",
    "u": "u, commanded cart velocity (m/s)",
    "v": "x', cart velocity (m/s)",
    "residual": "θ - θ_sim, residual (rad)",
    "sigma": "σ, rms error, eq. 4 (rad)",
    "amplitude": "A, half-cycle amplitude (rad)",
    "unexplained": "θ'' unexplained, angular acceleration (rad/s^2)",
    "energy": "E, energy (of upright)",
}
"""The labels of the quantities the figures share."""


def label(symbol: str, name: str, unit: str) -> str:
    """'symbol, name (unit)', the one label style."""
    return f"{symbol}, {name} ({unit})" if unit else f"{symbol}, {name}"


def pyplot():
    """matplotlib.pyplot, on the Agg backend unless a backend was chosen before: pyplot
    already imported, or MPLBACKEND set (a notebook's kernel sets it to its inline
    backend), so that figures still show there."""
    import os
    import sys

    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        import matplotlib

        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def mark_data(*artists):
    """Mark ``artists`` as the data the axes are for (see the module docstring)."""
    for artist in artists:
        for part in getattr(artist, "patches", None) or [artist]:  # a bar chart's container: its bars
            part.set_gid(DATA_GID)
    return artists[0] if len(artists) == 1 else artists


def fit_to_data(ax, values, margin: float = 0.08, include=()) -> None:
    """Set ``ax``'s y limits to the finite ``values`` (and ``include``) plus ``margin`` of
    their span each side, so that no reference curve can take the axes over."""
    values = np.asarray(values, dtype=float).ravel()
    values = np.concatenate([values[np.isfinite(values)], np.asarray(include, dtype=float).ravel()])
    if values.size == 0:
        return
    low, high = float(values.min()), float(values.max())
    span = high - low or max(abs(high), 1e-12)
    ax.set_ylim(low - margin * span, high + margin * span)


def legend_outside(ax, **options):
    """A legend above the axes, where it can cover no trace."""
    return ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=options.pop("ncol", 3), fontsize=8,
                     frameon=False, borderaxespad=0.0, **options)


def save(fig, path: str | Path, option: str = "--plots", dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` as PNG (the whole of every label kept) and close it."""
    path = Path(path)
    try:
        fig.savefig(path, dpi=dpi, bbox_inches="tight")
    except OSError as exc:
        raise UsageError(f"{option}: cannot write {path}: {exc.strerror or exc}") from None
    finally:
        pyplot().close(fig)
    return path


__all__ = ["DATA_GID", "LABEL", "fit_to_data", "label", "legend_outside", "mark_data", "pyplot", "save"]
