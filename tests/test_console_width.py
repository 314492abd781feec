"""Status lines fit the terminal (rig.console.fit_line, terminal_width): whole fields are
left off from the end, never a word or a unit cut."""

from __future__ import annotations

import io

import pytest

from rig.console import Console, fit_line, terminal_width

BALANCE = "rig balance: alpha +0.012 rad  x -0.031 m  rate 999.8 Hz  misses 0  swinging up  energy 98%"


@pytest.mark.parametrize("width", range(20, len(BALANCE) + 2))
def test_a_status_line_keeps_whole_fields_at_every_width(width):
    fields = ["rig balance: alpha +0.012 rad", "x -0.031 m", "rate 999.8 Hz", "misses 0", "swinging up", "energy 98%"]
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
    assert first == "rig balance: alpha +0.012 rad  x -0.031 m  rate 999.8 Hz" and len(first) <= 59
    monkeypatch.setenv("COLUMNS", "200")  # the window was widened: the whole line
    console.progress(BALANCE.removeprefix("rig balance: "))
    assert stream.getvalue().rsplit("\r", 1)[-1].rstrip() == BALANCE
