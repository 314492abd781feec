"""The identifier on real recordings from other people's rigs.

The data directory is the first that exists of: the environment variable RIG_REAL_DATA,
../shared/data/real next to this repository, /work/shared/data/real. Without any the
tests skip, except under CI=true, where `test_real_recordings_are_present` fails (a
clean clone elsewhere must not skip them quietly). A RIG_REAL_DATA naming no directory
always fails. The window search runs on every file in the default run; the full
three-model identification of the long records (tens of thousands of samples, minutes of
decay) is marked slow.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from rig.identify import find_window, identify_record
from rig.records import load_record

REPO = Path(__file__).resolve().parents[2]
FALLBACKS = (REPO.parent / "shared" / "data" / "real", Path("/work/shared/data/real"))


def find_real_data(environ, fallbacks=FALLBACKS) -> tuple[Path | None, list[str]]:
    """(the data directory or None, the places looked at, in order)."""
    given = environ.get("RIG_REAL_DATA")
    if given:
        return Path(given), [f"RIG_REAL_DATA={given}"]
    for candidate in fallbacks:
        if candidate.is_dir():
            return candidate, [str(candidate)]
    return None, [str(c) for c in fallbacks]


DATA, LOOKED = find_real_data(os.environ)
FILES = sorted(p.name for p in DATA.glob("*.csv")) if DATA is not None and DATA.is_dir() else []
LONG = {"kawata_cart_pendulum.csv", "aau_cart_pendulum_1.csv", "aau_cart_pendulum_2.csv", "wah_cart_pendulum.csv"}


def test_real_recordings_are_present():
    if DATA is not None and not DATA.is_dir():
        pytest.fail(f"RIG_REAL_DATA={DATA} is not a directory")
    if not FILES:
        message = f"no real recordings (*.csv) in {' or '.join(LOOKED)}; set RIG_REAL_DATA to their directory"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    assert set(FILES) == set(EXPECTED_START_S)


def test_the_data_is_looked_for_in_order(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    second.mkdir()
    assert find_real_data({"RIG_REAL_DATA": str(tmp_path / "env")}, (first, second)) == (
        tmp_path / "env",
        [f"RIG_REAL_DATA={tmp_path / 'env'}"],
    )
    assert find_real_data({}, (first, second)) == (second, [str(second)])
    first.mkdir()
    assert find_real_data({}, (first, second))[0] == first
    assert find_real_data({}, (tmp_path / "a", tmp_path / "b")) == (None, [str(tmp_path / "a"), str(tmp_path / "b")])
    assert FALLBACKS == (REPO.parent / "shared" / "data" / "real", Path("/work/shared/data/real"))


# Where the free vibration starts, from the data's README and a look at the plots:
# kawata released near 4.3 s from about 1 rad after a hand lift from hanging (the lift's
# top, the release, is at 4.07 s); aau let fall from upright, first turning point;
# rotary released after about 0.25 s of hand motion (the data's README), but in 1 and 2
# the hand still brakes the bar after the turning point: the first swing accelerates at
# about half of what gravity gives until about 0.4 s (1) and 0.3 s (2), where the free
# motion traced back from later swings meets the record; wah released from -1.57 rad
# near 7.3 s.
EXPECTED_START_S = {
    "kawata_cart_pendulum.csv": (3.9, 4.4),
    "aau_cart_pendulum_1.csv": (4.0, 5.5),
    "aau_cart_pendulum_2.csv": (3.5, 5.0),
    "rotary_free_swing_1.csv": (0.35, 0.55),
    "rotary_free_swing_2.csv": (0.2, 0.4),
    "rotary_free_swing_3.csv": (0.05, 0.3),
    "wah_cart_pendulum.csv": (7.0, 7.4),
}


@pytest.mark.parametrize("name", FILES)
def test_window_found_automatically(name):
    record = load_record(DATA / name)
    window = find_window(record)
    low, high = EXPECTED_START_S[name]
    assert low <= window.start_s <= high, window
    assert window.end_s - window.start_s > 0.8 * (record.t[-1] - high) * (0.5 if name.startswith("aau") else 1.0)


def check_identification(name, models):
    record = load_record(DATA / name)
    ident = identify_record(record, models)
    cut = ident.data[0]
    amplitude = float(np.max(np.abs(cut.theta)))
    best = ident.best_model()
    assert best.name in ("coulomb", "cubic")
    assert best.sigma < 0.03 * amplitude, (name, best.name, best.sigma)
    for model in ident.models.values():
        assert 0 < model.sigma < 0.1 * amplitude, (name, model.name, model.sigma)
        assert model.params["viscous"] >= 0.0
        assert model.k > 0
    if "linear" in ident.models:
        for other in ("coulomb", "cubic"):
            if other in ident.models:  # nested models never fit worse
                assert ident.models[other].sigma <= ident.models["linear"].sigma * (1 + 1e-6)
    return ident


@pytest.mark.parametrize("name", [n for n in FILES if n not in LONG])
def test_short_real_recordings_identified(name):
    check_identification(name, ("linear", "coulomb", "cubic"))


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in FILES if n in LONG])
def test_long_real_recordings_identified(name):
    ident = check_identification(name, ("linear", "coulomb", "cubic"))
    if name == "kawata_cart_pendulum.csv":
        # The source's geometry gives m g l / J_pivot of about 33.3 1/s^2.
        assert ident.k == pytest.approx(33.3, rel=0.01)
