"""One CLI dialect (rig.arguments, issue 18): --out names every command's primary output,
--history DB the history database, --model the friction model(s); the old names work as
hidden aliases (never in --help, one note on stderr); one error prefix; defaults shown as
values in --help."""

from __future__ import annotations

import argparse
import re

import pytest

from rig import cli
from rig.arguments import aliases, hidden_alias, renamed
from rig.cli import COMMANDS, build_parser

RENAMED = [("balance", "--log", "--out"), ("export", "--csv", "--out"), ("demo", "--out-dir", "--out"),
           ("history", "--db", "--history"), ("identify", "--models", "--model")]


def _parser(command: str) -> argparse.ArgumentParser:
    parser = build_parser(command)
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices[command]


def _help(command: str) -> str:
    return _parser(command).format_help()


@pytest.mark.parametrize("command, old, new", RENAMED)
def test_an_old_name_is_a_hidden_alias_of_the_new_one(command, old, new):
    parser = _parser(command)
    assert aliases(parser)[old] == new
    text = parser.format_help()
    assert re.search(rf"(?<![\w-]){re.escape(new)}(?![\w-])", text)
    assert not re.search(rf"(?<![\w-]){re.escape(old)}(?![\w-])", text), f"{old} shows in rig {command} --help"
    primary = next(a for a in parser._actions if new in a.option_strings)
    alias = next(a for a in parser._actions if old in a.option_strings)
    assert alias.dest == primary.dest and alias.help == argparse.SUPPRESS and alias.type is primary.type


@pytest.mark.parametrize("command, old, new", RENAMED)
def test_the_old_name_parses_to_what_the_new_name_gives(command, old, new):
    parser = _parser(command)
    base = {"export": ["in.mcap"], "identify": ["rec.csv"]}.get(command, [])
    value = {"balance": "x.mcap", "export": "x.csv", "history": "x.sqlite", "identify": "coulomb"}.get(command, "folder")
    by_new = vars(parser.parse_args([*base, new, value]))
    by_old = vars(parser.parse_args([*base, old, value]))
    assert by_old == by_new
    assert renamed(parser, [*base, f"{old}={value}"]) == [(old, new)]
    assert renamed(parser, [*base, new, value]) == []
    assert renamed(parser, ["--", old]) == []


def test_history_merges_databases_given_by_both_names():
    parser = _parser("history")
    assert parser.parse_args(["--history", "a.sqlite", "--db", "b.sqlite"]).history == ["a.sqlite", "b.sqlite"]
    assert parser.parse_args([]).history is None


def test_an_old_name_says_once_that_it_changed_and_the_run_is_the_same(tmp_path, capsys):
    missing = tmp_path / "missing.mcap"
    assert cli.main(["export", str(missing), "--csv", str(tmp_path / "a.csv"), "--csv", str(tmp_path / "a.csv")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "rig export: note: --csv is now --out (the old name still works, for now)"
    assert len(err) == 2 and err[1].startswith("rig export: error: ") and str(missing) in err[1]
    assert cli.main(["export", str(missing), "--out", str(tmp_path / "a.csv")]) == 2
    assert "note" not in capsys.readouterr().err


def test_export_without_out_names_the_new_option(tmp_path, capsys):
    assert cli.main(["export", str(tmp_path / "x.mcap")]) == 2
    assert capsys.readouterr().err == "rig export: error: give --out OUT.csv, the CSV to write (or --out - for standard output)\n"


def test_hidden_alias_refuses_a_name_that_is_taken():
    parser = argparse.ArgumentParser(prog="rig x")
    out = parser.add_argument("--out")
    parser.add_argument("--log")
    with pytest.raises(ValueError, match="--log already names another option"):
        hidden_alias(parser, out, "--log")


def test_one_primary_output_name_across_the_commands():
    """Every command that writes one primary file or folder names it --out (issue 18)."""
    for command in ("record", "recover", "export", "identify", "balance", "diagnose", "check", "demo"):
        options = {o for a in _parser(command)._actions if a.help != argparse.SUPPRESS for o in a.option_strings}
        assert "--out" in options, command
        assert not options & {"--log", "--csv", "--out-dir", "--db", "--models"}, command
    for command in ("identify", "check", "history"):
        shown = [a for a in _parser(command)._actions if "--history" in a.option_strings]
        assert shown and shown[0].metavar == "DB", command
    for command in ("identify", "check", "history"):
        rig = next(a for a in _parser(command)._actions if "--rig" in a.option_strings)
        assert rig.metavar == "NAME", command


@pytest.mark.parametrize("command", COMMANDS)
def test_help_shows_defaults_as_values_not_as_config_keys(command):
    text = " ".join(_help(command).split())
    assert "of the config" not in text and "the config's" not in text, command


def test_help_computes_the_config_defaults(tmp_path, monkeypatch):
    (tmp_path / "configs").mkdir()
    from pathlib import Path

    shipped = Path(__file__).resolve().parents[1] / "configs" / "balance.yaml"
    text = shipped.read_text()
    assert "duration_s: 10.0 " in text and "rate_hz: 1000 " in text
    (tmp_path / "configs" / "balance.yaml").write_text(text.replace("duration_s: 10.0 ", "duration_s: 7.5 ").replace("rate_hz: 1000 ", "rate_hz: 500 "))
    monkeypatch.chdir(tmp_path)  # the lab's own configs/ is the one the run would read
    text = " ".join(_help("balance").split())
    assert "(default: 7.5 s, duration_s in configs/balance.yaml)" in text
    assert "(default: 500 Hz, rate_hz in configs/balance.yaml;" in text
    assert "(default: 500 Hz, rate_hz in configs/balance.yaml)" in " ".join(_help("lqr").split())
    (tmp_path / "configs" / "balance.yaml").write_text("rate_hz: [1\n")
    assert "rate_hz in configs/balance.yaml (unreadable: " in " ".join(_help("lqr").split())


@pytest.mark.parametrize("command, option, shown", [
    ("record", "--duration", r"300 s, max_duration_s in \S*configs/record\.yaml"),
    ("record", "--out", r"drive-step-UTCTIME\.mcap, in logs, out_dir in \S*configs/record\.yaml"),
    ("record", "--port", r"/dev/ttyUSB0, port in \S*configs/rig\.yaml"),
    ("balance", "--port", r"/dev/ttyUSB0, port in \S*configs/rig\.yaml"),
    ("check", "--port", r"/dev/ttyUSB0, port in \S*configs/rig\.yaml"),
    ("identify", "--method", r"default: default"),
    ("lqr", "--estimator", r"filtered, estimator in \S*configs/balance\.yaml"),
    ("balance", "--estimator", r"filtered, estimator in \S*configs/balance\.yaml"),
    ("lqr", "--half-span", r"\d[\d.]* m, half the simulator's travel"),
    ("lqr", "--params", r"nominal_plant in \S*configs/balance\.yaml"),
    ("sim", "--start-angle", r"0 rad, start_angle_rad in \S*configs/sim\.yaml"),
    ("diagnose", "--jobs", r"default: \d+, one per core"),
    ("check", "--duration", r"1\.1 x the baseline's window \+ 0\.5 s, at most 60 s"),
])
def test_defaults_are_values_in_help(monkeypatch, command, option, shown):
    monkeypatch.setenv("COLUMNS", "400")
    monkeypatch.delenv("RIG_DIAGNOSE_JOBS", raising=False)
    action = next(a for a in _parser(command)._actions if option in a.option_strings)
    text = re.sub(r"\s+", " ", _parser(command)._get_formatter()._expand_help(action))
    assert re.search(shown, text), text


@pytest.mark.parametrize("command", COMMANDS)
def test_config_paths_in_help_are_the_files_read(tmp_path, monkeypatch, command):
    """From a folder without configs/, an option's --help names the installed configs by
    their full path, never a bare configs/NAME.yaml that is not there."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("COLUMNS", "400")
    parser = _parser(command)
    for action in parser._actions:
        if action.help and action.help != argparse.SUPPRESS:
            text = parser._get_formatter()._expand_help(action)
            assert not re.search(r"(?<![/\w])configs/\w+\.yaml", text), f"{action.option_strings}: {text}"


def test_a_config_shown_by_several_options_is_read_once_until_it_changes(tmp_path, monkeypatch):
    from pathlib import Path

    from rig import configuration

    (tmp_path / "configs").mkdir()
    shipped = Path(__file__).resolve().parents[1] / "configs" / "balance.yaml"
    mine = tmp_path / "configs" / "balance.yaml"
    mine.write_text(shipped.read_text())
    monkeypatch.chdir(tmp_path)
    reads = []
    real = configuration.load_yaml
    monkeypatch.setattr(configuration, "load_yaml", lambda path, *a, **k: reads.append(path) or real(path, *a, **k))
    first = _help("balance")
    assert len(reads) == 1  # three options show values of configs/balance.yaml
    mine.write_text(shipped.read_text().replace("duration_s: 10.0 ", "duration_s: 7.25 "))
    assert "7.25 s, duration_s in configs/balance.yaml" in " ".join(_help("balance").split())
    assert len(reads) == 2 and first != _help("balance")
