"""The history shown: each parameter over time, per rig, and the rig of a fleet that
stands out.

- `usable_sessions(sessions, source)`: the sessions whose every field has the type the
  others read (a REAL column holding text or a blob, a name that is a number: a database
  edited by hand or by another tool), and a note for each one left out.
- `series(sessions)`: every (rig, model, term)'s estimates in time order.
- `format_table(sessions)`: a table per rig, one row per session and model, each
  parameter as value +- standard error, with the check's verdict.
- `plot_series(sessions, folder)`: a PNG per model and parameter (``coulomb-coulomb.png``:
  the Coulomb model's Coulomb friction), every rig's estimates over time with error bars
  (one standard error), drifted sessions marked; matplotlib's Agg backend.
- `fleet_outliers(sessions)`: for each friction term of the Coulomb model, each rig's
  latest reliable estimate against the other rigs' median, as logarithms (rigs differ by
  factors, and friction is positive); the rig furthest out stands out when it is more
  than `FLEET_Z` times the others' spread (1.4826 median absolute deviations, or its own
  relative standard error if larger) and more than `FLEET_MIN_RELATIVE` away from their
  median. Rigs of one build differ by their tolerances, so a fleet needs `FLEET_MIN_RIGS`
  rigs before one can be said to stand out.

Failure modes: `UsageError` when the plot folder cannot be created or written; a session
`usable_sessions` leaves out is a note, never an error.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from rig.errors import UsageError
from rig.history.store import Session
from rig.identify.fit import UNITS

FLEET_TERMS = ("viscous", "coulomb", "quadratic_drag", "stribeck")
"""The friction terms compared across a fleet (all positive: compared as logarithms)."""

FLEET_MODELS = ("coulomb",)
"""The models whose estimates are compared across a fleet: the one with both kinds of
friction (the cubic model's terms stand in for each other and change sign)."""

FLEET_Z = 3.5
"""A rig stands out beyond this many spreads of the others."""

FLEET_MIN_RELATIVE = 0.25
"""... and only if it differs from the others' median by more than this fraction."""

FLEET_MIN_RIGS = 3
"""Fewer rigs than this cannot say which one stands out."""



NOTED_SESSIONS = 5
"""Sessions left out that are named one by one; the rest are counted."""


def usable_sessions(sessions: Iterable[Session], source: str) -> tuple[list[Session], list[str]]:
    """(the sessions of the database ``source`` fit to show, a note per one left out);
    see the module docstring."""
    kept, bad = [], []
    for s in sessions:
        problem = _session_problem(s)
        if problem is None:
            kept.append(s)
        else:
            bad.append((s, problem))
    notes = []
    for s, problem in bad[:NOTED_SESSIONS]:
        rig = s.rig_id if isinstance(s.rig_id, str) else "?"
        notes.append(f"{source}: session {s.id} (rig {rig}) left out: {problem}")
    if len(bad) > NOTED_SESSIONS:
        notes.append(f"{source}: {len(bad) - NOTED_SESSIONS} more sessions left out for the same kind of reason")
    return kept, notes


def _session_problem(s: Session) -> str | None:
    """What in ``s`` has a type the table, the plots and the fleet cannot read (None: nothing)."""
    for name in ("rig_id", "source", "kind"):
        value = getattr(s, name)
        if not isinstance(value, str) or not value:
            return f"its {name} is empty" if value == "" else f"its {name} is {_shown(value)}, not text"
    for name in ("firmware_id", "recorded_utc", "analysed_utc", "verdict", "summary", "baseline"):
        value = getattr(s, name)
        if value is not None and not isinstance(value, str):
            return f"its {name} is {_shown(value)}, not text"
    for name, pair in (("window", s.window_s), ("amplitude", s.amplitude_rad)):
        if pair is not None and not all(_finite(v) for v in pair):
            return f"its {name} holds {_shown(next(v for v in pair if not _finite(v)))}, not a number"
    for model, fit in s.models.items():
        if not isinstance(model, str):
            return f"a model named {_shown(model)}"
        if not _finite(fit.sigma_rad):
            return f"the {model} model's sigma is {_shown(fit.sigma_rad)}, not a number"
        if fit.ljung_box_p is not None and not _finite(fit.ljung_box_p):
            return f"the {model} model's Ljung-Box p is {_shown(fit.ljung_box_p)}, not a number"
        for term, e in fit.parameters.items():
            if not _finite(e.value):
                return f"the {model} model's {term} is {_shown(e.value)}, not a number"
            if e.stderr is not None and not (_finite(e.stderr) and e.stderr >= 0):
                return f"the {model} model's {term} has a standard error of {_shown(e.stderr)}"
    for term, c in s.comparisons.items():
        for name in ("baseline_value", "value"):
            if not _finite(getattr(c, name)):
                return f"the comparison of {term} has a {name} of {_shown(getattr(c, name))}, not a number"
        for name in ("baseline_stderr", "stderr", "z"):
            value = getattr(c, name)
            if value is not None and not _finite(value):
                return f"the comparison of {term} has a {name} of {_shown(value)}, not a number"
    return None


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _shown(value) -> str:
    if value is None:
        return "NULL"
    if isinstance(value, bytes):
        return f"a blob of {len(value)} bytes"
    text = repr(value)
    return text if len(text) <= 30 else text[:27] + "..."


@dataclass(frozen=True)
class Point:
    """One estimate of a parameter: when (ISO text), value, standard error (None:
    unknown), the session's verdict, kind and recording."""

    when: str
    value: float
    stderr: float | None
    verdict: str | None
    kind: str
    source: str


def series(sessions: Iterable[Session]) -> dict[tuple[str, str, str], list[Point]]:
    """(rig, model, term) -> its estimates, oldest first (sessions in time order)."""
    out: dict[tuple[str, str, str], list[Point]] = {}
    for s in sorted(sessions, key=lambda s: (s.when_utc, s.id or 0)):
        for model, fit in s.models.items():
            for term, estimate in fit.parameters.items():
                out.setdefault((s.rig_id, model, term), []).append(
                    Point(s.when_utc, estimate.value, estimate.stderr, s.verdict, s.kind, s.source)
                )
            out.setdefault((s.rig_id, model, "sigma"), []).append(
                Point(s.when_utc, fit.sigma_rad, None, s.verdict, s.kind, s.source)
            )
    return out


def _estimate(value: float, stderr: float | None) -> str:
    return f"{value:.5g} +- {stderr:.2g}" if stderr is not None else f"{value:.5g}"


def format_table(sessions: Sequence[Session]) -> str:
    """One table per rig (see the module docstring)."""
    lines = []
    rigs = sorted({s.rig_id for s in sessions})
    for rig in rigs:
        mine = sorted((s for s in sessions if s.rig_id == rig), key=lambda s: (s.when_utc, s.id or 0))
        firmware = sorted({s.firmware_id for s in mine if s.firmware_id})
        lines.append(
            f"{rig}: {len(mine)} session{'s' if len(mine) != 1 else ''}, {_day(mine[0].when_utc)} to "
            f"{_day(mine[-1].when_utc)}" + (f", firmware {', '.join(firmware)}" if firmware else "")
        )
        terms = []
        for s in mine:
            for fit in s.models.values():
                terms.extend(t for t in fit.parameters if t not in terms)
        header = f"  {'when':16} {'kind':8} {'verdict':11} {'model':8}"
        header += "".join(f" {t + ' ' + UNITS.get(t, ''):>24}" for t in terms) + f" {'sigma rad':>10}  recording"
        lines.append(header)
        for s in mine:
            for model, fit in s.models.items():
                cells = "".join(
                    f" {_estimate(fit.parameters[t].value, fit.parameters[t].stderr) if t in fit.parameters else '':>24}"
                    for t in terms
                )
                lines.append(
                    f"  {_minute(s.when_utc):16} {s.kind:8} {s.verdict or '-':11} {model:8}{cells} "
                    f"{fit.sigma_rad:10.3g}  {s.source}"
                )
            if not s.models:
                lines.append(f"  {_minute(s.when_utc):16} {s.kind:8} {s.verdict or '-':11} (no fit)  {s.source}")
    return "\n".join(lines)


def _day(when: str) -> str:
    return when[:10] if when else "?"


def _minute(when: str) -> str:
    return when[:16].replace("T", " ") if when else "?"


@dataclass(frozen=True)
class Outlier:
    """A rig whose latest estimate of ``term`` (``model``) stands out of the fleet;
    ``others_spread`` is relative (of the logarithms)."""

    rig_id: str
    model: str
    term: str
    value: float
    stderr: float | None
    others_median: float
    others_spread: float
    rigs: int

    @property
    def relative(self) -> float:
        return (self.value - self.others_median) / abs(self.others_median) if self.others_median else math.inf

    def sentence(self) -> str:
        unit = UNITS.get(self.term, "")
        spread = max(self.others_spread, (self.stderr or 0.0) / self.value)
        gap = abs(math.log(self.value / self.others_median))
        size = f"{gap / spread:.2g} spreads" if spread > 1e-12 else "the others agree exactly"
        relative = f"{self.relative * 100:+.0f}%"
        return (
            f"{self.rig_id} stands out in {self.term} ({self.model} model): {_estimate(self.value, self.stderr)} {unit} "
            f"against the other {self.rigs - 1} rigs' median {self.others_median:.4g} ({relative}, {size})"
        )


def fleet_outliers(sessions: Sequence[Session], models: Sequence[str] = FLEET_MODELS) -> tuple[list[Outlier], str | None]:
    """(the outliers, a note when the fleet is too small to tell); see the module docstring."""
    latest: dict[tuple[str, str], dict[str, tuple[float, float | None]]] = {}
    for s in sorted(sessions, key=lambda s: (s.when_utc, s.id or 0)):
        for model, fit in s.models.items():
            if model not in models:
                continue
            for term in FLEET_TERMS:
                e = fit.parameters.get(term)
                if e is None:
                    continue
                by_rig = latest.setdefault((model, term), {})
                if e.value > 0 and e.reliable is not False:
                    by_rig[s.rig_id] = (e.value, e.stderr)
                else:
                    by_rig.pop(s.rig_id, None)  # its latest estimate is at zero or unreliable
    rigs = {s.rig_id for s in sessions}
    if len(rigs) < FLEET_MIN_RIGS:
        return [], f"{len(rigs)} rig{'s' if len(rigs) != 1 else ''}: at least {FLEET_MIN_RIGS} are needed to say which one stands out"
    found = []
    for (model, term), by_rig in sorted(latest.items()):
        if len(by_rig) < FLEET_MIN_RIGS:
            continue
        best = None
        for rig, (value, stderr) in sorted(by_rig.items()):
            others = np.log([v for r, (v, _e) in by_rig.items() if r != rig])
            median = float(np.median(others))
            spread = 1.4826 * float(np.median(np.abs(others - median)))
            scale = max(spread, (stderr or 0.0) / value, 1e-12)
            z = abs(math.log(value) - median) / scale
            if best is None or z > best[0]:
                best = (z, rig, value, stderr, math.exp(median), spread)
        z, rig, value, stderr, median, spread = best
        if z > FLEET_Z and abs(value / median - 1.0) > FLEET_MIN_RELATIVE:
            found.append(Outlier(rig, model, term, value, stderr, median, spread, len(by_rig)))
    return found, None


def _moment(when: str):
    import datetime

    try:
        moment = datetime.datetime.fromisoformat(when)
    except ValueError:
        return None
    return moment if moment.tzinfo else moment.replace(tzinfo=datetime.timezone.utc)


DATE_AXIS_MIN_DAYS = 2.0
"""Sessions spread over at least this many days are drawn on a date axis; closer ones
(a day's checks) in time order, evenly spaced, so that none hides another."""


def _positions(points_by_rig: dict[str, list[Point]]):
    """x of every point per rig, the axis's label, and tick positions/labels (None: dates).

    Rigs checked at the same moments are spread a little apart (dodged) so that their
    points and error bars stay visible."""
    import matplotlib.dates as mdates

    moments = {p.when: _moment(p.when) for points in points_by_rig.values() for p in points}
    known = sorted({m for m in moments.values() if m is not None})
    rigs = sorted(points_by_rig)
    dodge = [(i - (len(rigs) - 1) / 2) for i in range(len(rigs))]
    if len(known) == len(moments) and len(known) > 1 and (known[-1] - known[0]).total_seconds() >= DATE_AXIS_MIN_DAYS * 86400:
        numbers = mdates.date2num(known)
        width = 0.12 * float(np.min(np.diff(numbers))) if len(numbers) > 1 else 0.1
        xs = {rig: [float(mdates.date2num(moments[p.when])) + dodge[i] * width / max(len(rigs), 1) for p in points_by_rig[rig]]
              for i, rig in enumerate(rigs)}
        return xs, "t, recorded (UTC)", None
    order = {when: i + 1 for i, when in enumerate(sorted(moments, key=lambda w: (moments[w] is None, moments[w] or w, w)))}
    xs = {rig: [order[p.when] + dodge[i] * 0.25 / max(len(rigs), 1) for p in points_by_rig[rig]] for i, rig in enumerate(rigs)}
    ticks = sorted(order.values())
    names = {v: k for k, v in order.items()}
    labels = [(names[i][:16].replace("T", "\n") if names[i] else "?") for i in ticks]
    step = max(1, len(ticks) // 10)
    return xs, "n, session in time order (recorded, UTC)", (ticks[::step], labels[::step])


def figure_series(sessions: Sequence[Session], model: str, term: str):
    """One model's estimates of ``term`` over time, every rig, with error bars."""
    from rig.figures import fit_to_data, label, mark_data, pyplot
    from rig.parameters import BY_NAME

    plt = pyplot()
    data = series(sessions)
    by_rig = {r: data[(r, m, t)] for r, m, t in data if (m, t) == (model, term)}
    xs, xlabel, ticks = _positions(by_rig)
    fig, ax = plt.subplots(figsize=(8.5, 4.6))
    everything = []
    for rig in sorted(by_rig):
        points, x = by_rig[rig], xs[rig]
        y = np.array([p.value for p in points])
        err = np.array([p.stderr if p.stderr is not None else 0.0 for p in points])
        line = ax.errorbar(x, y, yerr=err, marker="o", ms=4, capsize=3, lw=1, label=rig)
        mark_data(line.lines[0], *line.lines[2])  # the estimates and their error bars
        everything += [y - err, y + err]
        drifted = [i for i, p in enumerate(points) if p.verdict in ("drifted", "unexplained")]
        if drifted:
            ax.plot([x[i] for i in drifted], y[drifted], "o", ms=10, mfc="none",
                    mec=line.lines[0].get_color(), label=f"{rig}: drifted / unexplained")
    if everything:
        fit_to_data(ax, np.concatenate(everything), margin=0.1)
    record = BY_NAME.get(term)
    if term == "sigma":
        ylabel, what = label("σ", "rms error", "rad"), "σ, rms error"
    elif record is not None:
        ylabel, what = record.label(), f"{record.symbol}, {term.replace('_', ' ')}"
    else:
        ylabel, what = label(term, term, UNITS.get(term, "")), term
    ax.set_ylabel(ylabel)
    ax.set_xlabel(xlabel)
    if ticks is None:
        import matplotlib.dates as mdates

        locator = mdates.AutoDateLocator()
        ax.xaxis.set_major_locator(locator)
        ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator))
    else:
        ax.set_xticks(ticks[0], ticks[1], fontsize=7)
    ax.set_title(f"{what}: the {model} model's estimates, ± one standard error", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)
    fig.tight_layout()
    return fig


def plot_series(sessions: Sequence[Session], folder: str | Path) -> list[Path]:
    """A PNG per model and parameter in ``folder`` (see the module docstring); the paths."""
    from rig.figures import save

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from rig.files import folder_error

        raise UsageError(f"--plots {folder}: cannot create the folder: {folder_error(folder, exc)}") from None
    written = []
    for model, term in sorted({(m, t) for _r, m, t in series(sessions)}):
        path = folder / f"{_safe(model)}-{_safe(term)}.png"
        written.append(save(figure_series(sessions, model, term), path, f"--plots {folder}", dpi=100))
    return written


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


__all__ = [
    "FLEET_MIN_RELATIVE", "FLEET_MODELS", "FLEET_Z", "Outlier", "Point", "figure_series", "fleet_outliers", "format_table", "plot_series",
    "series", "usable_sessions",
]
