"""The docs' real-recordings tables (docs/guide/identify.md and diagnose.md), read from the
pages themselves and checked against
what `rig identify` and `rig diagnose` compute now, within a stated tolerance: every
printed number to its printed precision plus 1% (identify) and the effects named in
order with sigma to its printed precision plus 3% (diagnose). A change that moves a
figure beyond that turns this red: rerun, and update the page with the new figures.

The rotary recordings (5 s each) run in the default suite; the long ones (two to three
minutes of decay, tens of seconds to diagnose) are marked slow. The data is found as in
test_real.py (and its absence fails under CI there).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from rig.diagnose import diagnose
from rig.identify import identify_record
from rig.records import load_record
from tests.identify.test_real import DATA, FILES

GUIDE = Path(__file__).resolve().parents[2] / "docs" / "guide"
FAST = {"rotary_1", "rotary_2", "rotary_3"}
IDENTIFY_RELATIVE = 0.01
DIAGNOSE_RELATIVE = 0.03


def file_name(short: str) -> str:
    """aau_N = aau_cart_pendulum_N.csv, rotary_N = rotary_free_swing_N.csv, kawata and wah = *_cart_pendulum.csv."""
    kind, _, number = short.partition("_")
    if kind == "aau":
        return f"aau_cart_pendulum_{number}.csv"
    if kind == "rotary":
        return f"rotary_free_swing_{number}.csv"
    return f"{short}_cart_pendulum.csv"


def _table(page: str, after: str) -> list[list[str]]:
    """The rows (cells) of the first Markdown table after the line containing ``after``."""
    lines = (GUIDE / page).read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if after in line)
    rows, inside = [], False
    for line in lines[start:]:
        if line.startswith("|"):
            inside = True
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not set(cells[0]) <= set("-") and cells[0] != "file":
                rows.append(cells)
        elif inside:
            break
    return rows


def _printed(text: str) -> tuple[float, float]:
    """(value, half a unit of its last printed digit) of a number as the page prints it."""
    text = text.strip()
    if text.startswith("0 (at bound)"):
        return 0.0, 1e-6
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    step = 10.0 ** (-decimals) * (10.0 ** int(exponent) if exponent else 1.0)
    return float(text), 0.5 * step


def _close(actual: float, printed: str, relative: float) -> bool:
    value, half_step = _printed(printed)
    return abs(actual - value) <= half_step + relative * abs(value)


IDENTIFY_ROWS = {row[0]: row for row in _table("identify.md", "## Real recordings")}
DIAGNOSE_ROWS = {row[0].split(" (")[0]: row for row in _table("diagnose.md", "## Real recordings")}


def _cases(rows):
    out = []
    for short in rows:
        marks = () if short in FAST else (pytest.mark.slow,)
        out.append(pytest.param(short, marks=marks, id=short))
    return out


def test_the_tables_are_read_whole():
    assert set(IDENTIFY_ROWS) == set(DIAGNOSE_ROWS) == {"aau_1", "aau_2", "kawata", "rotary_1", "rotary_2", "rotary_3", "wah"}
    assert all(len(row) == 7 for row in IDENTIFY_ROWS.values())
    assert _printed("0.0490") == (0.049, 0.00005) and _printed("-3.7e-4") == (-3.7e-4, 0.05e-4)


def _present(short: str) -> Path:
    name = file_name(short)
    if name not in FILES:
        pytest.skip(f"{name} is not in the real-data directory (test_real.py says where it looked)")
    return DATA / name


@pytest.mark.parametrize("short", _cases(IDENTIFY_ROWS))
def test_the_identify_table_holds(short):
    ident = identify_record(load_record(_present(short)))
    row = IDENTIFY_ROWS[short]
    window, k_length, linear, coulomb, cubic, sigmas = row[1:]
    start, end = window.split("-")
    checks = [
        ("window start", ident.window[0], start),
        ("window end", ident.window[1], end),
        ("k", ident.k, k_length.split("/")[0]),
        ("length", ident.equivalent_length, k_length.split("/")[1]),
        ("linear viscous", ident.models["linear"].params["viscous"], linear),
    ]
    for name, cell in (("coulomb", coulomb), ("cubic", cubic)):
        viscous, second = cell.split(" / ")
        model = ident.models[name]
        checks += [(f"{name} viscous", model.params["viscous"], viscous), (f"{name} {name}", model.params[name], second)]
    for name, printed in zip(("linear", "coulomb", "cubic"), sigmas.split(" / ")):
        checks.append((f"{name} sigma", ident.models[name].sigma, printed))
    off = [(name, actual, printed) for name, actual, printed in checks if not _close(actual, printed, IDENTIFY_RELATIVE)]
    assert off == [], f"{short}: the docs' figures no longer hold (name, now, printed): {off}"


def _effects(cell: str) -> list[str]:
    """The effects named, in order, without the parenthetical rivals and values."""
    return [re.sub(r"\s*\(.*?\)", "", part).strip() for part in re.sub(r"\([^)]*\)", lambda m: m.group(0).replace(",", ";"), cell).split(",")]


@pytest.mark.parametrize("short", _cases(DIAGNOSE_ROWS))
def test_the_diagnose_table_holds(short):
    d = diagnose(load_record(_present(short)))
    _name, effects, sigma, _notes = DIAGNOSE_ROWS[short]
    before, after = (s.strip() for s in sigma.split("->"))
    assert d.effects == _effects(effects)
    assert _close(d.start_fit.sigma, before, DIAGNOSE_RELATIVE), (d.start_fit.sigma, before)
    assert _close(d.final_fit.sigma, after, DIAGNOSE_RELATIVE), (d.final_fit.sigma, after)
    assert math.isfinite(d.final_fit.sigma)
