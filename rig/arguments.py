"""What the command line's options share, so that every command speaks one dialect.

- `hidden_alias(parser, action, *old)`: the old names of a renamed option (``--log`` of
  balance's ``--out``), still accepted for a while and shown nowhere: each is an option
  of its own with ``help=argparse.SUPPRESS`` and the new option's dest, type and metavar,
  so --help, the usage line and the errors name the new option only, and every check
  that walks the parser's actions (the file rule's test, the hostile harness) sees the
  alias too. `renamed(parser, argv)` lists the old names a command line used, for
  `rig.cli`'s one note on stderr. A single-valued option given twice with different
  values by its two names (``--csv b.csv --out c.csv``), or by an old name twice, is a
  usage error instead of the last one silently winning: the user meant one of them.
- `shown_default(action, value)`: the value an option takes when it is not given, for
  defaults that a config file or this machine decides, computed only when --help is
  formatted (``%(shown_default)s`` in the help text): `config_value` ("10 s, duration_s
  in configs/balance.yaml"), `cores_value` ("2, one per core").

Failure modes: `hidden_alias` raises ValueError for an old name that another option has
(a programming error, caught by the tests). A config that cannot be read when --help is
shown is said in the help text ("unreadable: ...") instead of a value.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Callable, Sequence

_COPIED = ("type", "metavar", "choices", "nargs", "const")


class _StoreOnce(argparse._StoreAction):
    """A store action whose names (the new one and its hidden aliases) share ``given``: a
    second value that differs from the first, by either name, is a usage error."""

    given: dict

    def __call__(self, parser, namespace, values, option_string=None):
        first = self.given.get(id(namespace))
        if first is not None and first[0] is namespace and first[2] != values:
            _, name, value = first
            if name == option_string:
                parser.error(f"{name} given twice ({_shown(value)}, {_shown(values)}): give it once")
            new = getattr(self, "renamed_to", None) or self.option_strings[0]
            parser.error(f"{name} {_shown(value)} and {option_string} {_shown(values)} both given: they are one option ({new}), give it once")
        self.given[id(namespace)] = (namespace, option_string, values)
        super().__call__(parser, namespace, values, option_string)


_ALSO = {".yaml": (".yml",)}


def check_suffix(path, option: str, what: str, suffix: str, otherwise: str = "") -> None:
    """`UsageError` unless the output ``path`` ends in ``suffix`` (".yaml": or ".yml"):
    ``--out x.mcap: the CSV must be a .csv file``; ``otherwise`` is added (", or - for
    standard output")."""
    from rig.errors import UsageError

    if Path(os.fspath(path)).suffix.lower() not in (suffix, *_ALSO.get(suffix, ())):
        article = "an" if suffix[1:2] in tuple("aefhilmnorsx") else "a"
        raise UsageError(f"{option} {path}: the {what} must be {article} {suffix} file{otherwise}")


def _shown(value) -> str:
    return " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def hidden_alias(parser: argparse.ArgumentParser, action: argparse.Action, *old: str) -> argparse.Action:
    """Accept ``old`` option strings for ``action`` without showing them (module
    docstring); returns ``action``."""
    kind = type(action).__name__
    if kind == "_StoreAction":
        action.__class__ = _StoreOnce  # the new name shares the aliases' check (see _StoreOnce)
        action.given = {}
    for name in old:
        if name in parser._option_string_actions:  # argparse's table of the option strings it accepts
            raise ValueError(f"{parser.prog}: {name} already names another option")
        if kind == "_StoreAction":
            kwargs = {key: getattr(action, key) for key in _COPIED if getattr(action, key) is not None}
            alias = parser.add_argument(
                name, action=_StoreOnce, dest=action.dest, default=argparse.SUPPRESS, help=argparse.SUPPRESS, **kwargs
            )
            alias.given = action.given
        elif kind == "_AppendAction":
            kwargs = {key: getattr(action, key) for key in ("type", "metavar", "choices") if getattr(action, key) is not None}
            alias = parser.add_argument(
                name, dest=action.dest, action="append", default=argparse.SUPPRESS, help=argparse.SUPPRESS, **kwargs
            )
        elif kind == "_StoreTrueAction":
            alias = parser.add_argument(name, dest=action.dest, action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
        else:
            raise ValueError(f"{parser.prog}: no hidden alias for a {kind} option")
        alias.renamed_to = action.option_strings[0]
    return action


def aliases(parser: argparse.ArgumentParser) -> dict[str, str]:
    """{old name: the name it stands for} of every hidden alias of ``parser``."""
    return {
        option: action.renamed_to
        for action in parser._actions
        if getattr(action, "renamed_to", None)
        for option in action.option_strings
    }


def renamed(parser: argparse.ArgumentParser, argv: Sequence[str]) -> list[tuple[str, str]]:
    """[(old name, new name)] of the hidden aliases ``argv`` used (``--log X`` or
    ``--log=X``), each once, in the order used; nothing after a ``--``."""
    table = aliases(parser)
    used: dict[str, str] = {}
    for token in argv:
        if token == "--":
            break
        name = token.split("=", 1)[0]
        if name in table:
            used.setdefault(name, table[name])
    return list(used.items())


class _Shown:
    """A help text's default, computed when the help is formatted (``str``)."""

    def __init__(self, value: Callable[[], str]):
        self._value = value

    def __str__(self) -> str:
        return self._value()


def shown_default(action: argparse.Action, value: Callable[[], str]) -> argparse.Action:
    """Give ``action`` the default ``value()``, shown as ``%(shown_default)s`` in its help
    (argparse fills a help text's ``%(name)s`` from the action's attributes)."""
    action.shown_default = _Shown(value)
    return action


def config_value(
    name: str, load: Callable[[], object], key: str, unit: str = "", show: Callable[[object], str] | None = None,
):
    """What config ``name`` (configs/NAME.yaml, as the command finds it) gives ``key``
    (dotted), as "VALUE UNIT, KEY in PATH"; ``load()`` reads it, ``show(value)`` words it."""

    def value() -> str:
        from rig.configuration import find_config

        path = find_config(name)
        where = f"{key} in {_shown_path(path)}" if path is not None else f"{key} of the built-in {name} config"
        try:
            found = load()
            for part in key.split("."):
                found = getattr(found, part)
        except Exception as exc:  # noqa: BLE001 - --help shows what it can; the run reports it properly
            return f"{where} (unreadable: {str(exc).splitlines()[0][:80]})"
        text = show(found) if show is not None else (f"{found:g}" if isinstance(found, float) else str(found))
        return f"{text}{' ' + unit if unit else ''}, {where}"

    return value


def raw_loaded(cls: type, name: str) -> Callable[[], object]:
    """Like `loaded`, but the file's top-level keys as they are written, over ``cls``'s
    defaults, without building the config: for --help, where building it would import
    NumPy (the simulator's config checks its plant)."""

    def load():
        import dataclasses
        from types import SimpleNamespace

        from rig import configuration

        path = configuration.find_config(name)
        data = configuration.load_yaml(path) if path is not None else {}
        values = {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
        if isinstance(data, dict):
            values.update({k: v for k, v in data.items() if k in values})
        return SimpleNamespace(**values)

    return load


def config_file_value(name: str) -> Callable[[], str]:
    """The config file ``name`` a command reads when none is given, as --help shows it: the
    working folder's configs/NAME.yaml, else the installed one (its full path), else the
    built-in defaults."""

    def value() -> str:
        from rig.configuration import find_config

        path = find_config(name)
        return _shown_path(path) if path is not None else f"the built-in {name} config"

    return value


_LOADED: dict[tuple, object] = {}
"""Configs read for a --help, by (type, name, file, its size and time): one reading for
every option that shows a value of the same file (balance shows three)."""


def loaded(cls: type, name: str) -> Callable[[], object]:
    """``config_value``'s loader of config ``name`` (configs/NAME.yaml) into ``cls``; the
    file is read once while it stays the same (`_LOADED`)."""

    def load():
        from rig import configuration

        path = configuration.find_config(name)
        try:
            stat = Path(path).stat() if path is not None else None
        except OSError:
            stat = None
        key = (cls, name, None if path is None else str(path), None if stat is None else (stat.st_size, stat.st_mtime_ns))
        if key not in _LOADED or stat is None and path is not None:
            _LOADED[key] = configuration.load(None, cls, default_name=name)
        return _LOADED[key]

    return load


def cores_value() -> str:
    """The local worker processes a batch uses by default: one per core it may run on."""
    from rig.executors import cores

    return f"{cores()}, one per core"


UTC_STAMP = "%Y%m%dT%H%M%SZ"
"""The time in every default output name (``UTCTIME`` in the help texts): ISO 8601's basic
form in UTC, e.g. ``free-vibration-20261224T040832Z.mcap``."""


def utc_stamp() -> str:
    """Now as `UTC_STAMP` says."""
    import time

    return time.strftime(UTC_STAMP, time.gmtime())


def _shown_path(path: Path) -> str:
    """``path`` relative to the working folder when it is inside it, else as it is."""
    try:
        return os.path.relpath(path) if Path(path).resolve().is_relative_to(Path.cwd().resolve()) else str(path)
    except (OSError, ValueError):
        return str(path)


__all__ = [
    "UTC_STAMP",
    "aliases",
    "check_suffix",
    "config_file_value",
    "config_value",
    "cores_value",
    "hidden_alias",
    "loaded",
    "raw_loaded",
    "renamed",
    "shown_default",
    "utc_stamp",
]
