"""`rig record` with an encoder that has counted a full turn: the angle is wrapped first."""

from __future__ import annotations

import json
import math

import pytest

from rig.cli import main
from rig.logio import read_channel, read_events


@pytest.mark.parametrize("turns", [1, -2])
def test_release_is_found_on_the_wrapped_angle(tmp_path, capsys, turns):
    sim = tmp_path / "sim.yaml"
    sim.write_text(f"plant:\n  angle_offset_rad: {turns * 2 * math.pi!r}\n")  # hanging reads a whole turn off
    out = tmp_path / "turned.mcap"
    code = main(["record", "--sim", "--sim-config", str(sim), "--duration", "1", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    assert summary["release_angle_rad"] == pytest.approx(1.0, abs=0.01)  # configs/sim.yaml hold_angle_rad
    assert summary["amplitude_start_rad"] == pytest.approx(1.0, abs=0.03)
    events = read_events(out)
    assert [e.name for e in events][:3] == ["clamped", "sim_hold", "lifted"]  # not lifted at rest
    assert next(e for e in events if e.name == "lifted").detail["angle_rad"] == pytest.approx(1.0, abs=0.01)
    angle = read_channel(out, "/telemetry").values["angle_rad"]
    assert angle[0] == pytest.approx(turns * 2 * math.pi, abs=0.01)  # the log keeps the angle as measured


def test_human_summary_shows_the_wrapped_release_angle(tmp_path, capsys):
    sim = tmp_path / "sim.yaml"
    sim.write_text(f"plant:\n  angle_offset_rad: {2 * math.pi!r}\n")
    code = main(["record", "--sim", "--sim-config", str(sim), "--duration", "1", "--out", str(tmp_path / "t.mcap")])
    out = capsys.readouterr().out
    assert code == 0 and "released at +0.99" in out
