"""`rig balance --out`: an existing file is refused unless --force; default names never collide."""

from __future__ import annotations

import json
import time

from rig.cli import main
from rig.logio import read_metadata

RUN = ["balance", "--sim", "--duration", "0.2", "--json"]


def test_an_existing_log_is_refused_without_force(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    log.write_bytes(b"an earlier run")
    assert main([*RUN, "--out", str(log)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(log) in err and "--force" in err
    assert log.read_bytes() == b"an earlier run"


def test_force_overwrites_the_log(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    log.write_bytes(b"an earlier run")
    assert main([*RUN, "--out", str(log), "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["log"] == str(log)
    assert read_metadata(log)["balance"]["outcome"] == "balanced"


def test_default_log_names_in_the_same_second_do_not_collide(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(time, "strftime", lambda fmt, t=None: "20260101T000000Z")
    logs = []
    for _ in range(2):
        assert main(RUN) == 0
        logs.append(json.loads(capsys.readouterr().out)["log"])
    assert logs == ["logs/balance-20260101T000000Z.mcap", "logs/balance-20260101T000000Z-2.mcap"]
    assert all(read_metadata(tmp_path / p)["balance"]["outcome"] == "balanced" for p in logs)


def test_a_default_name_taken_meanwhile_moves_on_to_the_next(tmp_path):
    from rig.commands.balance import _open_log

    taken = tmp_path / "balance-X.mcap"
    taken.write_bytes(b"another process")
    log = _open_log(taken, "balance-X", force=True)
    try:
        assert log.path == str(tmp_path / "balance-X-2.mcap")
    finally:
        log.close()
    assert taken.read_bytes() == b"another process"
