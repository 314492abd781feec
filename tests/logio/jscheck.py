"""Run the independent MCAP reader (tests/js/check_mcap.cjs: @mcap/core + Foxglove's CDR decoder).

`js_checker()` returns a function path -> summary dict, or calls `pytest.skip` when Node,
npm or the packages are not available. The packages are installed once per machine into
a cache directory (``$RIG_TEST_CACHE`` or ``~/.cache/rig-tests``) from tests/js/package.json;
when that install fails (no network) the cross-check is skipped, never failed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

JS_DIR = Path(__file__).resolve().parent.parent / "js"


def _cache_dir() -> Path:
    root = Path(os.environ.get("RIG_TEST_CACHE") or Path.home() / ".cache" / "rig-tests")
    return root / "mcap-js"


def _installed(cache: Path) -> bool:
    wanted = (JS_DIR / "package.json").read_text()
    have = cache / "package.json"
    return have.is_file() and have.read_text() == wanted and (cache / "node_modules" / "@mcap" / "core").is_dir()


def js_checker():
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node/npm not available: independent MCAP reader cross-check skipped")
    cache = _cache_dir()
    if not _installed(cache):
        try:
            cache.mkdir(parents=True, exist_ok=True)
            shutil.copy(JS_DIR / "package.json", cache / "package.json")
            done = subprocess.run(
                [npm, "install", "--no-audit", "--no-fund", "--loglevel=error"],
                cwd=cache,
                capture_output=True,
                text=True,
                timeout=240,
            )
        except (OSError, subprocess.TimeoutExpired) as exc:
            pytest.skip(f"could not install @mcap/core into {cache}: {exc}")
        if done.returncode != 0 or not _installed(cache):
            pytest.skip(f"could not install @mcap/core into {cache}: {done.stderr.strip()[-300:]}")
    env = dict(os.environ, NODE_PATH=str(cache / "node_modules"))

    def check(path: Path) -> dict:
        done = subprocess.run(
            [node, str(JS_DIR / "check_mcap.cjs"), str(path)], capture_output=True, text=True, env=env, timeout=120
        )
        if done.returncode != 0:
            raise AssertionError(f"@mcap/core rejected {path}: {done.stderr.strip()}")
        return json.loads(done.stdout)

    return check
