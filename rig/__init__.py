"""rig: host software for an inverted-pendulum lab rig (record, identify, balance, diagnose)."""

from rig._version import __version__

__all__ = ["__version__"]
