"""Where the balance design's plant comes from: an identified results file or the config.

`design_parameters(path, config)` returns (PlantParameters, source): the identifier's
results file (``rig identify`` writes it; read by `rig.results.load_results`, whose
``parameters()`` carries the cubic fit, c1 in viscous_per_s) when ``path`` is given,
else the balance config's ``nominal_plant`` (the paper's cubic values by default).

Failure modes: `UsageError` naming ``--params`` when the file does not exist or is a
directory (likely cause: `rig identify` not run yet, or a typo); `UsageError` when this
installation has no results reader; whatever `load_results` raises for a malformed file
(its `RigError`s name the file).
"""

from __future__ import annotations

from pathlib import Path

from rig.control.config import BalanceConfig
from rig.errors import UsageError


def design_parameters(path: str | Path | None, config: BalanceConfig):
    """(PlantParameters, a short description of where they came from)."""
    if path is None:
        return config.nominal_plant.parameters(), "nominal_plant of the balance config (paper's cubic fit)"
    path = Path(path)
    if not path.exists():
        raise UsageError(f"--params {path}: no such file (run `rig identify` first, or check the path)")
    if not path.is_file():
        raise UsageError(f"--params {path}: is a directory, not a results file")
    try:
        from rig.results import load_results
    except ImportError:
        raise UsageError(
            f"--params {path}: this installation cannot read results files yet (rig.results is missing); "
            "leave out --params to design on the config's nominal plant"
        ) from None
    return load_results(path).parameters(), str(path)
