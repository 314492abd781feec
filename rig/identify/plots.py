"""Figures of an identification, as PNG files (matplotlib, Agg backend, no display).

Like the paper's Figs. 3-7: the recorded motion with the window marked; the initial-state
fit (the paper's 0.1 s straight line against the fitted initial state); recorded against
simulated angle for each model; and, for each model, the residuals over time with their
autocorrelation (white residuals = nothing left to model).

Failure modes: `UsageError` when the output directory cannot be written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rig.errors import UsageError


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise UsageError(f"--plots: cannot write {path}: {exc.strerror or exc}") from None
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path


def _stem(source: str) -> str:
    return Path(source).stem or "record"


def plot_identification(ident, directory: str | Path) -> list[Path]:
    """Write the figures of ``ident`` (an `Identification`) into ``directory``."""
    from rig.identify.paper import INITIAL_FIT_S, initial_state_linear_fit

    plt = _pyplot()
    directory = Path(directory)
    stem = "joint" if len(ident.sources) > 1 else _stem(ident.sources[0])
    written = []

    fig, axes = plt.subplots(len(ident.full), 1, figsize=(9, 3 * len(ident.full)), squeeze=False)
    for ax, full, (t0, t1) in zip(axes[:, 0], ident.full, ident.windows):
        ax.plot(full.t, full.alpha, lw=0.6, color="0.3", label="recorded")
        ax.axvspan(t0, t1, color="tab:green", alpha=0.12, label="free-vibration window")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("alpha (rad)")
        ax.set_title(f"Recorded motion: {Path(full.source).name}")
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    written.append(_save(fig, directory / f"{stem}_motion.png"))

    cut = ident.data[0]
    fig, ax = plt.subplots(figsize=(7, 4))
    first = cut.t - cut.t[0] <= 3 * INITIAL_FIT_S
    ax.plot(cut.t[first], cut.alpha[first], ".", ms=3, color="0.3", label="recorded")
    a0, w0 = initial_state_linear_fit(cut.t, cut.alpha)
    line = cut.t[first] - cut.t[0] <= INITIAL_FIT_S
    ax.plot(cut.t[first][line], a0 + w0 * (cut.t[first][line] - cut.t[0]), color="tab:orange",
            label=f"paper: 0.1 s line, omega0 = {w0:.4g} rad/s")
    best = ident.best_model()
    fit = best.fit
    simulated = getattr(fit, "simulated", None)
    if simulated is not None:
        ax.plot(cut.t[first], simulated[: int(first.sum())], color="tab:blue",
                label=f"fitted ({best.name}): omega0 = {best.initial_state[1]:.4g} rad/s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("alpha (rad)")
    ax.set_title("Initial state")
    ax.legend(fontsize=8)
    fig.tight_layout()
    written.append(_save(fig, directory / f"{stem}_initial.png"))

    for name, model in ident.models.items():
        fit = model.fit
        t = getattr(fit, "t", cut.t)
        measured = getattr(fit, "measured", cut.alpha)
        simulated = fit.simulated
        residuals = measured - simulated
        params = ", ".join(f"{k} = {v:.4g}" for k, v in model.params.items())
        fig, ax = plt.subplots(figsize=(9, 4))
        # Two colours and widths that stay apart where the curves lie on each other.
        ax.plot(t, measured, lw=2.2, color="0.7", label="recorded")
        ax.plot(t, simulated, lw=0.7, color="tab:blue", label="simulated")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("alpha (rad)")
        ax.set_title(f"{name} model: {params}, k = {model.k:.4g} 1/s^2, sigma = {model.sigma:.3g} rad")
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        written.append(_save(fig, directory / f"{stem}_{name}.png"))

        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.5), gridspec_kw={"width_ratios": [3, 1]})
        ax1.plot(t, residuals, lw=0.5, color="tab:purple")
        ax1.axhline(0.0, color="0.5", lw=0.5)
        ax1.set_xlabel("t (s)")
        ax1.set_ylabel("recorded - simulated (rad)")
        ax1.set_title(f"{name} model residuals (sigma = {model.sigma:.3g} rad)")
        r = residuals - residuals.mean()
        lags = min(200, r.shape[0] // 4)
        denominator = float(r @ r) or 1.0
        acf = [float(r[: r.shape[0] - k] @ r[k:]) / denominator for k in range(lags)]
        ax2.plot(np.arange(lags), acf, color="tab:purple")
        ax2.axhline(2 / np.sqrt(r.shape[0]), color="0.5", ls="--", lw=0.5)
        ax2.axhline(-2 / np.sqrt(r.shape[0]), color="0.5", ls="--", lw=0.5)
        ax2.set_xlabel("lag (samples)")
        p = "" if model.ljung_box_p is None else f", Ljung-Box p = {model.ljung_box_p:.2g}"
        ax2.set_title(f"autocorrelation{p}", fontsize=9)
        fig.tight_layout()
        written.append(_save(fig, directory / f"{stem}_{name}_residuals.png"))
    return written


def plot_drive(drive, directory: str | Path) -> Path:
    """Recorded and simulated cart position of a drive fit, with the command."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(drive.t, drive.x, lw=0.8, color="0.3", label="recorded x")
    ax.plot(drive.t, drive.simulated, lw=0.8, color="tab:red", label=f"eq. (1), a = {drive.a:.4g} 1/s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("x (m)")
    twin = ax.twinx()
    twin.step(drive.t, drive.u, where="post", lw=0.6, color="tab:blue", alpha=0.6)
    twin.set_ylabel("u (m/s)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"Drive constant (position rms error {drive.sigma_m:.3g} m)")
    fig.tight_layout()
    return _save(fig, Path(directory) / f"{_stem(drive.source)}_drive.png")
