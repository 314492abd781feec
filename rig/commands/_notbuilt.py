"""Placeholder behaviour for subcommands whose issue has not landed yet."""

from __future__ import annotations

from rig.errors import RigError


class NotBuiltError(RigError):
    """The subcommand exists in the CLI but its implementation has not landed."""

    exit_code = 3


def not_built(name: str):
    def run(args) -> int:
        raise NotBuiltError(f"`rig {name}` is not built yet")

    run.not_built = True
    return run
