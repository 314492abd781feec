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
    alpha = np.concatenate([hold, lift, free.theta])
    t = np.arange(alpha.shape[0]) / rate
    window = find_window(Record(t=t, theta=alpha, source="<lift>"))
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
        find_window(Record(t=t, theta=rng.normal(0, 1e-4, t.shape), source="noise.csv"))



def hand_braked_record(brake_s: float, rate: float = 1000.0, noise_rad: float = 5e-4, seed: int = 3) -> Record:
    """The bar swung up by hand (file starts in motion, energy rising) to a turning point
    at 1.0 rad, then still braked by the hand (heavy viscous drag) for ``brake_s``
    seconds before it swings freely with the paper's Coulomb friction."""
    hand = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=6.0).vector()
    free = TRUTH.vector()
    t = np.arange(0, 8.0, 1 / rate)
    up = t < 0.3
    alpha_up = 1.0 - 1.5 * (0.3 - t[up]) ** 2 / 0.09 * 0.3  # rising to 1.0 rad, slowing to rest
    n_brake = int(round(brake_s * rate))
    state = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    braked = []
    for _ in range(n_brake):
        braked.append(state[0])
        for _s in range(4):
            plant.step(state, 0.0, 0.25 / rate, True, hand)
    rest_t = t[up.sum() + n_brake :]
    swing = plant.simulate_clamped(rest_t - rest_t[0], state[0], state[1], free, 4)
    alpha = np.concatenate([alpha_up, braked, swing])
    alpha += np.random.default_rng(seed).normal(0.0, noise_rad, alpha.shape)
    return Record(t=t, theta=alpha, source="<hand-braked>")


@pytest.mark.parametrize("brake_s", [0.1, 0.2])
def test_a_hand_still_on_the_bar_after_the_turning_point_is_left_out(brake_s):
    window = find_window(hand_braked_record(brake_s))
    assert 0.3 + brake_s - 0.02 <= window.start_s <= 0.3 + brake_s + 0.06, window
    assert "the hand was still on the bar" in window.start_reason


def test_a_hand_that_let_go_at_the_turning_point_moves_nothing():
    window = find_window(hand_braked_record(0.0))
    assert window.start_s == pytest.approx(0.3, abs=0.01)
    assert "still on the bar" not in window.start_reason


@pytest.mark.parametrize("rate", [100.0, 500.0, 1000.0])
@pytest.mark.parametrize("noise_rad", [0.0, 5e-4])
def test_a_clean_lift_by_hand_keeps_its_turning_point(rate, noise_rad):
    lift_t = np.arange(0, 1.0, 1 / rate)
    lift = 0.8 * np.sin(0.5 * np.pi * lift_t) ** 2
    free = make_record(TRUTH, duration_s=5.0, rate_hz=rate, theta0=0.8, noise_rad=noise_rad)
    alpha = np.concatenate([np.zeros(int(rate)), lift, free.theta])
    t = np.arange(alpha.shape[0]) / rate
    window = find_window(Record(t=t, theta=alpha, source="<lift>"))
    assert window.start_s == pytest.approx(2.0, abs=0.03)
    assert "still on the bar" not in window.start_reason


def test_leaving_the_hand_out_is_what_lets_coulomb_friction_be_found():
    """With the braked stretch in the window the fit puts Coulomb friction at zero (as
    rotary_free_swing_1/2 did before the window left their hand motion out)."""
    from rig.identify import identify_record

    record = hand_braked_record(0.2)
    found = identify_record(record, ("coulomb",), length_m=0.5).models["coulomb"]
    assert found.params["coulomb"] == pytest.approx(TRUTH.coulomb_rad_s2, rel=0.06)
    assert found.sigma < 1.1e-3
    with_hand = identify_record(record, ("coulomb",), length_m=0.5, start_s=0.3).models["coulomb"]
    assert with_hand.params["coulomb"] < 0.5 * TRUTH.coulomb_rad_s2 and with_hand.sigma > 10 * found.sigma


def test_a_window_end_given_is_said_to_be_given_and_the_other_end_still_found():
    from rig.identify.models import cut_window

    record = make_record(TRUTH, duration_s=6.0, rate_hz=500.0, rest_s=1.5, seed=1)
    found = find_window(record)
    _cut, info = cut_window(record, None, 4.0)
    assert (info.end_s, info.end_reason) == (4.0, "given (--end)")
    assert (info.start_s, info.start_reason) == (found.start_s, found.start_reason)
    _cut, info = cut_window(record, 2.0, None)
    assert (info.start_s, info.start_reason) == (2.0, "given (--start)")
    assert (info.end_s, info.end_reason) == (found.end_s, found.end_reason)
    assert cut_window(record, 2.0, 4.0)[1] is None  # both given: nothing was found
