"""Baselines written before the parameters had one name (fits keyed c1, c2 and k) still
check as they did: the same verdicts, the same numbers, as the baseline written now."""

from __future__ import annotations

import json

import pytest
import yaml

from rig import cli
from rig.parameters import PAPER_MODELS
from tests.check.test_command import TRUE, _csv


def _spelled_as_before(path, out):
    """The results file at ``path`` with every paper model's fit in the old spelling."""
    data = yaml.safe_load(path.read_text())
    for name, terms in PAPER_MODELS.items():
        fit = data["fits"].get(name)
        if fit is None:
            continue
        symbols = dict(zip(terms, ("c1", "c2")))
        fit["k"] = fit["params"].pop("stiffness")
        fit["params"] = {symbols[t]: v for t, v in fit["params"].items()}
        for key in ("stderr", "reliable"):
            fit[key] = {("k" if t == "stiffness" else symbols[t]): v for t, v in fit[key].items()}
        fit.pop("units", None)
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


@pytest.mark.parametrize("change, code", [({}, 0), ({"coulomb_rad_s2": 0.04273 * 1.3}, 3)], ids=["ok", "drifted"])
def test_an_earlier_baseline_checks_like_a_new_one(tmp_path, capsys, change, code):
    import dataclasses

    base = _csv(tmp_path / "base.csv", seed=60)
    new = tmp_path / "new.yaml"
    assert cli.main(["identify", str(base), "--out", str(new), "--rig", "bench-1"]) == 0
    old = _spelled_as_before(new, tmp_path / "old.yaml")
    assert "c1" in old.read_text() and "viscous:" not in yaml.safe_dump(yaml.safe_load(old.read_text())["fits"]["coulomb"])
    now = _csv(tmp_path / "now.csv", dataclasses.replace(TRUE, **change), seed=61)
    capsys.readouterr()
    results = []
    for baseline in (new, old):
        assert cli.main(["check", str(now), "--baseline", str(baseline), "--no-history", "--json"]) == code
        results.append(json.loads(capsys.readouterr().out))
    for key in ("verdict", "model"):
        assert results[0][key] == results[1][key]
    for key in ("parameters", "sigma", "baseline_sigma", "amplitude_rad", "window"):
        assert json.dumps(results[0][key], sort_keys=True) == json.dumps(results[1][key], sort_keys=True), key
