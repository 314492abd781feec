"""A balance run's online estimates as a drift signal: `rig check BALANCE.mcap --baseline R`.

Every balance run estimates the drive constant a (and, with the swing-up, the viscous
and Coulomb friction) while it runs (`rig.control.online`) and writes the final values
with their standard errors into its log's ``balance`` metadata record (the result's
``estimates``). `balance_estimates(path)` reads them back; `compare_estimates` holds them
against the baseline results file (`rig identify --out`): the drive constant against
the one identified from drive steps, the friction against the baseline's Coulomb fit.

Each comparison has z, the difference in combined standard errors, as `rig check`
computes it for a free vibration, with the online estimate's error taken as at least its
systematic floor (`DRIVE_FLOOR`, `FRICTION_FLOOR`: measured on the benchmark's
randomized rigs, where the white-residual standard errors alone were far smaller than
the errors against the truth). A parameter has drifted when |z| exceeds
`rig.check.compare.DRIFT_Z`. A baseline whose drive constant was not identified (the
default) is not compared: the run's estimate is then the first measurement of a, and
the verdict says so and how to identify it properly.

Failure modes: `DataError` (exit 2) for a log without estimates (not a balance log, or
one from before the online estimates); whatever `rig.results.load_results` raises for
the baseline.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from rig.errors import DataError

DRIVE_FLOOR = 0.01
"""The online drive estimate's error is taken as at least this fraction of its value:
the largest error against the truth over the benchmark's 200 virtual-time runs was
0.84% (README, swing-up section)."""

FRICTION_FLOOR = (0.004, 0.025)
"""The online friction estimates' error floors (viscous 1/s, Coulomb rad/s^2): the largest
errors against the truth over the benchmark's 300 virtual-time swing-ups (0.0037 and
0.023; their own standard errors were 2-8 times too small): Coulomb friction from a
swing-up is a rough figure, so only a large change in it shows as drift."""

EXIT_OK, EXIT_DRIFTED = 0, 3
"""The exit codes of `rig check` (ok, drifted)."""


@dataclasses.dataclass(frozen=True)
class Difference:
    """One parameter then (the baseline) and now (the balance run's estimate)."""

    term: str
    unit: str
    baseline: float
    baseline_stderr: float
    now: float
    now_stderr: float
    z: float
    drifted: bool

    @property
    def relative(self) -> float | None:
        return (self.now - self.baseline) / self.baseline if self.baseline else None

    def to_json(self) -> dict:
        return {
            "term": self.term, "unit": self.unit, "baseline": self.baseline, "baseline_stderr": self.baseline_stderr,
            "now": self.now, "now_stderr": self.now_stderr, "z": self.z, "relative": self.relative, "drifted": self.drifted,
        }


@dataclasses.dataclass(frozen=True)
class BalanceDrift:
    """The verdict on a balance run's estimates against a baseline."""

    source: str
    baseline: str
    differences: tuple[Difference, ...]
    notes: tuple[str, ...]

    @property
    def verdict(self) -> str:
        return "drifted" if any(d.drifted for d in self.differences) else "ok"

    @property
    def exit_code(self) -> int:
        return EXIT_DRIFTED if self.verdict == "drifted" else EXIT_OK

    @property
    def text(self) -> str:
        drifted = [d for d in self.differences if d.drifted]
        if not drifted:
            compared = ", ".join(d.term for d in self.differences) or "nothing"
            return f"ok: {compared} as the baseline's (within the combined errors)"
        parts = []
        for d in drifted:
            relative = f" {100 * d.relative:+.1f}%" if d.relative is not None else ""
            parts.append(f"{MEANING[d.term][0]}{relative} ({abs(d.z):.1f} standard errors): {MEANING[d.term][1]}")
        return "drifted: " + "; ".join(parts)

    def to_json(self) -> dict:
        return {
            "source": self.source, "baseline": self.baseline, "kind": "balance", "verdict": self.verdict, "text": self.text,
            "differences": [d.to_json() for d in self.differences], "notes": list(self.notes),
        }

    def lines(self) -> list[str]:
        out = [f"{self.source}: a balance run's online estimates, checked against {self.baseline}"]
        if self.differences:
            out.append(f"  {'parameter':18} {'baseline':>22} {'balance run':>22} {'difference':>12} {'z':>7}")
        for d in self.differences:
            relative = f"{100 * d.relative:+.2g}%" if d.relative is not None else ""
            flag = " <" if d.drifted else ""
            out.append(
                f"  {_shown_term(d.term) + ' ' + d.unit:18} {_pm(d.baseline, d.baseline_stderr):>22} {_pm(d.now, d.now_stderr):>22} "
                f"{relative:>12} {d.z:+7.2f}{flag}"
            )
        out.append(f"  verdict: {self.text}")
        out.extend(f"  note: {note}" for note in self.notes)
        return out


def _shown_term(field: str) -> str:
    """A plant field as every table shows it: its parameter's name ("viscous_per_s": "viscous")."""
    from rig.parameters import PARAMETERS

    return next((p.name for p in PARAMETERS if p.field == field), field)


MEANING = {
    "drive_per_s": ("the drive constant", "the drive's tuning or its load changed (a belt, the amplifier's gains, a mass on the cart)"),
    "viscous_per_s": ("viscous friction", "the bearing's lubrication or temperature changed"),
    "coulomb_rad_s2": ("Coulomb friction", "bearing wear or dirt"),
}


def is_balance_log(path: str | Path) -> bool:
    """Whether ``path`` is an MCAP log written by `rig balance` (it has a ``balance`` metadata record)."""
    path = Path(path)
    if path.suffix.lower() != ".mcap" or not path.is_file():
        return False
    from rig.logio import read_metadata

    try:
        return "balance" in read_metadata(path)
    except Exception:  # a damaged file is the recording reader's to report
        return False


def balance_estimates(path: str | Path) -> dict:
    """The ``estimates`` of a balance log's summary, as numbers: {"drive_per_s": (value,
    stderr) or None, "viscous_per_s": ..., "coulomb_rad_s2": ..., "friction_windows": n}."""
    from rig.logio import read_metadata

    record = read_metadata(path).get("balance", {})
    if not any(key.startswith("estimates.") for key in record):
        raise DataError(
            f"{path}: a balance log without online estimates (written before they existed, or with online.drive off): "
            "nothing to check"
        )

    def pair(prefix: str):
        value, stderr = _number(record.get(f"{prefix}.value")), _number(record.get(f"{prefix}.stderr"))
        return None if value is None or stderr is None else (value, stderr)

    return {
        "drive_per_s": pair("estimates.drive_per_s"),
        "viscous_per_s": pair("estimates.friction.viscous_per_s"),
        "coulomb_rad_s2": pair("estimates.friction.coulomb_rad_s2"),
        "friction_windows": int(_number(record.get("estimates.friction.windows")) or 0),
        "outcome": record.get("outcome"),
    }


def compare_estimates(estimates: dict, baseline, *, source: str, baseline_path: str) -> BalanceDrift:
    """``estimates`` (from `balance_estimates`) against ``baseline`` (`IdentifiedParameters`)."""
    from rig.check.compare import DRIFT_Z

    differences, notes = [], []
    drive = estimates.get("drive_per_s")
    if drive is None:
        notes.append("the run has no drive estimate (the cart hardly moved, or online.drive was off)")
    elif not baseline.drive_identified:
        notes.append(
            f"the baseline's drive constant is the default {baseline.plant.drive_per_s:g} 1/s, not identified, so it is not "
            f"compared; the balance run measured a = {drive[0]:.4g} +- {drive[1]:.2g} 1/s (identify it from drive steps: "
            "`rig record --drive-step`, then `rig identify FREE --drive STEPS`)"
        )
    else:
        then_se = _drive_stderr(baseline)
        now_se = max(drive[1], DRIVE_FLOOR * abs(drive[0]))
        differences.append(_difference("drive_per_s", "1/s", baseline.plant.drive_per_s, then_se, drive[0], now_se, DRIFT_Z))
    from rig.parameters import model_entry

    fit = baseline.fits.get("coulomb") if isinstance(baseline.fits, dict) else None
    try:  # by name, or the c1/c2 of earlier files
        values, errors, _reliable = model_entry("coulomb", fit) if isinstance(fit, dict) else (None, None, None)
    except ValueError:
        values = errors = None
    friction = [(k, estimates.get(k)) for k in ("viscous_per_s", "coulomb_rad_s2")]
    if all(v is None for _, v in friction):
        notes.append("the run has no friction estimate (friction is estimated while the bar swings: run with --swing-up)")
    elif values is None:
        notes.append("the baseline has no Coulomb fit (fits.coulomb) to compare the friction with (`rig identify --model coulomb,cubic`)")
    else:
        for (term, now), key, floor, unit in zip(friction, ("viscous", "coulomb"), FRICTION_FLOOR, ("1/s", "rad/s^2")):
            if now is None or key not in values:
                continue
            then_se = float((errors or {}).get(key) or 0.0)
            differences.append(_difference(term, unit, float(values[key]), then_se, now[0], max(now[1], floor), DRIFT_Z))
    if estimates.get("outcome") not in (None, "balanced"):
        notes.append(f"the run ended {estimates['outcome']}: its estimates cover only the motion before the stop")
    return BalanceDrift(source=str(source), baseline=str(baseline_path), differences=tuple(differences), notes=tuple(notes))


def check_balance_log(path: str | Path, baseline_path: str | Path) -> BalanceDrift:
    """`compare_estimates` for the balance log at ``path`` and the results file at ``baseline_path``."""
    from rig.results import load_results

    return compare_estimates(balance_estimates(path), load_results(baseline_path), source=str(path), baseline_path=str(baseline_path))


def _difference(term, unit, then, then_se, now, now_se, limit) -> Difference:
    combined = math.hypot(then_se, now_se)
    z = (now - then) / combined if combined > 0 else (0.0 if now == then else math.copysign(math.inf, now - then))
    return Difference(term, unit, float(then), float(then_se), float(now), float(now_se), float(z), abs(z) > limit)


def _drive_stderr(baseline) -> float:
    drive = baseline.fits.get("drive") if isinstance(baseline.fits, dict) else None
    stderr = drive.get("stderr") if isinstance(drive, dict) else None
    value = stderr.get("a") if isinstance(stderr, dict) else None
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else 0.0


def _number(text):
    if text is None or text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _pm(value: float, stderr: float) -> str:
    return f"{value:.5g} +- {stderr:.2g}"
