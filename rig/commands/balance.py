"""`rig balance`: not built yet (its issue has not landed)."""

from __future__ import annotations

from rig.commands._notbuilt import not_built

run = not_built("balance")


def add_parser(subparsers):
    return subparsers.add_parser("balance", help="(not built yet)", description="Not built yet.")
