"""The project's exception hierarchy.

Every error a user can cause or meet at the rig is a `RigError`; the CLI prints its
message as one line and exits with its `exit_code`. Messages say what went wrong and the
likely cause ("no answer from /dev/ttyUSB0 within 1.0 s: is the rig powered and the
firmware running?"), never just a type name. Anything that is not a RigError is a bug
and keeps its traceback.

Each error also derives from the built-in exception a Python user would catch for it, as
pyserial's ``SerialException(IOError)`` and python-control's
``ControlArgument(TypeError)`` do: bad input (`UsageError` and its children
`ConfigError`, `DataError`, `LogPathError`) is a `ValueError`; a rig that cannot be
reached (`RigConnectionError`) a `ConnectionError`; a rig that answers in a way this
software does not understand (`ProtocolError`) and a log that cannot be written
(`LogWriteError`) an `OSError`; a model that cannot do what was asked (`ModelError`)
an `ArithmeticError`. So ``except ValueError`` in a notebook catches a bad file, and
``except OSError`` a dead link.
"""

from __future__ import annotations


class RigError(Exception):
    """Base of every expected failure; ``exit_code`` is what the CLI returns."""

    exit_code = 1


class UsageError(RigError, ValueError):
    """Bad input from the user: arguments, files, data that cannot be used."""

    exit_code = 2


class ConfigError(UsageError):
    """A configuration file is missing, malformed, or has unknown keys or wrong types."""


class DataError(UsageError):
    """A recording cannot be used: missing columns, NaNs, non-monotonic time, too short."""


class LogPathError(UsageError):
    """A log or output file cannot be created where asked (exists, no directory, no permission)."""


class LogWriteError(RigError, OSError):
    """Writing to an open log failed (disk full, device removed)."""


class ModelError(RigError, ArithmeticError):
    """A model cannot do what was asked (e.g. linearise a discontinuous friction law)."""


class RigConnectionError(RigError, ConnectionError):
    """The rig cannot be reached or stopped answering: port missing, busy, or silent."""


class ProtocolError(RigError, OSError):
    """The rig answered, but not in a way this software understands (e.g. version)."""


class DeviceFault(RigError):
    """The device reports a latched fault (watchdog, travel limit, e-stop)."""

    def __init__(self, message: str, faults: int = 0):
        super().__init__(message)
        self.faults = faults


class SafetyStop(RigError):
    """The safety supervisor stopped a run; ``reason`` names why."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived; raised like Ctrl-C so every ``finally`` (zero the drive, finish
    the log) runs. The CLI installs the handler and exits with 143."""


class OutOfRange(ValueError):
    """A number of a config dataclass that is not finite or outside its physical range:
    ``name`` is the field, ``detail`` what is wrong and what is allowed. Raised by the
    dataclasses' own checks (a ValueError, so code that builds one directly sees the
    usual exception); `rig.config.load` turns it into a `ConfigError` naming the file and
    the dotted key."""

    def __init__(self, name: str, detail: str):
        super().__init__(f"{name}: {detail}")
        self.name = name
        self.detail = detail
