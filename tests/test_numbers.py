"""Numbers as a lab writes them: one rule (rig.numbers) for options, CSV cells, YAML and
the environment, so that ``1_0`` is never 10 anywhere (issue 23, section 4)."""

from __future__ import annotations

import argparse

import pytest

from rig import configuration as config
from rig.cli import build_parser, main
from rig.errors import ConfigError, DataError, UsageError
from rig.numbers import NotANumber, is_number_text, parse_number

NOT_LAB_NUMBERS = [
    "1_0", "1__0", "1_0.5", "1e1_0", "\u0661\u0660", "\uff11\uff10", "\u00b2", "1,5", "0x10", "0b11", "1:30", "", " ", "ten", "1e", "--1", "1.2.3",
]
"""Text Python's float()/int() or YAML 1.1 read as a number (or nothing at all), that a
lab does not write as one: underscores, Arabic-Indic and full-width digits, a
superscript, a decimal comma, hexadecimal, binary, base 60."""


@pytest.mark.parametrize(
    "text, value",
    [("0.25", 0.25), ("-3", -3.0), ("+.5", 0.5), ("5.", 5.0), ("1e3", 1000.0), ("2.5E-4", 2.5e-4), (" 7 ", 7.0), ("017", 17.0)],
)
def test_numbers_as_a_lab_writes_them_are_read(text, value):
    assert parse_number(text) == value and is_number_text(text)


@pytest.mark.parametrize("text", NOT_LAB_NUMBERS)
def test_anything_else_is_not_a_number_and_says_why(text):
    with pytest.raises(NotANumber) as refused:
        parse_number(text)
    assert refused.value.reason and repr(text) in str(refused.value)
    assert not is_number_text(text)


def test_the_reason_names_the_likely_typo():
    assert "underscore" in parse_number_reason("1_0")
    assert "decimal point" in parse_number_reason("0,5")
    assert "ASCII digits" in parse_number_reason("\u0661")


def parse_number_reason(text: str) -> str:
    with pytest.raises(NotANumber) as refused:
        parse_number(text)
    return refused.value.reason


@pytest.mark.parametrize("text, value", [("12", 12), ("1e3", 1000), ("4.0", 4), ("-2", -2), ("123456789012345678901234567890", 123456789012345678901234567890)])
def test_whole_numbers(text, value):
    got = parse_number(text, integer=True)
    assert got == value and isinstance(got, int)


@pytest.mark.parametrize("text", ["2.5", "nan", "inf", "1e400", "1_000"])
def test_a_whole_number_is_refused_when_it_is_none(text):
    with pytest.raises(NotANumber):
        parse_number(text, integer=True)


def test_non_finite_words_are_numbers_that_the_range_checks_refuse():
    assert parse_number("inf") == float("inf") and parse_number("-Infinity") == float("-inf")
    with pytest.raises(argparse.ArgumentTypeError, match="nan is not a finite number"):
        config.option(config.Range(0, 1))("nan")


# -- options ------------------------------------------------------------------------------


def _every_action():
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in commands.choices.items():
        for action in sub._actions:
            yield name, action


def test_no_option_of_any_command_reads_numbers_with_pythons_float_or_int():
    """Every number option goes through the one rule (`rig.configuration.option`): a new
    option with ``type=float`` would read 1_0 as 10 again."""
    wrong = [f"rig {name} {action.option_strings}" for name, action in _every_action() if action.type in (float, int)]
    assert wrong == []


def test_every_number_option_of_every_command_refuses_an_underscore(capsys):
    numeric = [
        (name, action) for name, action in _every_action()
        if action.option_strings and getattr(action.type, "__name__", "") in ("number", "int")
    ]
    assert len(numeric) >= 15  # --rate, --duration, --start-angle, --jobs, --length, --sim-seed, ...
    for _name, action in numeric:
        with pytest.raises(argparse.ArgumentTypeError, match="underscore"):
            action.type("1_0")
        with pytest.raises(argparse.ArgumentTypeError, match="ASCII digits"):
            action.type("\u0661\u0660")


@pytest.mark.parametrize(
    "argv",
    [
        ["record", "--sim", "--duration", "1_0"],
        ["balance", "--sim", "--rate", "1_000"],
        ["identify", "x.csv", "--length", "0,5"],
        ["check", "x.csv", "--baseline", "b.yaml", "--duration", "1_0"],
        ["sim", "--start-angle", "\u0661"],
    ],
)
def test_a_number_option_with_a_typo_is_one_usage_line(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not a number" in err, err


@pytest.mark.parametrize("command", ["identify", "diagnose"])
@pytest.mark.parametrize("jobs", ["0", "-3", "1025", "2.5", "1_0", "nan"])
def test_jobs_must_be_a_positive_whole_number_on_every_command(command, jobs, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "x.csv", "--jobs", jobs])
    assert exit_info.value.code == 2
    assert "argument --jobs" in capsys.readouterr().err


def test_every_command_with_jobs_or_a_scheduler_checks_them_in_its_parser():
    checked = {(name, action.dest) for name, action in _every_action() if action.dest in ("jobs", "scheduler")}
    assert {name for name, _dest in checked} >= {"identify", "diagnose"}
    for _name, action in _every_action():
        if action.dest == "jobs":
            for bad in ("0", "-1"):
                with pytest.raises(argparse.ArgumentTypeError):
                    action.type(bad)
            assert action.type("2") == 2
        if action.dest == "scheduler":
            for bad in ("", "   "):
                with pytest.raises(argparse.ArgumentTypeError, match="empty address"):
                    action.type(bad)


@pytest.mark.parametrize("command", ["identify", "diagnose"])
def test_an_empty_scheduler_is_refused_not_ignored(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([command, "a.csv", "b.csv", "--scheduler", ""])
    assert exit_info.value.code == 2
    assert "argument --scheduler: '': an empty address" in capsys.readouterr().err


def test_the_diagnose_jobs_variable_follows_the_rule(monkeypatch):
    from rig.diagnose.pool import JOBS_ENV, requested_jobs

    monkeypatch.setenv(JOBS_ENV, "1_0")
    with pytest.raises(UsageError, match=JOBS_ENV):
        requested_jobs()
    monkeypatch.setenv(JOBS_ENV, "\u0662")
    with pytest.raises(UsageError, match=JOBS_ENV):
        requested_jobs()
    monkeypatch.setenv(JOBS_ENV, "2")
    assert requested_jobs() == 2


@pytest.mark.parametrize("text", ["1_0", "\u00b2", "\u0661", "localhost:8_765", "localhost:\u00b2"])
def test_a_live_port_follows_the_rule(text):
    from rig.live.address import parse_live_address

    with pytest.raises(UsageError, match="--live"):
        parse_live_address(text)


@pytest.mark.parametrize("address", ["tcp://host:8_786", "host:\u00b2", "tcp://host:\u0661"])
def test_a_scheduler_port_follows_the_rule(address):
    from rig.executors import scheduler_endpoint

    with pytest.raises(UsageError, match="--scheduler"):
        scheduler_endpoint(address)


@pytest.mark.parametrize("spec", ["push@1_0", "push@start+1_0", "link_down@\u0662", "push@0x1"])
def test_a_fault_time_follows_the_rule(spec):
    from rig.control.faults import parse_fault

    with pytest.raises(UsageError, match=r"--fault .* is not a number of seconds"):
        parse_fault(spec)
    assert parse_fault("push@1.5").at_s == 1.5


# -- CSV cells ------------------------------------------------------------------------------


@pytest.mark.parametrize("cell", ["1_0", "0x1", "\u0661", "0,5"])
@pytest.mark.parametrize("column", ["t", "alpha"])
def test_a_csv_cell_follows_the_rule(tmp_path, cell, column):
    from rig.records import load_record

    rows = [f"{i * 0.01:.2f},{0.1 * (-1) ** i:.3f}" for i in range(200)]
    t, alpha = rows[5].split(",")
    rows[5] = f'{cell if column == "t" else t},{cell if column == "alpha" else alpha}'
    if "," in cell:
        rows[5] = f'"{cell}",{alpha}' if column == "t" else f'{t},"{cell}"'
    path = tmp_path / "r.csv"
    path.write_text("t,alpha\n" + "\n".join(rows) + "\n")
    with pytest.raises(DataError, match=rf"line 7: column {column} is not a number: '{cell}'"):
        load_record(path)


# -- YAML -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, words",
    [
        ("seed: 1_0\n", "seed: '1_0' is not a number: an underscore"),
        ("watchdog_s: 0x1\n", "watchdog_s: '0x1' is not a number: YAML 1.1 reads 0x1 in base 16"),
        ("counts_per_turn: 0b101\n", "counts_per_turn: '0b101' is not a number: YAML 1.1 reads 0b101 in base 2"),
        ("plant:\n  length_m: 1:30\n", "plant.length_m: '1:30' is not a number: YAML 1.1 reads 1:30 in base 60"),
        ("telemetry_rates_hz: [100, 1_000]\n", "telemetry_rates_hz[1]: '1_000' is not a number"),
        ("plant:\n  length_m: '1_0'\n", "plant.length_m: expected a number, got '1_0'"),
    ],
)
def test_a_yaml_number_follows_the_rule_and_the_key_is_named(tmp_path, text, words):
    path = tmp_path / "sim.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as refused:
        config.load(path, config.SimConfig)
    assert str(refused.value).startswith(f"{path}: ") and words in str(refused.value), refused.value


def test_yaml_reads_leading_zeros_as_decimal_and_keeps_suspect_text_where_text_is_wanted(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("counts_per_turn: 016384\nfirmware_id: 1_0\n")
    loaded = config.load(path, config.SimConfig)
    assert loaded.counts_per_turn == 16384  # YAML 1.1: octal 7428
    assert loaded.firmware_id == "1_0" and type(loaded.firmware_id) is str


def test_a_results_file_with_a_suspect_number_in_its_fits_is_written_back_as_plain_text(tmp_path):
    """The free-form part of a results file keeps such text as text (safe_dump can write it)."""
    import yaml

    from rig.results import results_from_mapping

    data = yaml.load("plant: {length_m: null, stiffness_per_s2: 30}\nfits: {note: 1_0}\n", Loader=config.NumberLoader)
    loaded = results_from_mapping(data)
    assert type(loaded.fits["note"]) is str
    yaml.safe_dump(loaded.fits)


from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_ASCII_NO_UNDERSCORE = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126, blacklist_characters="_"), max_size=12)


@given(st.one_of(_ASCII_NO_UNDERSCORE, st.from_regex(r"\A[-+]?[0-9]{1,4}(\.[0-9]{0,4})?([eE][-+]?[0-9]{1,3})?\Z")))
def test_on_ascii_text_without_underscores_float_is_the_rule(text):
    """Why `number_parser` may hand a whole CSV file's cells to float (1.06 times the time)."""
    from rig.numbers import number_parser

    assert number_parser(f"t\n{text}\n") is float
    try:
        expected = float(text)
    except ValueError:
        with pytest.raises(NotANumber):
            parse_number(text)
        return
    got = parse_number(text)
    assert got == expected or (got != got and expected != expected)


def test_a_file_with_an_underscore_or_other_script_anywhere_is_read_by_the_rule():
    from rig.numbers import number_parser

    assert number_parser("t,alpha\n1_0,2\n") is parse_number
    assert number_parser("t,alpha # caf\u00e9\n1,2\n") is parse_number
