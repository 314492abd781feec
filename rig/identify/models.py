"""The paper's friction models identified from free-vibration recordings.

`identify_record` finds the window (or takes the one given), then fits each of the
paper's models, linear (5) c1 w, Coulomb (6) c1 w + c2 sgn w, cubic (7) c1 w + c2 w^3,
with the stiffness k fitted too unless a length fixes it (k = 3g/2l):

- ``method="default"``: `rig.identify.fit.fit_output_error` with the initial state fitted,
  event-located Coulomb switching, an equation-error start (and the linear model's
  result as a second start whenever a two-term model ends above the linear model's
  cost), bounds c1 >= 0 and Coulomb c2 >= 0 (cubic c2 free), multiple shooting over
  segments of `SEGMENT_S` for windows longer than `LONG_RECORD_S`.
- ``method="paper"``: `rig.identify.paper.fit_paper`, the paper's procedure as written.

`identify_joint` fits one parameter set to several recordings, each with its own
initial state. `Identification.to_json` is the `rig identify --json` object.

Failure modes: `DataError` (from the window search or a window that holds too few
samples, or when even the best model does not fit: its sigma is at least
`SIGMA_LIMIT_RAD`, or its fitted k ends at its bound), `UsageError` for unknown model
names or a bad length or method, `ModelError` when a fit diverges.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from rig import plant, threads
from rig.errors import DataError, UsageError
from rig.identify.fit import BOUNDS, FitResult, fit_output_error
from rig.identify.window import Window, find_window
from rig.parameters import BY_NAME, PAPER_MODELS, PAPER_SYMBOLS, model_entry
from rig.records import MIN_SAMPLES, Record, describe_gaps

MODELS: dict[str, tuple[str, ...]] = PAPER_MODELS
"""The paper's friction models: name -> fit terms for c1 (and c2) (`rig.parameters.PAPER_MODELS`)."""

COEFFICIENT_NAMES = PAPER_SYMBOLS
METHODS = ("default", "paper")
LONG_RECORD_S = 40.0
"""Windows longer than this (s) are fitted by multiple shooting."""
SEGMENT_S = 20.0
"""Segment length for multiple shooting, s."""
SIGMA_LIMIT_RAD = 0.5
"""A best fit whose rms error is this large (rad) explains nothing: the identification fails."""


@dataclass(repr=False)
class ModelResult:
    """One friction model's fit, keyed by the parameter names of `rig.parameters`.

    params: every parameter of the model, the stiffness included (``{"stiffness": k,
    "viscous": c1, "coulomb": c2}``), SI units of `units`. stderr / reliable: the fitted
    ones only (the stiffness is missing when a length fixed it). The paper's symbols:
    ``symbols`` maps c1 (and c2) to the names. initial_state: (theta0 rad from hanging,
    omega0 rad/s) at the window start. ljung_box, ljung_box_p: residual whiteness (None
    for the paper's method). fit: the `FitResult` (default method) or `PaperFit` (paper
    method). notes: what the reader must know, among them every physically impossible
    estimate (`impossible`).

    ``summary()`` is the fit report (lmfit's ``fit_report`` as the model), ``repr`` one
    line, and notebooks show ``_repr_html_``'s table.
    """

    name: str
    params: dict[str, float]
    stderr: dict[str, float]
    reliable: dict[str, bool]
    sigma: float
    initial_state: tuple[float, float]
    ljung_box: float | None
    ljung_box_p: float | None
    elapsed_s: float
    fit: object
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        for text in self.impossible():
            if text not in self.notes:
                self.notes.append(text)

    @property
    def k(self) -> float:
        """The stiffness k = params["stiffness"], 1/s^2."""
        return self.params["stiffness"]

    @property
    def units(self) -> dict[str, str]:
        """Each parameter's unit (`rig.parameters`)."""
        return {name: BY_NAME[name].unit for name in self.params}

    @property
    def symbols(self) -> dict[str, str]:
        """The paper's symbols of this model: {"c1": "viscous", "c2": "coulomb"}."""
        return dict(zip(PAPER_SYMBOLS, MODELS[self.name]))

    def impossible(self) -> list[str]:
        """Every estimate outside its physical range, in words (a fit held to the bounds
        never has one; the paper's procedure can: negative friction)."""
        return [text for name, value in self.params.items() if (text := BY_NAME[name].impossible(value))]

    def plant_parameters(self) -> plant.PlantParameters:
        """The fitted model as `PlantParameters` (drive constant at its default)."""
        return plant.PlantParameters(**{BY_NAME[name].field: value for name, value in self.params.items()})

    def to_json(self) -> dict:
        out = {"params": dict(self.params), "stderr": dict(self.stderr), "sigma": self.sigma}
        out["reliable"] = dict(self.reliable)
        out["units"] = self.units
        out["elapsed_s"] = self.elapsed_s
        if self.ljung_box is not None:
            out["ljung_box"] = self.ljung_box
            out["ljung_box_p"] = self.ljung_box_p
        if self.notes:
            out["notes"] = list(self.notes)
        return out

    @classmethod
    def values_from_json(cls, name: str, entry) -> tuple[dict, dict, dict]:
        """(params, stderr, reliable) by name from a ``to_json`` object or a results file's
        fit, including the c1/c2/k spelling of earlier files (`rig.parameters.model_entry`)."""
        return model_entry(name, entry)

    def summary(self) -> str:
        """The fit report: values +- standard errors with units, sigma, Ljung-Box, the
        correlations above 0.8, AIC/BIC (`rig.identify.summary`)."""
        from rig.identify.summary import model_report

        return model_report(self)

    def __repr__(self) -> str:
        values = ", ".join(f"{n}={v:.4g}" for n, v in self.params.items())
        return f"<ModelResult {self.name}: {values}, sigma={self.sigma:.3g} rad>"

    def _repr_html_(self) -> str:
        from rig.identify.summary import model_html

        return model_html(self)


@dataclass(repr=False)
class Identification:
    """Everything identified from one recording (or several, jointly).

    sources: the files. window: (t0, t1) s (per recording in ``windows`` for a joint fit).
    method: "default" or "paper". length_m: the length given, or None (k fitted).
    k: the stiffness, 1/s^2 (the given length's, else the best model's);
    equivalent_length: 3g/(2k), m. initial_conditions: (theta0 rad from hanging, omega0
    rad/s) of the best model (per recording in ``initial_conditions_per_source`` for a
    joint fit). models: name -> ModelResult. data: the windowed records (for plots);
    window_info: how the windows were found.

    ``summary()`` is every model's fit report, ``repr`` one line, ``_repr_html_`` the
    table a notebook shows; `rig.design_lqr` takes it (its cubic model).
    """

    sources: list[str]
    windows: list[tuple[float, float]]
    method: str
    length_m: float | None
    k: float
    models: dict[str, ModelResult]
    initial_conditions_per_source: list[tuple[float, float]]
    data: list[Record]
    full: list[Record]
    window_info: list[Window | None]
    elapsed_s: float
    notes: list[str] = field(default_factory=list)
    """What the reader should know about the data (gaps: `rig.records.describe_gaps`)."""

    @property
    def window(self) -> tuple[float, float]:
        return self.windows[0]

    @property
    def equivalent_length(self) -> float:
        return plant.length_from_stiffness(self.k)

    @property
    def initial_conditions(self) -> tuple[float, float]:
        return self.initial_conditions_per_source[0]

    def best_model(self) -> ModelResult:
        """The model with the smallest sigma."""
        return min(self.models.values(), key=lambda m: m.sigma)

    def summary(self) -> str:
        """Every model's fit report under the window and the stiffness (`rig.identify.summary`)."""
        from rig.identify.summary import identification_report

        return identification_report(self)

    def __repr__(self) -> str:
        sources = self.sources[0] if len(self.sources) == 1 else f"{len(self.sources)} recordings"
        models = ", ".join(f"{n} sigma={m.sigma:.3g}" for n, m in self.models.items())
        return f"<Identification of {sources}: k={self.k:.5g} 1/s^2; {models} rad>"

    def _repr_html_(self) -> str:
        from rig.identify.summary import identification_html

        return identification_html(self)

    def to_json(self) -> dict:
        """The `rig identify --json` object (docs/guide/identify.md documents it)."""
        theta0, omega0 = self.initial_conditions
        out = {
            "source": self.sources[0] if len(self.sources) == 1 else list(self.sources),
            "method": self.method,
            "window": list(self.window),
            "stiffness": self.k,
            "equivalent_length_m": self.equivalent_length,
            "initial_conditions": {"theta0": theta0, "omega0": omega0},
            "models": {name: m.to_json() for name, m in self.models.items()},
        }
        if self.notes:
            out["notes"] = list(self.notes)
        if len(self.sources) > 1:
            out["windows"] = [list(w) for w in self.windows]
            out["initial_conditions_per_source"] = [
                {"theta0": a, "omega0": w} for a, w in self.initial_conditions_per_source
            ]
        return out


PAPER_TYPICAL_SIMULATIONS = 15
"""Simulations the paper's curve_fit typically needs per fitted value and one (16-76 for
one to three values on a 3 s record here); the estimate of the time left uses it."""


def paper_progress(name: str, position: int, sizes: Sequence[int], count: int, elapsed_s: float) -> str:
    """The paper's procedure's progress line, with an estimate of the time left.

    Model ``name`` is number ``position`` of the models to fit, whose fitted values are
    ``sizes``; ``count`` of its simulations took ``elapsed_s``. The estimate counts the
    typical simulations still to come (`PAPER_TYPICAL_SIMULATIONS` per value and one,
    at least one more round for this model) at this model's pace; the bound counts
    curve_fit's whole budget (`rig.identify.paper.MAX_SIMULATIONS_PER_TERM`)."""
    from rig.identify.paper import MAX_SIMULATIONS_PER_TERM

    per = elapsed_s / max(count, 1)
    now, later = sizes[position] + 1, [n + 1 for n in sizes[position + 1 :]]
    typical = max(PAPER_TYPICAL_SIMULATIONS * now - count, now) + PAPER_TYPICAL_SIMULATIONS * sum(later)
    most = max(MAX_SIMULATIONS_PER_TERM * now - count, 0) + MAX_SIMULATIONS_PER_TERM * sum(later)
    # the estimate first: a progress line is cut to the terminal's width
    return (
        f"about {_duration(typical * per)} left (at most {_duration(most * per)}): paper's {name} fit "
        f"{position + 1}/{len(sizes)}, {count} simulations of {per:.2g} s"
    )


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


def parse_models(text: str | Sequence[str]) -> tuple[str, ...]:
    """Model names from "linear,coulomb" (or a sequence); UsageError names unknown ones."""
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text) if n.strip()]
    if not names:
        raise UsageError("--model: give at least one of linear, coulomb, cubic")
    for name in names:
        if name not in MODELS:
            raise UsageError(f"--model: unknown model {name!r} (known: {', '.join(MODELS)})")
    return tuple(dict.fromkeys(names))


def cut_window(record: Record, start_s: float | None, end_s: float | None) -> tuple[Record, Window | None]:
    """The free-vibration part of ``record``: found automatically, or [start_s, end_s]
    (each given bound within the record's span, else `UsageError`)."""
    info = None
    first, last = float(record.t[0]), float(record.t[-1])
    step = (last - first) / max(record.t.shape[0] - 1, 1)  # a bound one sample past an end is that end ("0 to 4 s")
    for option, value in (("--start", start_s), ("--end", end_s)):
        if value is not None and not first - step <= value <= last + step:
            raise UsageError(
                f"{option} {value:g}: outside the record ({record.source} spans {first:.6g} to {last:.6g} s): "
                "give a time within it, or leave it out to find the window"
            )
    if start_s is None or end_s is None:
        info = find_window(record)
        if start_s is not None:
            info = dataclasses.replace(info, start_s=start_s, start_reason="given (--start)")
        if end_s is not None:
            info = dataclasses.replace(info, end_s=end_s, end_reason="given (--end)")
        start_s, end_s = info.start_s, info.end_s
    if not end_s > start_s:
        raise UsageError(f"--start/--end: the window [{start_s}, {end_s}] s is empty (start must be before end)")
    cut = record.between(start_s, end_s)
    if cut.t.shape[0] < MIN_SAMPLES * 5:
        raise DataError(
            f"{record.source}: the window [{start_s:.6g}, {end_s:.6g}] s holds only {cut.t.shape[0]} samples "
            f"(the record spans {record.t[0]:.6g} to {record.t[-1]:.6g} s): too short to identify"
        )
    return cut, info


def _k_at_bound(model: ModelResult) -> bool:
    """Whether the fitted k ended at (or within one standard error of) its lower bound."""
    if "stiffness" not in model.stderr:
        return False
    lower = BOUNDS["stiffness"][0]
    err = model.stderr["stiffness"]
    return model.k <= 2 * lower or (math.isfinite(err) and model.k - lower <= err)


def check_fit(ident: "Identification") -> None:
    """DataError (one line, naming the recording) when even the best model does not fit."""
    best = ident.best_model()
    problems = []
    if not best.sigma < SIGMA_LIMIT_RAD:
        problems.append(f"an rms error of {best.sigma:.3g} rad (limit {SIGMA_LIMIT_RAD:g} rad)")
    if _k_at_bound(best):
        problems.append(f"k = {best.k:.3g} +- {best.stderr['stiffness']:.2g} 1/s^2, at its bound 0")
    if problems:
        source = ", ".join(ident.sources)
        raise DataError(
            f"{source}: no model fits: the best, {best.name}, has {' and '.join(problems)}; "
            "is the angle in radians, and is this a free vibration (check the window with --start/--end)?"
        )


def _stiffness(length_m: float | None) -> float | None:
    if length_m is None:
        return None
    if not (isinstance(length_m, (int, float)) and length_m > 0 and math.isfinite(length_m)):
        raise UsageError(f"--length: must be a positive length in metres, got {length_m!r}")
    return plant.stiffness_from_length(length_m)


def _model_from_fit(name: str, fit: FitResult, stiffness_fixed: bool, elapsed: float, piece: int = 0) -> ModelResult:
    free = MODELS[name] if stiffness_fixed else ("stiffness", *MODELS[name])
    return ModelResult(
        name=name,
        params={"stiffness": fit.params.stiffness_per_s2, **{t: fit.values[t] for t in MODELS[name]}},
        stderr={t: fit.stderr[t] for t in free},
        reliable={t: fit.reliable[t] for t in free},
        sigma=fit.sigma,
        initial_state=fit.initial_states[piece],
        ljung_box=fit.ljung_box,
        ljung_box_p=fit.ljung_box_p,
        elapsed_s=elapsed,
        fit=fit,
        notes=list(fit.notes),
    )


def _fit_models(pieces_t, pieces_theta, models, stiffness, segment_s, progress=None) -> dict[str, ModelResult]:
    """Each model's fit, at once on threads when the simulations release the GIL
    (`rig.threads`: the fits do not depend on each other; a retry from the linear result,
    below, comes after). The same fits, to the last bit, as one after another."""
    fixed = {"stiffness": stiffness if stiffness is not None else 1.0}
    order = sorted(models, key=lambda m: m != "linear")
    terms = {name: MODELS[name] if stiffness is not None else ("stiffness", *MODELS[name]) for name in order}
    count = threads.default_threads()

    def fitted(name):
        started = time.perf_counter()
        fit = fit_output_error(pieces_t, pieces_theta, terms[name], fixed, segment_s=segment_s)
        return fit, time.perf_counter() - started

    if count > 1 and len(order) > 1:
        if progress:
            for name in order:
                progress(f"fitting the {name} model")
        longest_first = sorted(range(len(order)), key=lambda i: -len(terms[order[i]]))
        first = dict(zip(order, threads.run([functools.partial(fitted, n) for n in order], count, longest_first)))
    else:
        first = None
    results: dict[str, ModelResult] = {}
    linear_start = None
    linear_fit = None
    for name in order:
        if first is None:
            if progress:
                progress(f"fitting the {name} model")
            fit, elapsed = fitted(name)
        else:
            fit, elapsed = first[name]
        started = time.perf_counter()
        if linear_fit is not None and name != "linear" and fit.cost > linear_fit.cost:
            # Both models contain the linear one, so a higher cost is a wrong local
            # minimum: start again from the linear result (c2 = 0) and keep the better.
            start = {**linear_start, MODELS[name][1]: 0.0}
            retry = fit_output_error(pieces_t, pieces_theta, terms[name], fixed, start, segment_s=segment_s, guess=False)
            fit = retry if retry.cost < fit.cost else fit
        if name == "linear":
            linear_fit = fit
            linear_start = {"viscous": fit.values["viscous"]}
            if stiffness is None:
                linear_start["stiffness"] = fit.values["stiffness"]
        results[name] = _model_from_fit(name, fit, stiffness is not None, elapsed + time.perf_counter() - started)
    return {name: results[name] for name in models}


def identify_record(
    record: Record,
    models: Sequence[str] = ("linear", "coulomb", "cubic"),
    *,
    length_m: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    method: str = "default",
    segment_s: float | None = None,
    progress=None,
) -> Identification:
    """Identify the friction models of ``record`` (see the module docstring).

    segment_s: multiple-shooting segment length; default None = automatic (segments of
    `SEGMENT_S` when the window is longer than `LONG_RECORD_S`). progress: an optional
    callable taking a status line.
    """
    started = time.perf_counter()
    models = parse_models(models)
    if method not in METHODS:
        raise UsageError(f"--method: unknown method {method!r} (known: {', '.join(METHODS)})")
    stiffness = _stiffness(length_m)
    cut, info = cut_window(record, start_s, end_s)
    window = (float(cut.t[0]), float(cut.t[-1]))
    if method == "paper":
        from rig.identify.paper import fit_paper

        results = {}
        sizes = [len(MODELS[m]) + (stiffness is None) for m in models]  # fitted values per model
        for position, name in enumerate(models):
            if progress:
                progress(f"fitting the {name} model (paper's procedure)")
            report = None
            if progress:
                def report(count, elapsed_s, _budget, name=name, position=position):
                    progress(paper_progress(name, position, sizes, count, elapsed_s))
            pf = fit_paper(cut.t, cut.theta, MODELS[name], stiffness, on_simulation=report)
            k = stiffness if stiffness is not None else pf.values["stiffness"]
            params = {"stiffness": k, **{t: pf.values[t] for t in MODELS[name]}}
            stderr = {t: pf.stderr[t] for t in pf.terms}
            reliable = {t: bool(np.isfinite(e) and e < abs(params[t])) for t, e in stderr.items()}
            results[name] = ModelResult(
                name=name, params=params, stderr=stderr, reliable=reliable, sigma=pf.sigma,
                initial_state=pf.initial_state, ljung_box=None, ljung_box_p=None, elapsed_s=pf.elapsed_s, fit=pf,
            )
    else:
        if segment_s is None and window[1] - window[0] > LONG_RECORD_S:
            segment_s = SEGMENT_S
        results = _fit_models(cut.t, cut.theta, models, stiffness, segment_s, progress)
    best = min(results.values(), key=lambda m: m.sigma)
    k = stiffness if stiffness is not None else best.k
    ident = Identification(
        sources=[record.source],
        windows=[window],
        method=method,
        length_m=length_m,
        k=k,
        models=results,
        initial_conditions_per_source=[best.initial_state],
        data=[cut],
        full=[record],
        window_info=[info],
        elapsed_s=time.perf_counter() - started,
        notes=_gap_notes([cut]) if method == "default" else _paper_gap_notes(cut),
    )
    check_fit(ident)
    return ident


def _paper_gap_notes(cut: Record) -> list[str]:
    from rig.records import find_gaps

    gaps = find_gaps(cut.t)
    if not gaps:
        return []
    return [f"samples are missing ({gaps[0].text()}{' and more' if len(gaps) > 1 else ''}): the paper's procedure integrates through"]


def _gap_notes(cuts: Sequence[Record]) -> list[str]:
    notes = []
    for cut in cuts:
        note = describe_gaps(cut.t)
        if note:
            notes.append(f"{cut.source}: {note}" if len(cuts) > 1 else note)
    return notes


def identify_joint(
    records: Sequence[Record],
    models: Sequence[str] = ("linear", "coulomb", "cubic"),
    *,
    length_m: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    segment_s: float | None = None,
    progress=None,
) -> Identification:
    """One friction parameter set (and k) fitted across ``records``, each with its own
    initial state (and segments when long). Default method only."""
    started = time.perf_counter()
    models = parse_models(models)
    stiffness = _stiffness(length_m)
    cuts, infos = [], []
    for record in records:
        cut, info = cut_window(record, start_s, end_s)
        cuts.append(cut)
        infos.append(info)
    longest = max(c.duration_s for c in cuts)
    if segment_s is None and longest > LONG_RECORD_S:
        segment_s = SEGMENT_S
    results = _fit_models([c.t for c in cuts], [c.theta for c in cuts], models, stiffness, segment_s, progress)
    best = min(results.values(), key=lambda m: m.sigma)
    # The first segment of each recording holds that recording's initial state.
    firsts, index = [], 0
    from rig.identify.fit import split_segments

    for cut in cuts:
        firsts.append(best.fit.initial_states[index])
        index += len(split_segments(cut.t, segment_s))
    k = stiffness if stiffness is not None else best.k
    ident = Identification(
        sources=[r.source for r in records],
        windows=[(float(c.t[0]), float(c.t[-1])) for c in cuts],
        method="default",
        length_m=length_m,
        k=k,
        models=results,
        initial_conditions_per_source=firsts,
        data=cuts,
        full=list(records),
        window_info=infos,
        elapsed_s=time.perf_counter() - started,
        notes=_gap_notes(cuts),
    )
    check_fit(ident)
    return ident
