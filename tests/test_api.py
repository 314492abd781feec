"""The public Python API: `import rig` offers the documented names, cheaply, and the
README's worked example runs as written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import rig
from rig import errors

ROOT = Path(__file__).resolve().parents[1]


def test_every_public_name_resolves():
    for name in rig.__all__:
        assert getattr(rig, name) is not None
    assert set(rig.__all__) <= set(dir(rig))
    with pytest.raises(AttributeError, match="no attribute 'identify_recording'"):
        rig.identify_recording  # noqa: B018


def test_import_rig_loads_nothing_heavy():
    code = "import rig, sys; print(sorted(m for m in sys.modules if m.startswith(('rig.', 'numpy', 'scipy'))))"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "['rig._version']"


@pytest.mark.parametrize(
    "error, builtin",
    [
        (errors.UsageError, ValueError),
        (errors.ConfigError, ValueError),
        (errors.DataError, ValueError),
        (errors.LogPathError, ValueError),
        (errors.RigConnectionError, ConnectionError),
        (errors.RigConnectionError, OSError),
        (errors.ProtocolError, OSError),
        (errors.LogWriteError, OSError),
        (errors.ModelError, ArithmeticError),
    ],
)
def test_errors_are_also_the_builtin_a_user_would_catch(error, builtin):
    assert issubclass(error, errors.RigError) and issubclass(error, builtin)
    assert str(error("the likely cause")) == "the likely cause"


def test_a_usage_error_is_not_mistaken_for_a_connection_error():
    assert not issubclass(errors.UsageError, OSError)
    assert not issubclass(errors.RigConnectionError, ValueError)
    assert not issubclass(errors.DeviceFault, (ValueError, OSError))


def test_a_missing_recording_is_a_value_error_naming_the_file(tmp_path):
    with pytest.raises(ValueError, match="nope.csv"):
        rig.load_record(tmp_path / "nope.csv")


def test_the_documented_example_runs_twice(tmp_path):
    page = (ROOT / "docs" / "guide" / "python.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    for _ in range(2):  # re-runnable: overwrite=True
        done = subprocess.run(
            [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300, env={"PYTHONPATH": str(ROOT), **_env()}
        )
        assert done.returncode == 0, done.stderr
    assert "stable True" in done.stdout and "[[Model]] coulomb" in done.stdout and "StateSpace" in done.stdout
    assert (tmp_path / "logs" / "api-free.mcap").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"]


def test_the_readme_example_runs(tmp_path):
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", readme.split("## From Python", 1)[1], re.S).group(1)
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300, env={"PYTHONPATH": str(ROOT), **_env()}
    )
    assert done.returncode == 0, done.stderr
    assert "[[Model]] coulomb" in done.stdout


def _env() -> dict:
    import os

    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
