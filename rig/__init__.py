"""rig: host software for an inverted-pendulum lab rig (record, identify, balance, diagnose).

The Python API (numpydoc docstrings in `rig.api`)::

    import rig
    with rig.open_rig(sim=True) as r:            # or rig.open_rig(port="/dev/ttyUSB0")
        rig.record_free_vibration(r, "logs/free.mcap", overwrite=True)
    record = rig.load_record("logs/free.mcap")   # CSV or MCAP
    ident = rig.identify_record(record)          # linear, Coulomb, cubic
    print(ident.models["coulomb"].summary())     # values +- errors, sigma, Ljung-Box, AIC/BIC
    diagnosis = rig.diagnose_record(record)      # what the model misses
    design = rig.design_lqr(ident)               # or rig.load_results("logs/results.yaml")
    design.closed_loop_discrete                  # a python-control StateSpace

Names are loaded on first use, so ``import rig`` stays cheap (the command line imports
only what the chosen command needs). The errors (`RigError`, `UsageError`, `DataError`,
`ConfigError`, `RigConnectionError`, ...) are those of `rig.errors`.
"""

from rig._version import __version__

_API = {
    "open_rig": "rig.api",
    "record_free_vibration": "rig.api",
    "load_record": "rig.api",
    "identify_record": "rig.api",
    "diagnose_record": "rig.api",
    "design_lqr": "rig.api",
    "load_results": "rig.api",
    "plant_of": "rig.api",
    "Identification": "rig.identify.models",
    "ModelResult": "rig.identify.models",
    "FitResult": "rig.identify.fit",
    "Diagnosis": "rig.diagnose.workflow",
    "IdentifiedParameters": "rig.results",
    "Design": "rig.control.design",
    "PARAMETERS": "rig.parameters",
    "Rig": "rig.interface",
    "Sample": "rig.interface",
    "Record": "rig.series",
    "PlantParameters": "rig.plant",
    "RigError": "rig.errors",
    "UsageError": "rig.errors",
    "ConfigError": "rig.errors",
    "DataError": "rig.errors",
    "ModelError": "rig.errors",
    "RigConnectionError": "rig.errors",
    "ProtocolError": "rig.errors",
    "DeviceFault": "rig.errors",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'rig' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
