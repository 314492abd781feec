"""Numbers as a lab writes them: the one rule for every number rig reads as text.

`parse_number` reads options, CSV cells, YAML scalars (through
`rig.configuration.NumberLoader`, which applies the same rule) and environment
variables. Python's own ``float``/``int`` accept more than a lab means: ``1_0`` is 10
to them (a typo read as a number), digits of other scripts count, and YAML 1.1 adds
``0x10``, ``017`` (octal 15) and ``1:30`` (90).

Failure modes: `NotANumber` (a ValueError) with the reason in a few words.
"""

from __future__ import annotations

import math
import re
from typing import Any, Callable

_WHOLE = re.compile(r"[-+]?[0-9]+")


class NotANumber(ValueError):
    """Text that is not a number as a lab writes it; ``reason`` says why, in a few words."""

    def __init__(self, text: str, reason: str, what: str = "a number"):
        super().__init__(f"{text!r} is not {what}: {reason}" if reason else f"{text!r} is not {what}")
        self.text = text
        self.reason = reason


def parse_number(text: str, *, integer: bool = False) -> int | float:
    """``text`` as a number, the one rule for every number rig reads as text (options,
    CSV cells, YAML, environment variables): ASCII digits with an optional sign, decimal
    point and exponent (``0.25``, ``-3``, ``1e3``, ``2.5E-4``; spaces around it are
    ignored), or ``inf``/``nan`` (which the range checks refuse, saying the range).

    Python's ``float`` and ``int`` also accept underscores (``1_0`` is 10: a lab's typo
    read as a number) and digits of other scripts (``'١٠'``); `NotANumber` for those and
    for anything else. ``integer``: a whole number (``1e3`` and ``4.0`` are 1000 and 4;
    a run of digits is read exactly, however long).
    """
    if not isinstance(text, str):
        raise NotANumber(str(text), "not text")
    if "_" in text:
        raise NotANumber(text, "an underscore is not part of a number (1_0 would read as 10): write the digits alone, e.g. 10 or 1.0")
    if not text.isascii():
        raise NotANumber(text, "a number is written in ASCII digits (0-9), a sign, a point and an exponent (e.g. 1.5e-3)")
    if integer and _WHOLE.fullmatch(text.strip()):
        return int(text)
    try:
        value = float(text)
    except ValueError:
        hint = "a decimal point, not a comma (0.5)" if "," in text else "expected digits with an optional sign, point and exponent (e.g. 0.25, -3, 1e3)"
        raise NotANumber(text, hint) from None
    if integer:
        if not (math.isfinite(value) and value.is_integer()):
            raise NotANumber(text, "", "a whole number")
        return int(value)
    return value


def number_parser(text: str) -> Callable[[str], int | float]:
    """The fastest parser that follows the rule on the cells of ``text`` (a whole CSV file):
    Python's ``float`` where ``text`` is ASCII without an underscore (the rule and ``float``
    then agree on every cell), else `parse_number`. Both raise ValueError."""
    return float if text.isascii() and "_" not in text else parse_number


def why_not_a_number(text: str) -> str:
    """The reason `parse_number` gives for ``text`` ("" when it is a number)."""
    try:
        parse_number(text)
    except NotANumber as exc:
        return exc.reason or "not a number"
    return ""


def is_number_text(text: Any) -> bool:
    """Whether ``text`` is a string `parse_number` reads (e.g. a quoted number in YAML)."""
    try:
        parse_number(text)
    except NotANumber:
        return False
    return True


class SuspectNumber(str):
    """A plain YAML scalar that YAML 1.1 reads as a number and a lab would not write as
    one (``1_0``, ``0x10``, ``1:30``): text, which `from_mapping` refuses where a number
    is wanted (`rig.configuration`: `NotANumber`'s reason) and keeps as text where text is
    (made by `rig.yaml_loader.NumberLoader`)."""


__all__ = ["NotANumber", "SuspectNumber", "is_number_text", "number_parser", "parse_number", "why_not_a_number"]

