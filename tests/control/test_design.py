"""LQR design: closed-form answers, python-control vs SciPy, ZOH, delay, delay margin."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from rig.control.design import (
    augment_delay,
    closed_loop_eigenvalues,
    continuous_lqr,
    design_lqr,
    discrete_lqr,
    zoh,
)
from rig.errors import ModelError, UsageError
from rig.plant import PlantParameters, linearise_upright
from tests.control.helpers import nominal_design


def test_double_integrator_continuous_lqr_matches_closed_form():
    # x'' = u, Q = I, R = 1: Riccati solution P = [[sqrt3, 1], [1, sqrt3]], K = [1, sqrt3]
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, eig = continuous_lqr(A, B, np.eye(2), np.eye(1))
    np.testing.assert_allclose(K, [[1.0, math.sqrt(3.0)]], rtol=1e-9)
    # closed loop s^2 + sqrt3 s + 1: s = (-sqrt3 +- j) / 2
    np.testing.assert_allclose(sorted(eig, key=lambda z: z.imag), [(-math.sqrt(3) - 1j) / 2, (-math.sqrt(3) + 1j) / 2], atol=1e-9)


def test_scalar_discrete_lqr_matches_closed_form():
    # x+ = 2x + u, q = r = 1: P = 1 + 4P/(1+P) -> P = 2 + sqrt5, K = 2P/(1+P)
    P = 2.0 + math.sqrt(5.0)
    K, eig = discrete_lqr(np.array([[2.0]]), np.array([[1.0]]), np.eye(1), np.eye(1))
    assert K[0, 0] == pytest.approx(2.0 * P / (1.0 + P), rel=1e-9)
    assert eig[0] == pytest.approx(2.0 - 2.0 * P / (1.0 + P), rel=1e-9)


def test_continuous_gain_agrees_with_scipy_care_on_the_pendulum():
    design = nominal_design()
    Q = np.diag(design.q)
    R = np.array([[design.r]])
    P = scipy.linalg.solve_continuous_are(design.A, design.B, Q, R)
    np.testing.assert_allclose(design.K_continuous, np.linalg.solve(R, design.B.T @ P), rtol=1e-7)


def test_discrete_gain_agrees_with_scipy_dare_on_the_augmented_plant():
    design = nominal_design()
    Qa = scipy.linalg.block_diag(np.diag(design.q), np.zeros((1, 1)))
    R = np.array([[design.r]])
    P = scipy.linalg.solve_discrete_are(design.Aa, design.Ba, Qa, R)
    Ba = design.Ba
    K = np.linalg.solve(R + Ba.T @ P @ Ba, Ba.T @ P @ design.Aa)
    np.testing.assert_allclose(design.K_discrete, K, rtol=1e-6, atol=1e-9)


def test_zoh_matches_scipy_cont2discrete():
    A, B = linearise_upright(PlantParameters.for_uniform_bar(0.4, drive_per_s=15.0, viscous_per_s=0.3))
    Ad, Bd = zoh(A, B, 2e-3)
    Ad2, Bd2, *_ = scipy.signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), 2e-3, method="zoh")
    np.testing.assert_allclose(Ad, Ad2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Bd, Bd2, rtol=1e-10, atol=1e-12)


def test_augmentation_delays_the_input_by_one_sample():
    Ad, Bd = np.array([[1.0]]), np.array([[1.0]])
    Aa, Ba = augment_delay(Ad, Bd)
    z = np.zeros((2, 1))
    z = Aa @ z + Ba * 1.0  # u_0 = 1 goes into the delay state only
    assert z[0, 0] == 0.0
    z = Aa @ z  # ... and reaches the plant at the next step
    assert z[0, 0] == 1.0


def test_design_is_stable_and_its_eigenvalues_are_those_of_the_loop():
    design = nominal_design()
    assert design.stable and design.verdict == "stable"
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(design.Aa - design.Ba @ design.K_discrete)), np.sort_complex(design.eig_discrete), atol=1e-9
    )
    # the upright open loop is unstable (sqrt(k) = 5.4 1/s): the verdict is about the feedback
    assert np.max(np.linalg.eigvals(design.A).real) > 5.0


def _stable_with_extra_delay(design, samples: int) -> bool:
    """Closed loop with ``samples`` more one-sample delays between controller and plant."""
    n = design.Aa.shape[0]
    size = n + samples
    M = np.zeros((size, size))
    M[:n, :n] = design.Aa
    # the controller output enters a chain of delays before the augmented plant's u_prev
    if samples == 0:
        M[:n, :n] -= design.Ba @ design.K_discrete
    else:
        M[n - 1, :] = 0.0
        M[n - 1, size - 1] = 1.0
        M[n, :n] = -design.K_discrete
        for j in range(1, samples):
            M[n + j, n + j - 1] = 1.0
    return bool(np.max(np.abs(np.linalg.eigvals(M))) < 1.0)


@pytest.mark.parametrize("rate_hz", [200.0, 1000.0])
def test_delay_margin_is_where_the_loop_goes_unstable(rate_hz):
    design = nominal_design(rate_hz)
    margin_samples = design.delay_margin_s * rate_hz
    assert math.isfinite(margin_samples) and margin_samples > 1.0
    below = int(math.floor(margin_samples * 0.9))
    above = int(math.ceil(margin_samples * 1.1))
    assert _stable_with_extra_delay(design, below)
    assert not _stable_with_extra_delay(design, above)


def test_continuous_delay_margin_is_close_to_the_sampled_one_at_1khz():
    design = nominal_design(1000.0)
    assert design.delay_margin_continuous_s == pytest.approx(design.delay_margin_s, rel=0.05)


def test_coulomb_friction_cannot_be_designed_on():
    with pytest.raises(ModelError, match="Coulomb"):
        design_lqr(PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06, coulomb_rad_s2=0.04), 1000.0, (1, 0, 1, 0), 1.0)


def test_bad_weights_and_rates_are_usage_errors():
    params = PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.2)
    with pytest.raises(UsageError, match="Q must be 4"):
        design_lqr(params, 1000.0, (1.0, 2.0), 1.0)
    with pytest.raises(UsageError, match="R must be positive"):
        design_lqr(params, 1000.0, (1, 0, 1, 0), 0.0)
    with pytest.raises(UsageError, match="rate"):
        design_lqr(params, -5.0, (1, 0, 1, 0), 1.0)


def test_robust_to_20_percent_errors_in_a_l_c1_linear_check():
    design = nominal_design()
    nominal = design.params
    for fa in (0.8, 1.0, 1.2):
        for fl in (0.8, 1.0, 1.2):
            for fc in (0.8, 1.0, 1.2):
                true = PlantParameters.for_uniform_bar(
                    nominal.equivalent_length_m * fl, drive_per_s=nominal.drive_per_s * fa, viscous_per_s=nominal.viscous_per_s * fc
                )
                assert np.max(np.abs(closed_loop_eigenvalues(design, true))) < 1.0, (fa, fl, fc)


@pytest.mark.parametrize("function", ["lqr", "dlqr"])
def test_a_riccati_failure_is_said_in_our_words_not_the_librarys(monkeypatch, function):
    import control

    from rig.control import design
    from rig.errors import ModelError

    library_text = "The associated symplectic pencil has eigenvalues too close to the unit circle"

    def fails(*_args, **_kwargs):
        raise ValueError(library_text)

    monkeypatch.setattr(control, function, fails)
    solve = design.continuous_lqr if function == "lqr" else design.discrete_lqr
    with pytest.raises(ModelError) as caught:
        solve(np.eye(2), np.ones((2, 1)), np.eye(2), np.eye(1))
    message = str(caught.value)
    assert library_text not in message and "the Riccati equation has no stabilising solution" in message
