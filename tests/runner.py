"""Running `rig` commands fast and contained, for the tests that run hundreds of them.

`Runner` starts one helper process that imports rig's command line and the modules the
commands load, once; then it forks a child per run (the helper is single-threaded, so
forking it is safe): a run costs a fork, not a Python start-up and rig's imports (about
50 ms instead of 0.5-1 s). Each child runs ``rig.cli.main(argv)`` in its own working
directory and process group, with stdout and stderr to files and stdin from /dev/null,
under an address-space limit (RLIMIT_AS: what the helper maps already plus
``memory_bytes``) and a wall-clock timeout, after which its whole process group is
killed and the `Run` says so. An exception that escapes ``main`` is printed as a
traceback on stderr (exit 70), as the real program would print it.

    with Runner() as runner:
        run = runner.run(["identify", "rec.csv"], cwd=tmp_path, timeout=30)
        assert run.code == 0 and not run.traceback

Failure modes: `RuntimeError` when the helper cannot start or dies.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PRELOAD = (
    "rig.cli",
    *(f"rig.commands.{name}" for name in ("sim", "status", "record", "recover", "export", "identify", "lqr", "balance",
                                          "diagnose", "demo", "check", "history")),
    "rig.plant",
    "rig.records",
    "rig.logio",
    "rig.identify.models",
    "rig.identify.drive",
    "rig.diagnose.workflow",
    "rig.check.compare",
    "rig.check.session",
    "rig.history.store",
    "rig.history.view",
    "rig.control.params",
    "rig.control.design",
    "rig.control.loop",
    "rig.record",
    "rig.sim.inprocess",
    "rig.batch",
)
"""What the helper imports before it forks (what a run would import anyway)."""

TRACEBACK = "Traceback (most recent call last)"

ESCAPED = 70
"""The exit code of a child whose command let an exception escape (a bug)."""


@dataclass
class Run:
    """One run: its argv, exit code (None: killed at the timeout), output, time."""

    argv: list[str]
    code: int | None
    stdout: str
    stderr: str
    seconds: float

    @property
    def timed_out(self) -> bool:
        return self.code is None

    @property
    def traceback(self) -> bool:
        return TRACEBACK in self.stderr

    def __str__(self) -> str:
        return f"rig {' '.join(self.argv)} -> {self.code} in {self.seconds:.2f} s\nstdout: {self.stdout[-2000:]}\nstderr: {self.stderr[-3000:]}"


class Runner:
    """The helper process (module docstring); ``env``: variables every run gets."""

    def __init__(self, env: dict[str, str] | None = None, preload: tuple[str, ...] = PRELOAD):
        environment = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
        environment.setdefault("OPENBLAS_NUM_THREADS", "1")
        environment.update(env or {})
        self._scratch = tempfile.TemporaryDirectory(prefix="rig-runner-")
        self._process = subprocess.Popen(
            [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT)!r}); from tests.runner import _serve; _serve({list(preload)!r})"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=environment, cwd=ROOT, text=True,
        )
        ready = self._process.stdout.readline()
        if ready.strip() != "ready":
            raise RuntimeError(f"the runner's helper did not start: {ready}{self._process.stderr.read()}")
        self._count = 0

    def run(
        self, argv: list[str], cwd: str | os.PathLike, *, timeout: float = 60.0, memory_bytes: int = 1 << 30,
        env: dict[str, str] | None = None, stdin: str | os.PathLike | None = None,
    ) -> Run:
        """Run ``rig argv`` in ``cwd`` (module docstring); ``stdin``: a file to read as standard input."""
        self._count += 1
        out = Path(self._scratch.name) / f"{self._count}.out"
        err = Path(self._scratch.name) / f"{self._count}.err"
        request = {
            "argv": [str(a) for a in argv], "cwd": str(cwd), "timeout": timeout, "memory": memory_bytes,
            "out": str(out), "err": str(err), "env": env or {}, "stdin": str(stdin) if stdin else os.devnull,
        }
        if self._process.poll() is not None:
            raise RuntimeError(f"the runner's helper died: {self._process.stderr.read()}")
        self._process.stdin.write(json.dumps(request) + "\n")
        self._process.stdin.flush()
        line = self._process.stdout.readline()
        if not line:
            raise RuntimeError(f"the runner's helper died: {self._process.stderr.read()}")
        reply = json.loads(line)
        text = {p: p.read_text(errors="replace") if p.exists() else "" for p in (out, err)}
        for p in (out, err):
            p.unlink(missing_ok=True)
        return Run(request["argv"], reply["code"], text[out], text[err], reply["seconds"])

    def close(self) -> None:
        if self._process.poll() is None:
            self._process.stdin.close()
            try:
                self._process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        self._scratch.cleanup()

    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _serve(preload: list[str]) -> None:
    """The helper: import ``preload``, then fork a child per request line on stdin."""
    import importlib
    import threading

    for name in preload:
        importlib.import_module(name)
    if threading.active_count() != 1:
        print(f"threads after the preload: {threading.enumerate()}", file=sys.stderr, flush=True)
        sys.exit(1)
    print("ready", flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        started = time.monotonic()
        pid = os.fork()
        if pid == 0:
            _child(request)
        code = _wait(pid, request["timeout"])
        print(json.dumps({"code": code, "seconds": time.monotonic() - started}), flush=True)


def _wait(pid: int, timeout: float) -> int | None:
    """The exit code of child ``pid`` (128 + N when killed by signal N), or None after
    killing its process group at the timeout."""
    import signal

    fd = os.pidfd_open(pid)
    try:
        ready, _w, _x = select.select([fd], [], [], timeout)
    finally:
        os.close(fd)
    if not ready:
        for target in (lambda: os.killpg(pid, signal.SIGKILL), lambda: os.kill(pid, signal.SIGKILL)):
            try:
                target()
            except (ProcessLookupError, PermissionError):
                pass
        os.waitpid(pid, 0)
        return None
    _pid, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        return 128 + os.WTERMSIG(status)
    code = os.WEXITSTATUS(status)
    try:  # whatever the command left running in its group (a worker) goes with it
        os.killpg(pid, 9)
    except (ProcessLookupError, PermissionError):
        pass
    return code


def _child(request: dict) -> None:
    """Run one command as the real program would, then leave without clean-up."""
    import resource
    import signal
    import traceback

    code = ESCAPED
    try:
        os.setpgid(0, 0)
        for number in (signal.SIGINT, signal.SIGTERM, signal.SIGPIPE):
            signal.signal(number, signal.SIG_DFL if number != signal.SIGINT else signal.default_int_handler)
        stdin = os.open(request["stdin"], os.O_RDONLY)
        out = os.open(request["out"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        err = os.open(request["err"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(stdin, 0)
        os.dup2(out, 1)
        os.dup2(err, 2)
        for fd in (stdin, out, err):
            os.close(fd)
        sys.stdin = open(0, "r", closefd=False)
        sys.stdout = open(1, "w", closefd=False)
        sys.stderr = open(2, "w", closefd=False)
        os.chdir(request["cwd"])
        os.environ.update(request["env"])
        mapped = _mapped_bytes()
        limit = mapped + int(request["memory"])
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        from rig.cli import main

        try:
            code = int(main(request["argv"]) or 0)
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        except BaseException:
            traceback.print_exc()
            code = ESCAPED
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


def _mapped_bytes() -> int:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0
