"""Is the rig still the rig it was? (`rig check`)

- `rig.check.compare`: a recording against a baseline results file, parameter by
  parameter, and the verdict (ok, drifted, unexplained) with what a drift likely means.
- `rig.check.amplitude`: the amplitude range of a free vibration, and the part of
  another that covers it (a check compares over the baseline's range).
- `rig.check.session`: history sessions from checks and identifications; which rig made
  a recording.
"""

from rig.check.compare import DRIFT_Z, EXIT_CODES, Baseline, Check, Difference, check_record, load_baseline

__all__ = ["DRIFT_Z", "EXIT_CODES", "Baseline", "Check", "Difference", "check_record", "load_baseline"]
