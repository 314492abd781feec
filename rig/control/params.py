"""Where the balance design's plant comes from: an identified results file or the config.

`design_from_files(params_path, balance_config_path, ...)` loads the balance config
(with the rate and estimator a caller overrides), the plant, and designs the LQR: what
`rig lqr` and `rig balance` both start from. `design_parameters(path, config)` returns
(PlantParameters, source): the identifier's
results file (``rig identify`` writes it; read by `rig.results.load_results`, whose
``parameters()`` carries the cubic fit, c1 in viscous_per_s) when ``path`` is given,
else the balance config's ``nominal_plant`` (the paper's cubic values by default).

Failure modes: `UsageError` naming ``--params`` when the file does not exist (likely cause:
`rig identify` not run yet, or a typo), and `load_results`' one line for a path that is
not a file (a folder, a FIFO, a device: said, never opened); `UsageError` naming the
file when its plant has Coulomb or Stribeck friction, which has no linearisation (a
``rig diagnose --out`` file, or an identify run without the cubic model); `UsageError`
when this installation has no results reader; whatever `load_results` raises for a
malformed file (its `RigError`s name the file). Terms that are smooth at zero velocity or
do not change the linearisation (quadratic drag, a torque bias, an encoder offset) are
accepted: the design is the same with or without them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rig.control.config import BalanceConfig, load_balance_config
from rig.control.design import Design, design_lqr
from rig.errors import UsageError


def design_from_files(
    params_path: str | Path | None,
    balance_config_path: str | Path | None = None,
    *,
    rate_hz: float | None = None,
    estimator: str | None = None,
) -> tuple[Design, BalanceConfig, str]:
    """(Design, balance config, where the plant came from) for a loop at ``rate_hz``
    (default: the config's) with ``estimator`` ("filtered" or "kalman"; default: the
    config's). `UsageError` names ``--rate`` when the rate is refused."""
    config = load_balance_config(balance_config_path)
    if estimator is not None:
        config = dataclasses.replace(config, estimator=estimator)
    if rate_hz is not None:
        try:
            config = dataclasses.replace(config, rate_hz=float(rate_hz))
        except ValueError as exc:
            raise UsageError(f"--rate {rate_hz:g}: {exc}") from None
    params, source = design_parameters(params_path, config)
    return design_lqr(params, config.rate_hz, config.design.q, config.design.r), config, source


def design_parameters(path: str | Path | None, config: BalanceConfig):
    """(PlantParameters, a short description of where they came from)."""
    if path is None:
        return config.nominal_plant.parameters(), "nominal_plant of the balance config (paper's cubic fit)"
    path = Path(path)
    if not path.exists():
        raise UsageError(f"--params {path}: no such file (run `rig identify` first, or check the path)")
    try:
        from rig.results import load_results
    except ImportError:
        raise UsageError(
            f"--params {path}: this installation cannot read results files yet (rig.results is missing); "
            "leave out --params to design on the config's nominal plant"
        ) from None
    results = load_results(path)
    params = results.parameters()
    rough = [
        f"{what} ({key} = {value:g})"
        for what, key, value in (
            ("Coulomb friction", "coulomb_rad_s2", params.coulomb_rad_s2),
            ("Stribeck friction", "stribeck_rad_s2", params.stribeck_rad_s2),
        )
        if value != 0.0
    ]
    if rough:
        origin = "written by `rig diagnose --out`, " if "diagnose" in results.fits else ""
        raise UsageError(
            f"--params {path}: model {results.model!r} ({origin}{' and '.join(rough)}) cannot be linearised at upright; "
            "design needs a cubic or linear model: use the file from `rig identify --out` (its default models include cubic)"
        )
    return params, str(path)
