"""Operator output on stderr and the stop signals, shared by every long-running job.

- `Console`: lines for the operator (`say`) and one progress line redrawn in place
  (`progress`, at most once per interval), shown only where the stream is a terminal
  unless told otherwise; `done` clears the progress line before anything else prints.
  The progress line fits the terminal's width (`terminal_width`, read at every redraw,
  so a resized window is followed) by `fit_line`: whole fields ("energy 98%", separated
  by two spaces or ", ") are left off from the end, never cut mid-word or from their unit.
- `StopSignals`: while active (a ``with`` block on the main thread), SIGINT and SIGTERM
  become a request (`requested`, `signal`) or a callback instead of an exception, so the
  job stops at a point of its choosing with its files finished and the drive zeroed. A
  second SIGINT raises `KeyboardInterrupt` at once where ``second_interrupt_raises``.

`STOPS_RAISED` lists the stop signals the command line raised as exceptions in this run
(`rig.cli`); a `StopSignals` block entered while one is listed starts as requested: the
exception was swallowed on its way (PyYAML's import catches what its C part raises, and
the program used to run on to the end), and the job stops at its first check instead.

Failure modes: none; writing to a closed stream is the caller's `OSError`. Outside the
main thread `StopSignals` installs nothing (Python delivers signals there only).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import sys
import threading
import time
from typing import Callable, TextIO

FIELD_SEPARATOR = re.compile(r"( {2,}|, )")
"""What separates the fields of a status line: two spaces or more, or a comma and a space."""


def terminal_width(stream: TextIO | None = None) -> int:
    """The columns of the terminal ``stream`` shows on: $COLUMNS when set, else the
    terminal's own size (``stream``'s, then `shutil.get_terminal_size`'s: stdout's, 80
    when none)."""
    if "COLUMNS" not in os.environ and stream is not None:
        try:
            return os.get_terminal_size(stream.fileno()).columns
        except (AttributeError, OSError, ValueError):
            pass
    return shutil.get_terminal_size((80, 24)).columns


def fit_line(text: str, width: int) -> str:
    """``text`` within ``width`` characters: whole fields left off from the end (see
    `FIELD_SEPARATOR`); a first field longer than the width is cut at a space, never
    between a number and its label or unit ("angle +1.000 rad" stays whole or goes)."""
    if len(text) <= width:
        return text
    parts = FIELD_SEPARATOR.split(text)  # field, separator, field, ...
    kept = parts[0]
    for i in range(2, len(parts), 2):
        candidate = kept + parts[i - 1] + parts[i]
        if len(candidate) > width:
            break
        kept = candidate
    if len(kept) <= width:
        return kept
    words = [m for m in re.finditer(r"\S+", kept)]
    cuts = [  # after a word that is not a number and is not the label of the number after it
        a.end() for a, b in zip(words, words[1:])
        if a.end() <= width and not _NUMBER.fullmatch(a.group()) and not _NUMBER.fullmatch(b.group())
    ]
    if cuts:
        return kept[: cuts[-1]]
    cut = kept.rfind(" ", 0, width + 1)
    return kept[:cut].rstrip() if cut > 0 else kept[:width]


_NUMBER = re.compile(r"[+-]?(\d[\d.,]*|\.\d+)([eE][+-]?\d+)?%?")
"""A number as a status line writes it ("+1.000", "98%", "1e-05"): never cut from its label or unit."""


class Console:
    """Operator messages and one live progress line on ``stream`` (default stderr).

    ``prefix`` starts every line ("rig identify: "). ``show_progress`` defaults to whether
    the stream is a terminal (a progress line in a log file is noise); ``speak`` False
    silences `say` as well (e.g. ``--json`` into a pipe). ``width``: the progress line's
    columns (default: the terminal's, less one so that the cursor never wraps).
    """

    def __init__(
        self, *, prefix: str = "", show_progress: bool | None = None, speak: bool = True, stream: TextIO | None = None,
        width: int | None = None,
    ):
        self.stream = stream if stream is not None else sys.stderr
        if show_progress is None:
            isatty = getattr(self.stream, "isatty", None)
            show_progress = bool(isatty and isatty())
        self.prefix = prefix
        self.show_progress = show_progress
        self.speak = speak
        self.width = width
        self._last_s = -math.inf
        self._shown = 0

    def say(self, text: str) -> None:
        """One line for the operator (the progress line is cleared first)."""
        if self.speak:
            self.done()
            print(f"{self.prefix}{text}", file=self.stream, flush=True)

    def progress(self, text: str, interval_s: float = 0.0) -> None:
        """Redraw the progress line, at most once per ``interval_s`` of wall time."""
        if not self.show_progress:
            return
        now = time.monotonic()
        if now - self._last_s < interval_s:
            return
        self._last_s = now
        width = self.width if self.width is not None else max(terminal_width(self.stream) - 1, 20)
        line = fit_line(f"{self.prefix}{text}", width)
        self.stream.write("\r" + line.ljust(max(self._shown, len(line))))
        self.stream.flush()
        self._shown = len(line)

    def done(self) -> None:
        """Clear the progress line (no-op when none is shown)."""
        if self._shown:
            self.stream.write("\r" + " " * self._shown + "\r")
            self.stream.flush()
            self._shown = 0


STOPS_RAISED: list[int] = []
"""Stop signals raised as exceptions in this run (see the module docstring)."""


class StopSignals:
    """SIGINT/SIGTERM as a stop request while the ``with`` block runs (see the module docstring).

    ``on_request(signum)``, if given, is called from the handler on every request (keep it
    to setting a flag). A second SIGINT raises `KeyboardInterrupt` when
    ``second_interrupt_raises`` (the operator insists); the previous handlers come back on
    exit.
    """

    def __init__(self, on_request: Callable[[int], None] | None = None, *, second_interrupt_raises: bool = True):
        self.on_request = on_request
        self.second_interrupt_raises = second_interrupt_raises
        self.requested = False
        self.signal: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum, _frame) -> None:
        if self.requested and signum == signal.SIGINT and self.second_interrupt_raises:
            raise KeyboardInterrupt
        self.requested = True
        if self.signal is None:
            self.signal = signum
        if self.on_request is not None:
            self.on_request(signum)

    @property
    def exit_code(self) -> int:
        """The shell's exit status for the signal that stopped the job (143 SIGTERM, else 130)."""
        return 143 if self.signal == signal.SIGTERM else 130

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handle)
            if STOPS_RAISED:  # a stop before the job, whose exception was swallowed on its way
                self.requested = True
                self.signal = STOPS_RAISED[-1]
                if self.on_request is not None:
                    self.on_request(self.signal)
        return self

    def __exit__(self, *exc_info) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()
