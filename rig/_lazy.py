"""Package names imported on first use (PEP 562), so that importing one light module of a
package does not import its heavy siblings (a command's ``--help`` builds its options
from such modules).

``__getattr__, __dir__ = lazy(__name__, globals(), {"Name": "submodule", ...})`` in a
package's ``__init__``: ``package.Name`` and ``from package import Name`` import
``package.submodule`` then, and keep the value. Failure modes: an unknown name is the
usual AttributeError; a submodule's import errors are its own.
"""

from __future__ import annotations

import importlib
from typing import Callable, Mapping


def lazy(package: str, namespace: dict, where: Mapping[str, str]) -> tuple[Callable, Callable]:
    """(``__getattr__``, ``__dir__``) for ``package`` whose names ``where`` maps to the
    submodule defining each."""

    def __getattr__(name: str):
        if name in where:
            value = getattr(importlib.import_module(f"{package}.{where[name]}"), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted([*namespace, *where])

    return __getattr__, __dir__
