"""README.md: short, opening with the two commands, and its quickstart runs as written in
an empty folder, twice, writing only under logs/, from recording to a balanced pendulum
and a drift check."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_LINES = 200


def quickstart() -> list[str]:
    """The commands of the first ```sh block of the README's Quickstart section."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## Quickstart", 1)[1]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_the_readme_is_short_and_opens_with_the_two_commands():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_LINES
    blocks = re.findall(r"```\n(.*?)\n```", "\n".join(lines[:20]), re.S)
    assert blocks[:2] == ["pip install -e . && rig demo", "pip install -e '.[test]' && python -m pytest"]
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert ci[-1] == "pip install -e '.[test]' && python -m pytest"  # .ci/run runs the second verbatim


def test_the_quickstart_chains_its_files():
    commands = quickstart()
    assert [shlex.split(c)[1] for c in commands] == ["record", "record", "identify", "lqr", "balance", "diagnose", "check", "history"]
    written = set()
    for command in commands:
        words = shlex.split(command)
        for option in ("--out", "--plots", "--report"):
            if option in words:
                target = words[words.index(option) + 1]
                assert target.startswith("logs/"), f"{command}: {option} {target} is not under logs/"
                written.add(target)
        reads = [w for w in words[2:] if w.startswith("logs/") and words[words.index(w) - 1] not in ("--out", "--plots", "--report", "--history")]
        for path in reads:
            assert path in written, f"{command}: reads {path} before any step writes it"


def _run(folder: Path) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(ROOT)
    # `rig` is the installed entry point; here the same module run by this interpreter,
    # so the test runs this checkout's code whatever is installed
    script = f'rig() {{ {shlex.quote(sys.executable)} -m rig.cli "$@"; }}\nset -e\n' + "\n".join(quickstart()) + "\n"
    done = subprocess.run(["bash", "-c", script], cwd=folder, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, f"exit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def test_the_quickstart_runs_verbatim_twice_in_an_empty_folder(tmp_path):
    first = _run(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"]  # nothing outside logs/
    assert "verdict: STABLE" in first
    assert re.search(r"balanced", first) and "caught" in first
    assert re.search(r"verdict: ok", first)
    for path in ("free.mcap", "drive.mcap", "results.yaml", "balance.mcap", "diagnosis/report.md", "diagnosed.yaml",
                 "check.mcap", "history.sqlite", "balance-plots/balance.png"):
        assert (tmp_path / "logs" / path).is_file(), path
    second = _run(tmp_path)  # re-runnable: --force replaces, the history grows
    assert "verdict: ok" in second
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"]
    # the folder every command wrote to, identified as a whole: the free vibrations, the rest skipped by kind
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, "PYTHONPATH": str(ROOT)}
    folder = subprocess.run([sys.executable, "-m", "rig.cli", "identify", "logs/", "--json"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=300, env=env)
    assert folder.returncode == 0, folder.stderr
    assert sorted(r["source"] for r in json.loads(folder.stdout)) == ["logs/check.mcap", "logs/free.mcap"]
    assert "rig identify: skipped logs/balance.mcap: a balance log" in folder.stderr
    assert "rig identify: skipped logs/drive.mcap: a drive-step recording" in folder.stderr
    assert "error" not in folder.stderr
