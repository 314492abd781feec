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

``fits`` is free-form (a later version may add keys), but what rig reads of it is checked
when the file is read (`check_fits`), so every reader (check, swing-up, diagnose, lqr)
meets one rule: each model's params finite numbers, standard errors positive or null
(unknown), sigma and k positive, amplitude_rad two amplitudes from low to high, window
pairs from start to end, rig_id and firmware_id text. What a reader needs and a file
lacks (a baseline without k) is that reader's own error, naming the key the same way.

Failure modes: `ConfigError` (a UsageError, exit code 2) naming the file and key for a
missing file or one that is not a file (a folder, a FIFO, a device), bad YAML, unknown
keys, wrong types and values no fit gives; `UsageError` when writing fails.
"""

from __future__ import annotations

import dataclasses
import math
import stat
from pathlib import Path
from typing import Any, Mapping

from rig.configuration import PlantConfig, Range, from_mapping, load, number, number_text, to_mapping
from rig.errors import ConfigError, ModelError
from rig.numbers import is_number_text
from rig.parameters import FIT_TERMS, PAPER_MODELS, PAPER_SYMBOLS, model_entry, paper_symbol
from rig.plant import PlantParameters

DEFAULT_DRIVE_PER_S = PlantConfig().drive_per_s
"""The drive constant a (1/s) assumed when it has not been identified."""


@dataclasses.dataclass(frozen=True)
class ResultsPlantConfig(PlantConfig):
    """The plant section as a results file holds it: the configs' keys and ranges, but no
    default bar (a configs' plant defaults to 0.5 m): a results file names the stiffness
    or the length it was identified with, or it is refused ("give exactly one of length_m
    and stiffness_per_s2")."""

    length_m: float | None = number(None, 0, 100, low_open=True, unit="m")


@dataclasses.dataclass(frozen=True)
class IdentifiedParameters:
    """What identification found: the plant (configs' format) and how it was obtained.

    plant: the plant section, SI units, in the keys of configs/sim.yaml. model: the friction
    model the plant section holds ("linear", "coulomb", "cubic", or a workflow's name).
    drive_identified: False when drive_per_s is the configs' default, not a measurement.
    sources: the recordings used. fits: a free-form summary per model.
    """

    plant: ResultsPlantConfig
    model: str = "cubic"
    drive_identified: bool = False
    sources: list[str] = dataclasses.field(default_factory=list)
    fits: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if type(self.plant) is not ResultsPlantConfig and isinstance(self.plant, PlantConfig):  # a config's plant given in code
            values = {f.name: getattr(self.plant, f.name) for f in dataclasses.fields(ResultsPlantConfig)}
            object.__setattr__(self, "plant", ResultsPlantConfig(**values))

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
    what = _not_a_file(Path(path))
    if what is not None:
        what = "no such results file" if what == "no such file" else f"{what}, not a results file"
        raise ConfigError(f"{path}: {what} (`rig identify RECORDING --out FILE` writes one)")
    if Path(path).suffix.lower() in (".csv", ".mcap"):
        raise ConfigError(f"{path}: a recording, not a results file (`rig identify RECORDING --out FILE` writes one)")
    results = load(Path(path), IdentifiedParameters)
    check_fits(results.fits, str(path))
    return results


def _not_a_file(path: Path) -> str | None:
    """What ``path`` is when it is not a regular file ("no such file", "a folder", ...)."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return "no such file"
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def not_results_file(path: str | Path) -> str | None:
    """None when ``path`` holds a results file of ours (one `load_results` accepts), else
    why not, in a few words (for `rig.outputs.OutputPlan.file`'s ``ours`` check)."""
    try:
        load_results(path)
    except ConfigError as exc:
        return str(exc).removeprefix(f"{path}: ")
    return None


def results_from_mapping(data: Any, source: str = "results") -> IdentifiedParameters:
    """Build `IdentifiedParameters` from a plain mapping (as `load_results` would)."""
    results = from_mapping(data, IdentifiedParameters, source=source)
    check_fits(results.fits, source)
    return results


# -- what rig reads of ``fits``: checked when a file is read -----------------------------------

def _model_keys(model: str) -> tuple[str, ...]:
    """The keys a paper model's params, stderr and reliable may hold: the stiffness and its
    terms by name (written now), the paper's symbols c1, c2 and k (earlier files)."""
    terms = PAPER_MODELS[model]
    return ("stiffness", *terms, *PAPER_SYMBOLS[: len(terms)], "k")


def check_fits(fits: Mapping, source: str) -> None:
    """`ConfigError` ("FILE: fits.coulomb.params.c1: expected a number, got 'abc'") for
    the first value rig reads of ``fits`` that has the wrong type or a value no fit gives
    (see the module docstring); keys it does not know are left alone, missing keys are
    the reader's to require (`fit_number`)."""
    for name, entry in fits.items():
        where = f"fits.{name}"
        if name in PAPER_MODELS:
            _check_model_entry(entry, where, source, _model_keys(name))
            units = entry.get("units")
            if units is not None and not (isinstance(units, Mapping) and all(isinstance(u, str) for u in units.values())):
                _refuse(source, f"{where}.units", f"expected a mapping of parameter names to units, got {_describe(units)}")
        elif name == "diagnose":
            terms = _mapping(entry, where, source).get("terms")
            if terms is not None:
                if not isinstance(terms, list) or not all(isinstance(t, str) for t in terms):
                    _refuse(source, f"{where}.terms", f"expected a list of term names, got {_describe(terms)}")
                unknown = [t for t in terms if t not in FIT_TERMS]
                if unknown:
                    _refuse(source, f"{where}.terms", f"unknown term {unknown[0]!r} (known: {', '.join(FIT_TERMS)})")
            _check_model_entry(entry, where, source, tuple(terms or ()))
            for key in ("sigma_start", "noise_floor"):
                _number(entry, key, where, source, low=0.0, null=True)
            if entry.get("window") is not None:
                _pair(entry["window"], f"{where}.window", source, "start", "end", positive=False)
        elif name == "window":
            if not isinstance(entry, list):
                _refuse(source, where, f"expected a list of [start, end] pairs in s, got {_describe(entry)}")
            for i, pair in enumerate(entry):
                _pair(pair, f"{where}[{i}]", source, "start", "end", positive=False)
        elif name == "amplitude_rad":
            _pair(entry, where, source, "low", "high", positive=True)
        elif name in ("rig_id", "firmware_id", "method", "drive_note"):
            if not isinstance(entry, str) or not entry.strip():
                _refuse(source, where, f"expected a name (text), got {_describe(entry)}")
        elif name == "drive":
            drive = _mapping(entry, where, source)
            _number(drive, "a", where, source, low=0.0, low_open=True, null=True)
            _stderrs(drive, where, source, ("a",))
            if drive.get("source") is not None and not isinstance(drive["source"], str):
                _refuse(source, f"{where}.source", f"expected a file name, got {_describe(drive['source'])}")


def _check_model_entry(entry: Any, where: str, source: str, keys: tuple[str, ...]) -> None:
    entry = _mapping(entry, where, source)
    if "params" in entry:
        params = _mapping(entry["params"], f"{where}.params", source)
        for key in params:
            if key not in keys:
                _refuse(source, f"{where}.params.{key}", f"unknown parameter (this model has {', '.join(keys) or 'none'})")
            _number(params, key, f"{where}.params", source)
    _stderrs(entry, where, source, keys)
    _number(entry, "sigma", where, source, low=0.0, low_open=True, why="sigma is the fit's rms residual, rad: above 0")
    _number(entry, "k", where, source, low=0.0, low_open=True, why="k = m g d / J, 1/s^2: above 0")
    _number(entry, "elapsed_s", where, source, low=0.0, null=True)
    _number(entry, "ljung_box", where, source, low=0.0, null=True)
    _number(entry, "ljung_box_p", where, source, low=0.0, high=1.0, null=True)
    if entry.get("reliable") is not None:
        for key, flag in _mapping(entry["reliable"], f"{where}.reliable", source).items():
            if not isinstance(flag, bool):
                _refuse(source, f"{where}.reliable.{key}", f"expected true or false, got {_describe(flag)}")


def _stderrs(entry: Mapping, where: str, source: str, keys: tuple[str, ...]) -> None:
    """Standard errors: positive, or null (or NaN) when unknown; 0 or negative are no error."""
    if entry.get("stderr") is None:
        return
    errors = _mapping(entry["stderr"], f"{where}.stderr", source)
    for key, value in errors.items():
        if key not in keys:
            _refuse(source, f"{where}.stderr.{key}", f"unknown parameter (standard errors of {', '.join(keys) or 'none'})")
        if isinstance(value, float) and math.isnan(value):
            continue  # NaN: not estimated, as null
        _number(errors, key, f"{where}.stderr", source, low=0.0, low_open=True, null=True,
                why="a standard error is above 0 (null when it is unknown)")


def fit_number(entry: Mapping, key: str, where: str, source: str) -> float:
    """``entry[key]`` as a float, for a reader that needs it: `ConfigError` naming
    ``where.key`` when it is missing (the types are `check_fits`'s)."""
    if key not in entry or entry[key] is None:
        _refuse(source, f"{where}.{key}", "required key is missing" if key not in entry else "expected a number, got null")
    return _number(entry, key, where, source)


def model_fit(entry: Mapping, model: str, source: str, *, stiffness: bool = False) -> tuple[dict, dict, dict]:
    """(values, standard errors, reliable) by parameter name of a paper model's fit in a
    results file (`rig.parameters.model_entry`: the names, or c1/c2/k of earlier files);
    `ConfigError` naming the file and key for a missing coefficient (and, with
    ``stiffness``, a missing stiffness)."""
    if entry.get("params") is None:
        fit_number(entry, "params", f"fits.{model}", source)
    try:
        values, stderr, reliable = model_entry(model, entry)
    except ValueError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    if stiffness and "stiffness" not in values:
        _refuse(source, f"fits.{model}.params.stiffness", "required key is missing (k in files written before the names)")
    return values, stderr, reliable


def coulomb_friction(results: IdentifiedParameters, source: str = "the results file") -> tuple[float, float] | None:
    """(viscous c1 1/s, Coulomb c2 rad/s^2) of the file's Coulomb fit, None when it has none.

    A Coulomb fit that is there must be whole and physical: `ConfigError` naming the key
    for a missing coefficient (`model_fit`), and for a negative one (friction that feeds
    energy in: no bearing does; such a fit was pushed there by a recording that does not
    pin it down)."""
    entry = results.fits.get("coulomb")
    if entry is None:
        return None
    values, _stderr, _reliable = model_fit(entry, "coulomb", source)
    params = entry["params"]
    for name, what, unit in (("viscous", "viscous", "1/s"), ("coulomb", "Coulomb", "rad/s^2")):
        if values[name] < 0:
            key = name if name in params else paper_symbol("coulomb", name)
            _refuse(
                source, f"fits.coulomb.params.{key}", f"{values[name]:.4g} {unit}: the Coulomb fit found a negative {what} friction, "
                "which no bearing has (the recording does not pin it down: identify a longer free vibration, from a larger angle)"
            )
    return values["viscous"], values["coulomb"]


def standard_errors_for_file(stderr: Mapping[str, float]) -> dict[str, float | None]:
    """Standard errors as a results file holds them: None (null) where a fit has none to
    give (0 from a column the residual does not depend on, NaN, infinite)."""
    return {k: (float(v) if v is not None and math.isfinite(v) and v > 0 else None) for k, v in stderr.items()}


def _mapping(value: Any, where: str, source: str) -> Mapping:
    if not isinstance(value, Mapping):
        _refuse(source, where, f"expected a mapping, got {_describe(value)}")
    return value


def _number(entry: Mapping, key: str, where: str, source: str, **limits) -> float | None:
    """``entry[key]`` checked as a finite number in range (absent: None; see `_value`)."""
    if key not in entry:
        return None
    return _value(entry[key], f"{where}.{key}", source, **limits)


def _value(value: Any, dotted: str, source: str, *, low: float | None = None, high: float | None = None,
           low_open: bool = False, null: bool = False, why: str = "") -> float | None:
    """``value`` as a float: a finite number within [low, high] (None where ``null``)."""
    if value is None:
        if null:
            return None
        _refuse(source, dotted, "expected a number, got null")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        quoted = " (write it without quotes)" if is_number_text(value) else ""
        _refuse(source, dotted, f"expected a number, got {_describe(value)}{quoted}")
    try:
        value = float(value)
    except OverflowError:
        _refuse(source, dotted, f"{str(value)[:12]}... ({len(str(value))} digits) is too large for a number")
    if not math.isfinite(value):
        _refuse(source, dotted, f"{value} is not a finite number")
    below = low is not None and (value <= low if low_open else value < low)
    if below or (high is not None and value > high):
        _refuse(source, dotted, f"{number_text(value)} is outside its range: {why or Range(low, high, low_open=low_open).text()}")
    return float(value)


def _pair(value: Any, where: str, source: str, first: str, second: str, *, positive: bool) -> tuple[float, float]:
    """[first, second], two finite numbers in order (``positive``: both above 0)."""
    if not isinstance(value, list) or len(value) != 2:
        _refuse(source, where, f"expected [{first}, {second}], got {_describe(value)}")
    low = 0.0 if positive else None
    a, b = (_value(v, f"{where}[{i}]", source, low=low, low_open=positive) for i, v in enumerate(value))
    if not (a <= b if positive else a < b):
        _refuse(source, where, f"{first} {a:g} is {'above' if positive else 'not below'} {second} {b:g}")
    return a, b


def _refuse(source: str, key: str, problem: str):
    raise ConfigError(f"{source}: {key}: {problem}")


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def write_results(path: str | Path, obj: IdentifiedParameters) -> None:
    """Write ``obj`` as YAML to ``path`` by `rig.files.writing` (a temporary file with a
    unique name, renamed into place when whole; a device such as /dev/null written
    through); `LogPathError` naming ``path`` when it cannot be written, leaving nothing."""
    import yaml  # here: `rig identify` without --out needs no PyYAML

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
