"""The plant's compiled forms (rig._jit): same numbers from every backend, a build that
happens once (however many processes start together) and is then loaded without numba,
failed or damaged builds that fall back to numba and recover, and argument conversion
that keeps arrays of the wrong type or layout away from the compiled code."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rig import _jit, plant

ROOT = Path(__file__).resolve().parents[1]
HAVE_CC = plant.BACKEND == "aot" or shutil.which("cc") is not None

# Prints, as JSON, the backend and a few results of the plant's compiled entry points.
PROBE = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from rig import plant
    p = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06, coulomb_rad_s2=0.04).vector()
    t = np.arange(3001) * 1e-3
    free = plant.simulate_clamped(t, 0.2, -1.0, p, 4)
    x, v = plant.simulate_cart(t, np.where(t < 1.0, 0.3, -0.2), 0.0, 0.0, p, 4)
    state = np.array([0.1, 0.5, 0.0, 0.0, 0.0])
    for _ in range(100):
        plant.step(state, 0.2, 1e-3, False, p)
    omega = np.linspace(-2.0, 2.0, 41)
    print(json.dumps({
        "backend": plant.BACKEND,
        "numba_imported": "numba" in sys.modules,
        "free": free.tolist(), "x": x.tolist(), "v": v.tolist(), "state": state.tolist(),
        "friction": plant.friction_samples(omega, p).tolist(),
        "scalar": plant.pendulum_acceleration(0.3, 0.7, 0.1, 1.0, p),
    }))
    """
)


def start_probe(cwd: Path = ROOT, **env: str) -> subprocess.Popen:
    """PROBE in a fresh process from ``cwd`` (rig taken from this checkout), ``env`` added."""
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r})\n" + PROBE
    return subprocess.Popen(
        [sys.executable, "-c", code],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, **env),
    )


def finish(process: subprocess.Popen) -> tuple[dict, str]:
    out, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    return json.loads(out), err


def probe(cwd: Path = ROOT, **env: str) -> tuple[dict, str]:
    """Run PROBE in a fresh process with ``env`` added; (its JSON, its stderr)."""
    return finish(start_probe(cwd, **env))


@pytest.mark.skipif(plant.BACKEND != "aot", reason=f"this process's plant is {plant.BACKEND}, not aot")
def test_every_backend_gives_the_same_numbers():
    aot, _ = probe()
    numba_result, _ = probe(RIG_NO_AOT="1")
    python, _ = probe(RIG_NO_JIT="1")
    assert (aot["backend"], numba_result["backend"], python["backend"]) == ("aot", "numba", "python")
    assert not aot["numba_imported"] and numba_result["numba_imported"]
    for key in ("free", "x", "v", "state", "friction"):
        np.testing.assert_allclose(aot[key], numba_result[key], rtol=1e-12, atol=1e-14, err_msg=key)
        np.testing.assert_allclose(aot[key], python[key], rtol=1e-9, atol=1e-12, err_msg=key)
    assert aot["scalar"] == pytest.approx(numba_result["scalar"], rel=1e-14)


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler: the ahead-of-time build cannot run here")
def test_the_build_happens_once_for_processes_started_together(tmp_path):
    """Two processes on an empty cache, started from a directory holding another (broken)
    `rig` package: one builds this checkout's plant, the other waits for it."""
    decoy = tmp_path / "elsewhere" / "rig"
    decoy.mkdir(parents=True)
    (decoy / "__init__.py").write_text("raise ImportError('the decoy rig package was imported')\n")
    cache = tmp_path / "cache"
    processes = [start_probe(decoy.parent, RIG_CACHE_DIR=str(cache)) for _ in range(2)]
    results = [finish(p) for p in processes]
    assert [r["backend"] for r, _ in results] == ["aot", "aot"]
    assert not any(r["numba_imported"] for r, _ in results)
    assert sum("compiling the plant model ahead of time" in err for _, err in results) == 1
    built = list((cache / "aot").glob("_rig_aot_plant_*.so"))
    assert len(built) == 1
    again, again_err = probe(RIG_CACHE_DIR=str(cache))
    assert again["backend"] == "aot" and again_err == ""
    assert again["free"] == results[0][0]["free"]

    built[0].write_bytes(built[0].read_bytes()[:1000])  # damaged on disk: mapping it would crash
    rebuilt, rebuilt_err = probe(RIG_CACHE_DIR=str(cache))
    assert "is damaged" in rebuilt_err and "compiling the plant model ahead of time" in rebuilt_err
    assert rebuilt["backend"] == "aot" and rebuilt["free"] == results[0][0]["free"]


@pytest.mark.skipif(plant.BACKEND != "aot", reason=f"this process's plant is {plant.BACKEND}, not aot")
def test_compiled_code_others_can_write_to_is_not_loaded(tmp_path):
    name = _jit.build_name("rig.plant", Path(plant.__file__))
    suffix = _jit._SUFFIX
    cache = tmp_path / "shared"
    (cache / "aot").mkdir(parents=True)
    for ending in (suffix, suffix + ".size"):
        shutil.copy(_jit.cache_directory() / (name + ending), cache / "aot" / (name + ending))
    (cache / "aot").chmod(0o777)
    result, err = probe(RIG_CACHE_DIR=str(cache))
    assert result["backend"] == "numba" and "others can write in" in err
    (cache / "aot").chmod(0o755)
    result, err = probe(RIG_CACHE_DIR=str(cache))
    assert result["backend"] == "aot" and err == ""


def test_old_builds_are_pruned_with_their_files(tmp_path):
    suffix = _jit._SUFFIX
    names = [f"_rig_aot_plant_{i:016x}" for i in range(7)]
    for age, name in enumerate(names):
        for ending in (suffix, suffix + ".size", ".lock"):
            path = tmp_path / (name + ending)
            path.write_text("")
            os.utime(path, (1e9 - age, 1e9 - age))
    (tmp_path / (names[6] + ".failed")).write_text("error")
    stale = tmp_path / (names[0] + ".abc")
    stale.mkdir()
    os.utime(stale, (1e9, 1e9))
    other = tmp_path / "_rig_aot_other_0000000000000000.so"
    other.write_text("")
    _jit._remove_old_builds(tmp_path, "rig.plant", keep=names[5])
    left = sorted(p.name for p in tmp_path.iterdir())
    kept = [names[0], names[1], names[2], names[5]]
    assert left == sorted([n + e for n in kept for e in (suffix, suffix + ".size", ".lock")] + [other.name])


def test_a_failed_build_falls_back_to_numba_and_is_remembered(tmp_path):
    env = {"RIG_CACHE_DIR": str(tmp_path), "CC": "/bin/false"}
    first, first_err = probe(**env)
    assert first["backend"] == "numba"
    assert "ahead-of-time compilation failed" in first_err and "numba" in first_err
    failed = list((tmp_path / "aot").glob("*.failed"))
    assert len(failed) == 1 and failed[0].read_text()
    second, second_err = probe(**env)
    assert second["backend"] == "numba" and "compiling" not in second_err
    assert second["free"] == first["free"]


def test_an_unwritable_cache_directory_falls_back_to_numba(tmp_path):
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("")
    result, _ = probe(RIG_CACHE_DIR=str(blocker))
    assert result["backend"] == "numba"


def test_the_build_name_follows_the_source(tmp_path):
    source = tmp_path / "model.py"
    source.write_text("x = 1\n")
    before = _jit.build_name("pkg.model", source)
    assert before.startswith("_rig_aot_model_") and before == _jit.build_name("pkg.model", source)
    source.write_text("x = 2\n")
    assert _jit.build_name("pkg.model", source) != before


def _declared_example():
    @_jit.jit("f8[::1]", "f8", "i8", "b1", "f8[:,::1]", returns="none", inplace=("state",))
    def example(state, h, n, flag, table):
        """An example."""

    return example


def test_the_wrapper_converts_arguments_to_the_declared_types():
    received = []
    wrapper = _jit._checked(lambda *args: received.append(args) or "done", _declared_example())
    state = np.zeros(3)
    assert wrapper(state, 1, np.int64(3), 0, [[1, 2], [3, 4]]) == "done"
    got_state, h, n, flag, table = received[0]
    assert got_state is state
    assert (type(h), type(n), type(flag)) == (float, int, bool)
    assert table.dtype == np.float64 and table.flags.c_contiguous and table.tolist() == [[1, 2], [3, 4]]
    assert wrapper.__name__ == "example" and wrapper.__doc__ == "An example."


def test_the_wrapper_refuses_what_the_compiled_code_would_misread():
    wrapper = _jit._checked(lambda *args: None, _declared_example())
    with pytest.raises(TypeError, match="updated in place"):
        wrapper(np.zeros(6)[::2], 1.0, 1, True, np.zeros((2, 2)))
    with pytest.raises(TypeError, match="updated in place"):
        wrapper(np.zeros(3, dtype=np.float32), 1.0, 1, True, np.zeros((2, 2)))
    frozen = np.zeros(3)
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        wrapper(frozen, 1.0, 1, True, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="2-dimensional"):
        wrapper(np.zeros(3), 1.0, 1, True, np.zeros(4))
    with pytest.raises(TypeError):
        wrapper(np.zeros(3), 1.0, 2.5, True, np.zeros((2, 2)))


def test_strided_and_integer_input_give_the_contiguous_answer():
    p = plant.PlantParameters.for_uniform_bar(0.5, coulomb_rad_s2=0.04).vector()
    t = np.arange(201) * 1e-3
    expected = plant.simulate_clamped(t, 0.2, 0.0, p, 4)
    strided = np.repeat(t, 2)[::2]
    np.testing.assert_array_equal(plant.simulate_clamped(strided, 0.2, 0.0, p, 4), expected)
    omega = np.array([-2, -1, 1, 2])
    np.testing.assert_array_equal(plant.friction_samples(omega, p), plant.friction_samples(omega.astype(float), p))


def test_bad_declarations_are_refused():
    with pytest.raises(TypeError, match="unsupported argument type"):
        _jit.jit("f4", returns="f8")
    with pytest.raises(TypeError, match="parameters"):
        _jit.jit("f8", returns="f8")(lambda a, b: a)
    with pytest.raises(TypeError, match="in-place"):
        _jit.jit("f8", returns="none", inplace=("a",))(lambda a: None)
