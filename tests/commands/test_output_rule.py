"""The output rule in every command that writes (issue 10, data loss): a file read is never
written, by any name and whatever --force says; what exists needs --force unless it is
ours; missing folders are created and said; the same words everywhere."""

from __future__ import annotations

import os

import pytest

from rig.cli import main
from rig.results import load_results
from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects
from tests.logio.helpers import write_log

REFUSED = "never written, with --force or without"


@pytest.fixture(scope="module")
def short_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "release.csv"
    record = hidden_effect_record(
        with_effects(base_plant(0.5), "coulomb"), rate_hz=250, duration_s=5, theta0_rad=0.9, noise_rad=3e-4, seed=4
    )
    record_to_csv(record, path)
    return path


@pytest.fixture
def lab(tmp_path, monkeypatch, short_csv):
    """cwd = tmp_path/work with data/rec.csv, data/log.mcap, and links to both."""
    work = tmp_path / "work"
    (work / "data").mkdir(parents=True)
    monkeypatch.chdir(work)
    csv = work / "data" / "rec.csv"
    csv.write_bytes(short_csv.read_bytes())
    mcap = work / "data" / "log.mcap"
    write_log(mcap, 1000)
    for source in (csv, mcap):
        os.symlink(source, work / f"sym{source.suffix}")
        os.link(source, work / f"hard{source.suffix}")
    return work


def _aliases(suffix: str, name: str) -> list[str]:
    return [f"data/{name}", f"./data/{name}", f"../work/data/{name}", f"data/../data/{name}", f"sym{suffix}", f"hard{suffix}"]


COMMANDS = {
    # name: (argv writing to OUT, the input's file name, extra flags allowed)
    "identify --out": (lambda out: ["identify", "data/rec.csv", "--out", out], "rec.csv"),
    "identify --drive --out": (lambda out: ["identify", "data/rec.csv", "--drive", "data/rec.csv", "--out", out], "rec.csv"),
    "diagnose --out": (lambda out: ["diagnose", "data/rec.csv", "--out", out], "rec.csv"),
    "export --out": (lambda out: ["export", "data/log.mcap", "--out", out], "log.mcap"),
    "recover --out": (lambda out: ["recover", "data/log.mcap", "--out", out], "log.mcap"),
}


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("force", [False, True])
def test_no_command_writes_its_input_by_any_name(command, force, lab, capsys):
    make, name = COMMANDS[command]
    source = lab / "data" / name
    before = source.read_bytes(), source.stat().st_mtime_ns
    for alias in _aliases(source.suffix, name):
        if "--drive" in command and force:
            continue  # --force needs the free vibration written: covered without it
        argv = make(alias) + (["--force"] if force else [])
        assert main(argv) == 2, (argv, capsys.readouterr())
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and REFUSED in err, (argv, err)
    assert (source.read_bytes(), source.stat().st_mtime_ns) == before


def test_balance_never_writes_its_params_or_configs(lab, capsys, tmp_path):
    params = lab / "results.yaml"
    assert main(["identify", "data/rec.csv", "--length", "0.5", "--model", "cubic", "--out", str(params)]) == 0
    config = lab / "balance.yaml"
    config.write_text("duration_s: 1.0\n")
    sim = lab / "sim.yaml"
    sim.write_text("seed: 3\n")
    os.symlink(sim, lab / "sim-link.yaml")
    capsys.readouterr()
    for argv in (
        ["--params", "results.yaml", "--out", "./results.yaml"],
        ["--balance-config", "balance.yaml", "--out", "balance.yaml"],
        ["--sim-config", "sim.yaml", "--out", "sim-link.yaml"],
    ):
        before = {p: p.read_bytes() for p in (params, config, sim)}
        assert main(["balance", "--sim", *argv, "--force"]) == 2
        err = capsys.readouterr().err
        assert REFUSED in err, err
        assert {p: p.read_bytes() for p in before} == before


def test_diagnose_out_needs_force_and_report_is_checked(lab, capsys):
    taken = lab / "mine.yaml"
    taken.write_text("my notes\n")
    assert main(["diagnose", "data/rec.csv", "--out", "mine.yaml"]) == 2
    assert "already exists; give another name, or --force to replace it" in capsys.readouterr().err
    assert taken.read_text() == "my notes\n"
    assert main(["diagnose", "data/rec.csv", "--force"]) == 2
    assert "give --out FILE too" in capsys.readouterr().err
    picture = lab / "data" / "envelope.png"
    picture.write_bytes(b"not a figure")
    assert main(["diagnose", "data/envelope.png", "--report", "data"]) == 2
    assert "holds the input" in capsys.readouterr().err and picture.read_bytes() == b"not a figure"
    assert main(["diagnose", "data/rec.csv", "--out", "mine.yaml", "--force", "--report", "new/report"]) == 0
    captured = capsys.readouterr()
    assert load_results(taken).model.startswith("linear")
    assert "rig diagnose: created the folder new/report" in captured.err
    assert (lab / "new" / "report" / "report.md").is_file()


def test_identify_updates_only_a_results_file_of_ours(lab, capsys):
    notes = lab / "notes.yaml"
    notes.write_text("plant: [1, 2]\n")
    assert main(["identify", "data/rec.csv", "--out", "notes.yaml"]) == 2
    err = capsys.readouterr().err
    assert "exists and is not a results file of rig" in err and "--force to replace it" in err
    assert notes.read_text() == "plant: [1, 2]\n"
    drive = lab / "steps.csv"
    drive.write_text("t,u,x\n" + "".join(f"{i * 0.01},{0.1 if i > 10 else 0},{0}\n" for i in range(100)))
    assert main(["identify", "--drive", "steps.csv", "--out", "notes.yaml"]) == 2
    assert "not a results file of rig" in capsys.readouterr().err and notes.read_text() == "plant: [1, 2]\n"
    assert main(["identify", "data/rec.csv", "--model", "linear", "--out", "notes.yaml", "--force"]) == 0
    assert load_results(notes).model == "linear"
    capsys.readouterr()
    assert main(["identify", "data/rec.csv", "--model", "cubic", "--out", "notes.yaml"]) == 0  # now ours: merged
    assert load_results(notes).model == "cubic"


@pytest.mark.parametrize(
    "argv, created",
    [
        (["identify", "data/rec.csv", "--model", "linear", "--out", "a/b/results.yaml"], "a/b/results.yaml"),
        (["identify", "data/rec.csv", "--model", "linear", "--plots", "figs/run1"], "figs/run1"),
        (["export", "data/log.mcap", "--out", "a/b/log.csv"], "a/b/log.csv"),
        (["recover", "data/log.mcap", "--out", "a/b/fixed.mcap"], "a/b/fixed.mcap"),
        (["balance", "--sim", "--duration", "0.5", "--out", "a/b/balance.mcap"], "a/b/balance.mcap"),
    ],
)
def test_a_missing_folder_is_created_and_said(argv, created, lab, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    assert code == 0, captured.err
    folder = created.rsplit("/", 1)[0] if "." in created.rsplit("/", 1)[-1] else created  # the one it went into
    assert f"rig {argv[0]}: created the folder {folder}\n" in captured.err
    assert (lab / created).exists()


def test_balance_makes_its_default_log_folder(lab, capsys):
    assert main(["balance", "--sim", "--duration", "0.5"]) == 0
    err = capsys.readouterr().err
    assert "rig balance: created the folder logs" in err
    assert len(list((lab / "logs").glob("balance-*.mcap"))) == 1


def test_export_to_standard_output(lab, capfdbinary):
    assert main(["export", "data/log.mcap", "--out", "-"]) == 0
    captured = capfdbinary.readouterr()
    assert captured.out.startswith(b"t,theta,u,x\n0.000000,")
    assert len(captured.out.splitlines()) == 901
    assert b"wrote 900 rows to standard output" in captured.err
    assert not (lab / "-").exists()
    assert main(["export", "data/log.mcap", "--out", "-", "--force"]) == 2


def test_demo_checks_its_options_and_folder_before_starting(lab, capsys):
    for seconds in ("-1", "0", "nan", "inf", "1e9", "ten"):
        with pytest.raises(SystemExit) as exit_info:
            main(["demo", "--balance-seconds", seconds, "--out", "d"])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("rig demo: error: argument --balance-seconds: ") and err.count("\n") == 1
        assert "not a finite number" in err or "outside its range: above 0 and at most 600 s" in err or "not a number" in err
    assert not (lab / "d").exists()
    (lab / "d").mkdir()
    (lab / "d" / "results.yaml").write_text("mine\n")
    assert main(["demo", "--out", "d"]) == 2
    assert "holds results.yaml already" in capsys.readouterr().err
    assert (lab / "d" / "results.yaml").read_text() == "mine\n"


def test_record_never_writes_a_config_it_reads_and_makes_its_folder(lab, capsys):
    sim = lab / "sim.mcap"  # a config named like a recording, to reach the input check
    sim.write_text("seed: 3\n")
    os.symlink(sim, lab / "link.mcap")
    settings = lab / "rec.mcap"
    settings.write_text("release_timeout_s: 5\n")
    for argv in (["--sim-config", "sim.mcap", "--out", "link.mcap", "--force"], ["--record-config", "rec.mcap", "--out", "./rec.mcap"]):
        assert main(["record", "--sim", *argv]) == 2
        assert REFUSED in capsys.readouterr().err
    assert sim.read_text() == "seed: 3\n" and settings.read_text() == "release_timeout_s: 5\n"
    (lab / "taken.mcap").write_bytes(b"mine")
    assert main(["record", "--sim", "--duration", "0.5", "--out", "taken.mcap"]) == 2
    assert "already exists; give another name, or --force to replace it" in capsys.readouterr().err
    assert main(["record", "--sim", "--duration", "0.5", "--out", "new/run/free.mcap", "--json"]) == 0
    assert "rig record: created the folder new/run\n" in capsys.readouterr().err
    assert (lab / "new" / "run" / "free.mcap").stat().st_size > 0
