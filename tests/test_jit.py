"""The plant's compiled forms (rig._jit): same numbers from every backend, a build that
happens once and is then loaded without numba, a failed build that falls back and is
remembered, and argument conversion that protects the compiled code from bad buffers."""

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


def probe(**env: str) -> tuple[dict, str]:
    """Run PROBE in a fresh process with ``env`` added; (its JSON, its stderr)."""
    done = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, env=dict(os.environ, **env), timeout=600
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), done.stderr


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler: the ahead-of-time build cannot run here")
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
def test_the_build_happens_once_into_the_cache_directory(tmp_path):
    first, first_err = probe(RIG_CACHE_DIR=str(tmp_path))
    assert first["backend"] == "aot" and not first["numba_imported"]
    assert "compiling the plant model" in first_err
    built = list((tmp_path / "aot").glob("_rig_aot_plant_*.so"))
    assert len(built) == 1
    second, second_err = probe(RIG_CACHE_DIR=str(tmp_path))
    assert second["backend"] == "aot" and second_err == ""
    assert second["free"] == first["free"]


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
