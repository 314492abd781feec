"""The `rig` command line: one entry point, one module per subcommand.

Each module in `rig.commands` provides ``add_parser(subparsers)`` and ``run(args) -> int``.
This module turns every `RigError` into one line on stderr (``rig: error: ...``) and its
exit code, Ctrl-C into exit 130; anything else is a bug and keeps its traceback.

It also limits OpenBLAS to one thread (unless OPENBLAS_NUM_THREADS is set): rig's matrices
are small, and OpenBLAS's idle workers spin, which doubled the CPU time of `rig diagnose`
(kawata_cart_pendulum.csv: 29.5 s CPU, 15.7 s with one thread, the same 16 s wall) and
would take a core from the balance loop on a two-core machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before NumPy is imported (see above)

import argparse
import importlib
import signal
import sys

from rig._version import __version__
from rig.errors import RigError, Terminated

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
    argument --rate: 1e+09 is outside its range: 200 to 10000 Hz (rig balance --help)``."""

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
    if argv is None and code in (130, 143):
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
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:  # start-up too: a Ctrl-C while the plant model compiles is one line, not a traceback
        parser = build_parser(chosen)
        args = parser.parse_args(argv)
        if not getattr(args, "_run", None):
            parser.print_help()
            return 2
        return int(args._run(args) or 0)
    except RigError as exc:
        print(f"rig: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except Terminated:
        print("rig: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("rig: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _pipe_closed()


def _pipe_closed() -> int:
    """The reader of standard output stopped reading (``rig export --csv - | head``): leave
    quietly with 141, what a shell shows for a program SIGPIPE ended. Standard output is
    pointed at /dev/null first, so that the interpreter's last flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    return 141


def _raise_terminated(_signum, _frame):
    raise Terminated()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
