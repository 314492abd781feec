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
import re
import reprlib
import types
import typing
from pathlib import Path
from typing import Any, Callable, TypeVar

import yaml

from rig.errors import ConfigError, OutOfRange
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


class NumberLoader(yaml.SafeLoader):
    """PyYAML's safe loader, which also reads ``1e3``, ``2.5E-4`` and ``-1e9`` as numbers
    (YAML 1.1 wants a dot and a signed exponent, so PyYAML reads them as text; YAML 1.2
    and every lab user read them as numbers). Integers stay integers, quoted text stays
    text. A key given twice in one mapping is an error (PyYAML keeps the last silently:
    the first of two ``max_velocity_m_s`` lines would be ignored)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _value in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":  # "<<: *anchor" merges; its keys may be overridden
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:  # an unhashable key: PyYAML's own error follows
                    continue
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"the key {key!r} is given twice (first on line {first.start_mark.line + 1})", key_node.start_mark
                    )
        return super().construct_mapping(node, deep=deep)


NumberLoader.yaml_implicit_resolvers = {k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
NumberLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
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
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'a whole number' if integer else 'a number'}") from None
        try:
            check_number("", value, where)
        except OutOfRange as exc:
            raise argparse.ArgumentTypeError(exc.detail) from None
        return value

    parse.__name__ = "int" if integer else "number"
    return parse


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
        return value
    if hint in (float, int) and isinstance(value, str) and _looks_numeric(value):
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
        return value
    if isinstance(hint, type) and issubclass(hint, __import__("enum").Enum):
        try:
            return hint(value)
        except ValueError:
            names = ", ".join(str(m.value) for m in hint)
            raise ConfigError(f"{source}: {key}: expected one of {names}, got {_describe(value)}") from None
    raise ConfigError(f"{source}: {key}: unsupported type {hint!r}")  # pragma: no cover


def _looks_numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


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

    def __post_init__(self) -> None:
        check_numbers(self)
        if not self.travel_min_m < self.travel_max_m:
            raise ValueError("travel_min_m must be below travel_max_m")
        if not self.telemetry_rates_hz:
            raise ValueError("telemetry_rates_hz must list at least one rate")
        if self.firmware not in ("python", "c"):
            raise ValueError(f"firmware must be python or c, not {self.firmware!r}")
