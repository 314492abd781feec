"""Tests of rig.identify.models: fits that explain nothing fail instead of returning numbers."""

import threading

import numpy as np
import pytest

from rig import plant
from rig.errors import DataError
from rig.identify import identify_record
from rig.identify.models import SIGMA_LIMIT_RAD
from rig.records import Record
from tests.identify.synthetic import PAPER_COULOMB, make_record

TRUTH = plant.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)


def test_a_small_swing_in_degrees_fails_with_its_rms_error():
    # 0.15 rad = 8.6 degrees: a span the reader's degree check lets through.
    record = make_record(TRUTH, duration_s=4.0, rate_hz=200.0, theta0=0.15, seed=5)
    degrees = Record(t=record.t, theta=np.degrees(record.theta), source="swing.csv")
    with pytest.raises(DataError, match=r"^swing\.csv: no model fits: the best, linear, has an rms error of [\d.]+ rad"):
        identify_record(degrees, ("linear",))


def test_a_fit_whose_k_ends_at_its_bound_fails():
    t = np.arange(0.0, 4.0, 0.005)
    creep = 0.3 * t + np.random.default_rng(1).normal(0.0, 1e-3, t.shape)
    with pytest.raises(DataError, match=r"creep\.csv: no model fits: .*k = .* at its bound 0; is the angle in radians"):
        identify_record(Record(t=t, theta=creep, source="creep.csv"), ("linear",), start_s=0.0, end_s=4.0)


def test_a_good_fit_passes_the_check():
    record = make_record(TRUTH, duration_s=4.0, rate_hz=200.0, theta0=0.15, seed=5)
    ident = identify_record(record, ("linear",))
    assert ident.best_model().sigma < 0.01 * SIGMA_LIMIT_RAD


@pytest.mark.parametrize("length_m", [0.5, None], ids=["k-known", "k-fitted"])
def test_the_models_fitted_at_once_on_threads_are_the_serial_fits_to_the_last_bit(length_m, monkeypatch):
    from rig import threads
    from rig.identify import models

    truth = plant.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)
    record = make_record(truth, duration_s=8.0, rate_hz=500.0, theta0=1.2, seed=11)
    said = {}
    outcomes = {}
    for name, count in (("serial", 1), ("threads", 2)):
        monkeypatch.setattr(threads, "default_threads", lambda count=count: count)
        lines = said.setdefault(name, [])
        ident = identify_record(record, length_m=length_m, progress=lines.append)
        outcomes[name] = {
            m: (r.sigma, r.params, r.stderr, r.fit.simulated.tobytes(), r.fit.integration_steps)
            for m, r in ident.models.items()
        }
    assert outcomes["serial"] == outcomes["threads"]
    assert said["serial"] == said["threads"]  # the same progress lines, in the same order
    ran = []
    real = models.fit_output_error
    monkeypatch.setattr(models, "fit_output_error", lambda *a, **k: ran.append(threading.get_ident()) or real(*a, **k))
    monkeypatch.setattr(threads, "default_threads", lambda: 2)
    identify_record(record, length_m=length_m)
    assert len(set(ran)) == 2  # the models were fitted on two threads

