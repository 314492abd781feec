"""Every option of every command that names a file, found from the parsers themselves
(hidden aliases included), tried with what is not a regular file and with the command's
own inputs (issue 23, s.1 and s.2).

The options are the actions whose ``type`` is a `rig.outputs.FileOption`; a guard test
fails for an option that looks like a file (its metavar or its name) but says no role,
so an option added later is either tried here or caught. For each command a valid run
is described once (`BASES`); each probe puts one option's value in it:

- an input (or a database) that is a FIFO, a character device like /dev/zero or a
  socket: refused with one line and exit 2, at once (a FIFO is never waited on,
  /dev/zero never read);
- an output that is a character device like /dev/null (written through: it stays a
  device, nothing appears beside it), a FIFO without a reader (refused, not waited on), a
  block device or a socket (refused); a folder option given a FIFO, a device or a file;
- every input of the command given again as an output or the database, by its own name
  and by a hard link: refused, the input unchanged to the byte and the time stamp.

Device nodes are made under tmp_path with mknod (root); the real /dev/null is checked to
stay a character device."""

from __future__ import annotations

import os
import re
import shutil
import stat
from pathlib import Path

import pytest

from rig.cli import COMMANDS, build_parser
from rig.outputs import DATABASE, FOLDER, INPUT, OUTPUT, FileOption
from tests.runner import Runner
from tests.special import SPECIAL_KINDS, assert_dev_null_intact

FILE_METAVARS = {"FILE", "FILE.mcap", "PATH", "DIR", "DB", "OUT", "IN", "RESULTS"}
FILE_DESTS = re.compile(r"(.*_)?(config|file|files|input|params|baseline|drive|out|csv|log|plots|report|out_dir|history|db)")

BASES: dict[str, list[dict]] = {
    # command: valid runs, as {dest: value} (True: a flag); the first that holds a probed
    # option is used for it, else the first (check FILE refuses --config: the options
    # of a recording made now are probed on the --sim run). Every output is named (nothing goes to a
    # default path) and --force is given where it exists: refusals must hold with it.
    "sim": [{"pty": True}],
    "status": [{"sim": True}],
    "record": [{"sim": True, "duration": "2", "out": "out.mcap", "force": True}],
    "recover": [{"input": "cut.mcap", "out": "out.mcap", "force": True}],
    "export": [{"input": "rec.mcap", "out": "out.csv", "force": True}],
    "identify": [{"files": ["rec.csv"], "model": "coulomb", "length": "0.5", "out": "out.yaml", "force": True}],
    "lqr": [{"params": "results.yaml"}],
    "balance": [{"sim": True, "duration": "0.3", "params": "results.yaml", "out": "out.mcap", "force": True}],
    "diagnose": [{"files": ["rec.csv"], "length": "0.5", "jobs": "1", "out": "out.yaml", "force": True}],
    "demo": [{"out": "demo-out"}],
    "check": [
        {"file": "rec.mcap", "baseline": "base.yaml", "history": "hist.sqlite"},
        {"sim": True, "baseline": "base.yaml", "duration": "3", "sim_seed": "1", "out": "out.mcap", "force": True, "history": "hist.sqlite",
         "config": "configs/rig.yaml", "sim_config": "configs/sim.yaml"},
    ],
    "history": [{"history": ["hist.sqlite"]}],
}

CONTENT = {
    "config:rig": "configs/rig.yaml", "config:sim": "configs/sim.yaml", "config:record": "configs/record.yaml",
    "config:balance": "configs/balance.yaml", "results": "results.yaml", "recording": "rec.mcap", "mcap": "rec.mcap",
    "drive": "drive.mcap", "history": "hist.sqlite",
}
"""A valid file of each FileOption content, in the lab."""


def _subparsers() -> dict:
    parser = build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return dict(action.choices)


PARSERS = _subparsers()


def _file_actions(role: str | tuple[str, ...]):
    roles = (role,) if isinstance(role, str) else role
    for command, parser in PARSERS.items():
        for action in parser._actions:
            if isinstance(action.type, FileOption) and action.type.role in roles:
                for option in action.option_strings or [action.dest]:
                    yield pytest.param(command, action, option, id=f"{command} {option}")


def test_every_option_that_names_a_file_says_its_role():
    assert set(PARSERS) == set(COMMANDS)
    unmarked = [
        f"rig {command} {'/'.join(action.option_strings) or action.dest}"
        for command, parser in PARSERS.items()
        for action in parser._actions
        if (action.metavar in FILE_METAVARS or FILE_DESTS.fullmatch(action.dest))
        and action.nargs != 0 and not isinstance(action.type, FileOption)
    ]
    assert unmarked == [], "give these options type=FileOption(...) (rig.outputs) so the file rule covers them"
    assert len(list(_file_actions((INPUT, OUTPUT, FOLDER, DATABASE)))) >= 35


def test_the_guard_sees_hidden_aliases():
    """An alias added with help=SUPPRESS (a rename's old name) is an option string of the
    same action or an action of its own: both are enumerated."""
    import argparse

    parser = argparse.ArgumentParser()
    parser.add_argument("--out", "--log", type=FileOption(OUTPUT, "log", suffix=".mcap"))
    parser.add_argument("--old-config", dest="config", type=FileOption(INPUT, "config"), help=argparse.SUPPRESS)
    found = [option for action in parser._actions if isinstance(action.type, FileOption) for option in action.option_strings]
    assert found == ["--out", "--log", "--old-config"]


def test_renamed_options_are_probed_by_their_old_names_too():
    """The old names of the options issue 18 renamed (rig.arguments.hidden_alias) are file
    options of their own, so every probe below runs with them as with the new names."""
    probed = {(command, option) for command, _action, option in (p.values for p in _file_actions((INPUT, OUTPUT, FOLDER, DATABASE)))}
    for command, old, new in [
        ("balance", "--log", "--out"), ("export", "--csv", "--out"), ("demo", "--out-dir", "--out"), ("history", "--db", "--history"),
    ]:
        assert {(command, old), (command, new)} <= probed, (command, old)


def _argv(command: str, values: dict) -> list[str]:
    """The argv of ``rig command`` with ``values`` by dest (the parser's first option
    string for each; positionals in their order)."""
    parser = PARSERS[command]
    argv = [command]
    for action in parser._actions:
        if action.option_strings or action.dest not in values:
            continue
        value = values[action.dest]
        argv += list(value) if isinstance(value, list) else [value]
    given = set()
    for action in parser._actions:
        if not action.option_strings or action.dest not in values or action.dest in given:
            continue  # a hidden alias shares its option's dest: the value is given once
        given.add(action.dest)
        value = values[action.dest]
        option = values.get(("option", action.dest), action.option_strings[0])
        if value is True:
            argv.append(option)
        else:
            for item in value if isinstance(value, list) else [value]:
                argv += [option, item]
    return argv


def _base(command: str, dest: str) -> dict:
    bases = BASES[command]
    return dict(next((b for b in bases if dest in b), bases[0]))


def _many(action) -> bool:
    return action.nargs in ("*", "+") or action.__class__.__name__ == "_AppendAction"


def _probe(command: str, action, option: str, value) -> list[str]:
    values = _base(command, action.dest)
    values[action.dest] = [value] if _many(action) else value
    if action.option_strings:
        values[("option", action.dest)] = option
    return _argv(command, values)


@pytest.fixture(scope="module")
def runner():
    with Runner(env={"RIG_DIAGNOSE_JOBS": "1"}) as running:
        yield running


@pytest.fixture(scope="module")
def lab(tmp_path_factory, runner):
    """A folder with one valid file of every kind a command reads."""
    from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects

    root = tmp_path_factory.mktemp("lab")
    shutil.copytree(Path(__file__).resolve().parents[1] / "configs", root / "configs")
    record = hidden_effect_record(
        with_effects(base_plant(0.5), "coulomb"), rate_hz=250, duration_s=5, theta0_rad=0.9, noise_rad=3e-4, seed=4
    )
    record_to_csv(record, root / "rec.csv")
    for argv in (
        ["record", "--sim", "--duration", "6", "--out", "rec.mcap"],
        ["record", "--sim", "--drive-step", "--out", "drive.mcap"],
        ["identify", "rec.mcap", "--drive", "drive.mcap", "--out", "results.yaml", "--model", "coulomb,cubic"],
        ["identify", "rec.mcap", "--out", "base.yaml", "--model", "coulomb"],
        ["check", "rec.mcap", "--baseline", "base.yaml", "--history", "hist.sqlite"],
    ):
        run = runner.run(argv, root, timeout=120)
        assert run.code == 0, str(run)
    data = (root / "rec.mcap").read_bytes()
    (root / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])
    return root


def _snapshot(root: Path) -> dict[str, tuple]:
    out = {}
    for path in sorted(root.rglob("*")):
        st = os.lstat(path)
        data = path.read_bytes() if stat.S_ISREG(st.st_mode) else None
        out[str(path.relative_to(root))] = (stat.S_IFMT(st.st_mode), st.st_mtime_ns, data)
    return out


def _one_line(run) -> bool:
    """One error line ("rig: error: ..." or argparse's "rig CMD: error: ..."); notes may come before it."""
    return len([line for line in run.stderr.splitlines() if re.match(r"^rig( \w+)?: error: ", line)]) == 1


@pytest.mark.parametrize("command, action, option", list(_file_actions((INPUT, DATABASE))))
@pytest.mark.parametrize("kind", ["fifo", "zero", "socket"])  # (a block device takes the same path as /dev/zero: tests/test_files.py)
def test_an_input_that_is_not_a_regular_file_is_refused_at_once(command, action, option, kind, lab, runner, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(lab, work, symlinks=True)
    special = SPECIAL_KINDS[kind](work, f"special-{kind}{'.mcap' if action.type.content in ('mcap', 'drive', 'recording') else ''}")
    mode = os.stat(special).st_mode
    run = runner.run(_probe(command, action, option, special.name), work, timeout=30)
    assert run.code == 2 and not run.traceback, str(run)
    assert _one_line(run) and special.name in run.stderr, str(run)
    assert os.stat(special).st_mode == mode
    assert_dev_null_intact()


@pytest.mark.parametrize("command, action, option", list(_file_actions(OUTPUT)))
@pytest.mark.parametrize("kind", ["null", "fifo", "block", "socket"])
def test_an_output_that_is_not_a_regular_file_is_written_through_or_refused(command, action, option, kind, lab, runner, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(lab, work, symlinks=True)
    special = SPECIAL_KINDS[kind](work, f"special-{kind}{action.type.suffix or ''}")
    mode = os.stat(special).st_mode
    before = _snapshot(work)
    run = runner.run(_probe(command, action, option, special.name), work, timeout=90)
    assert not run.timed_out and not run.traceback, str(run)
    assert run.code in ((0, 2) if kind == "null" else (2,)), str(run)
    if run.code == 2:
        assert _one_line(run), str(run)
    assert os.stat(special).st_mode == mode  # never renamed over, never replaced
    after = _snapshot(work)
    new = sorted(set(after) - set(before))
    assert new == [], f"files left beside the output: {new}\n{run}"
    assert {k: v for k, v in after.items() if k != special.name and v[0] == stat.S_IFREG} == {
        k: v for k, v in before.items() if k != special.name and v[0] == stat.S_IFREG
    }, str(run)
    assert_dev_null_intact()


@pytest.mark.parametrize("command, action, option", list(_file_actions(FOLDER)))
@pytest.mark.parametrize("kind", ["null", "fifo", "file"])
def test_a_folder_option_given_a_device_a_fifo_or_a_file_is_refused(command, action, option, kind, lab, runner, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(lab, work, symlinks=True)
    if kind == "file":
        special = work / "a-file"
        special.write_bytes(b"keep")
    else:
        special = SPECIAL_KINDS[kind](work, f"special-{kind}")
    mode = os.stat(special).st_mode
    run = runner.run(_probe(command, action, option, special.name), work, timeout=30)
    assert run.code == 2 and not run.traceback and _one_line(run), str(run)
    assert os.stat(special).st_mode == mode
    if kind == "file":
        assert special.read_bytes() == b"keep"


def _pairs():
    for command, parser in PARSERS.items():
        actions = [a for a in parser._actions if isinstance(a.type, FileOption)]
        inputs = [a for a in actions if a.type.role == INPUT]
        for written in (a for a in actions if a.type.role in (OUTPUT, DATABASE)):
            for read in inputs:
                for how in ("same name", "hard link"):
                    name = read.option_strings[0] if read.option_strings else read.dest
                    yield pytest.param(command, read, written, how, id=f"{command} {name} as {written.option_strings[0]} ({how})")


@pytest.mark.parametrize("command, read, written, how", list(_pairs()))
def test_no_input_is_ever_an_output_or_the_database(command, read, written, how, lab, runner, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(lab, work, symlinks=True)
    source = work / CONTENT[read.type.content]
    suffix = written.type.suffix if written.type.role == OUTPUT and written.type.suffix else source.suffix
    given = work / f"input-{read.dest}{suffix}"
    shutil.copyfile(source, given)
    as_output = given if how == "same name" else work / f"link-{read.dest}{suffix}"
    if how == "hard link":
        os.link(given, as_output)
    values = _base(command, written.dest)
    values.update(_base(command, read.dest) if read.dest not in values else {})
    values[read.dest] = [given.name] if _many(read) else given.name
    values[written.dest] = [as_output.name] if _many(written) else as_output.name
    if command == "check" and "sim" in values:
        values.pop("file", None)
    if command == "check" and read.dest == "file":
        values.pop("sim", None), values.pop("out", None), values.pop("duration", None), values.pop("sim_seed", None), values.pop("force", None)
        if written.dest == "out":
            pytest.skip("check FILE and --out do not go together (refused as such)")
    before = (given.read_bytes(), os.stat(given).st_mtime_ns)
    run = runner.run(_argv(command, values), work, timeout=90)
    assert run.code == 2 and not run.traceback and _one_line(run), str(run)
    assert (given.read_bytes(), os.stat(given).st_mtime_ns) == before, str(run)
