"""The documentation site builds with warnings as errors (a broken reference, a missing
page, a docstring that does not parse, a notebook cell that fails: all fail the build),
and what it renders is there: the executed tutorial, the API reference, the included
protocol and firmware pages."""

from __future__ import annotations

import html
import importlib.util
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NEEDED = ("sphinx", "numpydoc", "myst_nb", "furo", "ipykernel", "nbclient")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    missing = [name for name in NEEDED if importlib.util.find_spec(name) is None]
    if missing:
        message = f"the docs extra is not installed ({', '.join(missing)}): pip install -e '.[test]'"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    out = tmp_path_factory.mktemp("docs")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(ROOT)
    done = subprocess.run(
        [sys.executable, "-m", "sphinx", "-E", "-W", "--keep-going", "-q", "-b", "html", "-d", str(out / "doctrees"),
         str(ROOT / "docs"), str(out / "html")],
        capture_output=True, text=True, timeout=900, env=env, cwd=ROOT,
    )
    # Sphinx's own (the kernel logs "[IPKernelApp] WARNING | ..." about its local TCP transport)
    problems = [line for line in done.stderr.splitlines() if ": WARNING:" in line or ": ERROR:" in line]
    assert done.returncode == 0 and not problems, "\n".join(problems) or done.stderr[-4000:]
    return out / "html"


def test_every_page_is_built(site):
    for page in ("index", "quickstart", "your-rig", "protocol", "firmware", "api", "benchmarks", "tutorial",
                 "guide/identify", "guide/diagnose", "guide/balance", "guide/swing-up", "guide/check", "guide/record",
                 "guide/python", "firmware/generated/index"):
        assert (site / f"{page}.html").is_file(), page


def test_the_tutorial_ran_and_its_outputs_are_shown(site):
    page = (site / "tutorial.html").read_text(encoding="utf-8")
    assert page.count("<img") >= 3  # the residuals of two models and the balance run
    assert "stable: True" in page and "[[Model]] coulomb" in page
    assert "<td>viscous</td>" in page  # the identification's HTML table


def test_the_reference_and_the_included_files_are_there(site):
    api = (site / "api.html").read_text(encoding="utf-8")
    for name in ("rig.api.design_lqr", "rig.identify.models.ModelResult", "closed_loop_discrete", "rig.parameters.model_entry"):
        assert f'id="{name}"' in api or name in api, name
    protocol = (site / "protocol.html").read_text(encoding="utf-8")
    assert "Physical layer" in protocol and "Conventions: angle and position" in protocol
    firmware = (site / "firmware.html").read_text(encoding="utf-8")
    assert "Porting it" in firmware
    quick = re.sub(r"<[^>]+>", "", (site / "quickstart.html").read_text(encoding="utf-8"))
    assert "rig identify logs/free.mcap --drive logs/drive.mcap" in html.unescape(quick)  # the README's block, included
    assert not (ROOT / "docs" / "logs").exists()  # the notebook ran in a temporary folder


def test_the_test_extra_installs_everything_the_docs_build_needs():
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["optional-dependencies"]
    assert set(extras["docs"]) <= set(extras["test"])  # .ci/run installs only the test extra


OUTPUT_OPTIONS = ("--out", "--plots", "--report", "--history")
ELSEWHERE = ("/dev/", "tcp://", "../other-lab/", "../shared/", "logs/recordings/")
"""Paths an example may name that no example writes: ports, a cluster, another lab's files,
the real recordings, a folder of the reader's own."""


def _outputs(words: list[str]) -> tuple[str, ...]:
    """The options that name what the command ``words`` writes (`rig history` reads its --history)."""
    return tuple(o for o in OUTPUT_OPTIONS if not (o == "--history" and words[1:2] == ["history"]))


def _examples():
    """(page, command words) of every `rig` command in the docs' and README's sh blocks."""
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    for page in pages:
        if "_build" in page.parts or "generated" in page.parts:
            continue
        for block in re.findall(r"```sh\n(.*?)```", page.read_text(encoding="utf-8"), re.S):
            for line in block.splitlines():
                words = shlex.split(line, comments=True)
                if words[:1] == ["rig"]:
                    yield page.relative_to(ROOT), words


def test_every_example_writes_under_logs_and_reads_what_an_example_wrote():
    import fnmatch

    examples = list(_examples())
    assert len(examples) > 30
    written = set()
    for _page, words in examples:
        for i, word in enumerate(words[:-1]):
            if word in _outputs(words):
                written.add(words[i + 1].rstrip("/"))
    problems = []
    for page, words in examples:
        outputs = _outputs(words)
        for i, word in enumerate(words[1:], start=1):
            before = words[i - 1]
            if before in outputs and not word.startswith("logs/") and word != "-":
                problems.append(f"{page}: {' '.join(words)}: writes {word} outside logs/")
            is_input = ("/" in word or word.endswith((".mcap", ".csv", ".yaml"))) and not word.startswith("-")
            if not is_input or before in outputs or before == ">" or word.startswith(ELSEWHERE):
                continue
            folder = word.rstrip("/") + "/"  # a folder an example writes into (`rig identify logs/`)
            if word.rstrip("/") not in written and not any(fnmatch.fnmatch(w, word) or w.startswith(folder) for w in written):
                problems.append(f"{page}: {' '.join(words)}: reads {word}, which no example writes")
    assert problems == []


def test_no_machine_local_path_or_old_option_name_in_the_docs_and_configs():
    """Review of main, finding 17: docs name no path of one machine, config comments no
    renamed option, the API reference no c1/c2 keys."""
    root = Path(__file__).resolve().parents[1]
    texts = {p: p.read_text(encoding="utf-8") for p in [root / "README.md", *(root / "docs").rglob("*.md")]}
    for path, text in texts.items():
        assert "/work/" not in text, path
    for path in (root / "configs").glob("*.yaml"):
        assert not re.search(r"--(log|csv|out-dir|db|models)\b", path.read_text(encoding="utf-8")), path
    import rig.api

    assert "(c1, c2)" not in (rig.api.identify_record.__doc__ or "")
