"""The identified-parameters file (results.yaml): written by `rig identify`, read by
`rig lqr`, `rig balance` and `rig diagnose`.

Layout (YAML, loaded through `rig.configuration`, unknown keys rejected)::

    plant:              # the keys of rig.configuration.PlantConfig (rig.parameters: one per parameter)
      length_m: null
      stiffness_per_s2: 33.1    # fitted k; length_m is used instead only when k was fixed by --length
      drive_per_s: 20.0         # configs' default unless the drive was identified
      viscous_per_s: 0.21       # cubic model: c1
      coulomb_rad_s2: 0.0
      cubic_s_rad2: -0.11       # cubic model: c2
      ...
    model: cubic          # which friction model the plant section holds
    drive_identified: false
    sources: [logs/release.csv]
    fits: {...}           # free-form per-model summary (parameters, sigma, stderr, window)

An existing results file is updated rather than replaced by `rig identify --out` (unless
``--force``): `keep_identified_drive` keeps a drive constant identified earlier when the
new identification has none.

Failure modes: `ConfigError` (a UsageError, exit code 2) naming the file and key for a
missing file, bad YAML, unknown keys or wrong types; `UsageError` when writing fails.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from rig.configuration import PlantConfig, from_mapping, load, to_mapping
from rig.errors import ModelError
from rig.plant import PlantParameters

DEFAULT_DRIVE_PER_S = PlantConfig().drive_per_s
"""The drive constant a (1/s) assumed when it has not been identified."""


@dataclasses.dataclass(frozen=True)
class IdentifiedParameters:
    """What identification found: the plant (configs' format) and how it was obtained.

    plant: the plant section, SI units, in the keys of configs/sim.yaml. model: the friction
    model the plant section holds ("linear", "coulomb", "cubic", or a workflow's name).
    drive_identified: False when drive_per_s is the configs' default, not a measurement.
    sources: the recordings used. fits: a free-form summary per model.
    """

    plant: PlantConfig
    model: str = "cubic"
    drive_identified: bool = False
    sources: list[str] = dataclasses.field(default_factory=list)
    fits: dict[str, Any] = dataclasses.field(default_factory=dict)

    def parameters(self) -> PlantParameters:
        """The plant's `PlantParameters`."""
        return self.plant.parameters()


def plant_config(params: PlantParameters, *, length_m: float | None = None) -> PlantConfig:
    """The plant section for ``params``: ``length_m`` if k came from a given length, else k."""
    values = {k: float(v) for k, v in dataclasses.asdict(params).items()}
    try:
        if length_m is not None:
            values.pop("stiffness_per_s2")
            return PlantConfig(length_m=float(length_m), stiffness_per_s2=None, **values)
        return PlantConfig(length_m=None, **values)
    except ValueError as exc:  # a value outside its physical range (rig.parameters)
        raise ModelError(f"the identification is not physical ({exc}): not written as a results file") from None


def load_results(path: str | Path) -> IdentifiedParameters:
    """Read a results file; ConfigError (naming file and key) if it is missing or malformed."""
    from rig.errors import ConfigError
    from rig.files import check_input

    check_input(path, "results", ConfigError)  # a FIFO or a device is refused before anything reads it
    if not Path(path).is_file():
        what = "a folder, not a results file" if Path(path).is_dir() else "no such results file"
        raise ConfigError(f"{path}: {what} (`rig identify RECORDING --out FILE` writes one)")
    if Path(path).suffix.lower() in (".csv", ".mcap"):
        raise ConfigError(f"{path}: a recording, not a results file (`rig identify RECORDING --out FILE` writes one)")
    return load(Path(path), IdentifiedParameters)


def not_results_file(path: str | Path) -> str | None:
    """None when ``path`` holds a results file of ours (one `load_results` accepts), else
    why not, in a few words (for `rig.outputs.OutputPlan.file`'s ``ours`` check)."""
    from rig.errors import ConfigError

    try:
        load_results(path)
    except ConfigError as exc:
        return str(exc).removeprefix(f"{path}: ")
    return None


def results_from_mapping(data: Any, source: str = "results") -> IdentifiedParameters:
    """Build `IdentifiedParameters` from a plain mapping (as `load_results` would)."""
    return from_mapping(data, IdentifiedParameters, source=source)


def write_results(path: str | Path, obj: IdentifiedParameters) -> None:
    """Write ``obj`` as YAML to ``path`` by `rig.files.writing` (a temporary file with a
    unique name, renamed into place when whole; a device such as /dev/null written
    through); `LogPathError` naming ``path`` when it cannot be written, leaving nothing."""
    from rig.files import writing

    text = yaml.safe_dump(_plain(to_mapping(obj)), sort_keys=False, default_flow_style=False)
    with writing(path, durable=True) as stream:
        stream.write(text.encode("utf-8"))


def keep_identified_drive(
    new: IdentifiedParameters, old: IdentifiedParameters
) -> tuple[IdentifiedParameters, bool]:
    """``new``, with ``old``'s drive constant when only ``old`` has an identified one.

    Returns (the merged parameters, whether the drive constant was taken from ``old``).
    The drive's fit summary (``fits["drive"]``) and its source come along; everything
    else (plant friction and stiffness, model, the other fits) is ``new``'s.
    """
    if new.drive_identified or not old.drive_identified:
        return new, False
    fits = {k: v for k, v in new.fits.items() if k != "drive_note"}
    sources = list(new.sources)
    if "drive" in old.fits:
        fits["drive"] = old.fits["drive"]
        source = old.fits["drive"].get("source") if isinstance(old.fits["drive"], dict) else None
        if source and source not in sources:
            sources.append(str(source))
    merged = dataclasses.replace(
        new,
        plant=dataclasses.replace(new.plant, drive_per_s=old.plant.drive_per_s),
        drive_identified=True,
        sources=sources,
        fits=fits,
    )
    return merged, True


def _plain(value: Any) -> Any:
    """Numpy scalars and tuples to plain Python, so safe_dump accepts them."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item") and callable(value.item):
        return value.item()
    return value
