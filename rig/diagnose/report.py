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
from rig.identify.fit import UNITS, FitResult
from rig.results import IdentifiedParameters, plant_config, standard_errors_for_file


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
        "initial_conditions": {"alpha0": fit.initial_states[0][0], "omega0": fit.initial_states[0][1]},
    }
    return IdentifiedParameters(plant=plant, model=name, sources=[diagnosis.source], fits={"diagnose": summary})


def _fit_figure(plt, path: Path, before: FitResult, after: FitResult | None, title: str) -> None:
    rows = 2
    fig, axes = plt.subplots(rows, 1, figsize=(10, 6), sharex=True)
    axes[0].plot(before.t, before.measured, color="0.6", lw=1.5, label="recorded")
    axes[0].plot(before.t, before.simulated, color="C0", lw=0.8, label=f"before ({_terms(before)})")
    axes[1].plot(before.t, before.residuals, color="C0", lw=0.6, label=f"before: sigma {before.sigma:.3g} rad")
    if after is not None:
        axes[0].plot(after.t, after.simulated, color="C3", lw=0.8, ls="--", label=f"after ({_terms(after)})")
        axes[1].plot(after.t, after.residuals, color="C3", lw=0.6, label=f"after: sigma {after.sigma:.3g} rad")
    axes[0].set_ylabel("angle, rad")
    axes[1].set_ylabel("residual, rad")
    axes[1].set_xlabel("time, s")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _terms(fit: FitResult) -> str:
    return ", ".join(fit.terms)


def law_label(law: str, r2: float) -> str:
    """The legend entry of a decrement law fitted to the record: its R^2, or that it does
    not fit (R^2 below 0: worse than a constant, or a curve that leaves the data)."""
    fit = f"R^2 {r2:.3f}" if math.isfinite(r2) and r2 >= 0 else "does not fit: R^2 below 0"
    return f"{law} law fitted to the record ({fit})"


def _envelope_figure(plt, path: Path, d: Diagnosis) -> None:
    noise = d.noise_floor
    start, final = d.start_fit, d.final_fit
    rec = envelope(start.t, start.measured, noise)
    fig, ax = plt.subplots(figsize=(9, 5))
    if rec.times.size:
        ax.plot(rec.times, rec.amplitudes, "o", color="0.3", ms=4, label="record (half-cycle amplitude)")
        for law, curve in rec.law_curves.items():
            ax.plot(rec.times, np.where(np.isfinite(curve), curve, np.nan), lw=0.8, ls=":", label=law_label(law, rec.laws[law]))
    for fit, colour, label in ((start, "C0", f"start model ({d.start_model})"), (final, "C3", "final model")):
        env = envelope(fit.t, fit.simulated, noise)
        if env.times.size:
            ax.plot(env.times, env.amplitudes, "-", color=colour, lw=1.2, label=label)
    ax.set_xlabel("time, s")
    ax.set_ylabel("amplitude, rad")
    slope = f", log-log decrement slope {rec.log_slope:.2f}" if rec.log_slope is not None else ""
    best = f"record best fitted by the {rec.best_law} law{slope}" if rec.best_law else "too few cycles to fit a decrement law"
    ax.set_title(f"Decay envelope: {best}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _sigma_figure(plt, path: Path, d: Diagnosis) -> None:
    labels = [f"start\n({d.start_model})"] + [f"+ {s.effect}" for s in d.steps]
    sigmas = [d.start_fit.sigma] + [s.fit_after.sigma for s in d.steps]
    fig, ax = plt.subplots(figsize=(max(4, 1.6 * len(labels)), 4))
    ax.bar(range(len(sigmas)), sigmas, color="C0")
    ax.axhline(d.noise_floor, color="C3", ls="--", label=f"noise floor {d.noise_floor:.3g} rad")
    ax.set_xticks(range(len(sigmas)), labels)
    ax.set_yscale("log")
    ax.set_ylabel("sigma (eq. 4), rad")
    ax.legend(fontsize=8)
    ax.set_title("The gap shrinking, step by step")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _torque_figure(plt, path: Path, d: Diagnosis) -> None:
    where = d.steps[0].where if d.steps else d.final_where
    fig, ax = plt.subplots(figsize=(8, 5))
    from rig.identify.fit import smoothed_derivatives

    fit = d.start_fit
    speeds = []
    for s in fit.segment_slices:
        _th, omega, _a = smoothed_derivatives(fit.t[s], fit.measured[s])
        edge = max(3, omega.shape[0] // 50)
        speeds.append(omega[edge : omega.shape[0] - edge])
    omega = np.concatenate(speeds) if speeds else np.zeros(0)
    n = min(omega.shape[0], where.torque.shape[0])
    step = max(1, n // 5000)
    ax.plot(omega[:n:step], where.torque[:n:step], ".", ms=2, alpha=0.5)
    ax.set_xlabel("angular velocity w, rad/s")
    ax.set_ylabel("unexplained angular acceleration, rad/s^2")
    ax.set_title(f"Start model ({d.start_model}): what it leaves unexplained, against w")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _value_table(fit: FitResult) -> list[str]:
    lines = ["| term | value | std. error | unit |", "|---|---|---|---|"]
    for term in fit.terms:
        flag = "" if fit.reliable.get(term, True) else " (unreliable)"
        lines.append(f"| {term} | {fit.values[term]:.6g} | {fit.stderr[term]:.3g}{flag} | {UNITS[term]} |")
    return lines


def write_report(d: Diagnosis, directory: str | Path) -> Path:
    """Write ``report.md`` and its PNGs into ``directory``; returns the report's path."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--report {directory}: cannot create the directory: {exc.strerror or exc}") from None
    plt = _pyplot()
    try:
        _sigma_figure(plt, directory / "sigma.png", d)
        _envelope_figure(plt, directory / "envelope.png", d)
        _torque_figure(plt, directory / "torque.png", d)
        if d.steps:
            for i, s in enumerate(d.steps, start=1):
                _fit_figure(plt, directory / f"fit_step_{i}.png", s.fit_before, s.fit_after, f"Step {i}: + {s.effect}")
        else:
            _fit_figure(plt, directory / "fit_start.png", d.start_fit, None, f"Start model ({d.start_model})")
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
