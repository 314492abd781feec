"""Tests of the general output-error core, rig.identify.fit, on synthetic recordings."""

import numpy as np
import pytest

from rig import plant
from rig.errors import UsageError
from rig.identify.fit import (
    BOUNDS,
    TERMS,
    effective_sample_size,
    fit_output_error,
    ljung_box,
    split_segments,
)
from tests.identify.synthetic import PAPER_COULOMB, make_record, noise_floor


def coulomb_truth(length_m=0.5, **extra):
    return plant.PlantParameters.for_uniform_bar(length_m, **{**PAPER_COULOMB, **extra})


@pytest.mark.parametrize(
    "length_m, rate_hz, theta0, duration_s",
    [(0.5, 1000.0, 1.0, 10.0), (0.3, 250.0, 2.5, 8.0), (1.0, 100.0, 1.5, 15.0)],
)
def test_coulomb_recovered_within_3_percent_and_sigma_at_the_noise_floor(length_m, rate_hz, theta0, duration_s):
    truth = coulomb_truth(length_m)
    noise = 5e-4
    record = make_record(truth, duration_s=duration_s, rate_hz=rate_hz, theta0=theta0, noise_rad=noise, seed=3)
    fit = fit_output_error(record.t, record.theta, ["stiffness", "viscous", "coulomb"], {"stiffness": 1.0})
    assert fit.values["viscous"] == pytest.approx(truth.viscous_per_s, rel=0.03)
    assert fit.values["coulomb"] == pytest.approx(truth.coulomb_rad_s2, rel=0.03)
    assert fit.values["stiffness"] == pytest.approx(truth.stiffness_per_s2, rel=1e-3)
    assert fit.sigma == pytest.approx(noise_floor(noise), rel=0.10)
    assert fit.initial_states[0][0] == pytest.approx(theta0, abs=5e-3)
    assert all(fit.reliable.values())
    assert fit.stderr["coulomb"] < 0.03 * truth.coulomb_rad_s2
    assert fit.ljung_box_p > 1e-3  # the right model leaves white residuals
    assert fit.n == record.t.shape[0]
    assert fit.residuals == pytest.approx(fit.measured - fit.simulated)


def test_cubic_shows_the_papers_pattern_and_linear_is_clearly_worse():
    truth = coulomb_truth()
    record = make_record(truth, duration_s=8.0, rate_hz=500.0, theta0=0.3, seed=1)
    k = {"stiffness": truth.stiffness_per_s2}
    coulomb = fit_output_error(record.t, record.theta, ["viscous", "coulomb"], k)
    cubic = fit_output_error(record.t, record.theta, ["viscous", "cubic"], k)
    linear = fit_output_error(record.t, record.theta, ["viscous"], k)
    assert cubic.values["cubic"] < 0
    assert cubic.values["viscous"] > coulomb.values["viscous"]
    assert cubic.sigma < 1.25 * coulomb.sigma
    assert linear.sigma > 1.2 * coulomb.sigma
    assert linear.ljung_box_p < 1e-6
    assert coulomb.bic < cubic.bic < linear.bic


def test_general_terms_angle_offset_and_torque_bias():
    truth = coulomb_truth(angle_offset_rad=0.01, torque_bias_rad_s2=0.05)
    record = make_record(truth, duration_s=6.0, rate_hz=500.0, theta0=2.0, seed=2)
    fit = fit_output_error(
        record.t,
        record.theta,
        ["stiffness", "viscous", "coulomb", "angle_offset", "torque_bias"],
        {"stiffness": 1.0},
    )
    assert fit.values["angle_offset"] == pytest.approx(0.01, abs=1e-3)
    assert fit.values["torque_bias"] == pytest.approx(0.05, rel=0.2)
    assert fit.values["coulomb"] == pytest.approx(truth.coulomb_rad_s2, rel=0.05)
    assert fit.params.angle_offset_rad == fit.values["angle_offset"]
    assert fit.covariance.shape == (len(fit.columns),) * 2 == (5 + 2,) * 2


def test_fixed_plant_parameters_and_a_parameter_at_its_bound_is_flagged():
    truth = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.1)
    record = make_record(truth, duration_s=5.0, rate_hz=200.0, seed=4)
    fit = fit_output_error(record.t, record.theta, ["viscous", "coulomb"], truth)
    assert BOUNDS["coulomb"][0] <= fit.values["coulomb"] < 1e-4
    assert not fit.reliable["coulomb"]
    assert any(note.startswith("coulomb = ") and "at its bound 0" in note for note in fit.notes)
    assert fit.values["viscous"] == pytest.approx(0.1, rel=0.03)


def test_multiple_shooting_on_a_long_record():
    truth = coulomb_truth(viscous_per_s=0.02, coulomb_rad_s2=0.01)
    record = make_record(truth, duration_s=60.0, rate_hz=200.0, theta0=1.0, seed=5)
    fit = fit_output_error(
        record.t, record.theta, ["stiffness", "viscous", "coulomb"], {"stiffness": 1.0}, segment_s=15.0
    )
    assert len(fit.initial_states) == len(fit.segment_slices) == 4
    assert fit.values["coulomb"] == pytest.approx(0.01, rel=0.03)
    assert fit.values["viscous"] == pytest.approx(0.02, rel=0.03)
    assert fit.sigma == pytest.approx(noise_floor(5e-4), rel=0.1)


def test_joint_pieces_share_parameters_with_their_own_initial_states():
    truth = coulomb_truth()
    a = make_record(truth, duration_s=4.0, rate_hz=200.0, theta0=1.0, seed=6)
    b = make_record(truth, duration_s=4.0, rate_hz=200.0, theta0=-0.6, seed=7)
    fit = fit_output_error([a.t, b.t], [a.theta, b.theta], ["viscous", "coulomb"], {"stiffness": truth.stiffness_per_s2})
    assert fit.initial_states[0][0] == pytest.approx(1.0, abs=5e-3)
    assert fit.initial_states[1][0] == pytest.approx(-0.6, abs=5e-3)
    assert fit.values["coulomb"] == pytest.approx(truth.coulomb_rad_s2, rel=0.05)


def test_bad_arguments_are_usage_errors():
    t = np.linspace(0, 1, 100)
    with pytest.raises(UsageError, match="unknown fit term 'wobble'"):
        fit_output_error(t, np.cos(t), ["wobble"], {"stiffness": 30.0})
    with pytest.raises(UsageError, match="stiffness must be fixed"):
        fit_output_error(t, np.cos(t), ["viscous"], {})
    with pytest.raises(UsageError, match="1-D arrays of one length"):
        fit_output_error(t, np.cos(t)[:50], ["viscous"], {"stiffness": 30.0})


def test_terms_cover_the_plant_vector():
    assert sorted(TERMS.values()) == sorted(set(range(plant.N_PARAMETERS)) - {plant.DRIVE})


def test_split_segments():
    t = np.arange(0, 100, 0.01)
    slices = split_segments(t, 20.0)
    assert len(slices) == 5 and slices[0].start == 0 and slices[-1].stop == t.shape[0]
    assert split_segments(t, None) == [slice(0, t.shape[0])]


def test_whiteness_statistics():
    rng = np.random.default_rng(0)
    white = rng.normal(size=5000)
    q, lags, p = ljung_box(white)
    assert lags == 20 and p > 0.01
    correlated = np.convolve(white, np.ones(20) / 20, mode="same")
    assert ljung_box(correlated)[2] < 1e-10
    assert effective_sample_size(white) > 4000
    assert effective_sample_size(correlated) < 500


@pytest.mark.parametrize("phi", [0.0, 0.3, 0.6, 0.9, 0.97])
def test_the_effective_sample_size_of_an_ar1_series_is_its_closed_form(phi):
    """For x_k = phi x_(k-1) + e_k the autocorrelation at lag j is phi^j, so
    n_eff = n / (1 + 2 sum phi^j) = n (1 - phi) / (1 + phi)."""
    n = 200_000
    rng = np.random.default_rng(int(phi * 100))
    e = rng.normal(size=n)
    x = np.empty(n)
    x[0] = e[0] / np.sqrt(1 - phi**2)
    for k in range(1, n):
        x[k] = phi * x[k - 1] + e[k]
    expected = n * (1 - phi) / (1 + phi)
    assert effective_sample_size(x) == pytest.approx(expected, rel=0.06 if phi < 0.95 else 0.15)


def test_the_effective_sample_size_is_at_most_n_and_n_for_white_noise():
    rng = np.random.default_rng(1)
    white = rng.normal(size=50_000)
    assert 0.9 * 50_000 < effective_sample_size(white) <= 50_000
    alternating = np.tile([1.0, -1.0], 1000)  # negative correlation counts as no correlation
    assert effective_sample_size(alternating) == 2000
    assert effective_sample_size(np.zeros(100)) == 100


def test_a_jacobian_kept_per_segment_gives_the_dense_fit(monkeypatch):
    """Over `DENSE_JACOBIAN_BYTES` the normal equations are summed segment by segment
    (10 minutes at 1 kHz would need 300 MB dense): the same fit to the solver's precision."""
    import rig.identify.fit as fit_module

    truth = coulomb_truth()
    record = make_record(truth, duration_s=60.0, rate_hz=250.0, theta0=1.5, seed=3)
    terms = ["stiffness", "viscous", "coulomb"]
    dense = fit_output_error(record.t, record.theta, terms, {"stiffness": 25.0}, segment_s=12.0)
    monkeypatch.setattr(fit_module, "DENSE_JACOBIAN_BYTES", 0)
    blocks = fit_output_error(record.t, record.theta, terms, {"stiffness": 25.0}, segment_s=12.0)
    assert len(blocks.segment_slices) == len(dense.segment_slices) == 5
    for name in terms:
        assert blocks.values[name] == pytest.approx(dense.values[name], rel=1e-7)
        assert blocks.stderr[name] == pytest.approx(dense.stderr[name], rel=1e-5)
    assert blocks.sigma == pytest.approx(dense.sigma, rel=1e-9)
    np.testing.assert_allclose(blocks.covariance, dense.covariance, rtol=1e-4, atol=1e-3 * np.abs(dense.covariance).max())


def test_the_segment_jacobian_is_the_dense_one_by_blocks():
    from rig.identify.fit import _Problem, _SegmentJacobian

    record = make_record(coulomb_truth(), duration_s=20.0, rate_hz=200.0, seed=5)
    cuts = [slice(0, 1500), slice(1500, 2800), slice(2800, 4001)]
    segments = [(record.t[s], record.theta[s]) for s in cuts]
    base = plant.PlantParameters.for_uniform_bar(0.5).vector()
    problem = _Problem(segments, ("viscous", "coulomb"), base, [5, 5, 5])
    x = np.array([0.06, 0.04] + [v for s in cuts for v in (record.theta[s.start], 0.0)])
    upper = np.full(x.shape, np.inf)
    dense = problem.jacobian(x, upper)
    problem.dense = False
    blocks = problem.jacobian(x, upper)
    assert isinstance(blocks, _SegmentJacobian) and blocks.shape == dense.shape
    r = np.random.default_rng(1).normal(size=dense.shape[0])
    A, g = blocks.normal_equations(r)
    np.testing.assert_allclose(A, dense.T @ dense, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(g, dense.T @ r, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(blocks.column_norms(), np.linalg.norm(dense, axis=0), rtol=1e-12)
    assert np.count_nonzero(dense[:1500, 4:]) == 0  # segment 0's rows: no other segment's columns


def test_a_record_fitted_whole_is_shared_not_copied():
    record = make_record(coulomb_truth(), duration_s=8.0, rate_hz=250.0, seed=2)
    first = fit_output_error(record.t, record.theta, ["viscous", "coulomb"], coulomb_truth())
    second = fit_output_error(record.t, record.theta, ["viscous"], coulomb_truth())
    for fit in (first, second):
        assert np.shares_memory(fit.t, record.t) and np.shares_memory(fit.measured, record.theta)
        assert not fit.measured.flags.writeable  # read only: no fit can change the recording
    np.testing.assert_array_equal(first.residuals, first.measured - first.simulated)


def _reference_jacobian(problem, x, upper):
    """The forward-difference Jacobian written out plainly: every column from its own
    simulations, one segment at a time, nothing remembered, no thread."""
    h = problem.steps(x, upper)
    k = problem.n_terms
    p0 = problem.vector(x)
    J = np.zeros((problem.offsets[-1], x.shape[0]))
    for i, (t, _a) in enumerate(problem.segments):
        rows = slice(problem.offsets[i], problem.offsets[i + 1])
        ic = k + 2 * i

        def sim(theta0, omega0, p, t=t, substeps=problem.substeps[i]):
            return plant.simulate_clamped(t, theta0, omega0, p, substeps) + p[plant.ANGLE_OFFSET]

        at = sim(x[ic], x[ic + 1], p0)
        J[rows, ic] = (sim(x[ic] + h[ic], x[ic + 1], p0) - at) / h[ic]
        J[rows, ic + 1] = (sim(x[ic], x[ic + 1] + h[ic + 1], p0) - at) / h[ic + 1]
        for j in range(k):
            p = p0.copy()
            p[problem.index[j]] += h[j]
            J[rows, j] = (sim(x[ic], x[ic + 1], p) - at) / h[j]
    return J


@pytest.mark.parametrize("threads", [1, 2, 3, 8])
def test_the_jacobian_on_threads_is_the_plain_one_to_the_last_bit(threads):
    """Rows shared out over threads (several per segment, or whole segments), with and
    without the simulation just made at x reused: the same bytes as the plain loop."""
    from rig.identify.fit import _Problem

    record = make_record(coulomb_truth(), duration_s=20.0, rate_hz=200.0, seed=5)
    cuts = [slice(0, 1500), slice(1500, 2800), slice(2800, 4001)]
    segments = [(record.t[s], record.theta[s]) for s in cuts]
    base = plant.PlantParameters.for_uniform_bar(0.5).vector()
    x = np.array([0.06, 0.04] + [v for s in cuts for v in (record.theta[s.start], 0.0)])
    upper = np.full(x.shape, np.inf)
    expected = _reference_jacobian(_Problem(segments, ("viscous", "coulomb"), base, [5, 4, 5]), x, upper)
    for remembered in (False, True):
        problem = _Problem(segments, ("viscous", "coulomb"), base, [5, 4, 5], threads_to_use=threads)
        if remembered:
            problem.simulate(x)
        got = problem.jacobian(x, upper)
        assert got.tobytes() == expected.tobytes(), (threads, remembered)
        problem.dense = False
        blocks = problem.jacobian(x, upper)
        for i, block in enumerate(blocks.blocks):
            rows = slice(problem.offsets[i], problem.offsets[i + 1])
            columns = [*range(2), 2 + 2 * i, 3 + 2 * i]
            assert block.tobytes() == np.ascontiguousarray(expected[rows][:, columns]).tobytes()


def test_a_remembered_simulation_is_given_only_for_the_same_point_and_still_counted():
    from rig.identify.fit import _Problem

    record = make_record(coulomb_truth(), duration_s=8.0, rate_hz=200.0, seed=4)
    base = plant.PlantParameters.for_uniform_bar(0.5).vector()
    problem = _Problem([(record.t, record.theta)], ("viscous", "coulomb"), base, [5], threads_to_use=1)
    x = np.array([0.06, 0.04, record.theta[0], 0.0])
    first = problem.simulate(x).copy()
    moved = x.copy()
    moved[1] *= 1.01  # another point: a new simulation
    other = problem.simulate(moved)
    again = problem.simulate(x)
    assert again.tobytes() == first.tobytes()
    assert other.tobytes() != first.tobytes()
    assert problem.steps_spent == 3 * problem.steps_per_simulation  # the budget counts every call


def test_a_fit_on_threads_is_the_serial_fit_to_the_last_bit(monkeypatch):
    import rig.identify.fit as fit_module

    record = make_record(coulomb_truth(), duration_s=40.0, rate_hz=250.0, theta0=1.4, seed=8)
    terms = ["stiffness", "viscous", "coulomb"]
    for dense_limit in (fit_module.DENSE_JACOBIAN_BYTES, 0):
        monkeypatch.setattr(fit_module, "DENSE_JACOBIAN_BYTES", dense_limit)
        fits = [
            fit_output_error(record.t, record.theta, terms, {"stiffness": 25.0}, segment_s=12.0, threads=n)
            for n in (1, 2)
        ]
        serial, threaded = fits
        assert len(serial.segment_slices) > 1
        assert serial.integration_steps == threaded.integration_steps
        assert serial.simulated.tobytes() == threaded.simulated.tobytes()
        assert serial.covariance.tobytes() == threaded.covariance.tobytes()
        assert [serial.values[n] for n in terms] == [threaded.values[n] for n in terms]
