"""Fit reports: what `ModelResult.summary()`, `Identification.summary()` and
`FitResult.summary()` print, and the HTML tables notebooks show (``_repr_html_``).

Modelled on lmfit's ``fit_report``: the fit statistics (samples, effective samples,
variables, sigma, Ljung-Box, AIC and BIC), each parameter as value +- standard error
with its unit and relative error, the correlations above `CORRELATION_SHOWN`, and the
flags a reader must see: estimates at a bound, not separable, or physically impossible.
Parameters are named as in `rig.parameters` ("viscous"), with the paper's symbol (c1,
c2) beside them for its three models.

AIC and BIC are counted on the effective sample size n_eff (the residual's correlation
discounted, as `rig diagnose` ranks its candidates): AIC = n_eff ln(sigma^2) + 2 p,
BIC = n_eff ln(sigma^2) + p ln(n_eff), p the fitted values (initial states included).

Failure modes: none of its own; a fit without a covariance (the paper's procedure) shows
no correlations and says so.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass

import numpy as np

from rig.parameters import BY_NAME, PAPER_MODELS, paper_symbol

CORRELATION_SHOWN = 0.8
"""Correlations of fitted values with an absolute value above this are listed."""


@dataclass(frozen=True)
class Row:
    """One parameter of a report: name, symbol, value, standard error (None: fixed), unit,
    whether the error is reliable, and a flag in words ('' when none)."""

    name: str
    symbol: str
    value: float
    stderr: float | None
    unit: str
    reliable: bool
    flag: str


def _rows(model_name: str | None, values: dict, stderr: dict, reliable: dict) -> list[Row]:
    rows = []
    for name, value in values.items():
        record = BY_NAME.get(name)
        unit = record.unit if record else ""
        symbol = (paper_symbol(model_name, name) if model_name else None) or (record.symbol if record else "")
        err = stderr.get(name)
        flag = (record.impossible(value) if record else None) or ""
        ok = bool(reliable.get(name, True))
        if not flag and err is not None and not ok:
            flag = "standard error unreliable (at or near a bound, or not separable)"
        rows.append(Row(name, symbol, float(value), None if err is None else float(err), unit, ok, flag))
    return rows


def _estimate(row: Row) -> str:
    if row.stderr is None:
        return f"{row.value:.6g} {row.unit} (fixed)"
    relative = f" ({abs(row.stderr / row.value) * 100:.2g}%)" if row.value and math.isfinite(row.stderr) else ""
    return f"{row.value:.6g} +- {row.stderr:.3g} {row.unit}{relative}"


def correlations(covariance, columns, shown: float = CORRELATION_SHOWN) -> list[tuple[str, str, float]]:
    """(a, b, r) for every pair of ``columns`` whose correlation r exceeds ``shown`` in
    absolute value, largest first."""
    if covariance is None:
        return []
    cov = np.asarray(covariance, dtype=float)
    if cov.ndim != 2 or cov.shape[0] != len(columns) or not np.all(np.isfinite(cov)):
        return []
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    found = []
    for i in range(len(columns)):
        for j in range(i + 1, len(columns)):
            if sd[i] > 0 and sd[j] > 0:
                r = float(cov[i, j] / (sd[i] * sd[j]))
                if abs(r) > shown:
                    found.append((columns[i], columns[j], r))
    return sorted(found, key=lambda c: -abs(c[2]))


@dataclass(frozen=True)
class Statistics:
    """A fit's statistics: samples, effective samples, fitted values, sigma (rad),
    Ljung-Box (Q, lags, p; None when not computed), AIC, BIC (None without n_eff)."""

    n: int
    n_effective: float | None
    n_fitted: int
    sigma: float
    ljung_box: tuple[float, int, float] | None
    aic: float | None
    bic: float | None


def statistics_of(fit, sigma: float) -> Statistics:
    """The statistics of a `FitResult` (or of the paper's `PaperFit`, which has fewer)."""
    n = int(getattr(fit, "n", 0) or np.asarray(getattr(fit, "residuals", ())).shape[0])
    n_eff = getattr(fit, "n_effective", None)
    n_fitted = int(getattr(fit, "n_fitted", 0) or len(getattr(fit, "terms", ())))
    q = getattr(fit, "ljung_box", None)
    lb = (float(q), int(fit.ljung_box_lags), float(fit.ljung_box_p)) if q is not None and hasattr(fit, "ljung_box_lags") else None
    aic = bic = None
    if n_eff and n_eff > 1 and sigma > 0:
        base = n_eff * math.log(sigma**2)
        aic, bic = base + 2 * n_fitted, base + n_fitted * math.log(n_eff)
    return Statistics(n, n_eff, n_fitted, sigma, lb, aic, bic)


def _statistics_lines(stats: Statistics, elapsed_s: float | None) -> list[str]:
    lines = [f"    samples            = {stats.n}"]
    if stats.n_effective is not None:
        lines.append(f"    effective samples  = {stats.n_effective:.6g} (correlation of the residual discounted)")
    lines.append(f"    fitted values      = {stats.n_fitted} (initial states included)")
    lines.append(f"    sigma              = {stats.sigma:.4g} rad (eq. 4, rms of recorded - simulated)")
    if stats.ljung_box is not None:
        q, lags, p = stats.ljung_box
        verdict = "white" if p >= 0.05 else "not white: the model misses something"
        lines.append(f"    Ljung-Box          = Q {q:.4g} over {lags} lags, p = {p:.3g} ({verdict})")
    else:
        lines.append("    Ljung-Box          = not computed (the paper's procedure)")
    if stats.aic is not None:
        lines.append(f"    AIC                = {stats.aic:.6g} (on the effective samples)")
        lines.append(f"    BIC                = {stats.bic:.6g}")
    if elapsed_s is not None:
        lines.append(f"    time               = {elapsed_s:.3g} s")
    return lines


def _variable_lines(rows: list[Row]) -> list[str]:
    width = max([len(f"{r.name} ({r.symbol})") for r in rows] + [18])
    lines = []
    for r in rows:
        label = f"{r.name} ({r.symbol})" if r.symbol else r.name
        flag = f"  <- {r.flag}" if r.flag else ""
        lines.append(f"    {label + ':':{width + 1}} {_estimate(r)}{flag}")
    return lines


def _correlation_lines(fit) -> list[str]:
    columns = getattr(fit, "columns", None)
    if columns is None:
        return ["    (not available: the paper's procedure gives no covariance)"]
    found = correlations(getattr(fit, "covariance", None), columns)
    if not found:
        return [f"    none above {CORRELATION_SHOWN:g}"]
    return [f"    C({a}, {b}) = {r:+.3f}" for a, b, r in found]


def _initial_lines(fit) -> list[str]:
    states = getattr(fit, "initial_states", None)
    errors = getattr(fit, "initial_stderr", None)
    if states is None:
        state = getattr(fit, "initial_state", None)
        if state is None:
            return []
        return [f"    {'theta0, omega0:':19} {state[0]:.6g} rad, {state[1]:.6g} rad/s (fixed: the paper's 0.1 s line)"]
    lines = []
    for i, (theta, omega) in enumerate(states[:3]):
        e = errors[i] if errors else (math.nan, math.nan)
        lines.append(f"    {f'theta0_{i}, omega0_{i}:':19} {theta:.6g} +- {e[0]:.2g} rad, {omega:.6g} +- {e[1]:.2g} rad/s")
    if len(states) > 3:
        lines.append(f"    ... and {len(states) - 3} more segments (multiple shooting)")
    return lines


def model_report(model) -> str:
    """The fit report of a `rig.identify.models.ModelResult`."""
    terms = PAPER_MODELS[model.name]
    law = {"linear": "c1 w", "coulomb": "c1 w + c2 sgn(w)", "cubic": "c1 w + c2 w^3"}[model.name]
    method = "the paper's procedure" if getattr(model.fit, "columns", None) is None else "output error, initial state fitted"
    rows = _rows(model.name, model.params, model.stderr, model.reliable)
    stats = statistics_of(model.fit, model.sigma)
    lines = [f"[[Model]] {model.name}: friction tau(w) = {law}  ({method}; {', '.join(terms)})", "[[Fit Statistics]]"]
    lines += _statistics_lines(stats, model.elapsed_s)
    lines += ["[[Variables]]", *_variable_lines(rows), *_initial_lines(model.fit)]
    lines += [f"[[Correlations]] (|r| > {CORRELATION_SHOWN:g})", *_correlation_lines(model.fit)]
    if model.notes:
        lines += ["[[Notes]]", *(f"    {note}" for note in model.notes)]
    return "\n".join(lines)


def fit_report(fit, title: str = "fit") -> str:
    """The fit report of a bare `rig.identify.fit.FitResult` (the diagnosis's fits)."""
    values = {"stiffness": fit.params.stiffness_per_s2} if "stiffness" not in fit.terms else {}
    values.update(fit.values)
    rows = _rows(None, values, dict(fit.stderr), dict(fit.reliable))
    lines = [f"[[Fit]] {title}: free terms {', '.join(fit.terms)}", "[[Fit Statistics]]"]
    lines += _statistics_lines(statistics_of(fit, fit.sigma), None)
    lines += ["[[Variables]]", *_variable_lines(rows), *_initial_lines(fit)]
    lines += [f"[[Correlations]] (|r| > {CORRELATION_SHOWN:g})", *_correlation_lines(fit)]
    if fit.notes:
        lines += ["[[Notes]]", *(f"    {note}" for note in fit.notes)]
    return "\n".join(lines)


def identification_report(ident) -> str:
    """Every model's report under what the identification shares (window, stiffness)."""
    lines = []
    for i, source in enumerate(ident.sources):
        t0, t1 = ident.windows[i]
        lines.append(f"{source}: window {t0:.3f} to {t1:.3f} s ({ident.method} method)")
    fixed = f"fixed by the length {ident.length_m:g} m" if ident.length_m is not None else "fitted"
    lines.append(f"k, stiffness = {ident.k:.6g} 1/s^2 ({fixed}); equivalent length 3g/2k = {ident.equivalent_length:.4g} m")
    lines += [f"note: {note}" for note in ident.notes]
    for model in ident.models.values():
        lines += ["", model.summary()]
    return "\n".join(lines)


def _html_rows(rows: list[Row]) -> str:
    out = []
    for r in rows:
        err = "fixed" if r.stderr is None else f"{r.stderr:.3g}"
        style = ' style="color:#b00"' if r.flag else ""
        out.append(
            f"<tr><td>{html.escape(r.name)}</td><td>{html.escape(r.symbol)}</td><td>{r.value:.6g}</td>"
            f"<td>{err}</td><td>{html.escape(r.unit)}</td><td{style}>{html.escape(r.flag)}</td></tr>"
        )
    return "".join(out)


_HEAD = "<tr><th>parameter</th><th>symbol</th><th>value</th><th>std. error</th><th>unit</th><th>flag</th></tr>"


def model_html(model) -> str:
    """The HTML table of a `ModelResult` (values, statistics, correlations, notes)."""
    rows = _rows(model.name, model.params, model.stderr, model.reliable)
    stats = statistics_of(model.fit, model.sigma)
    facts = [f"sigma {stats.sigma:.4g} rad", f"{stats.n} samples"]
    if stats.ljung_box is not None:
        facts.append(f"Ljung-Box p {stats.ljung_box[2]:.3g}")
    if stats.bic is not None:
        facts.append(f"AIC {stats.aic:.6g}, BIC {stats.bic:.6g}")
    columns = getattr(model.fit, "columns", None)
    found = correlations(getattr(model.fit, "covariance", None), columns) if columns is not None else []
    parts = [
        f"<p><b>{html.escape(model.name)} model</b>: {html.escape('; '.join(facts))}</p>",
        f"<table>{_HEAD}{_html_rows(rows)}</table>",
    ]
    if found:
        parts.append("<p>correlations above 0.8: " + html.escape(", ".join(f"C({a}, {b}) = {r:+.3f}" for a, b, r in found)) + "</p>")
    if model.notes:
        parts.append("<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in model.notes) + "</ul>")
    return "<div>" + "".join(parts) + "</div>"


def identification_html(ident) -> str:
    """The HTML of an `Identification`: the shared facts, then each model's table."""
    sources = ", ".join(html.escape(str(s)) for s in ident.sources)
    t0, t1 = ident.window
    head = (
        f"<p><b>Identification</b> of {sources}: window {t0:.3f} to {t1:.3f} s, k = {ident.k:.6g} 1/s^2 "
        f"(equivalent length {ident.equivalent_length:.4g} m), {html.escape(ident.method)} method</p>"
    )
    return "<div>" + head + "".join(m._repr_html_() for m in ident.models.values()) + "</div>"


__all__ = ["CORRELATION_SHOWN", "Row", "Statistics", "correlations", "fit_report", "identification_report", "model_report"]
