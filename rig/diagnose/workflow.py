"""The discrepancy workflow: fit, find where it disagrees, name the missing effect, add it.

`diagnose(record, model=..., length_m=...)`:

1. Cut the free vibration out of the record (`rig.identify.window.find_window`) and fit
   the starting model (linear, Coulomb or cubic friction; the stiffness fixed by
   ``length_m`` or fitted) with the identifier's output-error core
   (`rig.identify.fit.fit_output_error`; initial state always fitted, multiple shooting
   for windows over `SEGMENT_OVER_S`).
2. Say where the fit disagrees with the record (`rig.diagnose.where.analyse`).
3. Fit the current model augmented by every applicable candidate of the catalogue
   (`rig.diagnose.catalogue`), each started from the current solution (so the augmented
   fit can only improve on it) and from the candidate's own guesses, and rank them by
   the change in BIC,

       dBIC = n_e ln(sigma_aug^2 / sigma^2) + (added terms) ln(n_e),

   with n_e the effective sample size of the augmented fit's residuals (the fit core's
   `effective_sample_size`: correlated residuals count as fewer independent samples).
4. Add the best candidate that earns its place (each candidate is screened with a small
   evaluation budget, `SCREEN_MAX_NFEV`; the best one, and every rival ambiguous with it
   (see Ambiguity), is refined with `REFINE_MAX_NFEV` before they are judged and ranked
   again, so a two-term law stopped early is not compared with a one-term law that
   converged), and repeat from the augmented fit.

Stop rule (checked before each step):

- no candidate earns its place. To earn it, a candidate's fit must lower the BIC by more
  than `BIC_MARGIN` (10 is "very strong" evidence on Kass and Raftery's scale), its main
  term must be more than `SIGNIFICANCE` standard errors (inflated for correlated
  residuals) from zero and off its bounds, and it must explain at least
  `MATERIAL_FRACTION` of the residual variance above the noise floor (on real rigs
  nothing is white and every term buys a little; a term that buys only a little is
  not *the* missing effect);
- the current fit is already at the noise floor (sigma within `FLOOR_RATIO` of it) and
  the best candidate is ambiguous (see below) with a rival that also earns its place and
  is a physically different effect (anything but the offset/torque-bias pair): what is
  left is too small to tell the laws apart, so none is added and the stop reason reads
  "ambiguous between X and Y". Measured on the benchmark suite, this is what a weak
  Stribeck rise on top of Coulomb friction looks like at small amplitude (sigma 1.7%
  above the floor; w|w|, w^3 and the Stribeck law within 2 in BIC); naming the best of
  them was a false alarm. Above the floor the best one is still added (with the
  ambiguity reported): the model needs the term even if one record cannot name it, as on
  the real recordings of the README where Coulomb leaves sigma 6-16 times the floor;
- `MAX_STEPS` effects have been added.

Stopping as soon as the residual is white (Ljung-Box p > `WHITE_P`) and within
`FLOOR_RATIO` of the noise floor is an option (``stop_at_floor``), off by default: on the
benchmark suite (benchmarks/bench_diagnose.py) it stopped before a weak second effect
(Coulomb under 1e-3 rad noise) that the model comparison still found, and it never
prevented a false alarm the comparison would have raised.

Ambiguity: every other candidate whose own dBIC is below -`BIC_MARGIN` and whose BIC is
within `AMBIGUITY_MARGIN` of the chosen one's (on the chosen fit's n_e) is listed in
``Step.ambiguous_with``; the one with the lower BIC is added when the rivals are the
offset/torque-bias pair or do not earn their place themselves (else the stop rule above
names nothing). This is how an encoder offset and a torque bias are reported at small
amplitude, where they are the same effect to first order; at large release angles the
torque bias distorts the swing (it acts like an offset plus a term b(1 - cos)) and the
comparison tells them apart. Friction laws that one record cannot separate (w|w|, w^3
and a Stribeck rise re-weight the same decay when the amplitude range is narrow) are
physically different, so when two of them earn their place equally well at the noise
floor none is named.

Parallel fits: the fits of one round (every candidate's screening, then the refits of
the leader and its rivals) do not depend on each other, so they run at once on threads
of this process (`rig.diagnose.pool`: ``jobs``, else ``RIG_DIAGNOSE_JOBS``, else one per
core unless the window is small, the simulations hold the GIL, or NumPy's BLAS runs
several threads, as it does unless told otherwise, e.g. by the CLI), a candidate with
two starting points (Stribeck) split into one fit per start and combined as the fit core
combines them; a round of one fit shares out its Jacobian's simulations instead (the fit
core). The progress lines, the rankings and every number are a serial run's, to the last
bit (tests/diagnose/test_parallel.py); only the wall time differs (docs' benchmarks).

Failure modes: `DataError` from the window finder (no motion, too short), `UsageError`
for an unknown starting model or a non-positive length or ``jobs`` setting, `ModelError`
when the starting model's simulation diverges. A candidate whose fit fails is left out of the ranking and
its reason recorded in the step's evidence.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rig import plant
from rig.diagnose import catalogue, pool
from rig.diagnose.where import Where, analyse, noise_floor_estimate, reconcile
from rig.errors import RigError, UsageError
from rig.identify.fit import BOUNDS, TERMS, FitResult, fit_output_error, near_bound, smoothed_derivatives, substeps_for
from rig.identify.stats import crossing_period
from rig.identify.window import Window, find_window
from rig.jsonable import finite_or_none
from rig.records import Record, describe_gaps

START_MODELS: dict[str, tuple[str, ...]] = {
    "linear": ("viscous",),
    "coulomb": ("viscous", "coulomb"),
    "cubic": ("viscous", "cubic"),
}
"""The paper's friction models (eqs. 5-7) as free terms of the fit core."""

BIC_MARGIN = 10.0
"""A candidate must lower the BIC by more than this to be added."""

AMBIGUITY_MARGIN = 10.0
"""Candidates closer than this in BIC are reported as ambiguous (see the stop rule)."""

SIGNIFICANCE = 3.0
"""A candidate's main term must be this many standard errors from zero."""

WHITE_P = 0.01
"""Residuals with a Ljung-Box p-value above this count as white."""

FLOOR_RATIO = 1.03
"""Sigma within this factor of the noise floor counts as at the floor."""

MAX_STEPS = 5
"""The most effects one diagnosis adds."""

SEGMENT_OVER_S = 40.0
"""Windows longer than this are fitted by multiple shooting in `SEGMENT_S` pieces."""

SEGMENT_S = 20.0

SCREEN_MAX_NFEV = 25
"""Evaluation budget of one candidate's screening fit (it starts at the current solution)."""

REFINE_MAX_NFEV = 100
"""Evaluation budget of the refit of the candidate chosen."""

MATERIAL_FRACTION = 0.1
"""A candidate must explain this fraction of the residual variance above the noise floor."""


@dataclass
class CandidateFit:
    """One candidate tried at one step: its fit (None if it failed), dBIC, n_e used,
    the main term's value / standard error, whether it earned its place, and why not."""

    candidate: catalogue.Candidate
    fit: FitResult | None
    delta_bic: float
    n_effective: float
    t_ratio: float
    earns_place: bool
    reason: str

    def summary(self) -> dict:
        return {
            "effect": self.candidate.name,
            "delta_bic": finite_or_none(self.delta_bic),
            "sigma": None if self.fit is None else self.fit.sigma,
            "t_ratio": finite_or_none(self.t_ratio),
            "earns_place": self.earns_place,
            "reason": self.reason,
        }


@dataclass
class Step:
    """One named effect: what the fit before it looked like (``where``), the ranking of
    every candidate tried, the fit after adding it, and the offset/bias ambiguity."""

    effect: str
    where: Where
    ranking: list[CandidateFit]
    fit_before: FitResult
    fit_after: FitResult
    ambiguous_with: list[str] = field(default_factory=list)

    @property
    def chosen(self) -> CandidateFit:
        return next(c for c in self.ranking if c.candidate.name == self.effect)

    def to_json(self) -> dict:
        chosen = self.chosen
        evidence = {
            "meaning": chosen.candidate.meaning,
            "delta_bic": finite_or_none(chosen.delta_bic),
            "n_effective": chosen.n_effective,
            "t_ratio": finite_or_none(chosen.t_ratio),
            "ljung_box_p_before": self.fit_before.ljung_box_p,
            "ljung_box_p_after": self.fit_after.ljung_box_p,
            "ambiguous_with": list(self.ambiguous_with),
            "ranking": [c.summary() for c in self.ranking],
            **self.where.evidence(),
        }
        where = self.where.text()
        disagreement = reconcile(self.where, self.effect)
        if disagreement:
            where += " " + disagreement
        if self.ambiguous_with:
            where += (
                f" {self.effect} and {', '.join(self.ambiguous_with)} explain the record about equally "
                "well: the data cannot tell them apart"
            )
            if {self.effect, *self.ambiguous_with} <= set(catalogue.OFFSET_LIKE):
                where += " (at small amplitude both are a constant residual; a larger release angle would)."
            else:
                where += "; the one with the lower BIC is added."
        return {
            "effect": self.effect,
            "where": where,
            "evidence": evidence,
            "params": dict(self.fit_after.values),
            "sigma_before": self.fit_before.sigma,
            "sigma_after": self.fit_after.sigma,
        }


@dataclass(repr=False)
class Diagnosis:
    """The outcome of `diagnose`: the start fit, the steps, the final fit and where it
    still disagrees, why the workflow stopped, and the window and noise floor used."""

    source: str
    start_model: str
    length_m: float | None
    window: Window | None
    noise_floor: float
    start_fit: FitResult
    steps: list[Step]
    final_fit: FitResult
    final_where: Where
    stop_reason: str
    last_ranking: list[CandidateFit]
    elapsed_s: float
    notes: list[str] = field(default_factory=list)
    """What the reader should know about the data (gaps: `rig.records.describe_gaps`)."""

    @property
    def final_terms(self) -> list[str]:
        return list(self.final_fit.terms)

    def __repr__(self) -> str:
        effects = ", ".join(self.effects) or "nothing"
        return (
            f"<Diagnosis of {self.source}: from {self.start_model}, named {effects}; "
            f"sigma {self.start_fit.sigma:.3g} -> {self.final_fit.sigma:.3g} rad>"
        )

    @property
    def effects(self) -> list[str]:
        return [s.effect for s in self.steps]

    def to_json(self, report: str | None = None) -> dict:
        """The object `rig diagnose --json` prints (README, "What is the model missing")."""
        out = {
            "start_model": self.start_model,
            "sigma_start": self.start_fit.sigma,
            "steps": [s.to_json() for s in self.steps],
            "final_terms": self.final_terms,
            "sigma_final": self.final_fit.sigma,
            "report": report,
        }
        if self.notes:
            out["notes"] = list(self.notes)
        return out


def _at_bound(fit: FitResult, term: str, bounds: dict[str, tuple[float, float]]) -> bool:
    lo, hi = bounds.get(term, BOUNDS[term])
    value = fit.values[term]
    return near_bound(value, lo, hi, 1e-6 * max(abs(value), 1e-6))


def _window(record: Record) -> tuple[Record, Window | None]:
    """The free vibration cut out of ``record``: its time and angle only (the diagnosis
    reads nothing else, and a copy of the cart's columns would be as long as the record)."""
    window = find_window(record)
    keep = (record.t >= window.start_s) & (record.t <= window.end_s)
    return Record(record.t[keep], record.theta[keep], source=record.source), window


def diagnose(
    record: Record,
    *,
    model: str = "linear",
    length_m: float | None = None,
    find_release: bool = True,
    stop_at_floor: bool = False,
    progress: Callable[[str], None] | None = None,
    jobs: int | None = None,
) -> Diagnosis:
    """Run the workflow of the module docstring on ``record`` (angles in rad, t in s).

    model: the starting friction model (`START_MODELS`). length_m: fix the stiffness to
    3g/(2 length_m), else it is fitted. find_release: cut the free vibration out first
    (False: use the whole record as it is). stop_at_floor: also stop as soon as the
    residual is white and at the noise floor (see the module docstring; off by default). progress: called with one line per stage.
    jobs: threads to fit the candidates on (`rig.diagnose.pool.worker_count`; default
    ``RIG_DIAGNOSE_JOBS``, else one per core for windows that are not small when BLAS
    runs one thread); the diagnosis is the same, to the last digit, whatever it is.
    """
    started = time.perf_counter()
    say = progress or (lambda message: None)
    if model not in START_MODELS:
        raise UsageError(f"unknown starting model {model!r} (choose from {', '.join(START_MODELS)})")
    if length_m is not None and not (length_m > 0 and math.isfinite(length_m)):
        raise UsageError(f"--length must be a positive length in metres, got {length_m!r}")
    pool.requested_jobs(jobs)  # a bad value fails before any fitting
    window = None
    if find_release:
        record, window = _window(record)
    t, theta = record.t, record.theta
    note = describe_gaps(t)
    if note:
        say(f"note: {note}")
    segment_s = SEGMENT_S if t[-1] - t[0] > SEGMENT_OVER_S else None
    _theta, omega, _acc = smoothed_derivatives(t, theta)
    speed = float(np.max(np.abs(omega)))

    terms = tuple(START_MODELS[model])
    if length_m is not None:
        fixed = {"stiffness": plant.stiffness_from_length(length_m)}
    else:
        terms = ("stiffness",) + terms
        fixed = {"stiffness": _stiffness_guess(t, theta)}
    bounds: dict[str, tuple[float, float]] = {}
    workers = pool.worker_count(jobs, t.shape[0] * substeps_for(t))
    say(f"fitting the {model} model to {t.shape[0]} samples ({t[-1] - t[0]:.3g} s)")
    current = fit_output_error(t, theta, terms, fixed, segment_s=segment_s, threads=workers)
    start_fit = current
    noise = noise_floor_estimate(current.residuals)
    fixed_values = {name: float(current.params.vector()[index]) for name, index in TERMS.items()}
    fitter = _Fitter(_Run(t, theta, fixed_values, speed, segment_s), workers)
    try:
        steps, where, ranking, stop_reason, current = _steps(current, bounds, noise, speed, stop_at_floor, fitter, say)
    finally:
        fitter.close()
    return Diagnosis(
        source=record.source,
        start_model=model,
        length_m=length_m,
        window=window,
        noise_floor=noise,
        start_fit=start_fit,
        steps=steps,
        final_fit=current,
        final_where=where,
        stop_reason=stop_reason,
        last_ranking=ranking,
        elapsed_s=time.perf_counter() - started,
        notes=[note] if note else [],
    )


def _steps(current, bounds, noise, speed, stop_at_floor, fitter, say):
    """The loop of the module docstring from the start fit ``current``: (steps, where
    the final fit disagrees, the last ranking, the stop reason, the final fit)."""
    steps: list[Step] = []
    ranking: list[CandidateFit] = []
    stop_reason = f"{MAX_STEPS} effects added (the most one diagnosis adds)"
    while True:
        where = analyse(current, noise)
        if stop_at_floor and current.ljung_box_p > WHITE_P and current.sigma <= FLOOR_RATIO * noise:
            stop_reason = "the residual is white and at the noise floor: nothing is missing"
            ranking = []
            break
        if len(steps) >= MAX_STEPS:
            ranking = []
            break
        say(f"step {len(steps) + 1}: sigma {current.sigma:.3g} rad; trying the candidates")
        ranking = _try_candidates(fitter, current, bounds, noise, say)
        earning = [c for c in ranking if c.earns_place]
        for c in ranking:
            if not earning or c is not earning[0]:
                c.fit = _slim(c.fit)
        if not earning:
            best = ranking[0] if ranking else None
            stop_reason = (
                "no candidate earns its place"
                + (f" (best: {best.candidate.name}, {best.reason})" if best is not None else "")
            )
            break
        chosen = earning[0]
        ambiguous = _ambiguity(chosen, ranking)
        rivals = _undecided(chosen, ambiguous, ranking)
        if rivals and current.sigma <= FLOOR_RATIO * noise:
            names = [chosen.candidate.name, *rivals]
            stop_reason = (
                f"ambiguous between {', '.join(names[:-1])} and {names[-1]}: each earns its place and "
                f"their BICs are within {AMBIGUITY_MARGIN:g}, but they are physically different effects "
                "and the fit is already at the noise floor, so the data cannot say which one is "
                "missing and none is added"
            )
            break
        bounds.update(chosen.candidate.bounds(speed))
        say(f"step {len(steps) + 1}: adding {chosen.candidate.name} (dBIC {chosen.delta_bic:.4g})")
        steps.append(Step(chosen.candidate.name, where, ranking, current, chosen.fit, ambiguous))
        current = chosen.fit
    return steps, where, ranking, stop_reason, current


def _stiffness_guess(t: np.ndarray, theta: np.ndarray) -> float:
    """(2 pi / period)^2 from the zero crossings of the mean-free angle, 1/s^2 (a 0.5 m
    bar's when it crosses fewer than three times)."""
    period = crossing_period(t, theta)
    if period is None:
        return plant.stiffness_from_length(0.5)
    return (2.0 * math.pi / period) ** 2


@dataclass(frozen=True)
class _Base:
    """What a candidate fit needs of an earlier fit (``current``, or ``start`` when
    refining): a small object to send to a worker instead of the whole `FitResult`."""

    terms: tuple[str, ...]
    params: plant.PlantParameters
    values: dict[str, float]
    initial_states: list[tuple[float, float]]

    @classmethod
    def of(cls, fit: FitResult) -> "_Base":
        return cls(fit.terms, fit.params, fit.values, fit.initial_states)


@dataclass(frozen=True)
class _Run:
    """What every candidate fit of one diagnosis shares (the workers get it at the fork)."""

    t: np.ndarray
    theta: np.ndarray
    fixed_values: dict[str, float]
    speed: float
    segment_s: float | None


class _Fitter:
    """Runs a step's candidate fits, in this thread or on `count` threads at once
    (`rig.diagnose.pool.map_fits`)."""

    def __init__(self, run: _Run, workers: int):
        self.run = run
        self.count = workers

    def fits(self, base: _Base, bounds, jobs):
        """(fit, failure) of `_fit_candidate` for each (candidate, max_nfev, start) of
        ``jobs``, yielded in that order.

        On threads, a candidate with several starting points (the Stribeck law) is fitted
        from each on its own and the results combined as the fit core combines them
        (`_combined`), so that its two fits, the longest of a step, run at once.
        """
        units, parts, weights = [], [], []
        for c, max_nfev, start in jobs:
            n = len(c.starts(self.run.speed)) if start is None and not _guess(c, start) else 1
            pieces = list(range(n)) if n > 1 else [None]
            parts.append(len(pieces))
            for piece in pieces:
                units.append((c.name, base, bounds, max_nfev, start, piece, self.run))
                weights.append(len(c.terms) * (n if piece is None else 1))
        here = (
            _fit_task(c.name, base, bounds, max_nfev, start, run=self.run, threads=self.count)
            for c, max_nfev, start in jobs
        )
        if self.count <= 1 or len(units) <= 1:
            return here
        # Longest first (a two-term law fitted from all its starts), so none starts last.
        order = sorted(range(len(units)), key=lambda i: -weights[i])
        return _grouped(pool.map_fits(_fit_task, units, order, min(self.count, len(units))), parts)

    def close(self) -> None:
        """Nothing to release: the threads are the process's own (`rig.threads`)."""


def _grouped(results, parts: list[int]):
    """The results of `_Fitter.fits`'s units, one per job: ``parts[j]`` of them each."""
    results = iter(results)
    for n in parts:
        pieces = [next(results) for _ in range(n)]
        yield pieces[0] if n == 1 else _combined(pieces)


def _combined(pieces: list[tuple[FitResult | None, str]]) -> tuple[FitResult | None, str]:
    """One fit from several starts, fitted one start each: what `fit_output_error` returns
    given them all. It keeps the lowest cost (the first of equal ones) and fails only if
    that one diverged; a diverged start (its own fit failed) never has the lowest cost
    when another did not diverge, so: the cheapest of those that did not fail, else the
    first failure. The fit is the same to the last bit; only its start count and the
    integration steps (those of every start) are set."""
    best = None
    for fit, _failure in pieces:
        if fit is not None and (best is None or fit.cost < best.cost):
            best = fit
    if best is None:
        return pieces[0]
    steps = sum(fit.integration_steps for fit, _failure in pieces if fit is not None)
    return dataclasses.replace(best, starts=len(pieces), integration_steps=steps), ""


def _guess(c: catalogue.Candidate, start) -> bool:
    """Whether the fit core adds its equation-error guess to the starts."""
    return start is None and c.name == "natural_frequency"


def _fit_task(
    name: str, base: _Base, bounds, max_nfev: int, start: _Base | None, piece: int | None = None,
    run: _Run | None = None, threads: int | None = None,
):
    """`_fit_candidate` of the candidate called ``name`` on ``run``'s recording (from its
    ``piece``-th start alone if given; its simulations shared out over ``threads``)."""
    return _fit_candidate(
        run.t, run.theta, base, catalogue.candidate(name), bounds, run.fixed_values, run.speed, run.segment_s,
        max_nfev, start, piece, threads,
    )


def _slim(fit: FitResult | None) -> FitResult | None:
    """``fit`` without its curves (t, measured, simulated and residuals empty): what a
    ranking keeps of a candidate once the step is decided. The numbers stay; the curves
    stay for the fits the steps keep (each step's fit before and after), so memory does
    not grow with the candidates tried (7 a step, each two arrays as long as the record)."""
    if fit is None:
        return None
    empty = np.empty(0)
    return dataclasses.replace(fit, t=empty, measured=empty, simulated=empty, residuals=empty)


def _fit_candidate(
    t, theta, current, c, bounds, fixed_values, speed, segment_s, max_nfev, start=None, piece=None, threads=None
):
    """The output-error fit of ``current`` + candidate ``c`` (None and the reason if it fails).

    Started from the current solution with the candidate's terms at their fixed values
    (and the candidate's own guesses; only the ``piece``-th of them if given), or from
    ``start`` (a previous fit of the same model) when refining. ``current`` and
    ``start`` are `_Base` (or `FitResult`).
    """
    new_terms = tuple(term for term in c.terms if term not in current.terms)
    fit_bounds = {**bounds, **c.bounds(speed)}
    if start is None:
        starts = catalogue.start_mappings(c, current.values, fixed_values, speed)
        states = current.initial_states
    else:
        starts, states = [dict(start.values)], start.initial_states
    if piece is not None:
        starts = [starts[piece]]
    try:
        fit = fit_output_error(
            t,
            theta,
            current.terms + new_terms,
            current.params,
            starts,
            segment_s=segment_s,
            initial_states=states,
            bounds=fit_bounds,
            guess=_guess(c, start),
            max_nfev=max_nfev,
            threads=threads,
        )
    except RigError as exc:
        return None, f"fit failed: {exc}"
    return fit, ""


def _judge(c, fit, current, fixed_values, bounds, speed, noise) -> CandidateFit:
    """dBIC, significance and materiality of ``fit`` (= current + ``c``), per the stop rule."""
    new_terms = tuple(term for term in c.terms if term not in current.terms)
    fit_bounds = {**bounds, **c.bounds(speed)}
    n_e = max(fit.n_effective, 2.0)
    ratio = max(fit.sigma, 1e-300) ** 2 / max(current.sigma, 1e-300) ** 2
    delta = n_e * math.log(ratio) + len(new_terms) * math.log(n_e)
    main = new_terms[0]
    err = fit.stderr[main]
    reference = current.params.stiffness_per_s2 if main == "stiffness" else fixed_values.get(main, 0.0)
    t_ratio = abs(fit.values[main] - reference) / err if err > 0 else math.inf
    excess = max(current.sigma**2 - noise**2, 1e-300)
    explained = (current.sigma**2 - fit.sigma**2) / excess
    if not delta < -BIC_MARGIN:
        reason = f"dBIC {delta:.3g} is not below -{BIC_MARGIN:g}"
    elif _at_bound(fit, main, fit_bounds) and main != "stiffness":
        reason = f"{main} sits on its bound {fit.values[main]:.3g}"
    elif not t_ratio > SIGNIFICANCE:
        reason = f"{main} is only {t_ratio:.2g} standard errors from zero"
    elif not explained > MATERIAL_FRACTION:
        reason = f"it explains only {100 * explained:.2g}% of the variance above the noise floor"
    else:
        reason = "earns its place"
    return CandidateFit(c, fit, delta, n_e, t_ratio, reason == "earns its place", reason)


def _try_candidates(fitter: _Fitter, current, bounds, noise, say) -> list[CandidateFit]:
    """Screen every applicable candidate on top of ``current`` with a small evaluation
    budget, refine the best one that earns its place with the full budget; best first.
    The fits of a round are independent: ``fitter`` may run them at once."""
    fixed_values, speed = fitter.run.fixed_values, fitter.run.speed
    base = _Base.of(current)
    candidates = catalogue.applicable(current.terms)
    screens = fitter.fits(base, bounds, [(c, SCREEN_MAX_NFEV, None) for c in candidates])
    results = []
    for c, (fit, failure) in zip(candidates, screens, strict=True):
        if fit is None:
            results.append(CandidateFit(c, None, math.inf, 0.0, 0.0, False, failure))
            continue
        judged = _judge(c, fit, current, fixed_values, bounds, speed, noise)
        say(f"  {c.name}: sigma {fit.sigma:.4g} rad, dBIC {judged.delta_bic:.4g}, {judged.reason}")
        results.append(judged)
    results.sort(key=lambda c: c.delta_bic)
    refined: set[str] = set()

    # Refine the best candidate that earns its place, then every rival that is ambiguous
    # with it (judged on screening fits alone, a two-term law stopped early loses to a
    # one-term law that converged); repeat until the leader and its rivals are all refined.
    while True:
        earning = [i for i, r in enumerate(results) if r.earns_place]
        if not earning:
            break
        leader = results[earning[0]]
        todo = [earning[0]] if leader.candidate.name not in refined else []
        rivals = set(_ambiguity(leader, results))
        todo += [i for i, r in enumerate(results) if r.candidate.name in rivals and r.candidate.name not in refined]
        if not todo:
            break
        jobs = [(results[i].candidate, REFINE_MAX_NFEV, _Base.of(results[i].fit)) for i in todo]
        refits = fitter.fits(base, bounds, jobs)
        for i, (fit, _failure) in zip(todo, refits, strict=True):
            screened = results[i]
            refined.add(screened.candidate.name)
            if fit is not None and fit.cost <= screened.fit.cost:
                results[i] = _judge(screened.candidate, fit, current, fixed_values, bounds, speed, noise)
        results.sort(key=lambda c: c.delta_bic)
    return results


def _ambiguity(chosen: CandidateFit, ranking: list[CandidateFit]) -> list[str]:
    """The other candidates that explain the data about as well as ``chosen``: their own
    dBIC is below -`BIC_MARGIN` and their BIC is within `AMBIGUITY_MARGIN` of the
    chosen one's, both counted on the chosen fit's effective sample size."""
    out = []
    n_e = chosen.n_effective
    for other in ranking:
        if other is chosen or other.fit is None or not other.delta_bic < -BIC_MARGIN:
            continue
        extra = len(other.fit.terms) - len(chosen.fit.terms)
        gap = n_e * math.log(other.fit.sigma**2 / chosen.fit.sigma**2) + extra * math.log(n_e)
        if gap < AMBIGUITY_MARGIN:
            out.append(other.candidate.name)
    return out


def _undecided(chosen: CandidateFit, ambiguous: list[str], ranking: list[CandidateFit]) -> list[str]:
    """The rivals in ``ambiguous`` that also earn their place and are a physically
    different effect from ``chosen`` (anything but the offset/torque-bias pair, which is
    one constant residual at small amplitude): with one at the noise floor, nothing is
    named (the stop rule)."""
    earning = {c.candidate.name for c in ranking if c.earns_place}
    pair = set(catalogue.OFFSET_LIKE)
    return [
        name for name in ambiguous
        if name in earning and not {chosen.candidate.name, name} <= pair
    ]


__all__ = ["START_MODELS", "CandidateFit", "Diagnosis", "Step", "diagnose"]
