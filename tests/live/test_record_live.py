"""`rig record --live`: the recorder's channels, as its MCAP file holds them, to a Foxglove client."""

from __future__ import annotations

import json
import time

from rig.cli import main
from rig.live.options import shared
from rig.logio import read_metadata

from .mcapcheck import check_against_the_file
from .wsclient import SpecClient


def test_record_serves_its_mcap_channels(port, tmp_path, capsys):
    out = tmp_path / "free.mcap"
    # the server is opened here and shared with the command (as `rig demo --live` does), so
    # that the client is connected before the recording starts and the end is not cut off
    with shared(str(port), command="test") as server:
        client = SpecClient(f"ws://127.0.0.1:{port}")
        assert client.connected.wait(15), client.error
        code = main(["record", "--sim", "--duration", "1", "--out", str(out), "--json", "--live", str(port)])
        captured = capsys.readouterr()
        assert code == 0, captured.err
        server.flush()
        time.sleep(0.5)
    summary = json.loads(captured.out)
    assert client.wait_closed(15) and client.error is None
    assert {c["topic"] for c in client.channels.values()} == {"/telemetry", "/link", "/events"}
    for topic in ("/telemetry", "/link", "/events"):
        received, expected = check_against_the_file(client, out, topic)
        assert len(received) >= 0.99 * len(expected)
    assert len(client.messages["/telemetry"]) > 1000
    live = read_metadata(out)["live"]
    assert live["dropped"] == "0" and summary["live"]["dropped"] == 0
    assert summary["live"]["published"] >= int(live["published"]) > 1000
    assert "--live with --sim: the simulated rig runs at real speed" in captured.err
    assert f"rig record: note: live view ws://127.0.0.1:{port}:" in captured.err
