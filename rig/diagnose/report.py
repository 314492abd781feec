"""The diagnosis written out: a Markdown report with PNG figures, and the results file.

`write_report(diagnosis, directory)` writes ``directory/report.md`` and its figures
(matplotlib's Agg backend, no display needed):

- ``sigma.png``: sigma after each step, with the noise floor;
- ``envelope.png``: the record's half-cycle amplitudes against the start model's and the
  final model's, with the decrement laws fitted to the record;
- ``fit_start.png`` and ``fit_step_N.png``: recorded against simulated angle and the
  residuals, before and after each step;
- ``torque.png``: the start model's unexplained torque against the velocity (where in
  state space the disagreement lies).

`results_for(diagnosis)` is the augmented model as `rig.results.IdentifiedParameters`,
which `rig.results.write_results` writes for `--out` and every other command reads.

Failure modes: `UsageError` naming the directory when it cannot be created or written.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rig.diagnose.where import envelope
from rig.diagnose.workflow import Diagnosis
from rig.errors import UsageError
from rig.figures import LABEL, fit_to_data, legend_outside, mark_data, pyplot, save
from rig.identify.fit import UNITS, FitResult
from rig.results import IdentifiedParameters, plant_config, standard_errors_for_file


def results_for(diagnosis: Diagnosis) -> IdentifiedParameters:
    """The final (augmented) model as a results file's contents."""
    fit = diagnosis.final_fit
    stiffness_fixed = "stiffness" not in fit.terms
    plant = plant_config(fit.params, length_m=diagnosis.length_m if stiffness_fixed else None)
    name = "+".join([diagnosis.start_model, *diagnosis.effects])
    window = None
    if diagnosis.window is not None:
        window = [diagnosis.window.start_s, diagnosis.window.end_s]
    summary = {
        "window": window,
        "start_model": diagnosis.start_model,
        "effects": diagnosis.effects,
        "terms": list(fit.terms),
        "params": dict(fit.values),
        "stderr": standard_errors_for_file(fit.stderr),
        "sigma": fit.sigma,
        "sigma_start": diagnosis.start_fit.sigma,
        "noise_floor": diagnosis.noise_floor,
        "stop_reason": diagnosis.stop_reason,
        "initial_conditions": {"theta0": fit.initial_states[0][0], "omega0": fit.initial_states[0][1]},
    }
    return IdentifiedParameters(plant=plant, model=name, sources=[diagnosis.source], fits={"diagnose": summary})


LAW_NAMES = {
    "linear": "straight-line (Coulomb-like)",
    "exponential": "exponential (viscous-like)",
    "inverse": "1/A-linear (drag-like)",
}
"""The decrement laws as a reader meets them: the shape, and which friction makes it."""


def figure_fit(before: FitResult, after: FitResult | None, title: str):
    """Recorded against simulated angle and the residuals, before (and after) a step."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.4), sharex=True)
    mark_data(axes[0].plot(before.t, before.measured, color="0.6", lw=1.5, label="recorded θ")[0])
    axes[0].plot(before.t, before.simulated, color="C0", lw=0.8, label=f"before ({_terms(before)})")
    mark_data(axes[1].plot(before.t, before.residuals, color="C0", lw=0.6, label=f"before: σ {before.sigma:.3g} rad")[0])
    if after is not None:
        axes[0].plot(after.t, after.simulated, color="C3", lw=0.8, ls="--", label=f"after ({_terms(after)})")
        mark_data(axes[1].plot(after.t, after.residuals, color="C3", lw=0.6, label=f"after: σ {after.sigma:.3g} rad")[0])
    axes[0].set_ylabel(LABEL["theta"])
    axes[1].set_ylabel(LABEL["residual"])
    axes[1].set_xlabel(LABEL["t"])
    for ax in axes:
        legend_outside(ax)
        ax.grid(alpha=0.3)
    axes[0].set_title(title, pad=24)
    fig.tight_layout()
    return fig


def _terms(fit: FitResult) -> str:
    return ", ".join(fit.terms)


def law_label(law: str, r2: float) -> str:
    """The legend entry of a decrement law fitted to the record: its R^2, or that it does
    not fit (R^2 below 0: worse than a constant, or a curve that leaves the data)."""
    fit = f"R^2 {r2:.3f}" if math.isfinite(r2) and r2 >= 0 else "does not fit: R^2 below 0"
    return f"{law} law fitted to the record ({fit})"


def figure_envelope(d: Diagnosis):
    """The record's half-cycle amplitudes, the decrement laws fitted to them, and the
    start and final models' envelopes; the y axis is the record's (a law that leaves the
    data is cut, not followed)."""
    plt = pyplot()
    noise = d.noise_floor
    start, final = d.start_fit, d.final_fit
    rec = envelope(start.t, start.measured, noise)
    fig, ax = plt.subplots(figsize=(9, 5.4))
    if rec.times.size:
        mark_data(ax.plot(rec.times, rec.amplitudes, "o", color="0.3", ms=4, label="record: half-cycle amplitude")[0])
        for (law, curve), style in zip(rec.law_curves.items(), (":", "-.", (0, (1, 3)))):
            ax.plot(rec.times, np.where(np.isfinite(curve), curve, np.nan), lw=1.0, ls=style, color="0.45",
                    label=law_label(LAW_NAMES.get(law, law), rec.laws[law]))
    effects = ", ".join(d.effects) or "nothing added"
    for fit, colour, text in ((start, "C0", f"{d.start_model} friction, the start"), (final, "C3", f"final: + {effects}")):
        env = envelope(fit.t, fit.simulated, noise)
        if env.times.size:
            ax.plot(env.times, env.amplitudes, "-", color=colour, lw=1.2, label=f"model ({text})")
    if rec.times.size:
        fit_to_data(ax, rec.amplitudes)
    ax.set_xlabel(LABEL["t"])
    ax.set_ylabel(LABEL["amplitude"])
    slope = f", log-log decrement slope {rec.log_slope:.2f}" if rec.log_slope is not None else ""
    best = f"a {LAW_NAMES.get(rec.best_law, rec.best_law)} decay{slope}" if rec.best_law else "too few cycles to fit a decrement law"
    ax.set_title(f"Decay envelope: {best}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def figure_sigma(d: Diagnosis):
    """sigma after each step, on a linear axis from zero, with the noise floor."""
    plt = pyplot()
    labels = [f"start\n({d.start_model})"] + [f"+ {s.effect}" for s in d.steps]
    sigmas = [d.start_fit.sigma] + [s.fit_after.sigma for s in d.steps]
    fig, ax = plt.subplots(figsize=(max(4.5, 1.7 * len(labels)), 4.2))
    bars = mark_data(ax.bar(range(len(sigmas)), sigmas, color="C0", label="σ after the step"))
    for rect, value in zip(bars, sigmas):
        ax.annotate(f"{value:.3g}", (rect.get_x() + rect.get_width() / 2, value), ha="center", va="bottom", fontsize=8,
                    xytext=(0, 2), textcoords="offset points")
    ax.axhline(d.noise_floor, color="C3", ls="--", label=f"noise floor {d.noise_floor:.3g} rad")
    ax.set_xticks(range(len(sigmas)), labels)
    ax.set_ylim(0, 1.15 * max(max(sigmas), d.noise_floor))
    ax.set_ylabel(LABEL["sigma"])
    legend_outside(ax, ncol=2)
    ax.set_title("The gap shrinking, step by step", pad=22)
    fig.tight_layout()
    return fig


TORQUE_BINS = 40
"""Speed bins of the unexplained torque's binned mean."""


def binned_mean(x: np.ndarray, y: np.ndarray, bins: int = TORQUE_BINS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bin centres, mean of y, standard error of that mean) over equal-width bins of x;
    bins with fewer than 5 points are left out."""
    if x.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    edges = np.linspace(float(x.min()), float(x.max()), bins + 1)
    index = np.clip(np.digitize(x, edges) - 1, 0, bins - 1)
    count = np.bincount(index, minlength=bins)
    total = np.bincount(index, weights=y, minlength=bins)
    squares = np.bincount(index, weights=y * y, minlength=bins)
    keep = count >= 5
    mean = total[keep] / count[keep]
    spread = np.sqrt(np.maximum(squares[keep] / count[keep] - mean**2, 0.0))
    centres = 0.5 * (edges[:-1] + edges[1:])[keep]
    return centres, mean, spread / np.sqrt(count[keep])


def figure_torque(d: Diagnosis):
    """The start model's unexplained torque against w: the cloud faint, its binned mean
    (what a Coulomb step or a drag curve shows in) setting the axes."""
    from rig.identify.fit import smoothed_derivatives

    plt = pyplot()
    where = d.steps[0].where if d.steps else d.final_where
    fit = d.start_fit
    speeds = []
    for s in fit.segment_slices:
        _th, omega, _a = smoothed_derivatives(fit.t[s], fit.measured[s])
        edge = max(3, omega.shape[0] // 50)
        speeds.append(omega[edge : omega.shape[0] - edge])
    omega = np.concatenate(speeds) if speeds else np.zeros(0)
    n = min(omega.shape[0], where.torque.shape[0])
    omega, torque = omega[:n], where.torque[:n]
    fig, ax = plt.subplots(figsize=(8, 5.2))
    step = max(1, n // 5000)
    ax.plot(omega[::step], torque[::step], ".", ms=1.5, alpha=0.15, color="0.5", label="each sample")
    centres, mean, err = binned_mean(omega, torque)
    if centres.size:
        mark_data(ax.errorbar(centres, mean, yerr=err, fmt="o-", color="C3", ms=3, lw=1, capsize=2,
                              label=f"mean over {TORQUE_BINS} speed bins (± its standard error)").lines[0])
        fit_to_data(ax, np.concatenate([mean - err, mean + err]), margin=0.15, include=[0.0])
    ax.axhline(0.0, color="0.3", lw=0.6, label="nothing unexplained")
    ax.set_xlabel(LABEL["omega"])
    ax.set_ylabel(LABEL["unexplained"])
    ax.set_title(f"What the start model ({d.start_model}) leaves unexplained, against ω", pad=36)
    ax.grid(alpha=0.3)
    legend_outside(ax, ncol=2)
    fig.tight_layout()
    return fig


def _value_table(fit: FitResult) -> list[str]:
    """The fitted terms as a Markdown table: symbol, name, value, standard error, unit, and
    a flag for an unreliable error or a physically impossible value."""
    from rig.parameters import BY_NAME

    lines = ["| symbol | parameter | value | std. error | unit | flag |", "|---|---|---|---|---|---|"]
    for term in fit.terms:
        record = BY_NAME[term]
        flag = record.impossible(fit.values[term]) or ("" if fit.reliable.get(term, True) else "standard error unreliable")
        lines.append(
            f"| {record.symbol} | {term} | {fit.values[term]:.6g} | {fit.stderr[term]:.3g} | {UNITS[term]} | {flag} |"
        )
    return lines


def write_report(d: Diagnosis, directory: str | Path) -> Path:
    """Write ``report.md`` and its PNGs into ``directory``; returns the report's path."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--report {directory}: cannot create the directory: {exc.strerror or exc}") from None
    try:
        save(figure_sigma(d), directory / "sigma.png", "--report")
        save(figure_envelope(d), directory / "envelope.png", "--report")
        save(figure_torque(d), directory / "torque.png", "--report")
        if d.steps:
            for i, s in enumerate(d.steps, start=1):
                save(figure_fit(s.fit_before, s.fit_after, f"Step {i}: + {s.effect}"), directory / f"fit_step_{i}.png", "--report")
        else:
            save(figure_fit(d.start_fit, None, f"Start model ({d.start_model})"), directory / "fit_start.png", "--report")
    except OSError as exc:
        raise UsageError(f"--report {directory}: cannot write the figures: {exc.strerror or exc}") from None
    lines = [
        f"# Diagnosis of {d.source}",
        "",
        f"Start model: **{d.start_model}**"
        + (f", stiffness fixed by length {d.length_m:g} m" if d.length_m is not None else ", stiffness fitted")
        + ".",
    ]
    if d.window is not None:
        lines.append(
            f"Free vibration used: {d.window.start_s:.3f} s to {d.window.end_s:.3f} s "
            f"({d.window.start_reason}; end: {d.window.end_reason})."
        )
    lines += [f"Note: {note}." for note in d.notes]
    lines += [
        f"Noise floor (white part of the residual): {d.noise_floor:.3g} rad.",
        "",
        f"Effects named: **{', '.join(d.effects) if d.effects else 'none'}**. "
        f"Sigma {d.start_fit.sigma:.3g} rad -> {d.final_fit.sigma:.3g} rad. Stopped because {d.stop_reason}. "
        f"The diagnosis took {d.elapsed_s:.1f} s.",
        "",
        "![sigma per step](sigma.png)",
        "",
        "## Start model",
        "",
        *_value_table(d.start_fit),
        "",
    ]
    if not d.steps:
        lines += [d.final_where.text(), "", "![start fit](fit_start.png)", ""]
    for i, s in enumerate(d.steps, start=1):
        step = s.to_json()
        lines += [
            f"## Step {i}: {s.effect}",
            "",
            f"**Where.** {step['where']}",
            "",
            f"**Named:** {s.chosen.candidate.meaning} (what it looks like: {s.chosen.candidate.signature}). "
            f"dBIC {s.chosen.delta_bic:.4g} on {s.chosen.n_effective:.4g} effective samples; "
            f"sigma {s.fit_before.sigma:.3g} -> {s.fit_after.sigma:.3g} rad; Ljung-Box p "
            f"{s.fit_before.ljung_box_p:.3g} -> {s.fit_after.ljung_box_p:.3g}.",
            "",
            "| candidate | sigma, rad | dBIC | verdict |",
            "|---|---|---|---|",
        ]
        for c in s.ranking:
            sigma = f"{c.fit.sigma:.4g}" if c.fit is not None else "-"
            lines.append(f"| {c.candidate.name} | {sigma} | {c.delta_bic:.4g} | {c.reason} |")
        lines += ["", *_value_table(s.fit_after), "", f"![step {i}](fit_step_{i}.png)", ""]
    lines += [
        "## The final model's fit report",
        "",
        "```",
        d.final_fit.summary("final model: " + " + ".join([d.start_model, *d.effects])),
        "```",
        "",
        "## Where the final model still disagrees",
        "",
        d.final_where.text(),
        "",
        "![envelope](envelope.png)",
        "",
        "![unexplained torque](torque.png)",
        "",
    ]
    path = directory / "report.md"
    try:
        path.write_text("\n".join(lines), encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"--report {directory}: cannot write report.md: {exc.strerror or exc}") from None
    return path
