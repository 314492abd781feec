"""`rig export FILE.mcap --out OUT.csv`: the CSV the identifier reads, and refusals."""

from __future__ import annotations

import json

import numpy as np

from rig.cli import main
from rig.logio import TELEMETRY_FIELDS, McapLog, load_mcap_record
from rig.records import load_record
from tests.logio.helpers import BASE_NS, damaged_copy, write_balance_log, write_log


def test_export_writes_the_recorded_window(tmp_path, capsys):
    path = tmp_path / "log.mcap"
    write_log(path, 1000)
    csv = tmp_path / "log.csv"
    assert main(["export", str(path), "--out", str(csv)]) == 0
    assert capsys.readouterr().out == f"wrote 900 rows to {csv} (columns t,theta,u,x from {path})\n"
    assert csv.read_text().startswith("t,theta,u,x\n0.000000,")
    np.testing.assert_allclose(load_record(csv).theta, load_mcap_record(path).theta, rtol=1e-9)


def test_export_all_and_json(tmp_path, capsys):
    path = tmp_path / "log.mcap"
    write_log(path, 1000)
    csv = tmp_path / "all.csv"
    assert main(["export", str(path), "--out", str(csv), "--all", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"path": str(csv), "rows": 1000, "columns": ["t", "theta", "u", "x"], "source": str(path)}
    assert len(csv.read_text().splitlines()) == 1001


def test_export_refusals(tmp_path, capsys):
    path = tmp_path / "log.mcap"
    write_log(path, 1000)
    csv = tmp_path / "log.csv"
    csv.write_text("keep")
    assert main(["export", str(path), "--out", str(csv)]) == 2
    assert "--force" in capsys.readouterr().err and csv.read_text() == "keep"
    assert main(["export", str(path), "--out", str(csv), "--force"]) == 0
    capsys.readouterr()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-200])
    assert main(["export", str(cut), "--out", str(tmp_path / "cut.csv")]) == 2
    assert "rig recover" in capsys.readouterr().err
    assert not (tmp_path / "cut.csv").exists()
    assert main(["export", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "x.csv")]) == 2
    assert "no such recording" in capsys.readouterr().err


def test_export_of_a_damaged_recording_is_one_line_naming_recover(tmp_path, capsys):
    path = tmp_path / "log.mcap"
    write_log(path, 3000)
    bad = damaged_copy(path, tmp_path, "frame")
    csv = tmp_path / "bad.csv"
    assert main(["export", str(bad), "--out", str(csv)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rig export: error: {bad}: damaged data: a chunk does not decompress") and err.count("\n") == 1
    assert f"rig recover {bad} --out" in err
    assert not csv.exists()


def test_export_names_the_measured_velocity_column_when_written(tmp_path, capsys):
    path = tmp_path / "v.mcap"
    log = McapLog(path)
    telemetry = log.add_channel("/telemetry", "rig_msgs/msg/Telemetry", TELEMETRY_FIELDS)
    for i in range(10):
        log.write(telemetry, BASE_NS + i * 1_000_000, (5_000_000 + i * 1000, 0.1, 0.0, 0.0, 0.25, 0, 0, i))
    log.close()
    csv = tmp_path / "v.csv"
    assert main(["export", str(path), "--out", str(csv)]) == 0
    assert "(columns t,theta,u,x,v from" in capsys.readouterr().out
    assert csv.read_text().startswith("t,theta,u,x,v\n")


def test_export_into_an_unwritable_directory_names_the_output_not_a_temporary_file(tmp_path, capsys):
    path = tmp_path / "log.mcap"
    write_log(path, 1000)
    assert main(["export", str(path), "--out", "/proc/x.csv"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rig export: error: /proc/x.csv: cannot write in /proc: ") and err.count("\n") == 1
    assert "writing-" not in err and "does not exist" not in err


def test_export_of_a_balance_log(tmp_path, capsys):
    path = tmp_path / "balance.mcap"
    fields = write_balance_log(path, 20)
    csv = tmp_path / "balance.csv"
    assert main(["export", str(path), "--out", str(csv)]) == 0
    assert capsys.readouterr().out == f"wrote 20 rows to {csv} (columns {','.join(fields)} from {path})\n"
    assert len(csv.read_text().splitlines()) == 21
