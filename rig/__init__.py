"""rig: host software for an inverted-pendulum lab rig (record, identify, balance, diagnose)."""

__version__ = "0.1.0"
