"""Typed configuration: YAML files in `configs/` validated into frozen dataclasses.

`load(path, Type)` reads a YAML mapping with `yaml.safe_load` and builds ``Type`` from
it, recursively for nested dataclasses. Unknown keys, missing required keys and wrong
types are `ConfigError`s whose message names the file, the dotted key and the problem,
e.g. ``configs/sim.yaml: plant.length_m: expected a number, got 'half a metre'``.
`find_config(name)` locates a named config (``sim`` -> ``configs/sim.yaml``) in the
current directory's ``configs/`` or the project's own; a missing file falls back to the
dataclass defaults, which the shipped YAML files mirror.

The rig and simulator configurations live here; each later stage (recorder, balance)
declares its own dataclass next to its code and loads it through the same `load`.
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from pathlib import Path
from typing import Any, Callable, TypeVar

from rig.errors import ConfigError, OutOfRange
from rig.numbers import NotANumber, SuspectNumber, is_number_text, parse_number
from rig.parameters import check_fields, with_parameter_fields

T = TypeVar("T")

PROJECT_CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def find_config(name: str) -> Path | None:
    """The path of config ``name`` (``configs/NAME.yaml``), or None if there is none."""
    for directory in (Path.cwd() / "configs", PROJECT_CONFIG_DIR):
        candidate = directory / f"{name}.yaml"
        if candidate.is_file():
            return candidate
    return None


MAX_CONFIG_BYTES = 1 << 20
"""The largest config or results file read (the shipped ones are under 2 KiB)."""

MAX_YAML_NODES = 100_000
"""The most values a YAML document may stand for, aliases counted as what they repeat
(a 395-byte alias bomb stands for 387 million); the shipped configs hold under 200."""

MAX_YAML_DEPTH = 64
"""The deepest nesting of lists and mappings read (configs nest three levels)."""


def load(path: str | Path | None, cls: type[T], *, default_name: str | None = None) -> T:
    """Load ``path`` (or the named default config, or the defaults) into ``cls``."""
    if path is None and default_name is not None:
        path = find_config(default_name)
    if path is None:
        return from_mapping({}, cls, source="defaults")
    path = Path(path)
    return from_mapping(load_yaml(path), cls, source=str(path))


def load_yaml(path: str | Path, what: str = "config") -> Any:
    """The YAML document in the regular file ``path`` (`rig.files.read_input`: a FIFO or a
    device is refused), read within `MAX_CONFIG_BYTES`, `MAX_YAML_NODES` (aliases counted
    as what they stand for) and `MAX_YAML_DEPTH`, all checked before anything is built;
    {} for an empty document. `ConfigError` naming the file for every problem."""
    from rig.files import read_input

    try:
        raw = read_input(path, what, ConfigError, max_bytes=MAX_CONFIG_BYTES)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what} file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a YAML text file (is it a recording or another binary file?)") from None
    import yaml

    from rig.yaml_loader import NumberLoader

    try:
        _check_size(text, path)
        data = yaml.load(text, Loader=NumberLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(f"{path}: not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    return {} if data is None else data


def _check_size(text: str, path: str | Path) -> None:
    """`ConfigError` when the YAML ``text`` stands for more than `MAX_YAML_NODES` values or
    nests deeper than `MAX_YAML_DEPTH`: counted on the parser's events, before the document
    is composed (composing recurses, and aliases are expanded only later, when the values
    are used)."""
    import yaml

    from rig.yaml_loader import NumberLoader

    count = 0
    sizes: dict[str, int] = {}
    open_collections: list[tuple[str | None, int]] = []
    for event in yaml.parse(text, Loader=NumberLoader):
        if isinstance(event, yaml.ScalarEvent):
            count += 1
            if event.anchor:
                sizes[event.anchor] = 1
        elif isinstance(event, yaml.AliasEvent):
            count += sizes.get(event.anchor, 1)
        elif isinstance(event, yaml.CollectionStartEvent):
            count += 1
            open_collections.append((event.anchor, count))
            if len(open_collections) > MAX_YAML_DEPTH:
                line = event.start_mark.line + 1
                raise ConfigError(
                    f"{path}: lists and mappings nest more than {MAX_YAML_DEPTH} levels deep (line {line}): not a config"
                )
        elif isinstance(event, yaml.CollectionEndEvent):
            anchor, start = open_collections.pop()
            if anchor:
                sizes[anchor] = count - start + 1
        if count > MAX_YAML_NODES:
            line = event.start_mark.line + 1
            raise ConfigError(
                f"{path}: the YAML stands for more than {MAX_YAML_NODES:,} values (by line {line}"
                f"{', aliases counted as what they repeat' if sizes else ''}): not a config (an alias bomb?)"
            )






@dataclasses.dataclass(frozen=True)
class Range:
    """Where a number may lie: ``low``/``high`` (None: no bound), each bound allowed
    unless ``*_open``; ``unit`` and ``why`` (the reason for the bound) for messages."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    unit: str = ""
    why: str = ""

    def contains(self, value: float) -> bool:
        if self.low is not None and not (value > self.low if self.low_open else value >= self.low):
            return False
        if self.high is not None and not (value < self.high if self.high_open else value <= self.high):
            return False
        return True

    def text(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        if self.low is not None and self.high is not None:
            if not self.low_open and not self.high_open:
                text = f"{self.low:g} to {self.high:g}{unit}"
            else:
                text = f"{'above' if self.low_open else 'at least'} {self.low:g} and {'below' if self.high_open else 'at most'} {self.high:g}{unit}"
        elif self.low is not None:
            text = f"{'above' if self.low_open else 'at least'} {self.low:g}{unit}"
        elif self.high is not None:
            text = f"{'below' if self.high_open else 'at most'} {self.high:g}{unit}"
        else:
            text = f"any finite number{' of ' + self.unit if self.unit else ''}"
        return f"{text}: {self.why}" if self.why else text


def number(default: Any, low: float | None = None, high: float | None = None, *, low_open: bool = False,
           high_open: bool = False, unit: str = "", why: str = "") -> Any:
    """A dataclass field holding a number (or None, or a tuple of numbers) and its `Range`,
    checked by `check_numbers`."""
    return dataclasses.field(default=default, metadata={"range": Range(low, high, low_open, high_open, unit, why)})


def field_range(cls: type, name: str) -> Range | None:
    """The `Range` declared for field ``name`` of dataclass ``cls`` (None: none declared)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata.get("range")
    raise KeyError(name)


def check_number(name: str, value: Any, where: Range | None) -> None:
    """`OutOfRange` unless ``value`` (a number, None, or a tuple of them) is finite and in
    ``where``."""
    values = value if isinstance(value, (tuple, list)) else (value,)
    for i, v in enumerate(values):
        label = f"{name}[{i}]" if isinstance(value, (tuple, list)) else name
        if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        if isinstance(v, float) and not math.isfinite(v):
            allowed = f" (allowed: {where.text()})" if where is not None else ""
            raise OutOfRange(label, f"{v} is not a finite number{allowed}")
        if where is not None and not where.contains(v):
            raise OutOfRange(label, f"{number_text(v)} is outside its range: {where.text()}")


def number_text(value: int | float) -> str:
    """A number as messages show it (%g), also an integer too large for a float."""
    try:
        return f"{value:g}"
    except OverflowError:
        return f"an integer of {len(str(abs(value)))} digits"


def check_numbers(obj: Any) -> None:
    """`OutOfRange` for the first number field of dataclass ``obj`` that is not finite or
    outside its declared `Range` (call it from ``__post_init__``)."""
    for f in dataclasses.fields(obj):
        check_number(f.name, getattr(obj, f.name), f.metadata.get("range"))


def option(where: Range | tuple[type, str] | None = None, *, integer: bool = False) -> Callable[[str], Any]:
    """An argparse ``type`` for a number option: parsed, finite, and within ``where`` (a
    `Range`, or (dataclass, field) to use the range that field declares, so that the
    option and the config key it overrides are held to the same limits). Errors are
    argparse's one line: ``argument --rate: 1e+09 is outside its range: 200 to 10000 Hz``."""
    import argparse

    if isinstance(where, tuple):
        where = field_range(*where)

    def parse(text: str):
        try:
            value = parse_number(text, integer=integer)
        except NotANumber as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        try:
            check_number("", value, where)
        except OutOfRange as exc:
            raise argparse.ArgumentTypeError(exc.detail) from None
        return value

    parse.__name__ = "int" if integer else "number"
    return parse


def text_problem(text: str, *, name: bool = False) -> str | None:
    """Why ``text`` cannot be stored as text in a file (None: it can): bytes that are not
    UTF-8 (the shell passes them through, Python keeps them as lone surrogates that no
    file encoding takes) and, for a ``name`` (a rig's name), an empty text or control
    characters."""
    bad = next((i for i, ch in enumerate(text) if "\ud800" <= ch <= "\udfff"), None)
    if bad is not None:
        code = ord(text[bad])
        byte = f" (byte 0x{code - 0xDC00:02x})" if 0xDC80 <= code <= 0xDCFF else ""
        return f"not UTF-8 text{byte} at character {bad + 1}: set the terminal to UTF-8 or use plain ASCII"
    if name:
        if not text.strip():
            return "an empty name"
        control = next((ch for ch in text if ord(ch) < 32 or ord(ch) == 127), None)
        if control is not None:
            return f"a control character ({control!r}) in a name"
    return None


def text_option(*, name: bool = False) -> Callable[[str], str]:
    """An argparse ``type`` for text a command writes into files (``--note``, ``--rig``):
    UTF-8 text (`text_problem`), refused in argparse's one line before anything runs;
    ``name``: a rig's name, not empty, without control characters (spaces around it
    are dropped)."""
    import argparse

    def parse(text: str) -> str:
        problem = text_problem(text, name=name)
        if problem is not None:
            raise argparse.ArgumentTypeError(f"{shown_text(text)}: {problem}")
        return text.strip() if name else text

    parse.__name__ = "name" if name else "text"
    return parse


def scheduler_option(text: str) -> str:
    """An argparse ``type`` for ``--scheduler ADDRESS``: not empty (an empty address used
    to be ignored, running the batch locally without a word)."""
    import argparse

    problem = text_problem(text, name=True)
    if problem is not None:
        problem = "an empty address" if not text.strip() else problem.replace("in a name", "in an address")
        raise argparse.ArgumentTypeError(f"{shown_text(text)}: {problem}: give the Dask scheduler's address, e.g. tcp://host:8786")
    return text.strip()


def shown_text(text: str) -> str:
    """``text`` quoted for a message; text with bytes that are not UTF-8 as those bytes."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return repr(text.encode("utf-8", "surrogateescape"))
    return repr(text)


JOBS = Range(1, 1024, unit="worker processes")
"""What ``--jobs N`` may be, on every command that takes it."""


def from_mapping(data: Any, cls: type[T], *, source: str = "config", key: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, checking keys and types."""
    where = f"{source}: {key}: " if key else f"{source}: "
    if not isinstance(data, dict):
        raise ConfigError(f"{where}expected a mapping, got {_describe(data)}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(map(str, data)) - set(known))
    if unknown:
        prefix = f"{key}." if key else ""
        raise ConfigError(
            f"{source}: {prefix}{unknown[0]}: unknown key (known: {', '.join(sorted(known))})"
        )
    values = {}
    for name, f in known.items():
        dotted = f"{key}.{name}" if key else name
        if name in data:
            values[name] = _convert(data[name], hints[name], source, dotted, _allowed(f))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{source}: {dotted}: required key is missing")
    try:
        return cls(**values)
    except OutOfRange as exc:
        raise ConfigError(f"{source}: {key + '.' if key else ''}{exc.name}: {exc.detail}") from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}{exc}") from None


def to_mapping(obj: Any) -> Any:
    """The plain-YAML form of a config dataclass (inverse of `from_mapping`)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_mapping(v) for k, v in obj.items()}
    return obj


def _describe(value: Any) -> str:
    """``value`` as messages show it: a bounded repr (a few items of a list, a few levels),
    so a huge or alias-expanded value is never written out whole."""
    text = _SHORT.repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxtuple, _SHORT.maxlist, _SHORT.maxdict, _SHORT.maxstring, _SHORT.maxother = 2, 4, 4, 4, 40, 40


def _allowed(f: dataclasses.Field) -> str | None:
    """The allowed values of field ``f`` in words: its declared `Range`, or the physical
    range of the plant parameter it holds (`rig.parameters`), or None."""
    if f.metadata.get("range") is not None:
        return f.metadata["range"].text()
    from rig.parameters import BY_FIELD

    p = BY_FIELD.get(f.name)
    return f"{p.allowed()} {p.unit}" if p is not None else None


def _convert(value: Any, hint: Any, source: str, key: str, allowed: str | None = None) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return _convert(value, option, source, key, allowed)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{source}: {key}: unexpected null")
    if dataclasses.is_dataclass(hint):
        return from_mapping(value, hint, source=source, key=key)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: {key}: expected a list, got {_describe(value)}")
        item = args[0] if args else Any
        items = [_convert(v, item, source, f"{key}[{i}]", allowed) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: {key}: expected a mapping, got {_describe(value)}")
        return {str(k): _convert(v, args[1] if args else Any, source, f"{key}.{k}") for k, v in value.items()}
    if hint is Any:
        return _plain_text(value)
    if hint in (float, int) and isinstance(value, SuspectNumber):
        raise ConfigError(f"{source}: {key}: {NotANumber(value, _suspect_reason(value)).args[0]}")
    if hint in (float, int) and isinstance(value, str) and is_number_text(value):
        raise ConfigError(
            f"{source}: {key}: expected a number, got the text {_describe(value)}: write it without quotes"
        )
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: {key}: expected true or false, got {_describe(value)}")
        return value
    if hint is int:
        if isinstance(value, float) and math.isfinite(value) and value.is_integer() and abs(value) < 2**53:
            return int(value)  # 1e3 where a whole number is wanted
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: {key}: expected an integer, got {_describe(value)}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: {key}: expected a number, got {_describe(value)}")
        if isinstance(value, int) and abs(value) > 1e300:
            raise ConfigError(f"{source}: {key}: {number_text(value)} is too large for a number here")
        if not math.isfinite(value):
            where = f" (allowed: {allowed})" if allowed is not None else ""
            raise ConfigError(f"{source}: {key}: {value} is not a finite number{where}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: {key}: expected a string, got {_describe(value)}")
        return str(value)
    if isinstance(hint, type) and issubclass(hint, __import__("enum").Enum):
        try:
            return hint(value)
        except ValueError:
            names = ", ".join(str(m.value) for m in hint)
            raise ConfigError(f"{source}: {key}: expected one of {names}, got {_describe(value)}") from None
    raise ConfigError(f"{source}: {key}: unsupported type {hint!r}")  # pragma: no cover


def _suspect_reason(text: str) -> str:
    """Why a `SuspectNumber` is no number (YAML 1.1 would have read it as one)."""
    bare = text.lstrip("+-")
    if "_" not in text and ":" in text:
        return f"YAML 1.1 reads {text} in base 60 (1:30 as 90): write the number itself, or quote it if it is text"
    if bare[:2].lower() in ("0x", "0b", "0o"):
        return f"YAML 1.1 reads {text} in base {dict(x=16, b=2, o=8)[bare[1].lower()]}: write the decimal number, or quote it if it is text"
    try:
        parse_number(text)
    except NotANumber as exc:
        return exc.reason
    return "YAML 1.1 would read it as another number"  # pragma: no cover - every suspect fails the rule


def _plain_text(value: Any) -> Any:
    """``value`` with every `SuspectNumber` in it (free-form parts of a file) as plain text."""
    if isinstance(value, SuspectNumber):
        return str(value)
    if isinstance(value, dict):
        return {_plain_text(k): _plain_text(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain_text(v) for v in value]
    return value


TWO_TURNS = 4 * math.pi
"""Two turns, rad: the widest angle a config may give."""


def require_positive(name: str, value: float) -> None:
    """`ValueError` naming ``name`` unless ``value`` is positive and finite (for a
    dataclass's checks that declare no `Range`; the loader adds the file and the key)."""
    if not (value > 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")


def require_not_negative(name: str, value: float) -> None:
    """`ValueError` naming ``name`` unless ``value`` is finite and not negative."""
    if not (value >= 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be finite and not negative, got {value!r}")


@dataclasses.dataclass(frozen=True)
class RigConfig:
    """How the host talks to the rig and the limits it keeps (configs/rig.yaml).

    port: serial device path or pyserial URL. baud: line rate, bit/s. telemetry_rate_hz:
    the rate asked of the device. max_velocity_m_s: the safe maximum every velocity
    command is clipped to (it must not exceed the device's own maximum: checked after the
    handshake). travel_margin_m: distance from a travel limit at which the supervisor
    stops (below half the device's travel: checked after the handshake).
    answer_timeout_s: how long to wait for a reply before calling the rig silent. rig_id:
    the operator's name for this rig, stored with every recording (metadata ``config.rig``)
    and every session of its history (`rig check`, `rig history`); give each rig of a lab
    its own.
    """

    rig_id: str = "rig-1"
    port: str = "/dev/ttyUSB0"
    baud: int = number(1_000_000, 0, 100_000_000, low_open=True, unit="bit/s")
    telemetry_rate_hz: int = number(1000, 0, 100_000, low_open=True, unit="Hz")
    max_velocity_m_s: float = number(1.0, 0, 10, low_open=True, unit="m/s", why="the safety clip of every command")
    travel_margin_m: float = number(0.05, 0, 5, unit="m")
    answer_timeout_s: float = number(1.0, 0, 60, low_open=True, unit="s")

    def __post_init__(self) -> None:
        check_numbers(self)
        if not self.rig_id.strip():
            raise ValueError("rig_id must name the rig, got an empty name")


@with_parameter_fields
class PlantConfig:
    """A plant section of a config or results file: rig.plant's parameters, SI units.

    The keys are the ``field`` names of `rig.parameters.PARAMETERS`, each checked against
    its physical range when read (friction and lengths not negative, k and a positive,
    everything finite). Give length_m (a uniform bar, k = 3g/2l) or stiffness_per_s2,
    not both. Subclasses only change the defaults (`SimPlantConfig`, the simulator's
    truth; `rig.control.config.NominalPlantConfig`, the balance design's fallback).
    """

    length_m: float | None = number(0.5, 0, 100, low_open=True, unit="m")
    stiffness_per_s2: float | None = None

    def __post_init__(self) -> None:
        if (self.length_m is None) == (self.stiffness_per_s2 is None):
            raise ValueError("give exactly one of length_m and stiffness_per_s2")
        check_fields(self)  # the plant parameters, against rig.parameters
        check_numbers(self)  # length_m

    def parameters(self):
        """The plant's `PlantParameters`."""
        from rig.plant import PlantParameters, stiffness_from_length

        k = self.stiffness_per_s2 if self.stiffness_per_s2 is not None else stiffness_from_length(self.length_m)
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("length_m", "stiffness_per_s2")}
        return PlantParameters(stiffness_per_s2=k, **values)


@dataclasses.dataclass(frozen=True)
class SimPlantConfig(PlantConfig):
    """The simulated rig's true plant (configs/sim.yaml's plant: section): by default the
    paper's Coulomb friction, c1 = 0.06151 1/s, c2 = 0.04273 rad/s^2, on a 0.5 m bar."""

    viscous_per_s: float = 0.06151
    coulomb_rad_s2: float = 0.04273


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """The simulated rig (configs/sim.yaml): true plant, sensors, device behaviour.

    counts_per_turn: encoder resolution. angle_noise_rad: standard deviation of white
    noise added to the angle before quantisation. cart_position_noise_m: likewise for the
    cart. travel_min_m/travel_max_m: cart limits (the travel-limit fault latches there).
    max_velocity_m_s: the drive's own maximum. watchdog_s: device watchdog time.
    latency_s: one-way link latency added to every frame. telemetry_rates_hz: rates the
    device offers. physics_rate_hz: integration rate. hold_angle_rad: where the simulated
    operator holds the bar while the cart is clamped, until SimRelease. start_angle_rad:
    the pendulum's true angle at power-up when not held (0 hanging, pi upright; the
    encoder reads it plus the plant's angle_offset_rad; pi - 0.05 starts near upright).
    push_rad_s: size of a `push` fault. seed: noise seed.
    firmware: the device logic behind the simulated plant, "python" (rig/sim/firmware.py)
    or "c" (the C firmware core of firmware/src, built on first use; needs a C compiler).
    loop_rates_hz: the tick rates of the balance loop on the device (PROTOCOL.md 5.10;
    each a divisor of the physics rate: the tick's source is the plant's steps), empty
    for a device without it; max_link_grace_s: the longest link grace it allows.
    """

    plant: SimPlantConfig = dataclasses.field(default_factory=SimPlantConfig)
    firmware: str = "python"
    firmware_id: str = "rig-sim 0.1"
    counts_per_turn: int = number(4096 * 4, 1, 1 << 24, unit="counts")
    angle_noise_rad: float = number(2e-4, 0, 0.1, unit="rad")
    cart_position_noise_m: float = number(0.0, 0, 0.1, unit="m")
    travel_min_m: float = number(-0.4, -10, 10, unit="m")
    travel_max_m: float = number(0.4, -10, 10, unit="m")
    max_velocity_m_s: float = number(1.5, 0, 10, low_open=True, unit="m/s")
    watchdog_s: float = number(0.1, 0, 10, low_open=True, unit="s")
    latency_s: float = number(0.0, 0, 1, unit="s")
    telemetry_rates_hz: tuple[int, ...] = number((100, 200, 500, 1000), 1, 100_000, unit="Hz")
    physics_rate_hz: int = number(4000, 1, 1_000_000, unit="Hz")
    hold_angle_rad: float = number(1.0, -TWO_TURNS, TWO_TURNS, unit="rad")
    start_angle_rad: float = number(0.0, -TWO_TURNS, TWO_TURNS, unit="rad")
    push_rad_s: float = number(0.5, -100, 100, unit="rad/s")
    seed: int = number(0, 0, 2**63 - 1)
    loop_rates_hz: tuple[int, ...] = number((500, 1000, 2000, 4000), 1, 65535, unit="Hz")
    max_link_grace_s: float = number(1.0, 0, 65.535, unit="s")

    def __post_init__(self) -> None:
        check_numbers(self)
        if not self.travel_min_m < self.travel_max_m:
            raise ValueError("travel_min_m must be below travel_max_m")
        if not self.telemetry_rates_hz:
            raise ValueError("telemetry_rates_hz must list at least one rate")
        if self.firmware not in ("python", "c"):
            raise ValueError(f"firmware must be python or c, not {self.firmware!r}")
        check_simulated_device(self)
        check_simulated_plant(self)


SIM_MIN_PHYSICS_RATE_HZ = 1000
"""The slowest physics a simulated rig runs: the device polls its firmware once per physics
step, and its watchdog and 1 kHz commands count milliseconds."""

SIM_STEP_LIMIT = 1.0
"""The largest (fastest rate of the plant) x (physics step) the simulator accepts. RK4 is
stable on a decaying mode up to 2.79 and on an oscillation up to 2.83; past that the state
grows without bound (NaN within a few steps). 1 keeps a margin and the motion accurate."""


def check_simulated_device(config: "SimConfig") -> None:
    """`OutOfRange` naming the key for what the simulated device cannot announce or run
    (the wire's integers, PROTOCOL.md's HelloReply, the C core's own check): a firmware id
    over 16 characters or not printable ASCII, a watchdog not a whole number of
    milliseconds from 1 to 65535, more than 8 telemetry rates or one whose period is not
    whole microseconds or that the physics rate is not a multiple of, a physics rate
    below `SIM_MIN_PHYSICS_RATE_HZ` or not dividing 1,000,000, a drive maximum under
    1 mm/s, a travel the cart's start (0 m) is not inside."""
    fid = config.firmware_id
    if not fid or len(fid) > 16 or not all(" " <= ch <= "~" for ch in fid):
        raise OutOfRange("firmware_id", f"{shown_text(fid)}: 1 to 16 printable ASCII characters (the wire's HelloReply carries 16 bytes)")
    watchdog_ms = config.watchdog_s * 1000
    if abs(watchdog_ms - round(watchdog_ms)) > 1e-6 or not 1 <= round(watchdog_ms) <= 0xFFFF:
        raise OutOfRange("watchdog_s", f"{config.watchdog_s:g} s is not a whole number of milliseconds from 1 to 65535 (the wire carries ms)")
    rate = config.physics_rate_hz
    if rate < SIM_MIN_PHYSICS_RATE_HZ:
        raise OutOfRange(
            "physics_rate_hz", f"{rate} Hz is too low: at least {SIM_MIN_PHYSICS_RATE_HZ} Hz (the device polls its firmware every "
            "physics step, and its watchdog and commands count milliseconds)"
        )
    rates = config.telemetry_rates_hz
    if len(rates) > 8:
        raise OutOfRange("telemetry_rates_hz", f"{len(rates)} rates: a device announces at most 8")
    for i, r in enumerate(rates):
        if r in rates[:i]:
            raise OutOfRange(f"telemetry_rates_hz[{i}]", f"{r} Hz is listed twice")
        if r > rate or rate % r:
            raise OutOfRange(
                f"telemetry_rates_hz[{i}]", f"{r} Hz is not offered: physics_rate_hz {rate} is not a multiple of it "
                "(a telemetry rate must divide the physics rate, which divides 1,000,000)"
            )
    if 1_000_000 % rate:
        raise OutOfRange("physics_rate_hz", f"{rate} Hz does not divide 1,000,000: a physics step must be whole microseconds (e.g. 1000, 2000, 4000, 5000)")
    if config.max_velocity_m_s < 0.001:
        raise OutOfRange("max_velocity_m_s", f"{config.max_velocity_m_s:g} m/s is too small for a drive: at least 0.001 m/s (the wire carries um/s)")
    if not config.travel_min_m < 0 < config.travel_max_m:
        raise OutOfRange(
            "travel_min_m" if config.travel_min_m >= 0 else "travel_max_m",
            f"the travel {config.travel_min_m:g} to {config.travel_max_m:g} m must hold 0 m, where the simulated cart starts",
        )
    loop_rates = config.loop_rates_hz
    if len(loop_rates) > 8:
        raise OutOfRange("loop_rates_hz", f"{len(loop_rates)} rates: a device announces at most 8")
    for i, r in enumerate(loop_rates):
        if r in loop_rates[:i]:
            raise OutOfRange(f"loop_rates_hz[{i}]", f"{r} Hz is listed twice")
        if r > rate or rate % r:
            raise OutOfRange(
                f"loop_rates_hz[{i}]", f"{r} Hz is not offered: physics_rate_hz {rate} is not a multiple of it (the device "
                "loop ticks on the plant's steps)"
            )
    grace_ms = config.max_link_grace_s * 1000
    if abs(grace_ms - round(grace_ms)) > 1e-6:
        raise OutOfRange("max_link_grace_s", f"{config.max_link_grace_s:g} s is not a whole number of milliseconds (the wire carries ms)")
    if loop_rates and not -2.0 < config.travel_min_m < config.travel_max_m < 2.0:
        raise OutOfRange(
            "travel_min_m" if config.travel_min_m <= -2.0 else "travel_max_m",
            f"the device loop runs on a travel inside +-2 m (its fixed point), not {config.travel_min_m:g} to "
            f"{config.travel_max_m:g} m: set loop_rates_hz: [] for a longer rail",
        )


def check_simulated_plant(config: "SimConfig") -> None:
    """`OutOfRange` naming the plant key for a true plant the simulator cannot integrate or
    that is not a passive bar: friction that feeds energy in (a negative cubic term: an
    identified cubic fit is negative only over the speeds it saw), a constant torque
    beyond gravity's largest (the bar could not hang still), or a rate of the plant
    (the drive constant, the natural frequency, the friction's slope at the speeds the bar
    can reach) that the physics step cannot follow (`SIM_STEP_LIMIT`)."""
    plant = config.plant
    if plant.cubic_s_rad2 < 0:
        raise OutOfRange(
            "plant.cubic_s_rad2", f"{plant.cubic_s_rad2:g} s/rad^2 is negative: the simulated bar's friction must dissipate at every "
            "speed (a negative cubic term feeds energy in above sqrt(c1/|c3|) and the swing grows without bound); "
            "simulate the friction itself (viscous_per_s, coulomb_rad_s2)"
        )
    step_s = 1.0 / config.physics_rate_hz
    k = plant.parameters().stiffness_per_s2
    if abs(plant.torque_bias_rad_s2) >= k:
        raise OutOfRange(
            "plant.torque_bias_rad_s2", f"{plant.torque_bias_rad_s2:g} rad/s^2 is not below k = {k:.4g} 1/s^2, gravity's largest "
            "torque on the bar: it could not hang still, and would be driven round faster and faster"
        )
    speed = 2.0 * math.sqrt(k) + abs(config.push_rad_s) + 1.0  # from upright to hanging, a push, some margin
    if plant.length_m is not None:
        stiffness = ("plant.length_m", f"{plant.length_m:g} m (k = 3g/2l = {k:.3g} 1/s^2, a natural frequency of {math.sqrt(k):.3g} rad/s)")
    else:
        stiffness = ("plant.stiffness_per_s2", f"{k:g} 1/s^2 (a natural frequency of {math.sqrt(k):.3g} rad/s)")
    rates = [
        (math.sqrt(k), *stiffness),
        (plant.drive_per_s, "plant.drive_per_s", f"{plant.drive_per_s:g} 1/s"),
        (plant.viscous_per_s, "plant.viscous_per_s", f"{plant.viscous_per_s:g} 1/s"),
        (3.0 * plant.cubic_s_rad2 * speed**2, "plant.cubic_s_rad2", f"{plant.cubic_s_rad2:g} s/rad^2 (at {speed:.3g} rad/s)"),
        (2.0 * plant.quadratic_per_rad * speed, "plant.quadratic_per_rad", f"{plant.quadratic_per_rad:g} 1/rad (at {speed:.3g} rad/s)"),
        (plant.stribeck_rad_s2 * 0.8578 / plant.stribeck_velocity_rad_s, "plant.stribeck_rad_s2",
         f"{plant.stribeck_rad_s2:g} rad/s^2 over {plant.stribeck_velocity_rad_s:g} rad/s"),
    ]
    fastest, key, value = max(rates, key=lambda entry: entry[0])
    if not fastest * step_s <= SIM_STEP_LIMIT:
        needed = _physics_rate_for(fastest)
        advice = f"raise physics_rate_hz to {needed} Hz, or check the value" if needed else "no physics rate up to 1 MHz follows it: check the value"
        raise OutOfRange(
            key, f"{value} is too fast for the simulator's physics at {config.physics_rate_hz} Hz (a rate of {fastest:.3g} 1/s; "
            f"the integration diverges beyond {SIM_STEP_LIMIT:g} per {step_s * 1e6:g} us step): {advice}"
        )


def _physics_rate_for(rate_per_s: float) -> int | None:
    """The lowest physics rate (a divisor of 1,000,000) whose step follows ``rate_per_s``."""
    for candidate in (1000, 2000, 4000, 5000, 8000, 10_000, 20_000, 25_000, 40_000, 50_000, 100_000, 200_000, 250_000, 500_000, 1_000_000):
        if rate_per_s / candidate <= SIM_STEP_LIMIT:
            return candidate
    return None


def __getattr__(name: str):
    """`NumberLoader` (rig.yaml_loader), imported with PyYAML only when asked for."""
    if name == "NumberLoader":
        from rig.yaml_loader import NumberLoader

        return NumberLoader
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
