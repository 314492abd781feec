"""The rig's history: sessions in an SQLite database (`rig.history.store`) and how they
are shown over time and across a fleet (`rig.history.view`, `rig history`)."""

from rig.history.store import (
    DEFAULT_PATH,
    Comparison,
    Estimate,
    History,
    HistoryError,
    ModelFit,
    Session,
    open_history,
)

__all__ = ["Comparison", "DEFAULT_PATH", "Estimate", "History", "HistoryError", "ModelFit", "Session", "open_history"]
