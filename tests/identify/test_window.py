"""Tests of the free-vibration window search, rig.identify.window."""

import numpy as np
import pytest

from rig import plant
from rig.errors import DataError
from rig.identify.window import find_window
from rig.records import Record
from tests.identify.synthetic import PAPER_COULOMB, make_record

TRUTH = plant.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)


@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
def test_release_after_rest(rate_hz):
    record = make_record(TRUTH, duration_s=6.0, rate_hz=rate_hz, rest_s=1.5, seed=1)
    window = find_window(record)
    assert 1.5 <= window.start_s <= 1.5 + 0.03
    assert window.start_reason == "release after rest"
    assert window.end_s == pytest.approx(record.t[-1])


def test_record_starting_in_motion_starts_at_the_file_start():
    record = make_record(TRUTH, duration_s=5.0, rate_hz=500.0, theta0=0.0, omega0=3.0)
    window = find_window(record)
    assert window.start_s == 0.0
    assert window.start_reason == "start of the file, already in motion"


def test_bar_lifted_by_hand_from_hanging_starts_at_the_turning_point():
    rate = 500.0
    lift_t = np.arange(0, 1.0, 1 / rate)
    hold = np.zeros(int(rate))
    lift = 0.8 * np.sin(0.5 * np.pi * lift_t) ** 2  # the hand raises the bar to 0.8 rad
    free = make_record(TRUTH, duration_s=5.0, rate_hz=rate, theta0=0.8, noise_rad=0.0)
    alpha = np.concatenate([hold, lift, free.alpha])
    t = np.arange(alpha.shape[0]) / rate
    window = find_window(Record(t=t, alpha=alpha, source="<lift>"))
    assert window.start_s == pytest.approx(2.0, abs=0.03)
    assert window.start_reason == "last turning point before the first swing, after a lift by hand from rest"


def test_end_where_the_bar_sticks():
    strong = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.05, coulomb_rad_s2=0.4)
    record = make_record(strong, duration_s=20.0, rate_hz=200.0, theta0=0.5, rest_s=1.0)
    window = find_window(record)
    # Pure Coulomb decrement 2c/k per half cycle: the motion is over well before 20 s.
    assert window.end_s < 12.0
    assert window.end_reason == "the bar came to rest and stuck"


def test_noise_only_is_a_data_error():
    rng = np.random.default_rng(0)
    t = np.arange(0, 5, 1e-3)
    with pytest.raises(DataError, match="no free vibration found|too short"):
        find_window(Record(t=t, alpha=rng.normal(0, 1e-4, t.shape), source="noise.csv"))

