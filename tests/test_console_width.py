"""Status lines fit the terminal (rig.console.fit_line, terminal_width): whole fields are
left off from the end, never a word or a unit cut."""

from __future__ import annotations

import io

import pytest

from rig.console import Console, fit_line, terminal_width

BALANCE = "rig balance: swinging up  alpha +0.012 rad  energy 98%  x -0.031 m  rate 999.8 Hz  misses 0"


@pytest.mark.parametrize("width", range(20, len(BALANCE) + 2))
def test_a_status_line_keeps_whole_fields_at_every_width(width):
    fields = ["rig balance: swinging up", "alpha +0.012 rad", "energy 98%", "x -0.031 m", "rate 999.8 Hz", "misses 0"]
    line = fit_line(BALANCE, width)
    assert len(line) <= width
    kept = line.split("  ")
    if width >= len(fields[0]):
        assert kept == fields[: len(kept)]  # a prefix of the fields, each whole
    else:  # the first field alone is wider: cut at a space, never inside a word
        assert fields[0].startswith(line) and fields[0][len(line)] == " "
    longest = max(n for n in range(1, len(fields) + 1) if len("  ".join(fields[:n])) <= width) if width >= len(fields[0]) else 0
    assert len(kept) == max(longest, 1)


def test_comma_separated_fields_too():
    assert fit_line("rig identify: [####....] 3/9, 1 failed, 2.5/s, 12 s left", 46) == "rig identify: [####....] 3/9, 1 failed, 2.5/s"


def test_a_line_that_fits_is_unchanged():
    assert fit_line(BALANCE, len(BALANCE)) == BALANCE


def test_the_console_follows_the_terminal_width(monkeypatch):
    stream = io.StringIO()
    console = Console(prefix="rig balance: ", show_progress=True, stream=stream)
    monkeypatch.setenv("COLUMNS", "60")
    assert terminal_width(stream) == 60
    console.progress(BALANCE.removeprefix("rig balance: "))
    first = stream.getvalue().lstrip("\r").rstrip()
    assert first == "rig balance: swinging up  alpha +0.012 rad  energy 98%" and len(first) <= 59
    monkeypatch.setenv("COLUMNS", "200")  # the window was widened: the whole line
    console.progress(BALANCE.removeprefix("rig balance: "))
    assert stream.getvalue().rsplit("\r", 1)[-1].rstrip() == BALANCE


RECORD = "rig record: waiting for the release: angle +1.000 rad"


@pytest.mark.parametrize("width", range(12, len(RECORD) + 1))
def test_a_long_first_field_is_never_cut_between_a_number_and_its_label_or_unit(width):
    line = fit_line(RECORD, width)
    assert len(line) <= width and RECORD.startswith(line)
    assert line == RECORD or line in ("rig record: waiting for the release:", "rig record: waiting for the", "rig record: waiting for",
                                      "rig record: waiting", "rig record:", "rig"), line


@pytest.mark.parametrize("text, width, expected", [
    ("rig balance: alpha +0.012 rad", 27, "rig balance:"),  # not "rig balance: alpha +0.012" (the unit cut off)
    ("rig x: took 1e-05 s", 17, "rig x:"),
    ("rig x: energy 98% now", 20, "rig x:"),
])
def test_numbers_keep_their_label_and_unit(text, width, expected):
    assert fit_line(text, width) == expected


def test_the_balance_loop_puts_the_phase_first():
    """At 40 columns the operator still sees what the loop is doing (loop.py's status line)."""
    import inspect

    from rig.control import loop

    source = inspect.getsource(loop)
    assert 'f"{machine.doing}  alpha ' in source
    assert fit_line(BALANCE, 40) == "rig balance: swinging up"
    assert fit_line(BALANCE, 60) == "rig balance: swinging up  alpha +0.012 rad  energy 98%"
