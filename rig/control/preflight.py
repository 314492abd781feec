"""The pre-flight of `rig lqr` and `rig balance`: what is known, what is assumed, and what a
plausible error would do, before anything moves.

`parameter_origins(results)` says for each parameter the design uses (k, or the length;
the drive constant a; the viscous friction c1) whether it was identified (and how) or is
a default. `run_preflight(...)` then runs the design's LQR on the plant it was designed
on and on plants off by a plausible error, +-20% in a and in l, one at a time and at the
four corners, on the nonlinear model (`rig.plant.step`, the loop's rate, the one-sample
delay, the velocity clip) from the catch, then a push of push_rad_s after `PUSH_AT_S`,
for `HOLD_S`. The catch: plain balance, the bar at catch_angle_rad at rest, as a hand
lets go; swing-up, the bar entering the window at the swing-up's catch angle (both
sides) and, as the loop predicts every catch (`rig.control.catch`, swing_up.catch_predict),
the fastest entry up to the catch rate that its prediction accepts, on each side (with
the prediction off: at the catch rate). Each row has the track used (max |x - x_ref|), the largest
angle and whether the bar was held within the safe span and the angle limit.

With the online re-design (`rig.control.online`, `rig.control.schedule`) a swing-up is
caught with the gains designed for the estimated drive constant, which has converged by
then: the a-rows of a swing-up's pre-flight use those gains (the schedule's point for
the row's a). Plain balance is caught before the cart has moved, so its catch runs on
the design's gains whatever the estimate will say later.

`Preflight.refusal()`: a reason to refuse the design, or None. A design is refused only
when a results file was given, one of its parameters is a default, and a plausible error
in that parameter puts the margin at risk: a row varying it uses more than
`AT_RISK_FRACTION` of the safe half-span or of the angle limit, or loses the bar. The
reason names the parameter, the row and the command that identifies it. Without a
results file (the balance config's nominal plant, the simulator's own defaults) the
pre-flight is said, never refused.

Failure modes: none raised here (`ModelError` from the design functions propagates).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rig import plant

PLAUSIBLE_ERROR = 0.2
"""The relative error in a and l the pre-flight tries (the randomized rigs of the benchmark span it)."""

AT_RISK_FRACTION = 0.9
"""A row using more than this fraction of the safe half-span or of the angle limit puts the margin at risk (above the
swing-up's catch budget, swing_up.catch_track_fraction: a catch the loop makes on purpose is not a risk)."""

PUSH_AT_S = 1.0
HOLD_S = 4.0


@dataclasses.dataclass(frozen=True)
class Origin:
    """Where one design parameter came from: identified or a default."""

    name: str
    text: str  # e.g. "drive 20 1/s"
    identified: bool
    how: str


@dataclasses.dataclass(frozen=True)
class Row:
    """One perturbed plant: its factors, the track and angle used, held or not."""

    label: str
    drive_factor: float
    length_factor: float
    max_abs_x_m: float
    max_abs_alpha_rad: float
    held: bool
    gains_drive_per_s: float

    def to_json(self) -> dict:
        return {
            "label": self.label, "drive_factor": self.drive_factor, "length_factor": self.length_factor,
            "max_abs_x_m": _finite(self.max_abs_x_m), "max_abs_alpha_rad": _finite(self.max_abs_alpha_rad), "held": self.held,
            "gains_drive_per_s": self.gains_drive_per_s,
        }


@dataclasses.dataclass(frozen=True)
class Preflight:
    """The pre-flight's findings (see the module docstring)."""

    origins: tuple[Origin, ...]
    rows: tuple[Row, ...]
    scenario: str
    half_span_m: float
    angle_limit_rad: float
    results_given: bool
    fix: str

    def at_risk(self, row: Row) -> bool:
        return (
            not row.held
            or row.max_abs_x_m > AT_RISK_FRACTION * self.half_span_m
            or row.max_abs_alpha_rad > AT_RISK_FRACTION * self.angle_limit_rad
        )

    def worst(self, key: str) -> Row:
        return max(self.rows, key=lambda r: (getattr(r, key) if math.isfinite(getattr(r, key)) else math.inf))

    def refusal(self) -> str | None:
        """Why the design is refused (a default parameter whose plausible error puts the margin at risk), or None."""
        if not self.results_given:
            return None
        defaults = {o.name for o in self.origins if not o.identified}
        for origin in self.origins:
            if origin.identified or origin.name not in ("drive", "length"):
                continue
            # the rows that vary this default and no identified parameter (whose plausible error is far smaller)
            varied = [r for r in self.rows if origin.name in _varied(r) and _varied(r) <= defaults]
            risky = [r for r in varied if self.at_risk(r)]
            if not risky:
                continue
            row = max(risky, key=lambda r: r.max_abs_x_m / self.half_span_m if r.held else math.inf)
            what = (
                "makes no catch that would hold (the loop would swing up until not_caught)" if math.isnan(row.max_abs_x_m) else
                f"loses the bar ({self._row_text(row)})" if not row.held else
                f"uses {row.max_abs_x_m:.3f} m of the +-{self.half_span_m:.3f} m safe span and {row.max_abs_alpha_rad:.3f} of "
                f"{self.angle_limit_rad:.3f} rad (at risk above {AT_RISK_FRACTION:.0%})"
            )
            return (
                f"refused: {origin.text} is {origin.how}, and with it {PLAUSIBLE_ERROR:.0%} off ({row.label}) the design {what} "
                f"in the pre-flight ({self.scenario}); {self.fix}"
            )
        return None

    @staticmethod
    def _row_text(row: Row) -> str:
        return f"|x| {row.max_abs_x_m:.3f} m, |alpha| {row.max_abs_alpha_rad:.3f} rad"

    def lines(self) -> list[str]:
        """The pre-flight as a few lines for people."""
        known = "; ".join(f"{o.text} {'identified' if o.identified else 'DEFAULT'} ({o.how})" for o in self.origins)
        out = [f"pre-flight: {known}"]
        cells = []
        for r in self.rows:
            if math.isnan(r.max_abs_x_m):
                cells.append(f"{r.label}: no catch it would make")
            else:
                cells.append(f"{r.label}: {self._row_text(r) if r.held else 'LOST (' + self._row_text(r) + ')'}")
        out.append(f"  the design on plants off by +-{PLAUSIBLE_ERROR:.0%} ({self.scenario}):")
        for i in range(0, len(cells), 3):
            out.append("    " + "; ".join(cells[i:i + 3]))
        x, alpha = self.worst("max_abs_x_m"), self.worst("max_abs_alpha_rad")
        out.append(
            f"  worst: |x| {x.max_abs_x_m:.3f} m of +-{self.half_span_m:.3f} m ({x.label}), |alpha| {alpha.max_abs_alpha_rad:.3f} of "
            f"{self.angle_limit_rad:.3f} rad ({alpha.label})"
        )
        return out

    def to_json(self) -> dict:
        return {
            "parameters": [{"name": o.name, "text": o.text, "identified": o.identified, "how": o.how} for o in self.origins],
            "scenario": self.scenario,
            "half_span_m": self.half_span_m,
            "angle_limit_rad": self.angle_limit_rad,
            "rows": [r.to_json() for r in self.rows],
            "refused": self.refusal(),
        }


def parameter_origins(params, results=None, source: str | None = None) -> tuple[Origin, ...]:
    """Where each design parameter of ``params`` came from (``results``: the results file's
    `IdentifiedParameters`, None for the balance config's nominal plant)."""
    k_text = f"stiffness {params.stiffness_per_s2:.4g} 1/s^2 (l = {params.equivalent_length_m:.3f} m)"
    a_text = f"drive {params.drive_per_s:.4g} 1/s"
    c1_text = f"viscous {params.viscous_per_s:.4g} 1/s"
    if results is None:
        nominal = "the balance config's nominal plant: no --params"
        return (Origin("length", k_text, False, nominal), Origin("drive", a_text, False, nominal), Origin("viscous", c1_text, False, nominal))
    where = f" in {source}" if source else ""
    if results.plant.length_m is not None:
        length = Origin("length", k_text, True, f"from the length given to rig identify --length{where}")
    else:
        length = Origin("length", k_text, True, f"fitted to the free vibration{where}")
    if results.drive_identified:
        drive = Origin("drive", a_text, True, f"identified from drive steps{where}")
    else:
        drive = Origin("drive", a_text, False, f"the default, not identified ({source or 'the results file'} says drive_identified: false)")
    viscous = Origin("viscous", c1_text, True, f"the {results.model} fit's slope at zero velocity{where}")
    return (length, drive, viscous)


def fix_command(results=None) -> str:
    """The commands that identify the drive constant, with the results file's own recording."""
    free = results.sources[0] if results is not None and results.sources else "FREE.mcap"
    return (
        "identify it: `rig record --drive-step --out drive.mcap`, then "
        f"`rig identify {free} --drive drive.mcap --out RESULTS` (and pass that file to --params)"
    )


def hold_run(gains, p: np.ndarray, *, period_s: float, alpha0_rad: float, rate0_rad_s: float, velocity_limit_m_s: float,
             hold_s: float = HOLD_S, push_at_s: float | None = PUSH_AT_S, push_rad_s: float = 0.0,
             angle_limit_rad: float = math.inf, half_span_m: float = math.inf, substeps: int = 4) -> tuple[float, float, bool]:
    """The LQR ``gains`` holding the bar on plant ``p`` from alpha0 (rad from upright) and
    rate0, the cart at rest at its centre: (max |x|, max |alpha|, held within the limits).

    Each period the law sees the exact state and its command, clipped, holds for the next
    period (the loop's one-sample delay); a push adds ``push_rad_s`` to the bar's rate at
    ``push_at_s``. The run stops early when a limit is passed.
    """
    k0, k1, k2, k3, k4 = (float(v) for v in gains)
    state = np.array([math.pi + alpha0_rad, rate0_rad_s, 0.0, 0.0, 0.0])
    h = period_s / substeps
    step = plant.step
    u_prev = 0.0
    max_x = max_alpha = 0.0
    push_tick = -1 if push_at_s is None else int(round(push_at_s / period_s))
    for i in range(int(round(hold_s / period_s))):
        if i == push_tick:
            state[1] += push_rad_s
        alpha = math.remainder(float(state[0]) - math.pi, 2.0 * math.pi)
        x = float(state[2])
        max_x = max(max_x, abs(x))
        max_alpha = max(max_alpha, abs(alpha))
        if not (max_alpha <= angle_limit_rad and max_x <= half_span_m):
            return max_x, max_alpha, False
        u = -(k0 * x + k1 * float(state[3]) + k2 * alpha + k3 * float(state[1]) + k4 * u_prev)
        u = min(max(u, -velocity_limit_m_s), velocity_limit_m_s)
        for _ in range(substeps):
            step(state, u_prev, h, False, p)
        u_prev = u
    return max_x, max_alpha, True


def run_preflight(design, config, *, half_span_m: float, velocity_limit_m_s: float, results=None, source: str | None = None,
                  swing_up: bool = False, swing_plant=None, schedule=None) -> Preflight:
    """The pre-flight of ``design`` (see the module docstring).

    ``swing_plant``: the swing-up's plant (`rig.control.swingup.SwingUpPlant`, Coulomb
    friction: the catch is judged on it), else the design's. ``schedule``: the
    `GainSchedule` whose gains a swing-up's catch uses for each row's drive constant
    (None: the design's gains everywhere).
    """
    base = swing_plant.params if swing_plant is not None else design.params
    su = config.swing_up
    angle_limit = config.supervisor.angle_limit_rad
    gated = swing_up and su.catch_predict
    if swing_up:
        angle = su.catch_angle_rad
        rates = np.linspace(0.0, su.catch_rate_rad_s, GATED_RATES) if gated else (su.catch_rate_rad_s,)
        starts = [(side * angle, -side * rate) for side in (1.0, -1.0) for rate in rates]
        if gated:
            scenario = (f"the catches the loop would make (it predicts each one: entering the window at +-{angle:g} rad "
                        f"at 0-{su.catch_rate_rad_s:g} rad/s, the hardest it accepts on each side), a {config.push_rad_s:g} rad/s "
                        f"push at {PUSH_AT_S:g} s, {HOLD_S:g} s")
        else:
            scenario = (f"caught at +-{angle:g} rad moving in at {su.catch_rate_rad_s:g} rad/s, a {config.push_rad_s:g} rad/s push "
                        f"at {PUSH_AT_S:g} s, {HOLD_S:g} s")
    else:
        starts = [(config.catch_angle_rad, 0.0)]
        scenario = (f"caught at {config.catch_angle_rad:g} rad at rest, a {config.push_rad_s:g} rad/s push at {PUSH_AT_S:g} s, "
                    f"{HOLD_S:g} s")
    predictors = gate = None
    if gated:
        from rig.control.catch import CatchGate, catch_predictors

        predictors = catch_predictors(design, schedule, velocity_limit_m_s)
        gate = CatchGate(half_span_m=half_span_m, angle_limit_rad=angle_limit, track_fraction=su.catch_track_fraction,
                         angle_fraction=su.catch_angle_fraction)
    e = PLAUSIBLE_ERROR
    grid = [(1.0, 1.0, "as designed")]
    grid += [(1.0 - e, 1.0, f"a x{1 - e:g}"), (1.0 + e, 1.0, f"a x{1 + e:g}")]
    grid += [(1.0, 1.0 - e, f"l x{1 - e:g}"), (1.0, 1.0 + e, f"l x{1 + e:g}")]
    grid += [(fa, fl, f"a x{fa:g}, l x{fl:g}") for fa in (1.0 - e, 1.0 + e) for fl in (1.0 - e, 1.0 + e)]
    gains0 = np.asarray(design.K_discrete).ravel()
    rows = []
    for fa, fl, label in grid:
        p = dataclasses.replace(base, drive_per_s=base.drive_per_s * fa, stiffness_per_s2=base.stiffness_per_s2 / fl)
        gains, gains_a = gains0, design.params.drive_per_s
        if swing_up and schedule is not None and fa != 1.0 and schedule.covers(p.drive_per_s):
            point = schedule.nearest(p.drive_per_s)
            gains, gains_a = point.gains, point.drive_per_s
        chosen = starts
        if gated:
            chosen = _hardest_accepted(starts, gate, predictors(gains_a))
        worst_x = worst_alpha = 0.0
        held = bool(chosen)
        for alpha0, rate0 in chosen:
            x, alpha, ok = hold_run(
                gains, p.vector(), period_s=design.period_s, alpha0_rad=alpha0, rate0_rad_s=rate0,
                velocity_limit_m_s=velocity_limit_m_s, push_rad_s=config.push_rad_s,
                angle_limit_rad=angle_limit, half_span_m=half_span_m,
            )
            worst_x, worst_alpha, held = max(worst_x, x), max(worst_alpha, alpha), held and ok
        if not chosen:
            worst_x = worst_alpha = math.nan  # no catch the loop would make: it would swing on until not_caught
        rows.append(Row(label, fa, fl, worst_x, worst_alpha, held, float(gains_a)))
    return Preflight(
        origins=parameter_origins(design.params, results, source), rows=tuple(rows), scenario=scenario,
        half_span_m=float(half_span_m), angle_limit_rad=float(angle_limit), results_given=results is not None,
        fix=fix_command(results),
    )


GATED_RATES = 5
"""Entry rates tried on each side of the window (0 to the catch rate) for a predicted catch."""


def _hardest_accepted(starts, gate, predictor):
    """Per side of the window, the entry the catch gate accepts with the most predicted track."""
    chosen = []
    for side in (1.0, -1.0):
        best, best_x = None, -1.0
        for alpha0, rate0 in starts:
            if (alpha0 > 0) != (side > 0):
                continue
            if gate.allows(predictor, (0.0, 0.0, alpha0, rate0, 0.0)) and gate.last[0] > best_x:
                best, best_x = (alpha0, rate0), gate.last[0]
        if best is not None:
            chosen.append(best)
    return chosen


def _varied(row: Row) -> set[str]:
    return {name for name, factor in (("drive", row.drive_factor), ("length", row.length_factor)) if factor != 1.0}


def _finite(value: float):
    return float(value) if math.isfinite(value) else None
