"""The review of main's CLI findings 1, 2, 7 and 8 (issue 18), each as a class: every
command's unknown arguments carry its own prefix; every number option has an upper bound;
an option and its old name, or an old name twice, with different values are refused; no
abbreviation of any option is accepted."""

from __future__ import annotations

import argparse

import pytest

from rig import cli
from rig.arguments import aliases
from rig.cli import COMMANDS, build_parser


def _parser(command: str) -> argparse.ArgumentParser:
    parser = build_parser(command)
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices[command]


def _error(capsys, argv) -> str:
    try:
        code = cli.main(argv)
    except SystemExit as stop:
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("extra", [["--bogus"], ["--bogus=1"], ["extra1", "extra2", "extra3"]])
def test_unknown_arguments_name_the_command(capsys, command, extra):
    err = _error(capsys, [command, *extra])
    takes_files = command in ("identify", "diagnose") and not extra[0].startswith("-")  # the words are its files
    assert err.startswith(f"rig {command}: error: ") and (takes_files or err.rstrip().endswith(f"(rig {command} --help)")), err
    if "the following arguments are required" not in err and not takes_files:  # argparse says a missing one first
        assert "unrecognized arguments: " in err and extra[-1] in err, err


def test_unknown_arguments_before_a_command_are_the_root_parsers(capsys):
    err = _error(capsys, ["--bogus"])
    assert err.startswith("rig: error: unrecognized arguments: --bogus") and err.rstrip().endswith("(rig --help)")


def test_export_with_two_inputs_names_export(capsys):
    err = _error(capsys, ["export", "a.mcap", "b.mcap", "--out", "z.csv"])
    assert err.startswith("rig export: error: unrecognized arguments: b.mcap (rig export --help)")


def _options(command):
    parser = _parser(command)
    return parser, [a for a in parser._actions if a.option_strings and a.help != argparse.SUPPRESS]


NOT_A_SIZE = {
    ("check", "--sim-seed"): "a seed names a noise sequence, any 63-bit one is as cheap as another",
    ("identify", "--start"): "a time in the record: checked against the record's own span (finding 23)",
    ("identify", "--end"): "a time in the record: checked against the record's own span (finding 23)",
}


@pytest.mark.parametrize("command", COMMANDS)
def test_every_number_option_has_an_upper_bound(command):
    parser, actions = _options(command)
    for action in actions:
        assert action.type not in (int, float), f"rig {command} {action.option_strings[0]}: a bare {action.type.__name__}, no range"
        if getattr(action.type, "__name__", "") not in ("number", "int"):
            continue
        name = action.option_strings[0]
        if (command, name) in NOT_A_SIZE:
            continue
        huge = "1000000000000" if action.type.__name__ == "int" else "1e12"
        with pytest.raises(argparse.ArgumentTypeError, match="outside its range"):
            action.type(huge)


@pytest.mark.parametrize("command, argv", [
    ("balance", ["--duration", "86401"]),
    ("balance", ["--duration", "1e9"]),
    ("lqr", ["--half-span", "1e6"]),
    ("record", ["--duration", "86401"]),
    ("check", ["--duration", "86401"]),
    ("demo", ["--balance-seconds", "601"]),
    ("identify", ["x.csv", "--jobs", "1025"]),
    ("diagnose", ["x.csv", "--jobs", "1025"]),
])
def test_a_duration_count_or_size_past_its_bound_is_one_usage_error(capsys, command, argv):
    err = _error(capsys, [command, *argv])
    assert err.startswith(f"rig {command}: error: argument {argv[-2]}: ") and "outside its range" in err, err


def test_balance_duration_of_a_day_is_accepted():
    args = _parser("balance").parse_args(["--sim", "--duration", "86400"])
    assert args.duration == 86400


@pytest.mark.parametrize("argv, said", [
    (["export", "in.mcap", "--csv", "b.csv", "--out", "c.csv"], "--csv b.csv and --out c.csv both given"),
    (["export", "in.mcap", "--out", "c.csv", "--csv", "b.csv"], "--out c.csv and --csv b.csv both given"),
    (["export", "in.mcap", "--csv", "d.csv", "--csv", "e.csv"], "--csv given twice (d.csv, e.csv)"),
    (["balance", "--sim", "--log", "b2.mcap", "--out", "b3.mcap"], "--log b2.mcap and --out b3.mcap both given"),
    (["identify", "rec.csv", "--models", "linear", "--model", "cubic"], "--models linear and --model cubic both given"),
    (["demo", "--out-dir", "a", "--out", "b"], "--out-dir a and --out b both given"),
])
def test_an_option_and_its_old_name_with_different_values_is_a_usage_error(capsys, argv, said):
    err = _error(capsys, argv)
    assert err.startswith(f"rig {argv[0]}: error: {said}"), err
    assert "give it once" in err


@pytest.mark.parametrize("argv, dest, value", [
    (["export", "in.mcap", "--csv", "c.csv", "--out", "c.csv"], "out", "c.csv"),
    (["identify", "rec.csv", "--model", "cubic", "--models", "cubic"], "model", "cubic"),
])
def test_the_same_value_by_both_names_is_one_value(argv, dest, value):
    args = _parser(argv[0]).parse_args(argv[1:])
    assert str(getattr(args, dest)) == value


def test_a_second_parse_starts_afresh():
    parser = _parser("export")
    assert str(parser.parse_args(["in.mcap", "--out", "a.csv"]).out) == "a.csv"
    assert str(parser.parse_args(["in.mcap", "--csv", "b.csv"]).out) == "b.csv"


@pytest.mark.parametrize("command", COMMANDS)
def test_no_option_is_reached_by_an_abbreviation(capsys, command):
    parser = _parser(command)
    assert parser.allow_abbrev is False
    hidden = set(aliases(parser))
    for option in parser._option_string_actions:
        if not option.startswith("--") or len(option) < 4:
            continue
        prefix = option[:-1]
        if prefix in parser._option_string_actions:
            continue
        err = _error(capsys, [command, prefix, "x"])
        assert f"rig {command}: error:" in err, err
        assert not any(name in err for name in hidden), f"{prefix}: {err}"


@pytest.mark.parametrize("argv", [["export", "in.mcap", "--cs", "ab.csv"], ["history", "--d", "h.sqlite"], ["identify", "rec.csv", "--mod", "linear"]])
def test_the_reviewed_abbreviations_are_refused(capsys, argv):
    err = _error(capsys, argv)
    assert err.startswith(f"rig {argv[0]}: error: unrecognized arguments: {argv[-2]}"), err


WRONG_SUFFIX = {  # (command, option): an argv whose output has the wrong ending, and what it must say
    ("record", "--out"): (["record", "--sim", "--duration", "1", "--out", "{tmp}/x.csv"], "must be an .mcap file"),
    ("balance", "--out"): (["balance", "--sim", "--duration", "1", "--out", "{tmp}/x.csv"], "must be an .mcap file"),
    ("check", "--out"): (["check", "--sim", "--baseline", "{results}", "--no-history", "--out", "{tmp}/x.csv"], "must be an .mcap file"),
    ("recover", "--out"): (["recover", "{mcap}", "--out", "{tmp}/x.csv"], "must be an .mcap file"),
    ("export", "--out"): (["export", "{mcap}", "--out", "{tmp}/x.mcap"], "the CSV must be a .csv file (or - for standard output)"),
    ("identify", "--out"): (["identify", "{csv}", "--out", "{tmp}/x.csv"], "the results file must be a .yaml file"),
    ("diagnose", "--out"): (["diagnose", "{csv}", "--out", "{tmp}/x.mcap"], "the results file must be a .yaml file"),
}


def test_every_output_file_option_declares_its_suffix_and_is_tried():
    from rig.outputs import OUTPUT, file_options

    for command in COMMANDS:
        for _dest, kind, action in file_options(_parser(command)):
            if kind.role != OUTPUT or action.help == argparse.SUPPRESS:
                continue
            assert kind.suffix, f"rig {command} {action.option_strings[0]}: an output without a suffix"
            assert (command, action.option_strings[0]) in WRONG_SUFFIX, f"rig {command} {action.option_strings[0]}: not tried"


@pytest.fixture
def inputs(tmp_path):
    from tests.logio.helpers import write_log
    from tests.test_batch_skip import _free_csv

    csv = _free_csv(tmp_path / "in" / "free.csv")
    mcap = write_log(tmp_path / "in" / "free.mcap", 400).path
    results = tmp_path / "in" / "results.yaml"
    assert cli.main(["identify", str(csv), "--out", str(results), "--model", "coulomb"]) == 0
    return {"csv": str(csv), "mcap": str(mcap), "results": str(results)}


@pytest.mark.parametrize("key", sorted(WRONG_SUFFIX))
def test_an_output_with_the_wrong_suffix_is_refused_and_nothing_is_written(capsys, tmp_path, inputs, key):
    argv, said = WRONG_SUFFIX[key]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    argv = [a.format(tmp=out_dir, **inputs) for a in argv]
    capsys.readouterr()
    err = _error(capsys, argv)
    assert err.startswith(f"rig {argv[0]}: error: --out {out_dir}/x.") and said in err, err
    assert list(out_dir.iterdir()) == []


@pytest.mark.parametrize("argv", [
    ["record", "--sim", "--duration", "1", "--force"],
    ["balance", "--sim", "--duration", "1", "--force"],
    ["check", "--sim", "--baseline", "r.yaml", "--no-history", "--force"],
    ["demo", "--force"],
    ["export", "in.mcap", "--force"],
    ["identify", "in.csv", "--force"],
    ["diagnose", "in.csv", "--force"],
])
def test_force_without_out_is_a_usage_error_on_every_command(capsys, argv):
    err = _error(capsys, argv)
    assert err.startswith(f"rig {argv[0]}: error: --force replaces ") and "give --out " in err, err


def test_every_command_with_force_is_tried_without_out():
    tried = {"record", "balance", "check", "demo", "export", "identify", "diagnose", "recover"}  # recover: --out is required
    for command in COMMANDS:
        if "--force" in _parser(command)._option_string_actions:
            assert command in tried, command


def test_check_of_a_file_with_force_says_it_records_nothing(capsys):
    err = _error(capsys, ["check", "rec.csv", "--baseline", "r.yaml", "--force"])
    assert "checking a FILE records none: leave out --force" in err


def test_force_with_out_is_accepted_by_the_parser():
    assert _parser("record").parse_args(["--sim", "--out", "x.mcap", "--force"]).force


def test_every_default_output_name_has_one_utc_time_style(tmp_path, monkeypatch, capsys):
    """Review of main, finding 20: record, balance, check and demo's default names used
    three styles (and demo local time); now all UTCTIME = 20261224T040832Z."""
    import re

    monkeypatch.chdir(tmp_path)
    assert cli.main(["record", "--sim", "--duration", "1", "--json"]) == 0
    assert cli.main(["record", "--sim", "--drive-step", "--duration", "1", "--json"]) == 0
    assert cli.main(["balance", "--sim", "--duration", "0.5", "--json"]) == 0
    capsys.readouterr()
    names = sorted(p.name for p in (tmp_path / "logs").iterdir())
    stamp = r"\d{8}T\d{6}Z"
    assert [re.sub(stamp, "UTCTIME", n) for n in names] == [
        "balance-UTCTIME.mcap", "drive-step-UTCTIME.mcap", "free-vibration-UTCTIME.mcap"], names
    for command in ("record", "balance", "check", "demo"):
        text = _parser(command).format_help()
        assert "<UTC time>" not in text and "<local time>" not in text
