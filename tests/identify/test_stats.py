"""rig.identify.stats against SciPy, which it stands in for (SciPy's signal module costs a
second to import): the chi-square tail against scipy.stats on a grid, Savitzky-Golay
against scipy.signal.savgol_filter (mode="interp"), and the rolling standard deviation
against a direct computation."""

from __future__ import annotations

import numpy as np
import pytest

from rig.errors import UsageError
from rig.identify.stats import chi2_survival, rolling_std, savgol

scipy_stats = pytest.importorskip("scipy.stats")
scipy_signal = pytest.importorskip("scipy.signal")

DOFS = [1, 2, 3, 5, 10, 20, 50, 100, 400]


@pytest.mark.parametrize("dof", DOFS)
def test_the_chi_square_tail_matches_scipy_on_a_grid(dof):
    # From far below the mean to far into the tail (both branches: the series below a + 1,
    # the continued fraction above), down to p of about 1e-280.
    q = np.unique(np.concatenate([np.linspace(0.0, 4 * dof + 40, 400), dof * np.logspace(-4, 0.8, 200)]))
    ours = np.array([chi2_survival(float(x), dof) for x in q])
    theirs = scipy_stats.chi2.sf(q, dof)
    meaningful = theirs > 1e-280
    np.testing.assert_allclose(ours[meaningful], theirs[meaningful], rtol=1e-9, atol=1e-300)
    assert np.all((ours >= 0) & (ours <= 1))
    assert np.all(np.diff(ours) <= 1e-15)  # a tail never grows with q


def test_the_chi_square_tail_at_its_edges():
    assert chi2_survival(0.0, 5) == 1.0
    assert chi2_survival(-3.0, 5) == 1.0
    assert chi2_survival(1e6, 5) == 0.0
    assert chi2_survival(20.0, 20) == pytest.approx(scipy_stats.chi2.sf(20.0, 20), rel=1e-12)


@pytest.mark.parametrize("window, order", [(5, 2), (7, 3), (11, 3), (21, 2), (31, 4), (9, 0), (101, 3)])
@pytest.mark.parametrize("deriv", [0, 1, 2])
def test_savitzky_golay_matches_scipy(window, order, deriv):
    if deriv > order:
        pytest.skip("a derivative above the order is zero by construction")
    rng = np.random.default_rng(window * 10 + order)
    t = np.arange(400) * 2e-3
    values = np.cos(5.4 * t) * np.exp(-0.3 * t) + rng.normal(0, 1e-3, t.shape)
    delta = 2e-3
    ours = savgol(values, window, order, deriv=deriv, delta=delta)
    theirs = scipy_signal.savgol_filter(values, window, order, deriv=deriv, delta=delta, mode="interp")
    scale = np.max(np.abs(theirs))
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9 * scale)


def test_savitzky_golay_refuses_windows_that_do_not_fit():
    with pytest.raises(UsageError, match="window 8"):
        savgol(np.zeros(20), 8, 2)
    with pytest.raises(UsageError, match="window 21"):
        savgol(np.zeros(20), 21, 2)
    with pytest.raises(UsageError, match="order 5"):
        savgol(np.zeros(20), 5, 5)


@pytest.mark.parametrize("width", [1, 2, 5, 10, 51])
def test_rolling_std_matches_a_direct_window(width):
    rng = np.random.default_rng(width)
    values = np.cumsum(rng.normal(size=300))
    ours = rolling_std(values, width)
    left, right = width // 2, width - 1 - width // 2
    padded = np.concatenate([np.full(left, values[0]), values, np.full(right, values[-1])])
    direct = np.array([np.std(padded[i : i + width]) for i in range(values.shape[0])])
    np.testing.assert_allclose(ours, direct, atol=1e-6 * np.ptp(values))  # running sums: cancellation
