"""Figures of a balance or swing-up run from its tick log (`rig.figures`: Agg, PNG).

`figure_run(log_path, ...)` reads the run's MCAP log (`rig.control.ticklog`) and draws,
over the time since the start: for a swing-up the angle alpha from upright over the
whole run (+-pi is hanging); the angle while the controller is engaged, scaled to it,
with the angle limit; the cart position with the safe span; the command sent, with the
velocity clip; for a swing-up the energy as a fraction of the upright's with the cap;
and the phase (waiting, swinging, catching, balancing, letting down). Catches, injected
faults and the stop are vertical lines named in the legend. `plot_run` writes it as
``balance.png``.

Failure modes: `UsageError` naming the directory or file when it cannot be written;
`rig.logio`'s `DataError` for a log that is not a complete balance log.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rig.control.swingup import PHASES
from rig.control.ticklog import TICK_TOPIC
from rig.errors import UsageError
from rig.figures import LABEL, fit_to_data, mark_data, pyplot, save

EVENT_STYLE = {"catch": ("tab:green", "-"), "fault": ("tab:orange", "--"), "stop": ("tab:red", "-.")}
"""Colour and line style of each event drawn."""


def _event_label(event, at: float) -> str:
    if event.name == "fault":
        return f"fault injected: {event.detail.get('fault', 'fault')} at {at:.2f} s"
    if event.name == "stop":
        return f"stop: {event.detail.get('reason', 'stop')} at {at:.2f} s"
    return f"catch at {at:.2f} s"


def _limits(ax, data, low: float, high: float, text: str) -> None:
    """Limit lines at ``low`` and ``high``; the axes stay the data's (a reader wants the
    data), and the legend says when a limit lies beyond them."""
    values = np.asarray(data, dtype=float)
    values = values[np.isfinite(values)]
    fit_to_data(ax, values, margin=0.12)
    bottom, top = ax.get_ylim()
    beyond = "" if bottom <= low and high <= top else " (beyond the axis)" if (low < bottom and high > top) else ""
    ax.axhline(low, color="tab:red", ls="--", lw=0.8, label=text + beyond)
    ax.axhline(high, color="tab:red", ls="--", lw=0.8)
    ax.set_ylim(bottom, top)


def figure_run(
    log_path: str | Path,
    *,
    upright_energy_rad2_s2: float,
    span_m: tuple[float, float] | None = None,
    energy_cap_fraction: float | None = None,
    angle_limit_rad: float | None = None,
    velocity_limit_m_s: float | None = None,
    title: str = "",
):
    """The run's figure (see the module docstring)."""
    from rig.logio import read_channel, read_events

    plt = pyplot()
    channel = read_channel(log_path, TICK_TOPIC)
    ticks = channel.values
    events = read_events(log_path)
    t = ticks["actual_wake_s"]
    # log times are the run's start (Unix ns) plus the loop clock's elapsed time
    start_ns = int(channel.log_time_ns[0]) - int(round(float(t[0]) * 1e9)) if len(t) else 0
    alpha = ticks["alpha_rad"]
    engaged = ticks["engaged"] > 0.5
    swing = bool(np.any(ticks["phase"] == PHASES.index("swinging"))) if len(t) else False

    panels = (["whole"] if swing else []) + ["held", "x", "u"] + (["energy"] if swing else []) + ["phase"]
    heights = {"whole": 1.0, "held": 1.3, "x": 1.0, "u": 1.0, "energy": 0.8, "phase": 0.7}
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 1.9 * len(panels) + 1.2), sharex=True,
                             gridspec_kw={"height_ratios": [heights[p] for p in panels]})
    ax = dict(zip(panels, axes))

    if swing:
        wrapped = alpha.copy()
        wrapped[1:][np.abs(np.diff(alpha)) > np.pi] = np.nan  # no line across the wrap at hanging
        mark_data(ax["whole"].plot(t, wrapped, lw=0.8, color="C0", label="α, whole run (±π hanging)")[0])
        ax["whole"].set_yticks([-np.pi, -np.pi / 2, 0, np.pi / 2, np.pi], ["-π", "-π/2", "0", "π/2", "π"])
        ax["whole"].set_ylabel("α, from upright (rad)")
        ax["whole"].legend(fontsize=8, loc="upper right")

    held = np.where(engaged, alpha, np.nan)
    mark_data(ax["held"].plot(t, held, lw=0.8, color="C0", label="α while the controller is engaged")[0])
    if angle_limit_rad is not None:
        _limits(ax["held"], held, -angle_limit_rad, angle_limit_rad, f"angle limit ±{angle_limit_rad:g} rad")
    else:
        fit_to_data(ax["held"], held, margin=0.12)
    ax["held"].set_ylabel(LABEL["alpha"])

    mark_data(ax["x"].plot(t, ticks["x_m"], lw=0.8, color="C1", label="cart position x")[0])
    if span_m is not None:
        _limits(ax["x"], ticks["x_m"], span_m[0], span_m[1], f"safe span {span_m[0]:+.2f} to {span_m[1]:+.2f} m")
    ax["x"].set_ylabel(LABEL["x"])

    mark_data(ax["u"].plot(t, ticks["u_sent_m_s"], lw=0.6, color="C2", label="u sent (after the clip)")[0])
    if velocity_limit_m_s is not None:
        _limits(ax["u"], ticks["u_sent_m_s"], -velocity_limit_m_s, velocity_limit_m_s, f"velocity clip ±{velocity_limit_m_s:g} m/s")
    ax["u"].set_ylabel(LABEL["u"].replace("commanded cart velocity", "command"))

    if swing:
        energy = ticks["energy_rad2_s2"] / upright_energy_rad2_s2
        mark_data(ax["energy"].plot(t, energy, lw=0.8, color="C4", label="energy")[0])
        ax["energy"].axhline(1.0, color="0.5", ls="--", lw=0.8, label="upright's")
        if energy_cap_fraction is not None:
            ax["energy"].axhline(energy_cap_fraction, color="tab:red", ls="--", lw=0.8, label=f"cap {energy_cap_fraction:g}")
        ax["energy"].set_ylabel(LABEL["energy"])

    ax["phase"].step(t, ticks["phase"], where="post", lw=1.0, color="0.2")
    ax["phase"].set_yticks(range(len(PHASES)), [name.replace("_", " ") for name in PHASES], fontsize=8)
    ax["phase"].set_ylim(-0.5, len(PHASES) - 0.5)
    ax["phase"].set_xlabel("t, time since the start (s)")

    for event in events:
        style = EVENT_STYLE.get(event.name)
        if style is None:
            continue
        at = (event.log_time_ns - start_ns) * 1e-9
        for a in axes:
            a.axvline(at, color=style[0], ls=style[1], lw=0.9, alpha=0.8, label=_event_label(event, at) if a is axes[0] else None)
    for name, a in ax.items():
        a.grid(True, alpha=0.3)
        if name not in ("phase",):
            a.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig


def plot_run(log_path: str | Path, out_dir: str | Path, **options) -> list[Path]:
    """Write ``out_dir/balance.png`` (`figure_run`, whose options it takes); the files written."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--plots {out}: cannot create the directory: {exc.strerror or exc}") from None
    return [save(figure_run(log_path, **options), out / "balance.png", dpi=100)]
