"""Identification of the pendulum's friction from free-vibration recordings.

- `rig.identify.fit`: the general output-error core (`fit_output_error`, `FitResult`),
  over any subset of the plant's terms, with multiple shooting; reused by the
  discrepancy workflow.
- `rig.identify.window`: finding the free vibration in a recording.
- `rig.identify.models`: the paper's three friction models (`identify_record`,
  `identify_joint`), default and paper methods.
- `rig.identify.paper`: the paper's procedure exactly as written.
- `rig.identify.drive`: the drive constant a of eq. (1).
- `rig.identify.plots`: the figures (PNG).

Errors are `DataError`/`UsageError` (exit code 2 at the CLI) or `ModelError`.
"""

from rig.identify.fit import BOUNDS, TERMS, FitResult, fit_output_error
from rig.identify.models import MODELS, Identification, identify_joint, identify_record
from rig.identify.window import Window, find_window

__all__ = [
    "BOUNDS",
    "MODELS",
    "TERMS",
    "FitResult",
    "Identification",
    "Window",
    "find_window",
    "fit_output_error",
    "identify_joint",
    "identify_record",
]
