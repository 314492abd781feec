"""The discrepancy workflow (`rig diagnose`): find where a model and a recording
disagree, name the missing physical effect, add it, refit, and show the gap shrink.

Modules: `workflow` (the loop and its stop rule), `catalogue` (the candidate effects),
`where` (where the disagreement lies, in numbers and words), `report` (Markdown and PNG
report, results file), `pool` (the worker processes the candidate fits run on),
`rig.synthetic` (recordings with a known hidden effect, for tests and benchmarks). Failure
modes are those of `workflow.diagnose` and `report`.
"""

from rig.diagnose.workflow import START_MODELS, Diagnosis, Step, diagnose

__all__ = ["START_MODELS", "Diagnosis", "Step", "diagnose"]
