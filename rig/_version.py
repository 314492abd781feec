"""The version of the rig package (read by the package and by what it writes into logs)."""

__version__ = "0.1.0"
