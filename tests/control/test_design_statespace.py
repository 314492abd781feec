"""`rig.design_lqr` takes what the API returns, and `Design` offers python-control
StateSpace views whose poles are the design's own eigenvalues."""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest

import rig
from rig.errors import ModelError, UsageError
from rig.identify import identify_record
from rig.results import IdentifiedParameters, load_results, plant_config, write_results
from tests.identify.synthetic import PAPER_COULOMB, make_record

TRUTH = rig.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)


@pytest.fixture(scope="module")
def ident():
    return identify_record(make_record(TRUTH, duration_s=5.0, rate_hz=500.0, theta0=1.0, seed=31))


def _same(a, b):
    return np.allclose(np.sort_complex(np.asarray(a, complex)), np.sort_complex(np.asarray(b, complex)), atol=1e-9)


def test_design_from_an_identification_uses_its_cubic_model(ident):
    by_ident = rig.design_lqr(ident, rate_hz=500)
    by_model = rig.design_lqr(ident.models["cubic"], rate_hz=500)
    by_params = rig.design_lqr(ident.models["cubic"].plant_parameters(), rate_hz=500)
    assert np.array_equal(by_ident.K_discrete, by_params.K_discrete)
    assert np.array_equal(by_model.K_discrete, by_params.K_discrete)
    assert by_ident.params.cubic_s_rad2 == ident.models["cubic"].params["cubic"]
    linear = rig.design_lqr(ident.models["linear"], rate_hz=500)
    assert not np.array_equal(linear.K_discrete, by_params.K_discrete)


def test_design_from_a_results_file(tmp_path, ident):
    path = tmp_path / "results.yaml"
    write_results(path, IdentifiedParameters(plant=plant_config(ident.models["cubic"].plant_parameters())))
    design = rig.design_lqr(load_results(path), rate_hz=500)
    assert design.stable and np.allclose(design.K_discrete, rig.design_lqr(ident, rate_hz=500).K_discrete)


def test_an_identification_of_coulomb_alone_says_what_to_fit(ident):
    only = identify_record(make_record(TRUTH, duration_s=4.0, rate_hz=500.0, theta0=1.0, seed=32), ("coulomb",))
    with pytest.raises(ModelError, match=r"only the coulomb model: Coulomb friction cannot be linearised"):
        rig.design_lqr(only)
    with pytest.raises(ModelError, match="Coulomb"):
        rig.design_lqr(ident.models["coulomb"])


@pytest.mark.parametrize("wrong", ["results.yaml", {"viscous": 0.1}, 3.0])
def test_anything_else_is_a_usage_error_naming_its_type(wrong):
    with pytest.raises(UsageError, match=f"cannot design from a {type(wrong).__name__}: give PlantParameters"):
        rig.design_lqr(wrong)


def test_state_space_views_carry_the_designs_matrices_and_poles(ident):
    d = rig.design_lqr(ident, rate_hz=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plant_c, plant_d = d.plant_continuous, d.plant_discrete
        loop_c, loop_d = d.closed_loop_continuous, d.closed_loop_discrete
    for sys_ in (plant_c, plant_d, loop_c, loop_d):
        assert isinstance(sys_, control.StateSpace)
    assert plant_c.isctime() and loop_c.isctime()
    assert plant_d.dt == loop_d.dt == pytest.approx(1e-3)
    assert np.array_equal(plant_c.A, d.A) and np.array_equal(plant_c.B, d.B)
    assert np.array_equal(plant_d.A, d.Aa) and np.array_equal(plant_d.B, d.Ba)
    assert _same(loop_c.poles(), d.eig_continuous)
    assert _same(loop_d.poles(), d.eig_discrete)
    # the upright plant is unstable on its own; the loop is not
    assert np.max(plant_c.poles().real) > 0 and np.all(loop_c.poles().real < 0)
    assert np.all(np.abs(loop_d.poles()) < 1)
    assert plant_c.state_labels == ["x", "x_dot", "alpha", "alpha_dot"]  # alpha from upright
    assert loop_d.state_labels[-1] == "u_prev" and plant_d.input_labels == ["u"]
    # a step in u moves the cart: the open-loop plant's x' settles at u (eq. (1))
    response = control.step_response(plant_c[1, 0], T=np.linspace(0, 1, 200))
    assert response.outputs[-1] == pytest.approx(1.0, rel=1e-3)
