"""Figures of a balance or swing-up run from its tick log (matplotlib, Agg backend, PNG).

`plot_run(log_path, out_dir, ...)` reads the run's MCAP log (`rig.control.ticklog`) and
draws one figure, ``balance.png``, of four panels over time: the pendulum angle
(encoder frame, unwrapped, with upright marked), the cart position with the safe span,
the energy as a fraction of the upright's with the cap, and the phase (waiting,
swinging, catching, balancing, letting down); catches, faults and falls are marked.

Failure modes: `UsageError` naming the directory or file when it cannot be written;
`rig.logio`'s `DataError` for a log that is not a complete balance log.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rig.control.swingup import PHASES
from rig.control.ticklog import TICK_TOPIC
from rig.errors import UsageError


def plot_run(
    log_path: str | Path,
    out_dir: str | Path,
    *,
    upright_energy_rad2_s2: float,
    span_m: tuple[float, float] | None = None,
    energy_cap_fraction: float | None = None,
    title: str = "",
) -> list[Path]:
    """Write ``out_dir/balance.png`` from the log at ``log_path``; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rig.logio import read_channel, read_events

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--plots {out}: cannot create the directory: {exc.strerror or exc}") from None
    channel = read_channel(log_path, TICK_TOPIC)
    ticks = channel.values
    events = read_events(log_path)
    t = ticks["actual_wake_s"]
    # log times are the run's start (Unix ns) plus the loop clock's elapsed time
    start_ns = int(channel.log_time_ns[0]) - int(round(float(t[0]) * 1e9)) if len(t) else 0

    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    angle = np.unwrap(ticks["theta_rad"]) if len(t) else ticks["theta_rad"]
    axes[0].plot(t, angle, lw=0.8)
    for level in (-math.pi, math.pi):
        axes[0].axhline(level, color="0.6", ls="--", lw=0.8)
    axes[0].set_ylabel("angle theta (rad)\n(+-pi upright)")
    axes[1].plot(t, ticks["x_m"], lw=0.8)
    if span_m is not None:
        for level in span_m:
            axes[1].axhline(level, color="tab:red", ls="--", lw=0.8)
    axes[1].set_ylabel("cart x (m)")
    axes[2].plot(t, ticks["energy_rad2_s2"] / upright_energy_rad2_s2, lw=0.8)
    axes[2].axhline(1.0, color="0.6", ls="--", lw=0.8)
    if energy_cap_fraction is not None:
        axes[2].axhline(energy_cap_fraction, color="tab:red", ls="--", lw=0.8)
    axes[2].set_ylabel("energy / upright's")
    axes[3].step(t, ticks["phase"], where="post", lw=1.0)
    axes[3].set_yticks(range(len(PHASES)), [name.replace("_", " ") for name in PHASES])
    axes[3].set_ylim(-0.5, len(PHASES) - 0.5)
    axes[3].set_xlabel("time since the start (s)")
    colours = {"catch": "tab:green", "fault": "tab:orange", "stop": "tab:red"}
    for event in events:
        colour = colours.get(event.name)
        if colour is None:
            continue
        at = (event.log_time_ns - start_ns) * 1e-9
        for ax in axes:
            ax.axvline(at, color=colour, lw=0.7, alpha=0.7)
        label = event.name if event.name != "fault" else f"{event.detail.get('fault', 'fault')}"
        axes[0].annotate(label, (at, axes[0].get_ylim()[1]), fontsize=7, color=colour, rotation=90, va="top", ha="right")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    path = out / "balance.png"
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise UsageError(f"--plots: cannot write {path}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return [path]
