"""Is the rig still the rig it was? A recording compared with a baseline, parameter by
parameter, and a verdict.

`load_baseline(path)` reads a results file (`rig identify --out` or `rig diagnose
--out`): the model to check (the free terms of the model with the smallest sigma among
its ``fits:``, or the one named), their values and standard errors, the sigma, and the
amplitude range it was fitted over. `check_record(record, baseline)` fits the same
model (the same free terms, the others at the baseline's values) to the recording over
the same amplitude range (`rig.check.amplitude`), and compares:

- each parameter's difference in its units, in percent and in combined standard errors
  z = (now - then) / sqrt(se_now^2 + se_then^2) (the fit core's errors, inflated by
  sqrt(n / n_effective) for correlated residuals: about tenfold on the real recordings
  here, not at all on the simulated rig's white residual);
- the verdict: ``unexplained`` when the model no longer fits (sigma above
  `SIGMA_RATIO_LIMIT` times the baseline's, or the fit fails): something new, to be
  named by `rig diagnose`; else ``drifted`` when a parameter is more than `DRIFT_Z`
  combined standard errors away, with what the drift likely means (`MEANINGS`); else
  ``ok``.

How the thresholds were chosen is in their docstrings (benchmarks/bench_check.py
measures the false alarms and the detection power).

Failure modes: `UsageError` for a baseline without model fits, an unknown ``--model`` or
a recording that does not reach the baseline's amplitude range; `DataError` from the
window search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

from rig import plant
from rig.check.amplitude import AmplitudeRange, amplitude_range, common_range, covers, matched_window
from rig.errors import RigError, UsageError
from rig.identify.fit import UNITS, FitResult, fit_output_error
from rig.identify.models import LONG_RECORD_S, MODELS, SEGMENT_S
from rig.identify.window import find_window
from rig.records import Record
from rig.results import IdentifiedParameters, fit_number, load_results, model_fit

DRIFT_Z = 4.0
"""A parameter more than this many combined standard errors from the baseline has drifted.
Chosen for a false-alarm rate well under 1% with three parameters compared at once (a
Gaussian z beyond 4 has odds of 6e-5 each) and checked by benchmarks/bench_check.py on
unchanged simulated runs; the same real rotary rig recorded again stays within 1.8."""

SIGMA_RATIO_LIMIT = 2.0
"""The baseline's model no longer fits when sigma grows past this factor. The same rig
recorded again gave up to 1.44 (rotary_1 against rotary_3 over their common amplitudes:
real recordings' misfit varies from one to the next); 60 unchanged simulated runs
stayed within 1.3% of the baseline's sigma."""

VERDICTS = ("ok", "drifted", "unexplained")
EXIT_CODES = {"ok": 0, "drifted": 3, "unexplained": 4}
"""`rig check`'s exit code per verdict (1 stays a rig failure, 2 bad input)."""

NAMES = {
    "stiffness": "natural frequency",
    "viscous": "viscous friction",
    "coulomb": "Coulomb friction",
    "cubic": "cubic friction",
    "quadratic_drag": "quadratic drag",
    "stribeck": "Stribeck friction",
    "stribeck_velocity": "Stribeck velocity",
    "torque_bias": "torque bias",
    "angle_offset": "encoder offset",
}

MEANINGS: dict[tuple[str, str], str] = {
    ("coulomb", "up"): "bearing wear or dirt",
    ("coulomb", "down"): "the bearing ran in, was cleaned or lubricated",
    ("viscous", "up"): "thicker lubricant (cold?) or something rubbing (a cable, a seal)",
    ("viscous", "down"): "thinner lubricant (warm?) or a rubbing part freed",
    ("stiffness", "down"): "the bar or a mass changed (longer, or a mass moved outward)",
    ("stiffness", "up"): "the bar or a mass changed (shorter, or a mass moved inward)",
    ("cubic", "up"): "friction grows faster with speed than it did",
    ("cubic", "down"): "friction grows more slowly with speed than it did",
    ("quadratic_drag", "up"): "more air drag (something added to the bar?)",
    ("quadratic_drag", "down"): "less air drag",
    ("stribeck", "up"): "more stiction at low speed: dirt or dry bearing",
    ("stribeck", "down"): "less stiction at low speed",
    ("stribeck_velocity", "up"): "the low-speed friction reaches to higher speeds",
    ("stribeck_velocity", "down"): "the low-speed friction is confined to lower speeds",
    ("torque_bias", "up"): "a constant torque changed: a cable or a tilted rig",
    ("torque_bias", "down"): "a constant torque changed: a cable or a tilted rig",
    ("angle_offset", "up"): "the encoder slipped on its shaft",
    ("angle_offset", "down"): "the encoder slipped on its shaft",
}
"""What a drift of a parameter, up or down, likely means."""


@dataclass(frozen=True)
class Baseline:
    """What a recording is checked against: the free terms of the model, their values and
    standard errors (None when not estimated), sigma (rad), the fixed plant, the amplitude
    range fitted (None if unknown), the rig's name when the file carries one."""

    path: str
    model: str
    terms: tuple[str, ...]
    values: Mapping[str, float]
    stderr: Mapping[str, float | None]
    sigma_rad: float
    fixed: plant.PlantParameters
    amplitude: AmplitudeRange | None
    sources: tuple[str, ...] = ()
    window_s: tuple[float, float] | None = None
    rig_id: str | None = None
    firmware_id: str | None = None


def _model_fits(results: IdentifiedParameters, source: str) -> dict[str, dict]:
    """The results file's model fits: name -> {terms, values, stderr, sigma, fixed}.

    Their types were checked when the file was read (`rig.results.check_fits`); what a
    baseline needs and the file lacks (params, sigma, k) is a `ConfigError` naming the key."""
    out = {}
    for name, entry in results.fits.items():
        where = f"fits.{name}"
        if name in MODELS:
            # by name, or the c1/c2/k of earlier files (rig.parameters.model_entry)
            found, found_err, _reliable = model_fit(entry, name, source, stiffness=True)
            free = [t for t in found if t != "stiffness" or t in found_err]
            values = {t: found[t] for t in free}
            stderr = {t: _number(found_err.get(t)) for t in free}
            # The plant section holds one model (cubic, for the LQR): this model's fit had
            # every other term at zero and the stiffness fitted or given.
            k = found["stiffness"]
            out[name] = {
                "terms": tuple(values), "values": values, "stderr": stderr, "sigma": fit_number(entry, "sigma", where, source),
                "fixed": plant.PlantParameters(stiffness_per_s2=k),
            }
        elif name == "diagnose" and ("terms" in entry or "params" in entry):
            terms = entry.get("terms")
            if not terms:
                fit_number(entry, "terms", where, source)
            params = entry.get("params") or {}
            values = {t: fit_number(params, t, f"{where}.params", source) for t in terms}
            errors = entry.get("stderr") or {}
            stderr = {t: _number(errors.get(t)) for t in terms}
            out[results.model] = {
                "terms": tuple(terms), "values": values, "stderr": stderr, "sigma": fit_number(entry, "sigma", where, source),
                "fixed": results.parameters(),
            }
    return out


def _number(value) -> float | None:
    """A standard error from the results file (checked positive when read): None when it is
    missing or NaN (not estimated)."""
    return None if value is None or math.isnan(value) else float(value)


def load_baseline(path: str | Path, model: str | None = None) -> Baseline:
    """The baseline in the results file at ``path`` (see the module docstring)."""
    results = load_results(path)
    fits = _model_fits(results, str(path))
    if not fits:
        raise UsageError(
            f"{path}: the baseline holds no model fits with standard errors (fits: {', '.join(results.fits) or 'none'}): "
            "make it with `rig identify RECORDING --out FILE`"
        )
    if model is None:
        model = min(fits, key=lambda name: fits[name]["sigma"])
    elif model not in fits:
        raise UsageError(f"--model {model}: the baseline {path} holds fits of {', '.join(fits)} only")
    chosen = fits[model]
    amplitude = results.fits.get("amplitude_rad")
    found = None
    if isinstance(amplitude, (list, tuple)) and len(amplitude) == 2:
        found = AmplitudeRange(float(amplitude[0]), float(amplitude[1]))
    windows = results.fits.get("window")
    window = None
    if isinstance(windows, (list, tuple)) and windows and isinstance(windows[0], (list, tuple)) and len(windows[0]) == 2:
        window = (float(windows[0][0]), float(windows[0][1]))
    return Baseline(
        path=str(path),
        window_s=window,
        model=model,
        terms=chosen["terms"],
        values=chosen["values"],
        stderr=chosen["stderr"],
        sigma_rad=chosen["sigma"],
        fixed=chosen["fixed"],
        amplitude=found,
        sources=tuple(results.sources),
        rig_id=_text(results.fits.get("rig_id")),
        firmware_id=_text(results.fits.get("firmware_id")),
    )


def _text(value) -> str | None:
    return str(value) if value not in (None, "") else None


@dataclass(frozen=True)
class Difference:
    """One parameter compared: then and now (value, standard error), the difference in
    its units and relative, z in combined standard errors (None without errors)."""

    term: str
    baseline: float
    baseline_stderr: float | None
    now: float
    now_stderr: float | None
    z: float | None

    @property
    def difference(self) -> float:
        return self.now - self.baseline

    @property
    def relative(self) -> float | None:
        return self.difference / abs(self.baseline) if self.baseline != 0 else None

    @property
    def drifted(self) -> bool:
        return self.z is not None and abs(self.z) > DRIFT_Z

    def sentence(self) -> str:
        """"Coulomb friction up 38% (7 standard errors): bearing wear or dirt"."""
        direction = "up" if self.difference > 0 else "down"
        name = NAMES.get(self.term, self.term)
        if self.term == "stiffness":
            change = math.sqrt(max(self.now, 0.0) / self.baseline) - 1.0 if self.baseline > 0 else None
        else:
            change = self.relative
        size = f" {abs(change) * 100:.2g}%" if change is not None else f" by {abs(self.difference):.3g} {UNITS.get(self.term, '')}"
        z = f" ({abs(self.z):.2g} standard errors)" if self.z is not None else ""
        meaning = MEANINGS.get((self.term, direction))
        return f"{name} {direction}{size}{z}" + (f": {meaning}" if meaning else "")

    def to_json(self) -> dict:
        return {
            "term": self.term,
            "unit": UNITS.get(self.term, ""),
            "baseline": self.baseline,
            "baseline_stderr": self.baseline_stderr,
            "now": self.now,
            "now_stderr": self.now_stderr,
            "difference": self.difference,
            "relative": self.relative,
            "z": self.z,
            "drifted": self.drifted,
        }


@dataclass
class Check:
    """The outcome of `check_record`: the verdict, the sentence that explains it, every
    parameter compared, the fit (None if it failed), sigma then and now, the window and
    amplitude range used, notes."""

    verdict: str
    text: str
    differences: list[Difference]
    baseline: Baseline
    fit: FitResult | None
    sigma_rad: float | None
    window_s: tuple[float, float] | None
    amplitude: AmplitudeRange | None
    source: str
    notes: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.verdict]

    def to_json(self) -> dict:
        return {
            "verdict": self.verdict,
            "text": self.text,
            "source": self.source,
            "baseline": self.baseline.path,
            "model": self.baseline.model,
            "sigma": self.sigma_rad,
            "baseline_sigma": self.baseline.sigma_rad,
            "window": None if self.window_s is None else list(self.window_s),
            "amplitude_rad": None if self.amplitude is None else [self.amplitude.low, self.amplitude.high],
            "parameters": [d.to_json() for d in self.differences],
            "notes": list(self.notes),
        }


def _fit(cut: Record, baseline: Baseline) -> FitResult:
    """The baseline's model fitted to ``cut`` (started from the baseline's values too)."""
    segment_s = SEGMENT_S if cut.duration_s > LONG_RECORD_S else None
    return fit_output_error(cut.t, cut.theta, baseline.terms, baseline.fixed, [dict(baseline.values)], segment_s=segment_s)


def _refitted(baseline: Baseline, common: AmplitudeRange) -> tuple[Baseline | None, str]:
    """(the baseline fitted again from its own recording over ``common``, "") or (None,
    why not)."""
    if not baseline.sources or not Path(baseline.sources[0]).is_file():
        source = baseline.sources[0] if baseline.sources else "none named"
        return None, f"its recording ({source}) is not at hand"
    try:
        from rig.records import load_record

        record = load_record(baseline.sources[0])
        window = find_window(record)
        start, end = baseline.window_s or (window.start_s, window.end_s)
        cut = record.between(start, end)
        start, end = matched_window(cut, common, window.noise_rad)
        fit = _fit(cut.between(start, end), baseline)
    except RigError as exc:
        return None, str(exc)
    stderr = {t: (fit.stderr[t] if fit.reliable.get(t, False) else None) for t in baseline.terms}
    refitted = replace(
        baseline, values=dict(fit.values), stderr=stderr, sigma_rad=fit.sigma, amplitude=common, window_s=(start, end)
    )
    return refitted, ""


def check_record(record: Record, baseline: Baseline) -> Check:
    """Fit the baseline's model to ``record`` over the baseline's amplitude range and
    compare (see the module docstring).

    When the recording covers only part of the baseline's amplitudes, both are compared
    over the amplitudes they share: the baseline is fitted again there from its own
    recording (its ``sources``); when that is not at hand the check is refused
    (`UsageError`), since a difference could then be the range's."""
    window = find_window(record)
    cut = record.between(window.start_s, window.end_s)
    notes: list[str] = []
    here = amplitude_range(cut.t, cut.theta, window.noise_rad)
    if baseline.amplitude is None:
        notes.append(
            f"the baseline {baseline.path} does not say which amplitudes it was fitted over: compared over "
            "the whole free vibration (identify the baseline again to store its range)"
        )
    elif here is None or common_range(here, baseline.amplitude) is None:
        raise UsageError(
            f"{record.source}: its swings ({_range_text(here)}) do not reach the baseline's amplitudes "
            f"({_range_text(baseline.amplitude)}): record it from the baseline's release angle"
        )
    else:
        wanted = baseline.amplitude
        if not covers(here, baseline.amplitude):
            wanted = common_range(here, baseline.amplitude)
            refitted, why = _refitted(baseline, wanted)
            if refitted is None:
                raise UsageError(
                    f"{record.source}: its swings cover only {_range_text(wanted)} of the baseline's amplitudes "
                    f"({_range_text(baseline.amplitude)}), and the baseline cannot be fitted again over that range "
                    f"({why}): record for as long as the baseline, from the same release angle"
                )
            notes.append(
                f"the recording covers only part of the baseline's amplitudes: both compared over "
                f"{_range_text(wanted)}, the baseline fitted again there from {baseline.sources[0]}"
            )
            baseline = refitted
        start_s, end_s = matched_window(cut, wanted, window.noise_rad)
        cut = cut.between(start_s, end_s)
    window_s = (float(cut.t[0]), float(cut.t[-1]))
    amplitude = amplitude_range(cut.t, cut.theta, window.noise_rad)
    try:
        fit = _fit(cut, baseline)
    except RigError as exc:
        text = (
            f"unexplained: the baseline's {baseline.model} model does not fit this recording ({exc}): "
            f"something new; run `rig diagnose {record.source}` to name it"
        )
        return Check("unexplained", text, [], baseline, None, None, window_s, amplitude, record.source, notes)
    differences = []
    for term in baseline.terms:
        then_err = baseline.stderr.get(term)
        now_err = fit.stderr.get(term) if fit.reliable.get(term, False) else None
        z = None
        if then_err is not None and now_err is not None:
            combined = math.hypot(then_err, now_err)
            z = (fit.values[term] - baseline.values[term]) / combined if combined > 0 else None
        differences.append(Difference(term, baseline.values[term], then_err, fit.values[term], now_err, z))
    ratio = fit.sigma / baseline.sigma_rad if baseline.sigma_rad > 0 else math.inf
    if not ratio <= SIGMA_RATIO_LIMIT:
        verdict = "unexplained"
        text = (
            f"unexplained: the baseline's {baseline.model} model no longer fits: sigma {fit.sigma:.3g} rad is "
            f"{ratio:.3g} times the baseline's {baseline.sigma_rad:.3g} rad: something new; "
            f"run `rig diagnose {record.source}` to name it"
        )
    else:
        drifted = sorted((d for d in differences if d.drifted), key=lambda d: -abs(d.z))
        if drifted:
            verdict = "drifted"
            text = "drifted: " + "; ".join(d.sentence() for d in drifted)
            if len(drifted) > 1 and any(d.term == "stiffness" for d in drifted):
                text += (
                    " (friction here is torque per unit inertia: a changed bar or mass changes it too, so "
                    "identify the changed rig as a new baseline)"
                )
        else:
            verdict = "ok"
            largest = max((abs(d.z) for d in differences if d.z is not None), default=None)
            text = (
                f"ok: every parameter within {DRIFT_Z:g} standard errors of the baseline (largest {largest:.2g})" if largest is not None
                else f"ok: the model still fits (sigma {fit.sigma:.3g} rad, the baseline's {baseline.sigma_rad:.3g}); no parameter "
                "could be compared in standard errors (see the note)"
            )
    unreliable = [t for t in baseline.terms if not fit.reliable.get(t, False) or baseline.stderr.get(t) is None]
    if unreliable:
        notes.append(
            f"not compared in standard errors (an error unknown or unreliable, e.g. at a bound): {', '.join(unreliable)}"
        )
    return Check(verdict, text, differences, baseline, fit, fit.sigma, window_s, amplitude, record.source, notes)


def _range_text(r: AmplitudeRange | None) -> str:
    return "no swings" if r is None else f"{r.low:.3g} to {r.high:.3g} rad"


__all__ = [
    "DRIFT_Z",
    "EXIT_CODES",
    "MEANINGS",
    "SIGMA_RATIO_LIMIT",
    "Baseline",
    "Check",
    "Difference",
    "check_record",
    "load_baseline",
]
