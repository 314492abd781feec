"""Figures of an identification, as PNG files (`rig.figures`: Agg backend, no display).

Like the paper's Figs. 3-7: the recorded motion with the window marked; the initial-state
fit (the paper's 0.1 s straight line against the fitted initial state); recorded against
simulated angle for each model; and, for each model, the residuals over time with their
autocorrelation (white residuals = nothing left to model). `plot_drive`: the drive-step
fit of eq. (1) with the commanded velocity in its own panel. The ``figure_*`` functions
return the matplotlib figures, the ``plot_*`` ones write them.

Angles are theta, from hanging (the recordings' frame).

Failure modes: `UsageError` when the output directory cannot be written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rig.figures import LABEL, fit_to_data, legend_outside, mark_data, pyplot, save


def _stem(source: str) -> str:
    return Path(source).stem or "record"


def _finish_angle_axes(fig, ax, title: str, *, pad: float, ncol: int, fontsize: float | None = None):
    """Time and theta labels, the title, the legend above the trace; the laid-out figure."""
    ax.set_xlabel(LABEL["t"])
    ax.set_ylabel(LABEL["theta"])
    ax.set_title(title, pad=pad, fontsize=fontsize)
    legend_outside(ax, ncol=ncol)
    fig.tight_layout()
    return fig


def _values_text(model) -> str:
    return ", ".join(f"{n} {v:.4g} {model.units[n]}" for n, v in model.params.items() if n != "stiffness")


def figure_motion(ident):
    """The recorded motion of every recording, with its free-vibration window."""
    plt = pyplot()
    fig, axes = plt.subplots(len(ident.full), 1, figsize=(9, 3.2 * len(ident.full)), squeeze=False)
    for ax, full, (t0, t1) in zip(axes[:, 0], ident.full, ident.windows):
        mark_data(ax.plot(full.t, full.theta, lw=0.6, color="0.3", label="recorded θ")[0])
        ax.axvspan(t0, t1, color="tab:green", alpha=0.12, label="free-vibration window (fitted)")
        ax.set_xlabel(LABEL["t"])
        ax.set_ylabel(LABEL["theta"])
        ax.set_title(f"Recorded motion: {Path(full.source).name}", pad=22)
        legend_outside(ax)
    fig.tight_layout()
    return fig


def figure_initial(ident):
    """The first 0.3 s of the window: the paper's 0.1 s line against the fitted start."""
    from rig.identify.paper import INITIAL_FIT_S, initial_state_linear_fit

    plt = pyplot()
    cut = ident.data[0]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    first = cut.t - cut.t[0] <= 3 * INITIAL_FIT_S
    mark_data(ax.plot(cut.t[first], cut.theta[first], ".", ms=3, color="0.3", label="recorded θ")[0])
    a0, w0 = initial_state_linear_fit(cut.t, cut.theta)
    line = cut.t[first] - cut.t[0] <= INITIAL_FIT_S
    ax.plot(cut.t[first][line], a0 + w0 * (cut.t[first][line] - cut.t[0]), color="tab:orange",
            label=f"paper: 0.1 s line, ω0 = {w0:.4g} rad/s")
    best = ident.best_model()
    simulated = getattr(best.fit, "simulated", None)
    if simulated is not None:
        ax.plot(cut.t[first], simulated[: int(first.sum())], color="tab:blue",
                label=f"fitted ({best.name}): ω0 = {best.initial_state[1]:.4g} rad/s")
    return _finish_angle_axes(fig, ax, "Initial state", pad=36, ncol=2)


def figure_model(name: str, model, cut):
    """Recorded against simulated angle of one model."""
    plt = pyplot()
    fit = model.fit
    t = getattr(fit, "t", cut.t)
    measured = getattr(fit, "measured", cut.theta)
    fig, ax = plt.subplots(figsize=(9, 4.2))
    # Two colours and widths that stay apart where the curves lie on each other.
    mark_data(ax.plot(t, measured, lw=2.2, color="0.7", label="recorded θ")[0])
    ax.plot(t, fit.simulated, lw=0.7, color="tab:blue", label=f"simulated, {name} model")
    title = f"{name} model: {_values_text(model)}; k {model.k:.4g} 1/s^2; σ {model.sigma:.3g} rad"
    return _finish_angle_axes(fig, ax, title, pad=22, ncol=2, fontsize=10)


def figure_residuals(name: str, model, cut):
    """One model's residuals over time and their autocorrelation."""
    plt = pyplot()
    fit = model.fit
    t = getattr(fit, "t", cut.t)
    residuals = getattr(fit, "measured", cut.theta) - fit.simulated
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [3, 1]})
    mark_data(ax1.plot(t, residuals, lw=0.5, color="tab:purple", label="recorded - simulated")[0])
    ax1.grid(alpha=0.3)
    ax1.set_xlabel(LABEL["t"])
    ax1.set_ylabel(LABEL["residual"])
    ax1.set_title(f"{name} model residuals (σ = {model.sigma:.3g} rad)")
    r = residuals - residuals.mean()
    lags = min(200, r.shape[0] // 4)
    denominator = float(r @ r) or 1.0
    acf = np.array([float(r[: r.shape[0] - k] @ r[k:]) / denominator for k in range(lags)])
    mark_data(ax2.plot(np.arange(lags), acf, color="tab:purple", label="autocorrelation")[0])
    bound = 2 / np.sqrt(r.shape[0])
    ax2.axhline(bound, color="0.5", ls="--", lw=0.5, label="±2/√n: white noise")
    ax2.axhline(-bound, color="0.5", ls="--", lw=0.5)
    ax2.set_xlabel("lag, samples")
    ax2.set_ylabel("r, autocorrelation")
    p = "" if model.ljung_box_p is None else f"Ljung-Box p = {model.ljung_box_p:.2g}"
    ax2.set_title(p, fontsize=9)
    ax2.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def plot_identification(ident, directory: str | Path, stem: str | None = None) -> list[Path]:
    """Write the figures of ``ident`` (an `Identification`) into ``directory``."""
    directory = Path(directory)
    stem = stem or ("joint" if len(ident.sources) > 1 else _stem(ident.sources[0]))
    cut = ident.data[0]
    written = [
        save(figure_motion(ident), directory / f"{stem}_motion.png"),
        save(figure_initial(ident), directory / f"{stem}_initial.png"),
    ]
    for name, model in ident.models.items():
        written.append(save(figure_model(name, model, cut), directory / f"{stem}_{name}.png"))
        written.append(save(figure_residuals(name, model, cut), directory / f"{stem}_{name}_residuals.png"))
    return written


def figure_drive(drive):
    """Recorded and simulated cart position of a drive fit, the command below."""
    plt = pyplot()
    fig, (ax, command) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    mark_data(ax.plot(drive.t, drive.x, lw=1.6, color="0.6", label="recorded x")[0])
    ax.plot(drive.t, drive.simulated, lw=0.8, color="tab:red", label=f"drive model x'' = a (u - x'), a = {drive.a:.4g} 1/s")
    ax.set_ylabel(LABEL["x"])
    fit_to_data(ax, np.concatenate([drive.x, drive.simulated]))
    legend_outside(ax, ncol=2)
    ax.set_title(f"Drive constant (position rms error {drive.sigma_m:.3g} m)", pad=22)
    mark_data(command.step(drive.t, drive.u, where="post", lw=0.8, color="tab:blue", label="commanded u")[0])
    command.set_ylabel(LABEL["u"])
    command.set_xlabel(LABEL["t"])
    command.legend(fontsize=8, loc="upper right")
    for a in (ax, command):
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_drive(drive, directory: str | Path) -> Path:
    """Write ``directory/STEM_drive.png`` (`figure_drive`)."""
    return save(figure_drive(drive), Path(directory) / f"{_stem(drive.source)}_drive.png")
