"""The catalogue of candidate effects: which apply, their bounds and starting values."""

from __future__ import annotations

import math

import pytest

from rig.diagnose import catalogue
from rig.errors import UsageError
from rig.identify.fit import TERMS
from rig.synthetic import base_plant, hidden_effect_record, with_effects


def names(candidates):
    return [c.name for c in candidates]


def test_every_candidate_is_made_of_fit_terms_and_the_issue_list_is_there():
    assert set(names(catalogue.CATALOGUE)) >= {
        "coulomb", "quadratic_drag", "stribeck", "cubic", "angle_offset", "torque_bias", "natural_frequency",
    }
    for c in catalogue.CATALOGUE:
        assert set(c.terms) <= set(TERMS)
        assert c.meaning and c.signature


def test_applicable_leaves_out_what_is_free_and_stribeck_without_coulomb():
    linear = names(catalogue.applicable(("stiffness", "viscous")))
    assert "natural_frequency" not in linear and "stribeck" not in linear and "coulomb" in linear
    fixed_k = names(catalogue.applicable(("viscous", "coulomb")))
    assert "natural_frequency" in fixed_k and "stribeck" in fixed_k and "coulomb" not in fixed_k


def test_bounds_keep_the_terms_physical():
    assert catalogue.candidate("cubic").bounds(3.0) == {"cubic": (0.0, math.inf)}
    lo, hi = catalogue.candidate("stribeck").bounds(3.0)["stribeck_velocity"]
    assert 0 < lo < hi == 3.0


def test_starts_begin_at_the_current_solution_and_the_assumed_stiffness():
    fixed = {"stiffness": 29.43, "coulomb": 0.0}
    (start,) = catalogue.start_mappings(catalogue.candidate("natural_frequency"), {"viscous": 0.05}, fixed, 2.0)
    assert start == {"viscous": 0.05, "stiffness": 29.43}
    starts = catalogue.start_mappings(catalogue.candidate("stribeck"), {"viscous": 0.05, "coulomb": 0.03}, fixed, 2.0)
    assert len(starts) >= 2 and len({s["stribeck_velocity"] for s in starts}) == len(starts)
    assert all(s["coulomb"] == 0.03 for s in starts)


def test_unknown_names_are_usage_errors():
    with pytest.raises(UsageError, match="unknown effect 'friction'"):
        catalogue.candidate("friction")
    with pytest.raises(UsageError, match="unknown hidden effect"):
        with_effects(base_plant(), "gremlins")
    with pytest.raises(UsageError, match="noise_rad"):
        hidden_effect_record(base_plant(), noise_rad=-1.0)
