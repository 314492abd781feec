"""`rig sim`: not built yet (its issue has not landed)."""

from __future__ import annotations

from rig.commands._notbuilt import not_built

run = not_built("sim")


def add_parser(subparsers):
    return subparsers.add_parser("sim", help="(not built yet)", description="Not built yet.")
