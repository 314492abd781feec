"""The hostile pass as a property (issue 23, "Tests"): every command, driven with
generated mutations of valid inputs, stays inside its contract.

Each `Scenario` is a command with valid input files (made once, by rig itself: a
recording from `rig record --sim`, its results file, a history, the shipped configs) and
the outputs it names. An example takes one of its inputs and mutates it (`MUTATIONS`):
byte flips, truncations, a length field set huge, type changes and deletions in YAML
and results files, schema edits and wrong event values in MCAP, cell edits in CSV, or a
FIFO, a device, a folder or a dangling link in its place. The command then runs (on the
fork-server `tests.runner`: a small address-space limit over what the process maps, a
timeout), and the properties are:

- it ends within the timeout with an exit code its documentation gives;
- no traceback on stderr (every error is rig's one line);
- every input is byte-identical afterwards, and no file outside the outputs the command
  names was created, changed or removed (no temporary file, no journal left behind).

The default run tries a few examples of each scenario, the same ones every time
(``derandomize``): tens of seconds. ``-m slow`` runs many more, with new ones each run.

To add a case: append a `Scenario` to `SCENARIOS` (its argv, which of `SEEDS` it reads
under which names, its outputs and exit codes), or a mutation to `MUTATIONS` (a
function (hypothesis ``data``, path, kind) that rewrites the file at ``path``, listed
for the kinds of input it applies to).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import stat
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.logio.hostile import chunks, records, with_chunk_field, with_record_length, write_custom_log
from tests.runner import Runner
from tests.special import SPECIAL_KINDS, assert_dev_null_intact

ROOT = Path(__file__).resolve().parents[1]

SEEDS = {
    # name: how the seed is made in the lab (a file rig reads), by kind
    "rec.csv": "csv",
    "rec.mcap": "mcap",
    "drive.mcap": "mcap",
    "results.yaml": "yaml",
    "base.yaml": "yaml",
    "hist.sqlite": "sqlite",
    "rig.yaml": "yaml",
    "sim.yaml": "yaml",
    "record.yaml": "yaml",
    "balance.yaml": "yaml",
}


@dataclass(frozen=True)
class Scenario:
    """One command run: ``argv``; ``inputs``: the seeds it reads (names in its folder);
    ``outputs``: the names it may write (files or folders); ``codes``: its documented exit
    codes; ``timeout``: seconds before the run counts as hung."""

    name: str
    argv: list[str]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...] = ()
    codes: frozenset[int] = frozenset({0, 1, 2})
    timeout: float = 60.0
    examples: int = 8
    """Examples in the default run (the slow run multiplies them)."""
    mutated: tuple[str, ...] | None = None
    """The inputs an example mutates (default: every input, and a database it updates)."""
    pending: str = ""
    """Why the default run leaves this scenario out for now (a class another change fixes;
    the slow run still tries it): remove when that change lands."""


SCENARIOS = [
    Scenario("identify a CSV", ["identify", "rec.csv", "--length", "0.5", "--model", "coulomb", "--out", "out.yaml", "--json"],
             ("rec.csv",), ("out.yaml",), examples=10),
    Scenario("identify an MCAP with its drive", ["identify", "rec.mcap", "--drive", "drive.mcap", "--model", "coulomb", "--out", "out.yaml"],
             ("rec.mcap", "drive.mcap"), ("out.yaml",), examples=15),
    Scenario("diagnose", ["diagnose", "rec.csv", "--length", "0.5", "--jobs", "1", "--out", "out.yaml"], ("rec.csv",), ("out.yaml",),
             examples=4),
    Scenario("export", ["export", "rec.mcap", "--out", "out.csv"], ("rec.mcap",), ("out.csv",), examples=10),
    Scenario("recover", ["recover", "rec.mcap", "--out", "out.mcap"], ("rec.mcap",), ("out.mcap",), examples=12),
    Scenario("check a recording", ["check", "rec.mcap", "--baseline", "base.yaml", "--history", "hist.sqlite"],
             ("rec.mcap", "base.yaml"), ("hist.sqlite",), frozenset({0, 1, 2, 3, 4}), examples=12,
             mutated=("rec.mcap", "hist.sqlite")),
    Scenario("check against a baseline", ["check", "rec.mcap", "--baseline", "base.yaml", "--no-history"],
             ("rec.mcap", "base.yaml"), (), frozenset({0, 1, 2, 3, 4}), examples=12, mutated=("base.yaml",)),
    Scenario("lqr", ["lqr", "--params", "results.yaml", "--balance-config", "balance.yaml"], ("results.yaml", "balance.yaml"),
             examples=10),
    Scenario("balance", ["balance", "--sim", "--duration", "0.3", "--params", "results.yaml", "--config", "rig.yaml",
                         "--sim-config", "sim.yaml", "--out", "out.mcap"],
             ("results.yaml", "rig.yaml", "sim.yaml"), ("out.mcap",), examples=6),
    Scenario("record", ["record", "--sim", "--duration", "1", "--config", "rig.yaml", "--record-config", "record.yaml",
                        "--out", "out.mcap"],
             ("rig.yaml", "record.yaml"), ("out.mcap",), examples=6),
    Scenario("history", ["history", "--history", "hist.sqlite"], (), ("hist.sqlite",), frozenset({0, 2}), examples=8),
    # the old names of renamed options (rig.arguments.hidden_alias) keep the same contract
    Scenario("export by --csv", ["export", "rec.mcap", "--csv", "out.csv"], ("rec.mcap",), ("out.csv",), examples=3),
    Scenario("balance by --log", ["balance", "--sim", "--duration", "0.3", "--params", "results.yaml", "--log", "out.mcap"],
             ("results.yaml",), ("out.mcap",), examples=2),
    Scenario("history by --db", ["history", "--db", "hist.sqlite"], (), ("hist.sqlite",), frozenset({0, 2}), examples=3),
    Scenario("identify by --models", ["identify", "rec.csv", "--length", "0.5", "--models", "coulomb", "--json"],
             ("rec.csv",), examples=2),
]


# -- mutations -------------------------------------------------------------------------


def flip_bytes(data: st.DataObject, path: Path, kind: str) -> str:
    raw = bytearray(path.read_bytes())
    count = data.draw(st.integers(1, 8), label="flips")
    for _ in range(count):
        at = data.draw(st.integers(0, len(raw) - 1), label="at")
        raw[at] ^= data.draw(st.integers(1, 255), label="xor")
    path.write_bytes(bytes(raw))
    return f"{count} bytes flipped"


def truncate(data: st.DataObject, path: Path, kind: str) -> str:
    raw = path.read_bytes()
    keep = data.draw(st.integers(0, len(raw) - 1), label="keep")
    path.write_bytes(raw[:keep])
    return f"cut to {keep} of {len(raw)} bytes"


def huge_length(data: st.DataObject, path: Path, kind: str) -> str:
    raw = path.read_bytes()
    found = records(raw)
    offset, opcode, _length = data.draw(st.sampled_from(found), label="record")
    if opcode == 0x06 and data.draw(st.booleans(), label="inner"):
        which = data.draw(st.sampled_from(["uncompressed_size", "records_length"]), label="field")
        path.write_bytes(with_chunk_field(raw, offset, which, data.draw(st.sampled_from([1 << 40, 1 << 63, len(raw)]))))
        return f"chunk {which} at {offset} set huge"
    path.write_bytes(with_record_length(raw, offset, data.draw(st.sampled_from([1 << 40, 2**64 - 1, len(raw), 0]))))
    return f"record length at {offset} (opcode {opcode:#x}) changed"


_FIELDS = [("device_time_us", "uint64"), ("angle_rad", "float64"), ("cart_position_m", "float64"),
           ("cart_velocity_m_s", "float64"), ("commanded_velocity_m_s", "float64"), ("status", "uint32"),
           ("faults", "uint32"), ("frame_sequence", "uint32")]
_TYPES = ["string", "bool", "int8", "uint16", "int32", "float32", "float64", "uint64"]


def schema_edit(data: st.DataObject, path: Path, kind: str) -> str:
    fields = list(_FIELDS)
    how = data.draw(st.sampled_from(["drop", "retype", "rename", "events", "event value"]), label="schema edit")
    events_schema = [("name", "string"), ("detail", "string")]
    release = 5_100_000
    if how == "drop":
        fields.pop(data.draw(st.integers(0, len(fields) - 1)))
    elif how == "retype":
        i = data.draw(st.integers(0, len(fields) - 1))
        fields[i] = (fields[i][0], data.draw(st.sampled_from(_TYPES)))
    elif how == "rename":
        i = data.draw(st.integers(0, len(fields) - 1))
        fields[i] = (fields[i][0] + "_x", fields[i][1])
    elif how == "events":
        events_schema = data.draw(st.sampled_from([[("name", "string")], [("detail", "string")], [("name", "uint32"), ("detail", "string")]]))
    else:
        release = data.draw(st.sampled_from(["abc", [1, 2], True, 1.5, -5, 2**70, None, {"a": 1}, 5_000_000]))
    events = (("release_detected", {"release_device_time_us": release}), ("recording_ended", {"reason": "duration"}))
    write_custom_log(path, telemetry=fields, events_schema=events_schema, events=events, samples=800)
    return f"schema {how}"


_ODD_VALUES = ["abc", [1, 2], None, {"a": 1}, True, 1e308, -1e308, 10**400, math.nan, math.inf, 0, -1, "", "1_0", "x" * 5000]


def yaml_edit(data: st.DataObject, path: Path, kind: str) -> str:
    try:
        document = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError):
        document = None
    how = data.draw(st.sampled_from(["value", "value", "value", "delete", "unknown key", "document", "alias bomb"]), label="yaml edit")
    if how == "alias bomb":
        lines = ["b0: &b0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"] + [f"b{i}: &b{i} [" + ", ".join([f"*b{i - 1}"] * 9) + "]" for i in range(1, 8)]
        path.write_text("\n".join(lines) + "\n" + path.read_text())
        return "alias bomb prepended"
    if how == "document" or not isinstance(document, dict) or not document:
        document = data.draw(st.sampled_from(_ODD_VALUES), label="document")
        path.write_text(yaml.safe_dump(document))
        return "the whole document replaced"
    holders = []

    def walk(node):
        if isinstance(node, dict):
            for key in node:
                holders.append((node, key))
                walk(node[key])
        elif isinstance(node, list):
            for i in range(len(node)):
                holders.append((node, i))
                walk(node[i])

    walk(document)
    holder, key = data.draw(st.sampled_from(holders), label="where")
    if how == "value":
        holder[key] = data.draw(st.sampled_from(_ODD_VALUES), label="value")
    elif how == "delete":
        del holder[key]
    else:
        target = holder if isinstance(holder, dict) else document
        target["zz_unknown"] = 1
    path.write_text(yaml.safe_dump(document, allow_unicode=True))
    return f"yaml {how} at {key!r}"


_CELLS = ["abc", "nan", "inf", "-inf", "1e400", "", "1_0", '"' + "9" * 200_000 + '"', "\x00", "1,2", "0x10", "١٢"]


def csv_edit(data: st.DataObject, path: Path, kind: str) -> str:
    lines = path.read_text().splitlines()
    how = data.draw(st.sampled_from(["cell", "cell", "header", "swap", "few rows", "long line"]), label="csv edit")
    if how == "cell":
        row = data.draw(st.integers(1, len(lines) - 1))
        cells = lines[row].split(",")
        cells[data.draw(st.integers(0, len(cells) - 1))] = data.draw(st.sampled_from(_CELLS))
        lines[row] = ",".join(cells)
    elif how == "header":
        lines[0] = data.draw(st.sampled_from(["t", "alpha,t", "time,alpha", "t,alpha,t", "\ufefft,alpha", ""]))
    elif how == "swap":
        i = data.draw(st.integers(1, len(lines) - 2))
        lines[i], lines[i + 1] = lines[i + 1], lines[i]
    elif how == "few rows":
        lines = lines[: data.draw(st.integers(1, 30))]
    else:
        lines.insert(data.draw(st.integers(1, len(lines) - 1)), "0," * 600_000)
    path.write_text("\n".join(lines) + "\n")
    return f"csv {how}"


def special_file(data: st.DataObject, path: Path, kind: str) -> str:
    what = data.draw(st.sampled_from(["fifo", "zero", "folder", "dangling link", "empty"]), label="special")
    path.unlink()
    if what == "folder":
        path.mkdir()
    elif what == "dangling link":
        path.symlink_to(path.with_name("nowhere"))
    elif what == "empty":
        path.write_bytes(b"")
    else:
        SPECIAL_KINDS[what](path.parent, path.name)
    return f"replaced by {what}"


MUTATIONS: dict[str, list[Callable]] = {
    "csv": [flip_bytes, truncate, csv_edit, csv_edit, special_file],
    "mcap": [flip_bytes, truncate, huge_length, schema_edit, schema_edit, special_file],
    "yaml": [flip_bytes, truncate, yaml_edit, yaml_edit, yaml_edit, special_file],
    "sqlite": [flip_bytes, truncate, special_file],
}
"""The mutations of each kind of input (listed twice: drawn twice as often)."""


# -- the lab and the properties --------------------------------------------------------


@pytest.fixture(scope="module")
def runner():
    with Runner(env={"RIG_DIAGNOSE_JOBS": "1"}) as running:
        yield running


@pytest.fixture(scope="module")
def seeds(tmp_path_factory, runner) -> Path:
    """One valid file of every seed name, made by rig itself."""
    from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects

    root = tmp_path_factory.mktemp("seeds")
    for name in ("rig", "sim", "record", "balance"):
        shutil.copyfile(ROOT / "configs" / f"{name}.yaml", root / f"{name}.yaml")
    record = hidden_effect_record(with_effects(base_plant(0.5), "coulomb"), rate_hz=200, duration_s=4, theta0_rad=0.9, seed=4)
    record_to_csv(record, root / "rec.csv")
    for argv in (
        ["record", "--sim", "--duration", "4", "--out", "rec.mcap"],
        ["record", "--sim", "--drive-step", "--duration", "3", "--out", "drive.mcap"],
        ["identify", "rec.mcap", "--drive", "drive.mcap", "--out", "results.yaml", "--model", "coulomb,cubic"],
        ["identify", "rec.mcap", "--out", "base.yaml", "--model", "coulomb"],
        ["check", "rec.mcap", "--baseline", "base.yaml", "--history", "hist.sqlite"],
    ):
        run = runner.run(argv, root, timeout=120)
        assert run.code == 0, str(run)
    assert set(SEEDS) <= {p.name for p in root.iterdir()}
    return root


def _snapshot(root: Path) -> dict[str, tuple]:
    out = {}
    for path in sorted(root.rglob("*")):
        st_ = os.lstat(path)
        content = path.read_bytes() if stat.S_ISREG(st_.st_mode) else (os.readlink(path) if stat.S_ISLNK(st_.st_mode) else None)
        out[str(path.relative_to(root))] = (stat.S_IFMT(st_.st_mode), content)
    return out


def _link_targets(work: Path, outputs: tuple[str, ...]) -> list[str]:
    """The files that outputs given as symbolic links point to, inside ``work`` (an output
    is written where its link points)."""
    found = []
    for name in outputs:
        if (work / name).is_symlink():
            target = Path(os.path.realpath(work / name))
            if target.is_relative_to(work.resolve()):
                found.append(str(target.relative_to(work.resolve())))
    return found


def _outside(name: str, outputs: tuple[str, ...]) -> bool:
    return not any(name == o or name.startswith(o + "/") for o in outputs)


def check_scenario(scenario: Scenario, data: st.DataObject, seeds: Path, runner: Runner, timeout_scale: float = 1.0) -> None:
    """One example of ``scenario``: a mutation of one of its inputs, then the properties."""
    work = Path(tempfile.mkdtemp(prefix="hostile-", dir=seeds.parent))
    try:
        needed = set(scenario.inputs) | {o for o in scenario.outputs if o in SEEDS}
        for name in needed:
            shutil.copyfile(seeds / name, work / name)
        mutable = scenario.mutated or [n for n in (*scenario.inputs, *(o for o in scenario.outputs if o in SEEDS)) if n in SEEDS]
        target = data.draw(st.sampled_from(mutable), label="input")
        mutation = data.draw(st.sampled_from(MUTATIONS[SEEDS[target]]), label="mutation")
        what = mutation(data, work / target, SEEDS[target])
        outputs = (*scenario.outputs, *_link_targets(work, scenario.outputs))
        before = _snapshot(work)
        run = runner.run(scenario.argv, work, timeout=scenario.timeout * timeout_scale, memory_bytes=400 << 20)
        after = _snapshot(work)
        about = f"{scenario.name}: {target} {what}\n{run}"
        assert not run.timed_out, f"hung: {about}"
        assert run.code in scenario.codes, f"exit {run.code}: {about}"
        assert not run.traceback, f"traceback: {about}"
        if run.code == 2:
            errors = [line for line in run.stderr.splitlines() if re.match(r"^rig( \w+)?: error: ", line)]
            assert len(errors) == 1, f"not one error line: {about}"
        changed = sorted(
            name for name in set(before) | set(after)
            if _outside(name, outputs) and before.get(name) != after.get(name)
        )
        assert changed == [], f"changed outside the outputs {outputs}: {changed}: {about}"
        assert_dev_null_intact()
    finally:
        for path in sorted(work.rglob("*"), reverse=True):  # FIFOs and nodes too
            if path.is_dir() and not path.is_symlink():
                path.rmdir()
            else:
                path.unlink()
        work.rmdir()


_QUICK = dict(deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_every_command_stays_in_its_contract_on_hostile_input(scenario, seeds, runner):
    if scenario.pending:
        pytest.skip(f"left out of the default run until it is fixed: {scenario.pending} (-m slow tries it)")

    @settings(max_examples=scenario.examples, **_QUICK)
    @given(st.data())
    def examples(data):
        check_scenario(scenario, data, seeds, runner)

    examples()


@pytest.mark.slow
@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_every_command_stays_in_its_contract_on_many_hostile_inputs(scenario, seeds, runner):
    @settings(max_examples=25 * scenario.examples, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(st.data())
    def examples(data):
        check_scenario(scenario, data, seeds, runner, timeout_scale=2.0)

    examples()


@dataclass
class _Recorder:
    """A stand-in for hypothesis' data object, for the test of the mutations themselves."""

    choices: list = field(default_factory=list)

    def draw(self, strategy, label=None):
        return strategy.example()


def test_each_mutation_changes_its_input(seeds, tmp_path):
    """The harness can fail: every mutation leaves a different file (or another kind of one)."""
    import warnings

    from hypothesis.errors import NonInteractiveExampleWarning

    warnings.simplefilter("ignore", NonInteractiveExampleWarning)
    for name, kind in SEEDS.items():
        for mutation in dict.fromkeys(MUTATIONS[kind]):
            path = tmp_path / name
            shutil.copyfile(seeds / name, path)
            original = path.read_bytes()
            mutation(_Recorder(), path, kind)
            changed = not path.is_file() or path.is_symlink() or path.read_bytes() != original
            assert changed, f"{mutation.__name__} left {name} as it was"
            if path.is_dir() and not path.is_symlink():
                path.rmdir()
            else:
                path.unlink()


def test_the_chunks_helper_finds_the_recorders_chunks(seeds):
    assert len(chunks((seeds / "rec.mcap").read_bytes())) >= 2
