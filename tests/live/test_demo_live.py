"""`rig demo --live`: one server for the whole demo, handed to the record and balance steps."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rig.cli import main
from rig.commands import demo
from rig.live import options

from .conftest import ROOT
from .wsclient import SpecClient


def test_the_steps_that_talk_to_the_rig_share_the_demos_server(monkeypatch, tmp_path, port, capsys):
    seen = []

    def fake_step(step):  # what each step's `open_live` gets: the demo's server, borrowed
        args = step.argv
        spec = args[args.index("--live") + 1] if "--live" in args else None
        live = options.open_live(spec, command=args[0])
        seen.append((step.name, None if live is None else live.url, type(live).__name__))
        if live is not None:
            live.close()  # a step's close leaves the shared server running
        step.outcome, step.summary = "ok", "done"

    monkeypatch.setattr(demo, "_run_step", fake_step)
    assert main(["demo", "--out", str(tmp_path / "demo"), "--live", str(port)]) == 0
    url = f"ws://127.0.0.1:{port}"
    assert seen == [
        ("record", url, "_Borrowed"),
        ("record drive steps", url, "_Borrowed"),
        ("identify", None, "NoneType"),
        ("lqr", None, "NoneType"),
        ("balance", url, "_Borrowed"),
        ("diagnose", None, "NoneType"),
    ]
    err = capsys.readouterr().err
    assert f"rig demo: live view on {url}" in err and "runs at real speed" in err
    assert options._shared == {}  # closed with the demo


@pytest.mark.slow
def test_the_whole_demo_live(port, tmp_path):
    client = SpecClient(f"ws://127.0.0.1:{port}", connect_timeout_s=60)
    result = subprocess.run(
        [sys.executable, "-m", "rig.cli", "demo", "--out", str(tmp_path / "demo"), "--balance-seconds", "2", "--json", "--live", str(port)],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )
    assert result.returncode == 0, result.stderr
    assert all(s["outcome"] == "ok" for s in json.loads(result.stdout)["steps"])
    assert client.wait_closed(30) and client.error is None
    assert {"/telemetry", "/link", "/events", "/balance/tick"} <= set(client.messages)
