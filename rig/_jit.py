"""Compiled forms of the plant's functions: ahead of time, just in time, or none.

The plant model (`rig.plant`) is written once, as plain Python on scalars and NumPy
arrays, so that it reads as the equations do. Each of its functions carries a type
signature (:func:`jit`), and the module ends with :func:`compile_module`, which replaces
them, in this order of preference, by:

1. ``"aot"``: an extension module compiled ahead of time from these same functions by
   numba's ``pycc``, built once per version of the source (a hash of the plant's and this
   file's text, the NumPy version and the Python build names the file) into the cache
   directory ``$RIG_CACHE_DIR`` (default ``$XDG_CACHE_HOME/rig`` or ``~/.cache/rig``),
   in a subprocess, under a file lock. Loading it takes about a millisecond and does not
   import numba: a whole `rig identify` process starts in a fraction of the time numba's
   just-in-time start-up costs (see benchmarks/bench_identify.py). Calls go through a
   thin wrapper that converts the arguments to the declared types (compiled code reads
   raw buffers and does not check them itself).
2. ``"numba"``: numba's just-in-time compiler (cached on disk), when the ahead-of-time
   build is disabled (``RIG_NO_AOT=1``) or failed (no C compiler, say).
3. ``"python"``: the functions unchanged, with ``RIG_NO_JIT=1`` or without numba: the
   same numbers, only slower.

Failure modes: a failed build is remembered (a ``.failed`` file next to where the module
would be, holding the compiler's output) and reported once as a warning; later processes
use numba until the source changes or the file is removed. A cache directory that cannot
be written also falls back to numba. Arguments that cannot be converted raise TypeError
or ValueError; an array the function updates in place must already be a contiguous
float64 vector (a converted copy would silently lose the update), else TypeError.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import importlib
import importlib.machinery
import importlib.util
import logging
import operator
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

_LOG = logging.getLogger(__name__)
_BUILDING = "_RIG_AOT_BUILDING"
_SIGNATURE = "__rig_signature__"
_BUILD_TIMEOUT_S = 900
_KEEP_BUILDS = 4

_SCALARS = {"f8": "float", "i8": "_index", "b1": "bool"}
_ARRAYS = {"f8[::1]": 1, "f8[:,::1]": 2}


def jit(*argument_types: str, returns: str, inplace: tuple[str, ...] = ()):
    """Declare a plant function's types for compilation (it is returned unchanged).

    argument_types: one per parameter, each ``"f8"`` (float), ``"i8"`` (integer), ``"b1"``
    (bool), ``"f8[::1]"`` (1-D float64 array) or ``"f8[:,::1]"`` (2-D, rows contiguous).
    returns: numba's name of the result type (``"f8"``, ``"none"``, ``"f8[::1]"``,
    ``"UniTuple(f8, 4)"``...). inplace: names of array parameters the function writes to.
    """
    for kind in argument_types:
        if kind not in _SCALARS and kind not in _ARRAYS:
            raise TypeError(f"unsupported argument type {kind!r} (known: {', '.join([*_SCALARS, *_ARRAYS])})")

    def declare(function):
        names = function.__code__.co_varnames[: function.__code__.co_argcount]
        if len(names) != len(argument_types):
            raise TypeError(f"{function.__name__} has {len(names)} parameters but {len(argument_types)} types")
        for name in inplace:
            if name not in names or _ARRAYS.get(argument_types[names.index(name)]) is None:
                raise TypeError(f"{function.__name__}: in-place parameter {name!r} is not an array parameter")
        setattr(function, _SIGNATURE, (tuple(argument_types), returns, tuple(inplace)))
        return function

    return declare


def compile_module(namespace: dict) -> str:
    """Replace the module's declared functions by compiled ones; return the backend used.

    Call it at the end of the module, with ``globals()``. Returns ``"aot"``, ``"numba"`` or
    ``"python"`` (see the module docstring for which is chosen when).
    """
    functions = _declared(namespace)
    if os.environ.get("RIG_NO_JIT"):
        return "python"
    if not os.environ.get("RIG_NO_AOT") and not os.environ.get(_BUILDING):
        try:
            compiled = _load_or_build(namespace["__name__"], Path(namespace["__file__"]))
        except OSError as exc:  # the source cannot be read (a frozen install), say
            _LOG.debug("no ahead-of-time build: %s", exc)
            compiled = None
        if compiled is not None:
            for name, function in functions.items():
                namespace[name] = _checked(getattr(compiled, name), function)
            return "aot"
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a declared dependency
        return "python"
    for name, function in functions.items():
        namespace[name] = numba.njit(cache=True, fastmath=False)(function)
    return "numba"


def _declared(namespace: dict) -> dict:
    return {
        name: value
        for name, value in namespace.items()
        if callable(value) and hasattr(value, _SIGNATURE) and value.__module__ == namespace["__name__"]
    }


def cache_directory() -> Path:
    """Where ahead-of-time builds are kept."""
    if os.environ.get("RIG_CACHE_DIR"):
        return Path(os.environ["RIG_CACHE_DIR"]) / "aot"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rig" / "aot"


def build_name(module_name: str, source: Path) -> str:
    """The extension module's name for this version of ``source`` (module ``module_name``)."""
    digest = hashlib.sha256()
    for part in (source.read_bytes(), Path(__file__).read_bytes()):
        digest.update(part)
        digest.update(b"\0")
    digest.update(f"{np.__version__}|{sys.version}|{sys.implementation.cache_tag}".encode())
    return f"_rig_aot_{module_name.rsplit('.', 1)[-1]}_{digest.hexdigest()[:16]}"


def _load_or_build(module_name: str, source: Path):
    directory = cache_directory()
    name = build_name(module_name, source)
    path = directory / (name + importlib.machinery.EXTENSION_SUFFIXES[0])
    failed = directory / (name + ".failed")
    if path.exists():
        return _load(name, path)
    if failed.exists():
        return None
    try:
        directory.mkdir(parents=True, exist_ok=True)
        lock = open(directory / (name + ".lock"), "w")
    except OSError as exc:
        _LOG.debug("no ahead-of-time build: cannot write %s (%s)", directory, exc)
        return None
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.exists() and not failed.exists():
            _build_in_subprocess(module_name, directory, name, failed)
        if not path.exists():
            return None
    _remove_old_builds(directory, module_name, keep=path)
    return _load(name, path)


def _build_in_subprocess(module_name: str, directory: Path, name: str, failed: Path) -> None:
    _LOG.warning("rig: compiling the plant model ahead of time (once per version; about 10 s)")
    env = dict(os.environ, **{_BUILDING: "1"})
    command = [sys.executable, "-m", __name__, module_name, str(directory), name]
    try:
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=_BUILD_TIMEOUT_S)
        output, ok = done.stdout + done.stderr, done.returncode == 0
    except (OSError, subprocess.TimeoutExpired) as exc:
        output, ok = str(exc), False
    if not ok:
        failed.write_text(output)
        _LOG.warning(
            "rig: ahead-of-time compilation failed, using numba's just-in-time compiler instead "
            "(compiler output in %s; delete it to try again)",
            failed,
        )


def _load(name: str, path: Path):
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except ImportError as exc:
        _LOG.warning("rig: cannot load %s (%s); using numba's just-in-time compiler", path, exc)
        return None
    return module


def _remove_old_builds(directory: Path, module_name: str, keep: Path) -> None:
    """Keep the newest few builds of this module (other checkouts may use them)."""
    prefix = f"_rig_aot_{module_name.rsplit('.', 1)[-1]}_"
    builds = sorted(
        (p for p in directory.glob(prefix + "*") if p.suffix != ".lock" and p != keep),
        key=lambda p: p.stat().st_mtime,
        reverse=True,
    )
    for old in builds[_KEEP_BUILDS:]:
        try:
            old.unlink()
        except OSError:
            pass


def _index(value) -> int:
    return operator.index(value)


def _array(value, ndim: int, name: str, inplace: bool) -> np.ndarray:
    if type(value) is np.ndarray and value.dtype == np.float64 and value.ndim == ndim and value.flags.c_contiguous:
        return value
    if inplace:
        raise TypeError(f"{name} is updated in place, so it must be a contiguous {ndim}-D float64 array")
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-dimensional, got shape {array.shape}")
    return array


def _checked(compiled, function):
    """A Python function with ``function``'s name, parameters and docstring that converts
    its arguments to the declared types and calls the ahead-of-time ``compiled`` one."""
    argument_types, _returns, inplace = getattr(function, _SIGNATURE)
    names = function.__code__.co_varnames[: function.__code__.co_argcount]
    converted = []
    for name, kind in zip(names, argument_types):
        if kind in _SCALARS:
            converted.append(f"{_SCALARS[kind]}({name})")
        else:
            converted.append(f"_array({name}, {_ARRAYS[kind]}, {name!r}, {name in inplace})")
    source = f"def {function.__name__}({', '.join(names)}):\n    return _compiled({', '.join(converted)})\n"
    namespace = {"_compiled": compiled, "_array": _array, "_index": _index}
    exec(source, namespace)
    wrapper = functools.update_wrapper(namespace[function.__name__], function)
    wrapper.py_func = function
    return wrapper


def _build(module_name: str, directory: Path, name: str) -> None:
    """Compile ``module_name``'s declared functions into ``directory/name``; run in a subprocess."""
    import tempfile
    import warnings

    warnings.simplefilter("ignore")
    from numba.pycc import CC

    module = importlib.import_module(module_name)
    functions = _declared(vars(module))
    with tempfile.TemporaryDirectory(dir=directory, prefix=name + ".") as scratch:
        cc = CC(name)
        cc.output_dir = scratch
        cc.verbose = False
        for function_name, dispatcher in functions.items():
            function = getattr(dispatcher, "py_func", dispatcher)
            argument_types, returns, _inplace = getattr(function, _SIGNATURE)
            cc.export(function_name, f"{returns}({', '.join(argument_types)})")(function)
        cc.compile()
        built = Path(scratch) / (name + importlib.machinery.EXTENSION_SUFFIXES[0])
        if not built.exists():
            candidates = list(Path(scratch).glob(name + "*"))
            if not candidates:
                raise RuntimeError(f"pycc wrote no module for {name}")
            built = candidates[0]
        os.replace(built, directory / (name + importlib.machinery.EXTENSION_SUFFIXES[0]))


if __name__ == "__main__":
    _build(sys.argv[1], Path(sys.argv[2]), sys.argv[3])
