"""Compiled forms of the plant's functions: ahead of time, just in time, or none.

The plant model (`rig.plant`) is written once, as plain Python on scalars and NumPy
arrays, so that it reads as the equations do. Each of its functions carries a type
signature (:func:`jit`), and the module ends with :func:`compile_module`, which replaces
them, in this order of preference, by:

1. ``"aot"``: an extension module compiled ahead of time from these same functions by
   numba's ``pycc``, built once per version of the source (a hash of the plant's and this
   file's text, the NumPy version and the Python build names the file) into
   `cache_directory` (``$RIG_CACHE_DIR/aot``, else ``~/.cache/rig/aot``), in a
   subprocess run from the package's own directory, under a file lock. Loading it takes
   about a millisecond and does not import numba: a whole `rig identify` process starts
   in a fraction of the time numba's just-in-time start-up costs (see
   benchmarks/bench_identify.py). Calls go through a thin wrapper that converts the
   arguments to the declared types (compiled code reads raw buffers and checks nothing).
2. ``"numba"``: numba's just-in-time compiler (cached on disk), when the ahead-of-time
   build is disabled (``RIG_NO_AOT=1``) or failed (no C compiler, say). Arguments go to
   numba as they are: it compiles a version for whatever types it is given.
3. ``"python"``: the functions unchanged, with ``RIG_NO_JIT=1`` or without numba: the
   same numbers, only slower.

Functions declared ``nogil`` (a whole simulation) release the GIL while their compiled
code runs, in both compiled forms, so threads run several at once on several cores
(`releases_gil` says whether they do here). pycc has no such option: the build passes
numba the flag numba's own ``nogil=True`` sets (`_releasing_gil`) and records the
functions it was set for (``.nogil`` beside the module).

Failure modes, each reported as one warning and never an exception: a failed build is
remembered for a day (a ``.failed`` file next to where the module would be, holding the
compiler's output), then retried; a module that is not the size recorded at its build
(``.size`` beside it) is rebuilt, one that does not load is removed and rebuilt next
time; a cache directory that cannot be written, or that other users could write to, is
not used. In each case the numba form runs instead, with the same numbers. The
wrapper raises TypeError or ValueError for arguments it cannot convert, and for an
array the function updates in place that is not a writable, contiguous float64 array of
the declared dimension (a converted copy would silently lose the update). It does not
check lengths: the functions index the parameter vector by the plant's constants.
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
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

_LOG = logging.getLogger(__name__)
_BUILDING = "_RIG_AOT_BUILDING"
_SIGNATURE = "__rig_signature__"
_NOGIL = "__rig_nogil__"
_RELEASED: set[str] = set()
"""Names (module.function) of the compiled functions that release the GIL in this process."""
_BUILD_TIMEOUT_S = 900
_RETRY_FAILED_S = 86400.0
_KEEP_BUILDS = 4
_SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]
_WRONG_SOURCE = 3
_WRONG_SOURCE_MESSAGE = "the compiler imported {found}, not {wanted}: another copy of rig is first on the path"

_SCALARS = {"f8": "float", "i8": "_index", "b1": "bool"}
_ARRAYS = {"f8[::1]": 1, "f8[:,::1]": 2}


def jit(*argument_types: str, returns: str, inplace: tuple[str, ...] = (), nogil: bool = False):
    """Declare a plant function's types for compilation (it is returned unchanged).

    argument_types: one per parameter, each ``"f8"`` (float), ``"i8"`` (integer), ``"b1"``
    (bool), ``"f8[::1]"`` (1-D float64 array) or ``"f8[:,::1]"`` (2-D, rows contiguous).
    returns: numba's name of the result type (``"f8"``, ``"none"``, ``"f8[::1]"``,
    ``"UniTuple(f8, 4)"``...). inplace: names of array parameters the function writes to.
    nogil: the compiled function releases the GIL while it runs (see `releases_gil`): for
    the long ones (a whole simulation), which other threads may run beside; never for
    the short ones a real-time loop calls, whose every call would then queue for the GIL
    behind whatever thread took it meanwhile.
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
        setattr(function, _NOGIL, bool(nogil))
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
            source = Path(namespace["__file__"])
            source.stat()
        except (KeyError, TypeError, OSError):  # no source file (a frozen install, say)
            compiled = None
        else:
            compiled, released = _load_or_build(namespace["__name__"], source)
        if compiled is not None:
            for name, function in functions.items():
                namespace[name] = _checked(getattr(compiled, name), function)
                if name in released and getattr(function, _NOGIL):
                    _RELEASED.add(f"{namespace['__name__']}.{name}")
            return "aot"
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a declared dependency
        return "python"
    for name, function in functions.items():
        nogil = getattr(function, _NOGIL)
        try:
            namespace[name] = numba.njit(cache=True, fastmath=False, nogil=nogil)(function)
        except RuntimeError:  # numba finds nowhere to cache: compile on every run instead
            namespace[name] = numba.njit(cache=False, fastmath=False, nogil=nogil)(function)
        if nogil:
            _RELEASED.add(f"{namespace['__name__']}.{name}")
    return "numba"


def releases_gil(function) -> bool:
    """Whether the compiled form of ``function`` (a module's declared function, as the
    module now holds it) runs without the GIL, so that threads can run several at once:
    declared ``nogil``, and compiled (ahead of time with the GIL released, or by numba);
    False for the plain Python form, and for an ahead-of-time build that could not
    release it (see `_build`)."""
    function = getattr(function, "py_func", None) or getattr(function, "__wrapped__", function)
    return f"{function.__module__}.{function.__name__}" in _RELEASED


def _declared(namespace: dict) -> dict:
    return {
        name: value
        for name, value in namespace.items()
        if callable(value) and hasattr(value, _SIGNATURE) and value.__module__ == namespace["__name__"]
    }


def cache_directory() -> Path:
    """Where ahead-of-time builds are kept: ``$RIG_CACHE_DIR/aot``, else
    ``$XDG_CACHE_HOME/rig/aot``, else ``~/.cache/rig/aot``."""
    if os.environ.get("RIG_CACHE_DIR"):
        return Path(os.environ["RIG_CACHE_DIR"]) / "aot"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rig" / "aot"


def build_name(module_name: str, source: Path) -> str:
    """The extension module's name for this version of ``source`` (module ``module_name``).

    The hash covers the module's file, this one and rig/parameters.py (whose order gives
    the plant's index constants), so the compiled functions may use only what those files
    define (and math, NumPy): constants from other modules would not trigger a rebuild
    when they change.
    """
    digest = hashlib.sha256()
    for part in (source.read_bytes(), Path(__file__).read_bytes(), Path(__file__).with_name("parameters.py").read_bytes()):
        digest.update(part)
        digest.update(b"\0")
    digest.update(f"{np.__version__}|{sys.version}|{sys.implementation.cache_tag}".encode())
    return f"{_prefix(module_name)}{digest.hexdigest()[:16]}"


def _prefix(module_name: str) -> str:
    return f"_rig_aot_{module_name.rsplit('.', 1)[-1]}_"


def _load_or_build(module_name: str, source: Path) -> tuple[object | None, frozenset[str]]:
    """(the compiled module or None, the names of its functions that release the GIL)."""
    directory = cache_directory()
    name = build_name(module_name, source)
    path = directory / (name + _SUFFIX)
    failed = directory / (name + ".failed")
    if _intact(path):
        return _load(name, path, directory), _released_names(path)
    if _failed_recently(failed):
        return None, frozenset()
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _LOG.warning("rig: cannot write %s (%s); using numba's just-in-time compiler", directory, exc)
        return None, frozenset()
    why = distrust(directory)
    if why is not None:  # said before 12 s of compiling, not after
        _LOG.warning("rig: not compiling into %s: %s; using numba's just-in-time compiler", directory, why)
        return None, frozenset()
    try:
        lock = os.open(directory / (name + ".lock"), os.O_RDONLY | os.O_CREAT, 0o644)
    except OSError as exc:
        _LOG.warning("rig: cannot write %s (%s); using numba's just-in-time compiler", directory, exc)
        return None, frozenset()
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            _LOG.warning("rig: waiting for another rig process to finish compiling the plant model")
            fcntl.flock(lock, fcntl.LOCK_EX)
        if not _intact(path) and not _failed_recently(failed):
            if path.exists():
                _LOG.warning("rig: %s is damaged (not the size it was built with): rebuilding it", path)
                path.unlink()
            _build_in_subprocess(module_name, source, directory, name, failed)
    finally:
        os.close(lock)
    if not _intact(path):
        return None, frozenset()
    _remove_old_builds(directory, module_name, keep=name)
    return _load(name, path, directory), _released_names(path)


def _released_names(path: Path) -> frozenset[str]:
    """The functions of the build at ``path`` compiled to release the GIL, as its build
    recorded them (``.nogil`` beside it; none when that is missing or unreadable)."""
    try:
        return frozenset(path.with_name(path.name + ".nogil").read_text().split())
    except OSError:
        return frozenset()


def _intact(path: Path) -> bool:
    """The module exists and has the size recorded when it was built (a truncated shared
    object would crash the process that maps it, not raise ImportError)."""
    try:
        recorded = int(path.with_name(path.name + ".size").read_text())
        return path.stat().st_size == recorded
    except (OSError, ValueError):
        return False


def _failed_recently(failed: Path) -> bool:
    """A build of this version failed less than `_RETRY_FAILED_S` ago (then it is retried:
    a compiler may have been installed since)."""
    try:
        return time.time() - failed.stat().st_mtime < _RETRY_FAILED_S
    except OSError:
        return False


def _build_in_subprocess(module_name: str, source: Path, directory: Path, name: str, failed: Path) -> None:
    _LOG.warning("rig: compiling the plant model ahead of time (once per version; about 12 s)")
    package_root = str(source.resolve().parents[module_name.count(".")])
    path = os.pathsep.join([package_root, *filter(None, [os.environ.get("PYTHONPATH")])])
    env = dict(os.environ, **{_BUILDING: "1", "PYTHONPATH": path})
    command = [sys.executable, "-m", __name__, module_name, str(source), str(directory), name]
    try:
        done = subprocess.run(
            command, cwd=package_root, env=env, capture_output=True, text=True, timeout=_BUILD_TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        _LOG.warning(
            "rig: compiling the plant model took over %d s; using numba's just-in-time compiler", _BUILD_TIMEOUT_S
        )
        return
    except OSError as exc:
        _LOG.warning("rig: cannot start the compiler (%s); using numba's just-in-time compiler", exc)
        return
    if done.returncode == 0:
        return
    if done.returncode == _WRONG_SOURCE:
        _LOG.warning("rig: %s; using numba's just-in-time compiler", done.stderr.strip().splitlines()[-1])
        return
    try:
        failed.write_text(done.stdout + done.stderr)
    except OSError:
        pass
    _LOG.warning(
        "rig: ahead-of-time compilation failed, using numba's just-in-time compiler instead "
        "(compiler output in %s; retried after a day, or delete it to retry now)",
        failed,
    )


def _load(name: str, path: Path, directory: Path):
    why = distrust(directory)
    if why is not None:
        _LOG.warning("rig: not loading compiled code from %s: %s; using numba's just-in-time compiler", directory, why)
        return None
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except ImportError as exc:
        _LOG.warning("rig: cannot load %s (%s): removed, it is rebuilt next time; using numba for now", path, exc)
        try:
            path.unlink()
        except OSError:
            pass
        return None
    return module


def distrust(directory: Path) -> str | None:
    """Why code in ``directory`` could be someone else's (None: only the user or root can
    have put it there): the folder, or the one holding it, belongs to another user, or
    others can write in it."""
    for folder in (directory, directory.parent):
        try:
            info = folder.stat()
        except OSError as exc:
            return f"{folder} cannot be read ({exc.strerror})"
        if info.st_uid not in (os.getuid(), 0):
            return f"{folder} belongs to another user (uid {info.st_uid})"
        if info.st_mode & 0o022 and not (folder == directory.parent and info.st_mode & 0o1000):
            return f"others can write in {folder} (chmod go-w it)"
    return None


def _remove_old_builds(directory: Path, module_name: str, keep: str) -> None:
    """Keep the newest few builds of this module (other checkouts may use them); remove
    older ones with their lock and failure files, and scratch directories of builds that
    were killed."""
    prefix = _prefix(module_name)
    now = time.time()
    builds = []
    for entry in directory.glob(prefix + "*"):
        try:
            if entry.is_dir():
                if now - entry.stat().st_mtime > 2 * _BUILD_TIMEOUT_S:
                    shutil.rmtree(entry, ignore_errors=True)
            elif entry.name.endswith(_SUFFIX) and not entry.name.startswith(keep):
                builds.append((entry.stat().st_mtime, entry))
        except OSError:  # another process pruned it first
            continue
    builds.sort(reverse=True)
    for _mtime, old in builds[_KEEP_BUILDS - 1 :]:
        stem = old.name[: -len(_SUFFIX)]
        companions = (old.name + ".size", old.name + ".nogil", stem + ".lock", stem + ".failed")
        for leftover in (old, *(directory / companion for companion in companions)):
            try:
                leftover.unlink()
            except OSError:
                pass


def _index(value) -> int:
    return operator.index(value)


def _array(value, ndim: int, name: str, inplace: bool) -> np.ndarray:
    if type(value) is np.ndarray and value.dtype == np.float64 and value.ndim == ndim and value.flags.c_contiguous:
        if inplace and not value.flags.writeable:
            raise ValueError(f"{name} is updated in place, but the array is read-only")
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


def _build(module_name: str, source: Path, directory: Path, name: str) -> None:
    """Compile ``module_name``'s declared functions into ``directory/name``; run in a subprocess.

    Exits with `_WRONG_SOURCE` when the module imported here is not ``source`` (another
    copy of the package first on the path), so that no wrong code is stored under its name.
    """
    import tempfile
    import warnings

    module = importlib.import_module(module_name)
    if not Path(module.__file__).resolve().samefile(source) or build_name(module_name, source) != name:
        sys.exit(_WRONG_SOURCE_MESSAGE.format(found=module.__file__, wanted=source))
    warnings.simplefilter("ignore")  # numba.pycc is pending deprecation; the fallback covers its removal
    from numba.pycc import CC

    functions = _declared(vars(module))
    nogil = {}
    with tempfile.TemporaryDirectory(dir=directory, prefix=name + ".") as scratch:
        cc = CC(name)
        cc.output_dir = scratch
        cc.verbose = False
        for function_name, dispatcher in functions.items():
            function = getattr(dispatcher, "py_func", dispatcher)
            argument_types, returns, _inplace = getattr(function, _SIGNATURE)
            cc.export(function_name, f"{returns}({', '.join(argument_types)})")(function)
            if getattr(function, _NOGIL):
                nogil[function] = function_name
        released = _releasing_gil(nogil, cc.compile)
        built = Path(scratch) / (name + _SUFFIX)
        size = Path(scratch) / "size"
        size.write_text(str(built.stat().st_size))
        marker = Path(scratch) / "nogil"
        marker.write_text("".join(f"{n}\n" for n in sorted(released)))
        for written in (built, size, marker):
            with open(written, "rb") as handle:
                os.fsync(handle.fileno())  # a power cut must not leave a truncated module
        final = directory / (name + _SUFFIX)
        os.replace(marker, final.with_name(final.name + ".nogil"))
        os.replace(size, final.with_name(final.name + ".size"))
        os.replace(built, final)


def _releasing_gil(nogil: dict, compile_all) -> set[str]:
    """Run ``compile_all`` (pycc's ``CC.compile``) with the Python entry point of each
    function in ``nogil`` (function -> exported name) compiled to release the GIL while the
    compiled code runs, as numba's ``nogil=True`` does just in time; the exported names it
    was done for.

    pycc has no option for it (numba issue 6382): its module compiler passes one set of
    compilation flags to numba's ``compile_extra`` for every export, so that call is
    wrapped here, in the build's own process, and the flags copied with ``release_gil``
    for the functions in ``nogil``. If a numba version no longer compiles through that
    name, nothing is released, the build says so in its ``.nogil`` record (empty), and
    callers run those functions on one thread (`releases_gil`).
    """
    try:
        from numba.pycc import compiler as pycc_compiler

        original = pycc_compiler.compile_extra
    except (ImportError, AttributeError):  # pragma: no cover - a numba without that layout
        compile_all()
        return set()
    released: set[str] = set()

    def compile_extra(typingctx, targetctx, func, args, return_type, flags, *rest, **options):
        if func in nogil:
            flags = flags.copy()
            flags.release_gil = True
            released.add(nogil[func])
        return original(typingctx, targetctx, func, args, return_type, flags, *rest, **options)

    pycc_compiler.compile_extra = compile_extra
    try:
        compile_all()
    finally:
        pycc_compiler.compile_extra = original
    return released


if __name__ == "__main__":
    try:
        _build(sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4])
    except SystemExit as exc:
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr)
            sys.exit(_WRONG_SOURCE)
        raise
