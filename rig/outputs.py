"""The one rule for the files a command writes, checked before any work starts.

Every command that writes (identify, diagnose, export, recover, balance, record, demo)
plans its outputs with one `OutputPlan`, given every file it reads:

- A file the command reads (a recording, a CSV, a config, a results file it does not
  update) is never written, whatever ``--force`` says. An output is compared with every
  input by its resolved path and by device and inode, so a symbolic or hard link,
  ``./x`` or ``../dir/x`` cannot slip by.
- A file updated in place by design (the results file `rig identify --out` merges into)
  is updated only when its content shows it is such a file of ours (the ``ours`` check
  given to `OutputPlan.file`); anything else that exists needs ``--force``.
- Two outputs of one command are never the same file.
- A missing parent folder is created, and said on stderr (``rig identify: created the
  folder logs/run3``), when every input is there (a run that will fail to read its
  input leaves nothing behind; the reader's error says what is missing).
- A folder that a command writes named files into (``--plots``, ``--report``) may hold
  earlier files of those names, which are replaced; never an input.
- An output that exists and is a character device or a FIFO (``/dev/null``) is written
  through, never replaced (with ``--force``, as anything that exists); a block device or
  a socket is refused. Every output's folder must take writes (a read-only folder or
  mount is refused here, before any work).
- The writing itself is `rig.files.writing`: a unique temporary name in the target's
  folder, renamed into place when whole (nothing is left on a failure or a full disk).
- A history database (`OutputPlan.database`) is planned like an output: never an input
  or another output, a regular file or new.

Every option of every command that names a file has a `FileOption` as its argparse
type, saying its role (input, output, folder, database): tests/test_file_options.py
finds every such option from the parsers to try it, so an option added later is covered
by adding its type.

Failure modes: `OutputRefused` (a UsageError, exit code 2), one line naming the option,
the path and what to do, the same words in every command.
"""

from __future__ import annotations

import fnmatch
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from rig.errors import UsageError

STDOUT = "-"
"""The output name meaning standard output (where a command supports it)."""


class OutputRefused(UsageError):
    """An output path the command may not write (an input, taken, a folder in the way)."""


INPUT = "input"
"""A file the command reads (a config, a results file, a recording)."""
OUTPUT = "output"
"""A file the command writes (never an input; written by `rig.files`)."""
FOLDER = "folder"
"""A folder the command writes named files into (``--plots``, ``--report``)."""
DATABASE = "database"
"""A history database: read, and updated in place."""


@dataclass(frozen=True)
class FileOption:
    """The argparse ``type`` of every option that names a file: it says the file's role,
    so every command's file options can be found from its parser (tests/test_file_options.py
    tries each of them, hidden aliases too, with FIFOs, devices and its own inputs).

    role: `INPUT`, `OUTPUT`, `FOLDER` or `DATABASE`. what: the file in messages
    ("config", "recording", "results", ...). content: what a valid such file holds
    ("config:sim", "recording", "mcap", "drive", "results", "history"), for the tests.
    suffix: the name's required ending (an output, e.g. ".mcap"). folders: an input that
    may also be a folder of recordings (or a glob pattern).

    The value is the text given, unchanged: the rule itself is applied where the file is
    opened (`rig.files`, the readers, `OutputPlan`), so it holds for the Python API too and
    for a file that changes in between, and a refusal is the command's one line.
    """

    role: str
    what: str
    content: str | None = None
    suffix: str | None = None
    folders: bool = False

    @property
    def __name__(self) -> str:  # argparse names the type in some of its messages
        return self.what

    def __call__(self, text: str) -> str:
        return text


def file_options(parser) -> list[tuple[str, FileOption, object]]:
    """(dest, FileOption, action) of every option of ``parser`` that names a file."""
    return [(a.dest, a.type, a) for a in parser._actions if isinstance(a.type, FileOption)]



@dataclass(frozen=True)
class Output:
    """A planned output: ``path``; ``existed``: it was there at planning time;
    ``update``: it is ours and is updated in place (else written new or replaced)."""

    path: Path
    existed: bool
    update: bool


@dataclass(frozen=True)
class _Identity:
    shown: str
    real: str
    inode: tuple[int, int] | None


def _identity(path: str | Path) -> _Identity:
    text = os.fspath(path)
    real = os.path.realpath(text)
    try:
        st = os.stat(text)
        inode = (st.st_dev, st.st_ino)
    except OSError:
        inode = None
    return _Identity(text, real, inode)


def _same(a: _Identity, b: _Identity) -> bool:
    return a.real == b.real or (a.inode is not None and a.inode == b.inode)


class OutputPlan:
    """The outputs of one command run, checked against its ``inputs`` and each other.

    command: the command's name, for the notes on stderr. inputs: every file the command
    reads (None entries are skipped). say: where notes go (default: a line on stderr).
    """

    def __init__(self, command: str, inputs: Iterable[str | Path | None] = (), *, say: Callable[[str], None] | None = None):
        self.command = command
        self._inputs = [_identity(p) for p in inputs if p is not None and os.fspath(p) != STDOUT]
        self._planned: list[tuple[str, _Identity]] = []
        self._say = say or (lambda text: print(f"rig {command}: {text}", file=sys.stderr, flush=True))

    def add_input(self, path: str | Path) -> None:
        """Another file the command reads."""
        self._inputs.append(_identity(path))

    def _check_against_inputs_and_outputs(self, path: Path, option: str) -> _Identity:
        me = _identity(path)
        for other in self._inputs:
            if _same(me, other):
                how = "" if os.path.normpath(other.shown) == os.path.normpath(me.shown) else f" ({other.shown}, the same file)"
                raise OutputRefused(
                    f"{option} {path}: that is an input of this command{how}; a file read as data is "
                    "never written, with --force or without: give another name"
                )
        for other_option, other in self._planned:
            if _same(me, other):
                raise OutputRefused(f"{option} {path}: {other_option} writes that file already: give them different names")
        return me

    def refuse_inputs(self, path: str | Path, option: str) -> None:
        """`OutputRefused` if ``path`` is an input (or another output) of the command, with
        the message `file` would give; nothing is created or planned."""
        self._check_against_inputs_and_outputs(Path(path), option)

    def _inputs_missing(self) -> bool:
        return any(not os.path.exists(i.shown) for i in self._inputs)

    def _parent(self, path: Path, option: str) -> None:
        parent = path.parent if str(path.parent) else Path(".")
        if parent.is_dir() or self._inputs_missing():
            return
        missing = []
        probe = parent
        while not probe.exists() and probe != probe.parent:
            missing.append(probe)
            probe = probe.parent
        if probe.exists() and not probe.is_dir():
            raise OutputRefused(f"{option} {path}: cannot create it: {probe} is a file, not a folder")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            from rig.files import folder_error

            raise OutputRefused(f"{option} {path}: cannot create the folder {parent}: {folder_error(parent, exc)}") from None
        self._say(f"created the folder {parent}")  # the one the file goes into (with every folder above it that was missing)

    def file(
        self,
        path: str | Path,
        option: str,
        *,
        force: bool = False,
        ours: Callable[[Path], str | None] | None = None,
        kind: str = "file",
        must_exist: str | None = None,
    ) -> Output:
        """Check the file output ``path`` of ``option`` (e.g. "--out").

        force: replace an existing file that is not ours. ours: for a file updated in
        place by design, returns None when the existing file at the path is such a file
        of ours, else why not (e.g. "not a results file: unknown key x"); ``kind`` names
        such files in messages ("results file"). must_exist: the command only updates
        (``rig identify --drive`` alone): what to do instead, said when the file is
        missing. Creates a missing parent folder.
        """
        path = Path(path)
        if os.fspath(path) == STDOUT:
            raise OutputRefused(f"{option}: '-' (standard output) is not supported here: give a file name")
        me = self._check_against_inputs_and_outputs(path, option)
        existed = os.path.lexists(path)
        if existed and path.is_dir():
            raise OutputRefused(f"{option} {path}: is a folder; give a file name")
        through = self._special(path, option)
        update = False
        if must_exist and not existed:
            raise OutputRefused(f"{option} {path}: no such {kind}: it must exist already to be updated ({must_exist})")
        if through:
            if must_exist:
                raise OutputRefused(f"{option} {path}: a device or FIFO, not a {kind}: give a {kind}")
            if not force:
                raise OutputRefused(
                    f"{option} {path}: already exists (a device or FIFO: it is written through, never replaced); "
                    "give another name, or --force to write to it"
                )
        elif existed:
            if ours is not None:
                why_not = ours(path)
                if why_not is None and not force:
                    update = True
                elif why_not is not None and (must_exist or not force):
                    raise OutputRefused(
                        f"{option} {path}: exists and is not a {kind} of rig ({why_not}), so it is not updated: "
                        + ("give a results file" if must_exist else "give another name, or --force to replace it")
                    )
            elif not force:
                raise OutputRefused(f"{option} {path}: already exists; give another name, or --force to replace it")
        else:
            self._parent(path, option)
        if not self._inputs_missing():
            _writable(path if through else (path.parent if str(path.parent) else Path(".")), path, option)
        self._planned.append((option, me))
        return Output(path, existed, update)

    @staticmethod
    def _special(path: Path, option: str) -> bool:
        """True for an existing character device or FIFO (written through); `OutputRefused`
        for one that cannot be an output (a block device, a socket)."""
        from rig.errors import LogPathError
        from rig.files import WRITE_THROUGH, output_kind

        try:
            return output_kind(path) == WRITE_THROUGH
        except LogPathError as exc:
            raise OutputRefused(f"{option} {exc}") from None

    def database(self, path: str | Path, option: str) -> Path:
        """Check the database ``path`` that ``option`` updates in place (a history): never
        an input or another output, a regular file or missing (a device or FIFO is refused:
        SQLite keeps a journal next to it), in a folder that takes writes. Its content is
        the database's own check (`rig.history.store.open_history`)."""
        from rig.files import special_kind

        path = Path(path)
        me = self._check_against_inputs_and_outputs(path, option)
        try:
            kind = special_kind(os.stat(path).st_mode)
        except OSError:
            kind = None
        if kind is not None:
            raise OutputRefused(f"{option} {path}: {kind}, not a database file: give a file (a new name makes a new history)")
        parent = path.parent if str(path.parent) else Path(".")
        probe = parent
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        if probe.is_dir() and not self._inputs_missing():
            _writable(probe, path, option)
        self._planned.append((option, me))
        return path

    def folder(self, path: str | Path, option: str, *, writes: Iterable[str] = ("*",)) -> Path:
        """Check (and create) the folder ``path`` that ``option`` writes files into, named
        like the glob patterns ``writes``: none of them may be an input."""
        path = Path(path)
        if os.path.lexists(path) and not path.is_dir():
            raise OutputRefused(f"{option} {path}: is a file, not a folder: give a folder name")
        me = self._check_against_inputs_and_outputs(path, option)
        patterns = tuple(writes)
        real = os.path.realpath(path)
        for other in self._inputs:
            directory, name = os.path.split(other.real)
            if directory == real and any(fnmatch.fnmatch(name, p) for p in patterns):
                raise OutputRefused(
                    f"{option} {path}: holds the input {other.shown}, and files named like it are written there: "
                    "give another folder"
                )
        for other_option, other in self._planned:
            if os.path.dirname(other.real) == real and any(fnmatch.fnmatch(os.path.basename(other.real), p) for p in patterns):
                raise OutputRefused(f"{option} {path}: {other_option} {other.shown} is written there too: give them different names")
        if not path.is_dir() and not self._inputs_missing():
            try:
                path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                from rig.files import folder_error

                raise OutputRefused(f"{option} {path}: cannot create the folder: {folder_error(path, exc)}") from None
            self._say(f"created the folder {path}")
        if path.is_dir():
            _writable(path, path, option)
        self._planned.append((option, me))
        return path


def _writable(where: Path, path: Path, option: str) -> None:
    """`OutputRefused` unless the folder (or write-through file) ``where`` takes writes:
    checked when the run is planned, so a read-only folder is refused before anything
    moves (root passes permission bits, not a read-only mount)."""
    if os.access(where, os.W_OK | (os.X_OK if where.is_dir() else 0)):
        return
    try:
        read_only = bool(os.statvfs(where).f_flag & os.ST_RDONLY)
    except OSError:
        read_only = False
    folder = where if where.is_dir() else where.parent
    why = "read-only file system" if read_only else "permission denied (is it writable by you?)"
    subject = f"cannot write in {folder}" if where.is_dir() else f"cannot write to {where}"
    raise OutputRefused(f"{option} {path}: {subject}: {why}")


__all__ = ["DATABASE", "FOLDER", "INPUT", "OUTPUT", "STDOUT", "FileOption", "Output", "OutputPlan", "OutputRefused", "file_options"]
