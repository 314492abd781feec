"""Text a command writes into files (--note, --rig): UTF-8, refused in one line before
anything is recorded (issue 23, section 3: a non-UTF-8 --note left a 48-byte junk file)."""

from __future__ import annotations

import argparse
import os

import pytest

from rig.cli import build_parser, main

NOT_UTF8 = os.fsdecode(b"caf\xe9")  # Latin-1 bytes from a terminal that is not UTF-8
WRITTEN = ("note", "rig")


def _text_actions():
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in commands.choices.items():
        for action in sub._actions:
            if action.dest in WRITTEN:
                yield name, action


def test_every_note_and_rig_option_checks_its_text():
    found = list(_text_actions())
    assert {name for name, _a in found} >= {"record", "identify", "check", "history"}
    for _name, action in found:
        with pytest.raises(argparse.ArgumentTypeError, match=r"not UTF-8 text \(byte 0xe9\) at character 4"):
            action.type(NOT_UTF8)
        assert action.type("caf\u00e9 rig 2") == "caf\u00e9 rig 2"  # UTF-8 is text, accents and all


@pytest.mark.parametrize("name", ["", "   ", "rig\n2", "rig\t2", "a\x00b", "\x7f"])
def test_a_rig_name_is_not_empty_and_has_no_control_characters(name):
    for _command, action in _text_actions():
        if action.dest == "rig":
            with pytest.raises(argparse.ArgumentTypeError):
                action.type(name)


def test_a_rig_name_loses_the_spaces_around_it():
    for _command, action in _text_actions():
        if action.dest == "rig":
            assert action.type("  rig-2 ") == "rig-2"


def test_a_note_that_is_not_utf8_records_nothing(tmp_path, capsys):
    out = tmp_path / "free.mcap"
    with pytest.raises(SystemExit) as exit_info:
        main(["record", "--sim", "--duration", "2", "--out", str(out), "--note", NOT_UTF8])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "argument --note: b'caf\\xe9': not UTF-8 text" in err, err
    assert list(tmp_path.iterdir()) == []


def test_a_note_in_utf8_is_stored(tmp_path, capsys):
    from rig.logio import read_metadata

    out = tmp_path / "free.mcap"
    assert main(["record", "--sim", "--duration", "1", "--out", str(out), "--note", "bar \u00e9 \u2013 ok", "--json"]) == 0
    assert read_metadata(out)["session"]["note"] == "bar \u00e9 \u2013 ok"
