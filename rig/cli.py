"""The `rig` command line: one entry point, one module per subcommand.

Each module in `rig.commands` provides ``add_parser(subparsers)`` and ``run(args) -> int``.
This module turns every `RigError` into one line on stderr and its exit code, with the
prefix argparse gives its own errors (``rig identify: error: ...``: one prefix for every
error of every command; ``rig: error:`` before a command is known), says once on stderr
when an option was given by its old name (``rig balance: note: --log is now --out``,
`rig.arguments.hidden_alias`), Ctrl-C into exit 130 and SIGTERM into 143; anything else is a bug and keeps its
traceback.

SIGTERM stops the program with 143 from the first line of this module on, before the heavy
imports: while this module imports, at once (nothing is open yet); from `main` on, as an
exception (`Terminated`, so that every ``finally`` runs: logs finished, drive zeroed,
workers ended, a compile of the plant model cleaned up). An exception raised while Python
runs a callback of its own (the import machinery's module-lock callback, a ``__del__``) is
only printed ("Exception ignored in ..."), and the program used to run on to exit 0;
`sys.unraisablehook` sees such a swallowed Ctrl-C or SIGTERM and sends the signal again a
few milliseconds later, when the interpreter is back in ordinary code. A library may also
swallow it (PyYAML's import catches what its C part raises) or turn it into its own error
(NumPy's: ImportError): the handlers note every stop they raise (`rig.console.STOPS_RAISED`),
so the run ends as that stop once the command's modules are imported, a job's
`StopSignals` starts as requested, and the exit status is the stop's. Once the command is
over, SIGTERM has its default action again.

It also limits OpenBLAS to one thread (unless OPENBLAS_NUM_THREADS is set): rig's matrices
are small, and OpenBLAS's idle workers spin, which doubled the CPU time of `rig diagnose`
(kawata_cart_pendulum.csv: 29.5 s CPU, 15.7 s with one thread, the same 16 s wall) and
would take a core from the balance loop on a two-core machine.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

from rig.errors import RigError, Terminated

REDELIVER_S = 0.005
"""How long after a swallowed stop signal it is sent again (see the module docstring)."""

_swallowed: list[int] = []
_previous_unraisablehook = sys.unraisablehook


def _leave_terminated(_signum, _frame):
    """SIGTERM before a command runs (this module still importing): nothing is open or
    written yet, so leave at once, with the line and the status a stopped command gives."""
    os.write(2, b"rig: terminated (SIGTERM)\n")
    os._exit(143)


def _raise_terminated(_signum, _frame):
    _stopped_by.append(signal.SIGTERM)
    raise Terminated()


def _raise_interrupt(_signum, _frame):
    _stopped_by.append(signal.SIGINT)
    raise KeyboardInterrupt()


def _on_unraisable(unraisable) -> None:
    """A Ctrl-C or SIGTERM raised inside one of Python's own callbacks was swallowed: send
    it again from a timer, once the interpreter is back in ordinary code."""
    exc = unraisable.exc_value
    if isinstance(exc, KeyboardInterrupt) and threading.current_thread() is threading.main_thread():
        _swallowed.append(signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)
        signal.signal(signal.SIGALRM, _redeliver)
        signal.setitimer(signal.ITIMER_REAL, REDELIVER_S)
        return
    _previous_unraisablehook(unraisable)


def _redeliver(_signum, _frame) -> None:
    """Send the swallowed signals again: whatever handler is active now takes them."""
    while _swallowed:
        os.kill(os.getpid(), _swallowed.pop(0))


def install_stop_handlers() -> None:
    """SIGTERM as `Terminated` and swallowed stop signals sent again (module docstring);
    on the main thread only."""
    global _previous_unraisablehook
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    if signal.getsignal(signal.SIGINT) in (signal.default_int_handler, _raise_interrupt):
        signal.signal(signal.SIGINT, _raise_interrupt)
    if sys.unraisablehook is not _on_unraisable:
        _previous_unraisablehook = sys.unraisablehook
        sys.unraisablehook = _on_unraisable


if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
    signal.signal(signal.SIGTERM, _leave_terminated)  # first of all: a SIGTERM from here on stops the program (143)

from rig.console import STOPS_RAISED  # noqa: E402 - after the handler (a few ms of imports)

_stopped_by = STOPS_RAISED
"""The stop signals this run raised as exceptions (`rig.console.STOPS_RAISED`): `_run`
reports them even when a library turned one into an error of its own (NumPy's import makes
it an ImportError) or swallowed it (PyYAML's import), and a job started after that stops
at once."""

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy is imported (see above)

import argparse  # noqa: E402
import importlib  # noqa: E402

from rig._version import __version__  # noqa: E402

COMMANDS = (
    "sim",
    "status",
    "record",
    "recover",
    "export",
    "identify",
    "lqr",
    "balance",
    "diagnose",
    "demo",
    "check",
    "history",
)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors, as every other error of rig: ``rig balance: error:
    argument --rate: 1e+09 is outside its range: 200 to 10000 Hz (rig balance --help)``.

    Abbreviated option names are refused (``allow_abbrev=False``) on every command: an
    abbreviation would reach the hidden old names of renamed options (``--cs`` for export's
    ``--csv``) without their note, and its errors named them (``--mod could match --model,
    --models``); a script that abbreviates also breaks the day an option with the same
    prefix is added."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} ({self.prog} --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or of the command ``only`` alone.

    Each command's module is imported to add its options, so building one command's parser
    keeps a run's start-up to what that command needs.
    """
    parser = _Parser(
        prog="rig",
        description=(
            "Host software for the inverted-pendulum rig: record free vibrations, identify "
            "friction, design and run an LQR balance loop, diagnose model gaps. The commands "
            "that talk to a rig (status, record, balance, check) take --port P (hardware, or the port "
            "`rig sim --pty` prints) or --sim (the simulated rig in the process); identify, "
            "lqr, diagnose, export, recover and history work on files (check on a file too)."
        ),
        epilog="Start with `rig demo`: the whole pipeline on the simulated rig.",
    )
    parser.add_argument("--version", action="version", version=f"rig {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS if only is None else (only,):
        module = importlib.import_module(f"rig.commands.{name}")
        sub = module.add_parser(subparsers)
        sub.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command ``argv`` (default: this process's arguments) and return its exit code.

    As the program itself (``argv`` None: the ``rig`` script, ``python -m rig.cli``), a run
    ended by Ctrl-C or SIGTERM leaves at once once every ``finally`` has run (logs finished,
    drive zeroed, workers ended): Python's own clean-up after SciPy and python-control are
    loaded takes most of a second (README, "What rig refuses, and why"), which a stop must not wait for.
    """
    code = _main(argv)
    if argv is None:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the command is over: a late SIGTERM ends it silently
        if code in (130, 141, 143):
            _leave_now(code)
    return code


def _leave_now(code: int) -> None:
    """Flush what was printed and end the process without the interpreter's clean-up."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def _main(argv: list[str] | None) -> int:
    arguments = sys.argv[1:] if argv is None else list(argv)
    chosen = arguments[0] if arguments and arguments[0] in COMMANDS else None
    _stopped_by.clear()
    main_thread = threading.current_thread() is threading.main_thread()
    interrupt, hook = (signal.getsignal(signal.SIGINT) if main_thread else None), sys.unraisablehook
    try:
        return _run(argv, chosen)
    finally:  # Ctrl-C and the hook as they were for the caller (a notebook, a test)
        _stopped_by.clear()
        if main_thread and interrupt is not None:
            signal.signal(signal.SIGINT, interrupt)
        sys.unraisablehook = hook


def _run(argv: list[str] | None, chosen: str | None) -> int:
    try:  # start-up too: a Ctrl-C while the plant model compiles is one line, not a traceback
        install_stop_handlers()
        parser = build_parser(chosen)
        if _stopped_by:  # raised while the command's modules were imported, and swallowed there
            return _stopped(_stopped_by[-1])
        args, extra = parser.parse_known_args(argv)
        if extra:  # the command's own prefix and help hint, not the root parser's
            _command_parser(parser, getattr(args, "command", None)).error(f"unrecognized arguments: {' '.join(extra)}")
        if not getattr(args, "_run", None):
            parser.print_help()
            return 2
        _note_renamed(parser, chosen, sys.argv[1:] if argv is None else list(argv))
        _check_force(_command_parser(parser, args.command), args)
        code = int(args._run(args) or 0)
        if _stopped_by and code not in (130, 143):  # raised, and swallowed on its way up
            return _stopped(_stopped_by[-1])
        return code
    except RigError as exc:
        print(f"{_prog(chosen)}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except Terminated:
        return _stopped(signal.SIGTERM)
    except KeyboardInterrupt:
        return _stopped(signal.SIGINT)
    except BrokenPipeError:
        return _pipe_closed()
    except BaseException:
        if _stopped_by:  # the stop, turned into another error on its way up (an ImportError from NumPy's import)
            return _stopped(_stopped_by[-1])
        raise


def _prog(chosen: str | None) -> str:
    """The prefix of the command's lines: ``rig identify`` (``rig`` before a command is known)."""
    return f"rig {chosen}" if chosen else "rig"


def _command_parser(parser: argparse.ArgumentParser, command: str | None) -> argparse.ArgumentParser:
    """The parser of ``command`` (the root parser when no command was given)."""
    if command is None:
        return parser
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices[command]


def _check_force(command: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--force without --out is a usage error on every command that has both: a default
    output name is new on every run, so --force would replace nothing and say nothing."""
    from rig.errors import UsageError
    out = next((a for a in command._actions if a.dest == "out" and "--out" in a.option_strings), None)
    if out is not None and getattr(args, "force", False) and getattr(args, "out", None) is None:
        if getattr(args, "file", None):  # rig check FILE: records nothing, writes no --out
            raise UsageError("--force replaces an existing --out recording; checking a FILE records none: leave out --force")
        kind = "folder's files" if getattr(out.type, "role", None) == "folder" else "file"
        raise UsageError(f"--force replaces an existing --out {kind}: give --out {out.metavar or 'FILE'} too")


def _note_renamed(parser: argparse.ArgumentParser, chosen: str | None, arguments: list[str]) -> None:
    """One note on stderr per old option name ``arguments`` used (`rig.arguments.hidden_alias`)."""
    from rig.arguments import renamed

    if chosen is None:
        return
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for old, new in renamed(action.choices[chosen], arguments[1:]):
        print(f"{_prog(chosen)}: note: {old} is now {new} (the old name still works, for now)", file=sys.stderr)


def _stopped(signum: int) -> int:
    """The line and the exit status of a run a stop signal ended."""
    if signum == signal.SIGTERM:
        print("rig: terminated (SIGTERM)", file=sys.stderr)
        return 143
    print("rig: interrupted", file=sys.stderr)
    return 130


def _pipe_closed() -> int:
    """The reader of standard output stopped reading (``rig export --out - | head``): leave
    quietly with 141, what a shell shows for a program SIGPIPE ended. Standard output is
    pointed at /dev/null first, so that the interpreter's last flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    return 141



if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
