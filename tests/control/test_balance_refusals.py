"""`rig balance` refuses bad arguments before it connects or creates its log."""

from __future__ import annotations

import pytest

from rig.cli import main


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--sim", "--duration", "2", "--fault", "push@5"], "--fault push@5"),
        (["--sim", "--duration", "2", "--fault", "link_down@2"], "--fault link_down@2"),
        (["--sim", "--fault", "shove@1"], "unknown fault 'shove'"),
        (["--port", "/dev/ttyUSB-not-a-pty", "--lift"], "--lift works only on the simulated rig"),
        (["--port", "/dev/ttyUSB-not-a-pty", "--fault", "push@1"], "--fault works only on the simulated rig"),
    ],
)
def test_refused_runs_name_the_argument_and_leave_no_log(argv, message, tmp_path, capsys):
    log = tmp_path / "refused.mcap"
    assert main(["balance", *argv, "--out", str(log)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert not log.exists()


def test_a_fault_beyond_the_config_duration_is_refused(tmp_path, capsys):
    config = tmp_path / "balance.yaml"
    config.write_text("duration_s: 3.0\n")
    argv = ["balance", "--sim", "--balance-config", str(config), "--fault", "push@4", "--out", str(tmp_path / "r.mcap")]
    assert main(argv) == 2
    assert "within the --duration of 3 s" in capsys.readouterr().err
    assert not (tmp_path / "r.mcap").exists()


def test_a_refused_default_log_is_not_created(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["balance", "--sim", "--duration", "1", "--fault", "push@1"]) == 2
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_a_pyserial_url_is_left_to_the_rig_to_say_whether_it_is_simulated(tmp_path, capsys):
    log = tmp_path / "url.mcap"
    assert main(["balance", "--port", "socket://127.0.0.1:9", "--lift", "--out", str(log)]) != 0
    err = capsys.readouterr().err
    assert "--lift works only" not in err and "rig balance: error:" in err
    assert not log.exists()


@pytest.mark.parametrize("name", ["victim.csv", "balance.yaml", "log", "tick.MCAP.bak"])
@pytest.mark.parametrize("force", [False, True])
def test_the_log_must_be_an_mcap_file_and_nothing_there_is_touched(name, force, tmp_path, capsys):
    log = tmp_path / name
    log.write_text("t,alpha\n0,0.1\n")
    code = main(["balance", "--sim", "--lift", "--duration", "0.5", "--out", str(log), *(["--force"] if force else [])])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "must be an .mcap file" in err and len(err.splitlines()) == 1, err
    assert log.read_text() == "t,alpha\n0,0.1\n"
