"""Fit results read like lmfit's: one name per parameter, a summary with units and the
statistics a reader needs, a short repr, an HTML table, impossible estimates flagged;
and results written with the paper's c1/c2 (and k) still read by name."""

from __future__ import annotations

import numpy as np
import pytest

from rig import plant
from rig.commands.identify import format_identification
from rig.identify import identify_record
from rig.identify.models import ModelResult
from rig.identify.paper import PaperFit
from rig.identify.summary import correlations
from rig.parameters import PAPER_MODELS, model_entry
from tests.identify.synthetic import PAPER_COULOMB, make_record

TRUTH = plant.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)


@pytest.fixture(scope="module")
def ident():
    record = make_record(TRUTH, duration_s=6.0, rate_hz=500.0, theta0=1.0, seed=21)
    return identify_record(record)


def test_every_model_is_keyed_by_the_parameter_names_with_units(ident):
    for name, model in ident.models.items():
        assert list(model.params) == ["stiffness", *PAPER_MODELS[name]]
        assert set(model.stderr) == set(model.reliable) == set(model.params)  # k fitted: it has an error too
        assert model.k == model.params["stiffness"]
        assert model.units["stiffness"] == "1/s^2" and model.units["viscous"] == "1/s"
    assert ident.models["coulomb"].symbols == {"c1": "viscous", "c2": "coulomb"}
    assert ident.models["cubic"].units["cubic"] == "s/rad^2"
    p = ident.models["coulomb"].plant_parameters()
    assert p.coulomb_rad_s2 == ident.models["coulomb"].params["coulomb"]
    assert p.stiffness_per_s2 == ident.models["coulomb"].params["stiffness"]


def test_repr_is_one_short_line_and_holds_no_arrays(ident):
    for text in (repr(ident), *(repr(m) for m in ident.models.values()), repr(ident.models["coulomb"].fit)):
        assert "\n" not in text and len(text) < 200 and "array" not in text
    assert "coulomb sigma=" in repr(ident)


def test_summary_reports_values_errors_units_statistics_and_correlations(ident):
    model = ident.models["coulomb"]
    text = model.summary()
    fit = model.fit
    for line in (
        "coulomb (c2):",
        "viscous (c1):",
        "stiffness (k):",
    ):
        assert line in text
    coulomb_line = next(line for line in text.splitlines() if "coulomb (c2):" in line)
    assert f"{model.params['coulomb']:.6g} +- {model.stderr['coulomb']:.3g} rad/s^2" in coulomb_line
    assert f"sigma              = {model.sigma:.4g} rad" in text
    assert f"p = {fit.ljung_box_p:.3g}" in text
    aic = fit.n_effective * np.log(model.sigma**2) + 2 * fit.n_fitted
    assert f"AIC                = {aic:.6g}" in text
    assert f"BIC                = {fit.bic:.6g}" in text  # the BIC diagnose ranks by
    # viscous and Coulomb friction trade against each other on one decay: shown
    i, j = fit.columns.index("viscous"), fit.columns.index("coulomb")
    r = fit.covariance[i, j] / np.sqrt(fit.covariance[i, i] * fit.covariance[j, j])
    assert r < -0.9 and f"C(viscous, coulomb) = {r:+.3f}" in text
    whole = ident.summary()
    assert whole.count("[[Model]]") == 3 and f"{ident.k:.6g} 1/s^2" in whole


def test_correlations_are_those_above_the_threshold():
    cov = np.array([[1.0, 0.9, 0.1], [0.9, 1.0, -0.85], [0.1, -0.85, 1.0]])
    assert correlations(cov, ("a", "b", "c")) == [("a", "b", 0.9), ("b", "c", -0.85)]
    assert correlations(cov, ("a", "b", "c"), shown=0.95) == []
    assert correlations(np.full((2, 2), np.nan), ("a", "b")) == []


def test_html_is_a_table_of_every_parameter(ident):
    page = ident._repr_html_()
    assert page.count("<table>") == 3
    for name in ("stiffness", "viscous", "coulomb", "cubic"):
        assert f"<td>{name}</td>" in page
    assert "<td>rad/s^2</td>" in ident.models["coulomb"]._repr_html_()


def _paper_model(coulomb: float) -> ModelResult:
    fit = PaperFit(("viscous", "coulomb"), {"viscous": -0.073, "coulomb": coulomb}, {"viscous": 0.01, "coulomb": 0.02},
                   2.5e-3, (1.0, 0.0), np.zeros(3), np.zeros(3), 1.0, "curve_fit converged")
    return ModelResult(
        name="coulomb", params={"stiffness": 29.43, "viscous": -0.073, "coulomb": coulomb},
        stderr={"viscous": 0.01, "coulomb": 0.02}, reliable={"viscous": True, "coulomb": True}, sigma=2.5e-3,
        initial_state=(1.0, 0.0), ljung_box=None, ljung_box_p=None, elapsed_s=1.0, fit=fit,
    )


def test_negative_friction_is_flagged_in_notes_summary_html_and_table(ident):
    model = _paper_model(-0.273)
    assert model.impossible() == [
        "viscous = -0.073 1/s is impossible: viscous friction (a passive bearing dissipates) must be at least 0",
        "coulomb = -0.273 rad/s^2 is impossible: Coulomb (dry) friction must be at least 0",
    ]
    assert model.impossible()[1] in model.notes and model.to_json()["notes"] == model.notes
    assert "<- coulomb = -0.273 rad/s^2 is impossible" in model.summary()
    assert 'style="color:#b00"' in model._repr_html_()
    assert "(not available: the paper's procedure gives no covariance)" in model.summary()
    ident.models["paper-like"] = model
    try:
        table = format_identification(ident)
    finally:
        del ident.models["paper-like"]
    row = next(line for line in table.splitlines() if line.strip().startswith("coulomb") and "-0.273" in line)
    assert "-0.273 +- 0.02 !" in row and "-0.073 +- 0.01 !" in row
    assert "note (coulomb): coulomb = -0.273 rad/s^2 is impossible" in table


def test_a_positive_estimate_is_not_flagged():
    assert _paper_model(0.04).impossible() == ["viscous = -0.073 1/s is impossible: viscous friction (a passive bearing dissipates) must be at least 0"]


def test_the_table_has_a_named_column_with_its_unit_per_parameter(ident):
    lines = format_identification(ident).splitlines()
    header = next(line for line in lines if line.strip().startswith("model"))
    for head in ("stiffness (1/s^2)", "viscous (1/s)", "coulomb (rad/s^2)", "cubic (s/rad^2)", "sigma (rad)", "LB p"):
        assert head in header
    assert "c1" not in header and "c2" not in header
    cubic = next(line for line in lines if line.strip().startswith("cubic "))
    model = ident.models["cubic"]
    # each value under its own column: the cubic term's cell ends where its header ends
    end = header.index("cubic (s/rad^2)") + len("cubic (s/rad^2)")
    assert cubic[:end].rstrip().endswith(f"{model.params['cubic']:.5g} +- {model.stderr['cubic']:.2g}")
    k_end = header.index("stiffness (1/s^2)") + len("stiffness (1/s^2)")
    assert cubic[:k_end].rstrip().endswith(f"+- {model.stderr['stiffness']:.2g}")  # k with its standard error
    assert any("viscous is the paper's c1" in line for line in lines)


def test_earlier_results_spelled_with_c1_c2_and_k_are_read_by_name():
    old = {"params": {"c1": 0.06, "c2": 0.04}, "stderr": {"c1": 0.001, "c2": 0.002, "k": 0.01}, "k": 29.4,
           "reliable": {"c1": True, "c2": False, "k": True}, "sigma": 1e-3}
    new = {"params": {"stiffness": 29.4, "viscous": 0.06, "coulomb": 0.04},
           "stderr": {"viscous": 0.001, "coulomb": 0.002, "stiffness": 0.01},
           "reliable": {"viscous": True, "coulomb": False, "stiffness": True}, "sigma": 1e-3}
    expected = ({"stiffness": 29.4, "viscous": 0.06, "coulomb": 0.04},
                {"stiffness": 0.01, "viscous": 0.001, "coulomb": 0.002},
                {"stiffness": True, "viscous": True, "coulomb": False})
    assert model_entry("coulomb", old) == expected
    assert model_entry("coulomb", new) == expected
    # the cubic model's c2 is its cubic term; k given by a length has no standard error
    values, stderr, _ = model_entry("cubic", {"params": {"c1": 0.2, "c2": -0.1}, "stderr": {"c1": 0.01, "c2": 0.02}, "k": 29.4})
    assert values == {"stiffness": 29.4, "viscous": 0.2, "cubic": -0.1} and "stiffness" not in stderr
    with pytest.raises(ValueError, match=r"fits.coulomb.params: no coulomb \(nor c2\)"):
        model_entry("coulomb", {"params": {"c1": 0.2}})
    with pytest.raises(ValueError, match="fits.linear.params.viscous: 'x' is not a number"):
        model_entry("linear", {"params": {"viscous": "x"}})
