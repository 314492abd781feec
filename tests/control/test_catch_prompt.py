"""Without a simulated lift the operator is asked to lift the bar; a miss says "never caught"."""

from __future__ import annotations

import json

from rig.cli import main

PROMPT = "lift the pendulum upright by hand; the controller engages within 0.15 rad"


def _short_catch(tmp_path):
    config = tmp_path / "balance.yaml"
    config.write_text("catch_timeout_s: 0.5\n")
    return str(config)


def test_a_sim_run_that_catches_nothing_says_never_caught(tmp_path, capsys):
    argv = ["balance", "--sim", "--start-angle", "0.02", "--balance-config", _short_catch(tmp_path), "--out", str(tmp_path / "n.mcap")]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert "never caught within 0.5 s" in captured.out
    assert "held 0.00 s" not in captured.out
    assert PROMPT not in captured.err  # --sim starts near upright: nobody is asked to lift


def test_without_lift_the_simulator_says_lift_does_it_and_a_miss_is_not_caught(pty_simulator, tmp_path, capsys):
    argv = ["balance", "--port", pty_simulator, "--rate", "200", "--balance-config", _short_catch(tmp_path)]
    assert main([*argv, "--json", "--out", str(tmp_path / "p.mcap")]) == 1
    captured = capsys.readouterr()
    hint = f"rig balance: {pty_simulator} is the simulated rig, whose pendulum nobody can lift by hand: give --lift"
    assert PROMPT not in captured.err  # the device says it is simulated: no hand will lift it
    assert len([line for line in captured.err.splitlines() if line.startswith(hint)]) == 1
    result = json.loads(captured.out)
    assert result["outcome"] == "aborted" and result["reason"] == "not_caught"
