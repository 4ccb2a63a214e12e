"""Scenarios in libcosim's sense: plain data, signal manipulators and events at times.

A :class:`Scenario` holds :class:`ManipulatorSpec` (one stage of a signal
manipulator: delay, noise, quantisation, ...) and :class:`Event` (set a value, ramp it,
start/stop/retune manipulators) in integer nanoseconds of master time. It is read from
a TOML scenario file (:func:`read_scenario`, format in ``docs/scenarios.md``, JSON Schema
``docs/scenario.schema.json``), from command-line short forms
(:func:`parse_short_manipulator`, :func:`parse_short_event`), or built in code, and
written back as TOML (:meth:`Scenario.to_toml`, e.g. into an SSP annotation).

:func:`check_scenario` checks a scenario against a system's FMUs, step and stop time and
reports every problem at once. :mod:`walkassist.cosim.manipulator` turns a checked
scenario into the manipulators of an execution.

Times in files are seconds, converted to the nearest nanosecond; a time that is not a
communication-step boundary is an error (nothing is rounded to a step), and so is a
time at or beyond the stop time (it would never apply).
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from ..errors import ConfigurationError
from .ssp.system import Connection, System, VariableId

__all__ = [
    "read_toml",
    "StageKind",
    "Distribution",
    "EventAction",
    "ManipulatorSpec",
    "Event",
    "ValueEvent",
    "Scenario",
    "SignalTarget",
    "read_scenario",
    "system_scenario",
    "parse_scenario",
    "parse_short_manipulator",
    "parse_short_event",
    "check_scenario",
    "SETTINGS",
]


def read_toml(path: str | os.PathLike, *, what: str) -> dict:
    """The TOML document in ``path`` (a scenario or study file).

    Parameters
    ----------
    path : path-like
    what : str
        The kind of file, for the messages (``"scenario"``, ``"study"``).

    Raises
    ------
    ConfigurationError
        ``"<what> file not found"``, or ``"cannot read <what> file: ..."`` when it is
        unreadable or not TOML; naming the file.
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ConfigurationError(f"{what} file not found", path=str(path)) from err
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigurationError(f"cannot read {what} file: {err}", path=str(path)) from err


class StageKind(str, Enum):
    """The kinds of signal manipulator stages (``type`` in a scenario file)."""

    DELAY = "delay"
    NOISE = "noise"
    QUANTIZE = "quantize"
    SATURATE = "saturate"
    BIAS = "bias"
    GAIN = "gain"
    RATE_LIMIT = "rate-limit"
    DROPOUT = "dropout"
    STUCK = "stuck"
    OVERRIDE = "override"


class Distribution(str, Enum):
    """Noise distributions."""

    GAUSSIAN = "gaussian"
    UNIFORM = "uniform"


class EventAction(str, Enum):
    """What an event does (the action key of an ``[[event]]`` table)."""

    SET = "set"
    RAMP = "ramp"
    START = "start"
    STOP = "stop"
    RETUNE = "retune"


#: The settings of each stage kind: name -> (required, default, description).
SETTINGS: dict[StageKind, dict[str, tuple[bool, Any, str]]] = {
    StageKind.DELAY: {"delay": (True, None, "transport delay [s], a multiple of the "
                                            "receiver's step"),
                      "initial": (False, None, "value during the first `delay` seconds "
                                               "(default: the first value)")},
    StageKind.NOISE: {"distribution": (True, None, "gaussian or uniform"),
                      "std": (False, 0.0, "standard deviation (gaussian) [signal unit]"),
                      "half_width": (False, 0.0, "half width (uniform) [signal unit]"),
                      "mean": (False, 0.0, "mean added [signal unit]"),
                      "seed": (False, 0, "seed of numpy.random.default_rng")},
    StageKind.QUANTIZE: {"step": (True, None, "resolution: y = step * floor(x/step + 1/2)")},
    StageKind.SATURATE: {"min": (False, None, "lower limit"), "max": (False, None, "upper limit")},
    StageKind.BIAS: {"offset": (True, None, "added: y = x + offset")},
    StageKind.GAIN: {"factor": (True, None, "multiplied: y = factor * x")},
    StageKind.RATE_LIMIT: {"rate": (True, None, "largest change per second [signal unit/s]")},
    StageKind.DROPOUT: {"probability": (False, None, "chance of each sample to be lost"),
                        "period": (False, None, "[s]: lose samples at the start of every period"),
                        "duration": (False, None, "[s] lost per period (default one step)"),
                        "value": (False, None, "value of a lost sample (default: hold the "
                                               "last delivered one)"),
                        "seed": (False, 0, "seed of the losses (probability)")},
    StageKind.STUCK: {"value": (False, None, "the stuck value (default: the value when it "
                                            "starts)")},
    StageKind.OVERRIDE: {"value": (True, None, "the forced value")},
}

#: Keys of a ``[[manipulator]]`` table besides the settings.
_COMMON = {"target", "type", "name", "start", "stop", "enabled"}
_EVENT_KEYS = {"time", "time_ns", "value", "to", "from", "duration"} | {a.value for a in EventAction}


@dataclass(frozen=True)
class ManipulatorSpec:
    """One stage of a signal manipulator.

    Attributes
    ----------
    name : str
        Addresses it in events and study axes; several stages may share a name
        (default ``"<type>:<target>"``).
    target : VariableId or Connection
        An input (connected or not), an output (every connection from it) or one
        connection.
    kind : StageKind
    settings : tuple of (str, object)
        The stage's settings (:data:`SETTINGS`), times in seconds.
    start_ns, stop_ns : int or None
        Active from the step starting at ``start_ns`` to the step before ``stop_ns`` [ns].
    enabled : bool
        False: stopped until an event starts it.
    where : str
        Where it was written (``"file.toml: manipulator[2]"``), for messages.
    """

    name: str
    target: VariableId | Connection
    kind: StageKind
    settings: tuple[tuple[str, Any], ...] = ()
    start_ns: int | None = None
    stop_ns: int | None = None
    enabled: bool = True
    where: str = ""

    def setting(self, name: str) -> Any:
        """A setting's value, else its default."""
        for key, value in self.settings:
            if key == name:
                return value
        return SETTINGS[self.kind][name][1]

    def with_settings(self, changes: Mapping[str, Any]) -> "ManipulatorSpec":
        """A copy with some settings changed."""
        merged = dict(self.settings)
        merged.update(changes)
        return replace(self, settings=tuple(sorted(merged.items())))

    def to_dict(self) -> dict[str, Any]:
        """The ``[[manipulator]]`` table (times in seconds)."""
        out: dict[str, Any] = {"name": self.name, "target": str(self.target),
                               "type": self.kind.value}
        out.update(self.settings)
        if self.start_ns is not None:
            out["start"] = self.start_ns / 1e9
        if self.stop_ns is not None:
            out["stop"] = self.stop_ns / 1e9
        if not self.enabled:
            out["enabled"] = False
        return out


@dataclass(frozen=True)
class Event:
    """A timed event.

    Attributes
    ----------
    time_ns : int
        Master time [ns]; applied at the step that starts then.
    action : EventAction
    target : str
        ``"comp.var"`` (set, ramp) or a manipulator name (start, stop, retune).
    value : object
        set: the value; ramp: the end value.
    duration_ns : int
        ramp: [ns] from the event to the end value.
    start_value : object or None
        ramp: the start value (default: the variable's value at the event).
    settings : tuple of (str, object)
        retune: the settings to change.
    where : str
    """

    time_ns: int
    action: EventAction
    target: str
    value: Any = None
    duration_ns: int = 0
    start_value: Any = None
    settings: tuple[tuple[str, Any], ...] = ()
    where: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The ``[[event]]`` table (times in seconds, the time also in ns)."""
        out: dict[str, Any] = {"time_ns": self.time_ns, self.action.value: self.target}
        if self.action is EventAction.SET:
            out["value"] = self.value
        elif self.action is EventAction.RAMP:
            out["to"] = self.value
            out["duration"] = self.duration_ns / 1e9
            if self.start_value is not None:
                out["from"] = self.start_value
        out.update(self.settings)
        return out

    def describe(self) -> str:
        """One line for the run's log, e.g. ``"set human.f_m = 0"``."""
        if self.action is EventAction.SET:
            return f"set {self.target} = {self.value!r}"
        if self.action is EventAction.RAMP:
            start = "its value" if self.start_value is None else repr(self.start_value)
            return (f"ramp {self.target} from {start} to {self.value!r} over "
                    f"{self.duration_ns * 1e-9:g} s")
        if self.action is EventAction.RETUNE:
            return f"retune {self.target}: " + ", ".join(f"{k} = {v!r}" for k, v in self.settings)
        return f"{self.action.value} {self.target}"


@dataclass(frozen=True)
class ValueEvent:
    """Set ``variable`` to ``value`` at ``time_ns`` [ns] of master time (an
    :class:`Event` with the set action: :meth:`as_event`)."""

    time_ns: int
    variable: VariableId
    value: Any

    def as_event(self) -> Event:
        """The same as an :class:`Event`."""
        return Event(self.time_ns, EventAction.SET, str(self.variable), self.value)


@dataclass(frozen=True)
class Scenario:
    """Manipulators and events of a run.

    Attributes
    ----------
    manipulators : tuple of ManipulatorSpec
        In composition order: stages acting on the same input apply in this order.
    events : tuple of Event
    sources : tuple of str
        The files (or ``"command line"``) it was read from.
    problems : tuple of str
        Problems found while reading; :func:`check_scenario` reports them together with
        those against the system (all of a file at once).
    """

    manipulators: tuple[ManipulatorSpec, ...] = ()
    events: tuple[Event, ...] = ()
    sources: tuple[str, ...] = ()
    problems: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.manipulators or self.events or self.problems)

    def __add__(self, other: "Scenario") -> "Scenario":
        return Scenario(self.manipulators + other.manipulators, self.events + other.events,
                        self.sources + tuple(s for s in other.sources if s not in self.sources),
                        self.problems + other.problems)

    def with_settings(self, changes: Mapping[str, Any]) -> "Scenario":
        """A copy with manipulator settings changed, by ``"name.setting"`` (a study
        axis); :class:`ConfigurationError` for a name or setting it does not have."""
        problems = []
        specs = list(self.manipulators)
        for key, value in changes.items():
            name, _, setting = key.rpartition(".")
            hits = [i for i, s in enumerate(specs) if s.name == name
                    and setting in SETTINGS[s.kind]]
            if not hits:
                problems.append(f"{key}: no manipulator {name!r} with a setting {setting!r} "
                                f"(manipulators: {', '.join(sorted({s.name for s in specs}))})")
            for i in hits:
                specs[i] = specs[i].with_settings({setting: value})
        if problems:
            raise ConfigurationError("unknown manipulator settings", problems=problems)
        out = replace(self, manipulators=tuple(specs))
        _check_settings(out.manipulators, problems)
        if problems:
            raise ConfigurationError("bad manipulator settings", problems=problems)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The TOML document (``manipulator`` and ``event`` arrays of tables)."""
        out: dict[str, Any] = {}
        if self.manipulators:
            out["manipulator"] = [m.to_dict() for m in self.manipulators]
        if self.events:
            out["event"] = [e.to_dict() for e in self.events]
        return out

    def to_toml(self) -> str:
        """The scenario as a TOML scenario file (reads back equal: :func:`parse_scenario`)."""
        lines = ["# walkassist scenario (docs/scenarios.md)"]
        for table, items in self.to_dict().items():
            for item in items:
                lines.append("")
                lines.append(f"[[{table}]]")
                for key, value in item.items():
                    lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
        return "\n".join(lines) + "\n"

    def record(self) -> dict[str, list]:
        """JSON-ready ``{"manipulators": [...], "events": [...]}`` (provenance)."""
        return {"manipulators": [m.to_dict() for m in self.manipulators],
                "events": [e.to_dict() for e in self.events]}


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    raise ConfigurationError(f"cannot write {value!r} to a scenario file")


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------


def read_scenario(path: str | os.PathLike, *, strict: bool = False) -> Scenario:
    """Read a TOML scenario file.

    Parameters
    ----------
    path : path-like
    strict : bool
        Raise the file's problems now; default: keep them in :attr:`Scenario.problems`
        for :func:`check_scenario`, which reports them with those against the system.

    Raises
    ------
    ConfigurationError
        The file is missing or not TOML (or, with ``strict``, has problems).
    """
    path = Path(path)
    scenario = parse_scenario(read_toml(path, what="scenario"), source=str(path))
    if strict and scenario.problems:
        raise ConfigurationError("invalid scenario", path=str(path),
                                 problems=list(scenario.problems))
    return scenario


def system_scenario(system: System) -> Scenario:
    """The scenario a system carries in its SSP annotation (empty if none); problems
    name the system file."""
    if not system.scenario_text:
        return Scenario()
    source = f"{system.path} (wa:Scenario annotation)"
    try:
        data = tomllib.loads(system.scenario_text)
    except tomllib.TOMLDecodeError as err:
        return Scenario(sources=(source,), problems=(f"{source}: not TOML: {err}",))
    return parse_scenario(data, source=source)


def parse_scenario(data: Mapping[str, Any], *, source: str = "",
                   allowed_tables: Iterable[str] = ()) -> Scenario:
    """A :class:`Scenario` from a TOML document's tables ``manipulator`` and ``event``.

    Parameters
    ----------
    data : mapping
    source : str
        Named in every problem (a file).
    allowed_tables : iterable of str
        Other top-level tables to ignore (a study file's); any other one is a problem.
    """
    problems: list[str] = []
    prefix = f"{source}: " if source else ""
    for key in sorted(set(data) - {"manipulator", "event", "scenario"} - set(allowed_tables)):
        problems.append(f"{prefix}unknown table {key!r} (a scenario has [[manipulator]] "
                        "and [[event]])")
    specs = _tables(data, "manipulator", _parse_manipulator, prefix, problems)
    _check_settings(specs, problems)
    events = _tables(data, "event", _parse_event, prefix, problems)
    return Scenario(tuple(specs), tuple(events), (source,) if source else (), tuple(problems))


def _tables(data: Mapping[str, Any], key: str, parse, prefix: str, problems: list[str]) -> list:
    """``parse(table, where, problems)`` of each table of the array ``key`` (None: left out)."""
    raw = data.get(key, [])
    if not isinstance(raw, list):
        problems.append(f"{prefix}{key} must be an array of tables ([[{key}]])")
        return []
    out = []
    for i, item in enumerate(raw):
        found = parse(item, f"{prefix}{key}[{i}]", problems)
        if found is not None:
            out.append(found)
    return out


def _seconds_ns(value: Any, where: str, problems: list[str], *, negative: bool = False
                ) -> int | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        problems.append(f"{where}: must be a number of seconds, got {value!r}")
        return None
    if value < 0 and not negative:
        problems.append(f"{where}: negative time {value!r} s")
        return None
    return int(round(value * 1e9))


def _parse_target(text: Any, where: str, problems: list[str]) -> VariableId | Connection | None:
    if not isinstance(text, str):
        problems.append(f"{where}: target must be \"comp.var\" or \"a.y -> b.u\", got {text!r}")
        return None
    try:
        if "->" in text:
            a, _, b = text.partition("->")
            return Connection(VariableId.parse(a.strip()), VariableId.parse(b.strip()))
        return VariableId.parse(text.strip())
    except (ValueError, ConfigurationError):
        problems.append(f"{where}: target {text!r} is not \"comp.var\" or \"a.y -> b.u\"")
        return None


def _parse_manipulator(item: Any, where: str, problems: list[str]) -> ManipulatorSpec | None:
    if not isinstance(item, dict):
        problems.append(f"{where}: must be a table")
        return None
    kind_text = item.get("type")
    try:
        kind = StageKind(kind_text)
    except ValueError:
        problems.append(f"{where}.type: unknown manipulator type {kind_text!r}; choose "
                        f"{', '.join(k.value for k in StageKind)}")
        return None
    target = _parse_target(item.get("target"), f"{where}.target", problems)
    known = SETTINGS[kind]
    for key in sorted(set(item) - _COMMON - set(known)):
        problems.append(f"{where}.{key}: unknown key for a {kind.value} manipulator "
                        f"(settings: {', '.join(known) or 'none'})")
    for key, (required, _default, _doc) in known.items():
        if required and key not in item:
            problems.append(f"{where}: a {kind.value} manipulator needs {key!r}")
    start = stop = None
    if "start" in item:
        start = _seconds_ns(item["start"], f"{where}.start", problems)
    if "stop" in item:
        stop = _seconds_ns(item["stop"], f"{where}.stop", problems)
    if start is not None and stop is not None and stop <= start:
        problems.append(f"{where}: stop {item['stop']!r} s is not after start {item['start']!r} s")
    enabled = item.get("enabled", True)
    if not isinstance(enabled, bool):
        problems.append(f"{where}.enabled: must be true or false")
    if target is None:
        return None
    name = item.get("name", f"{kind.value}:{target}")
    settings = tuple(sorted((k, v) for k, v in item.items() if k in known))
    return ManipulatorSpec(str(name), target, kind, settings, start, stop, enabled is not False,
                           where)


def _field(at: str, name: str) -> str:
    """Where a problem is: ``manipulator[2].delay`` in a file, ``command line: --delay
    controller.F=0.2 (delay)`` for a command-line option (whose text it is)."""
    option = at.startswith("--") or ": --" in at
    return f"{at} ({name})" if option else f"{at}.{name}"


def _number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float))


def _check_settings(specs: Sequence[ManipulatorSpec], problems: list[str]) -> None:
    """The settings' values (types, signs, distributions)."""
    for s in specs:
        at = f"{s.where or s.name}"
        var = f" ({s.target})"
        for key, value in s.settings:
            if key == "distribution":
                if value not in {d.value for d in Distribution}:
                    problems.append(f"{_field(at, 'distribution')}: unknown distribution {value!r}{var}; "
                                    f"choose {' or '.join(d.value for d in Distribution)}")
            elif key == "seed":
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    problems.append(f"{_field(at, 'seed')}: must be a non-negative integer, got {value!r}")
            elif value is not None and not _number(value):
                problems.append(f"{_field(at, key)}: must be a number, got {value!r}{var}")
            elif key in ("delay", "std", "half_width", "duration") and value < 0:
                problems.append(f"{_field(at, key)}: negative {key} {value!r}{var}")
            elif key in ("step", "rate", "period") and not value > 0:
                problems.append(f"{_field(at, key)}: must be positive, got {value!r}{var}")
            elif key == "probability" and not 0 <= value <= 1:
                problems.append(f"{_field(at, 'probability')}: must be in [0, 1], got {value!r}{var}")
        if s.kind is StageKind.SATURATE:
            lo, hi = s.setting("min"), s.setting("max")
            if lo is None and hi is None:
                problems.append(f"{at}: a saturate manipulator needs 'min' or 'max'{var}")
            elif lo is not None and hi is not None and _number(lo) and _number(hi) and lo > hi:
                problems.append(f"{at}: min {lo!r} > max {hi!r}{var}")
        if s.kind is StageKind.DROPOUT and \
                (s.setting("probability") is None) == (s.setting("period") is None):
            problems.append(f"{at}: a dropout manipulator needs exactly one of "
                            f"'probability' or 'period'{var}")


def _parse_event(item: Any, where: str, problems: list[str]) -> Event | None:
    if not isinstance(item, dict):
        problems.append(f"{where}: must be a table")
        return None
    actions = [a for a in EventAction if a.value in item]
    if len(actions) != 1:
        problems.append(f"{where}: needs exactly one of {', '.join(a.value for a in EventAction)}")
        return None
    action = actions[0]
    if ("time" in item) == ("time_ns" in item):
        problems.append(f"{where}: needs exactly one of 'time' [s] or 'time_ns'")
        time_ns = None
    elif "time_ns" in item:
        time_ns = item["time_ns"]
        if isinstance(time_ns, bool) or not isinstance(time_ns, int) or time_ns < 0:
            problems.append(f"{where}.time_ns: must be a non-negative integer, got {time_ns!r}")
            time_ns = None
    else:
        time_ns = _seconds_ns(item["time"], f"{where}.time", problems)
    target = item[action.value]
    if not isinstance(target, str) or not target:
        problems.append(f"{where}.{action.value}: must be a name, got {target!r}")
        return None
    allowed = {"time", "time_ns", action.value}
    value = item.get("value")
    duration_ns = 0
    start_value = None
    settings: tuple = ()
    if action in (EventAction.SET, EventAction.RAMP):
        try:
            VariableId.parse(target)
        except (ValueError, ConfigurationError):
            problems.append(f"{where}.{action.value}: {target!r} is not comp.var")
    if action is EventAction.SET:
        allowed.add("value")
        if "value" not in item:
            problems.append(f"{where}: a set event needs 'value'")
    elif action is EventAction.RAMP:
        allowed |= {"to", "duration", "from"}
        value = item.get("to")
        start_value = item.get("from")
        if not _number(value) or (start_value is not None and not _number(start_value)):
            problems.append(f"{where}: a ramp needs a number 'to' (and optionally 'from')")
        d = _seconds_ns(item.get("duration"), f"{where}.duration", problems)
        if d is not None and d <= 0:
            problems.append(f"{where}.duration: must be positive")
        duration_ns = d or 0
    elif action is EventAction.RETUNE:
        settings = tuple(sorted((k, v) for k, v in item.items() if k not in allowed))
        allowed |= {k for k, _ in settings}
        if not settings:
            problems.append(f"{where}: a retune event needs the settings to change")
    for key in sorted(set(item) - allowed):
        problems.append(f"{where}.{key}: unknown key for a {action.value} event")
    if time_ns is None:
        return None
    return Event(time_ns, action, target, value, duration_ns, start_value, settings, where)


# --------------------------------------------------------------------------------------
# short forms (command line)
# --------------------------------------------------------------------------------------


def _scalar(text: str) -> Any:
    text = text.strip()
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    return text


def parse_short_manipulator(kind: StageKind | str, text: str, *,
                            source: str = "command line") -> Scenario:
    """A one-stage scenario from a short form ``TARGET=ARGS``.

    ``ARGS`` are ``:``-separated: positional values first (delay: ``delay``; noise:
    ``distribution`` then ``std`` or ``half_width``; quantize: ``step``; bias:
    ``offset``; gain: ``factor``; rate-limit: ``rate``; override and stuck: ``value``;
    saturate: ``min`` then ``max``), then ``key=value`` for any setting and
    ``start``/``stop`` [s]. Examples: ``controller.F=0.08`` (``--delay``),
    ``controller.F=gaussian:1.5:seed=3`` (``--noise``).
    """
    kind = StageKind(kind)
    where = f"{source}: --{kind.value} {text}"
    target, sep, args = text.partition("=")
    problems: list[str] = []
    if not sep or not target.strip():
        return Scenario(sources=(source,), problems=(f"{where}: expected TARGET=ARGS",))
    positional = {StageKind.DELAY: ["delay"], StageKind.NOISE: ["distribution", None],
                  StageKind.QUANTIZE: ["step"], StageKind.BIAS: ["offset"],
                  StageKind.GAIN: ["factor"], StageKind.RATE_LIMIT: ["rate"],
                  StageKind.OVERRIDE: ["value"], StageKind.STUCK: ["value"],
                  StageKind.SATURATE: ["min", "max"], StageKind.DROPOUT: []}[kind]
    table: dict[str, Any] = {"target": target.strip(), "type": kind.value}
    n = 0
    for part in args.split(":") if args else []:
        key, eq, value = part.partition("=")
        if eq:
            table[key.strip()] = _scalar(value)
        elif n < len(positional):
            name = positional[n]
            if name is None:  # noise level: std or half_width by distribution
                name = "half_width" if table.get("distribution") == "uniform" else "std"
            table[name] = _scalar(key)
            n += 1
        else:
            problems.append(f"{where}: too many values ({part!r})")
    sc = parse_scenario({"manipulator": [table]})
    specs = tuple(replace(s, where=where) for s in sc.manipulators)
    found = [p.replace("manipulator[0]", where, 1) for p in sc.problems]
    return Scenario(specs, (), (source,), tuple(problems + found))


def parse_short_event(text: str, *, source: str = "command line") -> Scenario:
    """A one-event scenario from ``TIME:comp.var=VALUE`` (``--at 3.0:human.f_m=0``), TIME
    in seconds."""
    where = f"{source}: --at {text}"
    time_text, sep, rest = text.partition(":")
    var, eq, value = rest.partition("=")
    if not sep or not eq or not var.strip():
        return Scenario(sources=(source,), problems=(f"{where}: expected TIME:comp.var=VALUE",))
    problems: list[str] = []
    try:
        seconds = float(time_text)
    except ValueError:
        return Scenario(sources=(source,), problems=(f"{where}: time {time_text!r} is not "
                                                     "a number of seconds",))
    sc = parse_scenario({"event": [{"time": seconds, "set": var.strip(),
                                    "value": _scalar(value)}]})
    events = tuple(replace(e, where=where) for e in sc.events)
    problems += [p.replace("event[0]", where, 1) for p in sc.problems]
    return Scenario((), events, (source,), tuple(problems))


# --------------------------------------------------------------------------------------
# checking against a system
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SignalTarget:
    """A receiving input of a manipulated signal, as :func:`check_scenario` resolved it.

    Attributes
    ----------
    input : VariableId
        The input that receives the manipulated value.
    source : VariableId or None
        The output feeding it (None: an unconnected input).
    sample_ns : int
        The receiver's step [ns] (communication step times its step multiple): the
        interval between the values it receives.
    stages : tuple of ManipulatorSpec
        In composition order.
    """

    input: VariableId
    source: VariableId | None
    sample_ns: int
    stages: tuple[ManipulatorSpec, ...] = field(default=())


def check_scenario(scenario: Scenario, *, variables: Mapping[str, Mapping[str, Any]],
                   connections: Sequence[Connection], step_size_ns: int, start_time_ns: int,
                   stop_time_ns: int, step_multiples: Mapping[str, int] | None = None,
                   path: str | None = None) -> tuple[SignalTarget, ...]:
    """Check a scenario against a system and resolve its manipulators to inputs.

    Parameters
    ----------
    scenario : Scenario
    variables : mapping
        component -> variable name -> an object with ``type``, ``causality`` and
        ``variability`` (the FMUs' model variables).
    connections : sequence of Connection
    step_size_ns, start_time_ns, stop_time_ns : int
        [ns]
    step_multiples : mapping, optional
        component -> communication steps per step of it (default 1).
    path : str, optional
        Named in the error when the scenario has no source.

    Returns
    -------
    tuple of SignalTarget
        One per manipulated input, stages in composition order.

    Raises
    ------
    ConfigurationError
        Listing every problem: those found while reading and those against the
        system (unknown components and variables, times off the step grid or at/after
        the stop time, delays that are not a multiple of the receiver's step, two
        overrides on one input, events on connected inputs, unknown manipulator names).
    """
    problems = list(scenario.problems)
    multiples = dict(step_multiples or {})
    into = {c.end: c for c in connections}
    outof: dict[VariableId, list[Connection]] = {}
    for c in connections:
        outof.setdefault(c.start, []).append(c)

    def variable(vid: VariableId, where: str):
        comp = variables.get(vid.component)
        if comp is None:
            problems.append(f"{where}: unknown component {vid.component!r} ({vid}; "
                            f"components: {', '.join(variables)})")
            return None
        v = comp.get(vid.variable)
        if v is None:
            problems.append(f"{where}: unknown variable {vid}")
        return v

    def on_grid(time_ns: int | None, where: str) -> None:
        if time_ns is None:
            return
        if (time_ns - start_time_ns) % step_size_ns:
            problems.append(f"{where}: time {time_ns * 1e-9:.9g} s is between steps (step "
                            f"{step_size_ns * 1e-9:g} s): give a step boundary")
        if time_ns >= stop_time_ns:
            problems.append(f"{where}: time {time_ns * 1e-9:.9g} s is not before the stop "
                            f"time {stop_time_ns * 1e-9:g} s")
        if time_ns < start_time_ns:
            problems.append(f"{where}: time {time_ns * 1e-9:.9g} s is before the start time")

    targets: dict[VariableId, list] = {}
    for s in scenario.manipulators:
        at = s.where or s.name
        on_grid(s.start_ns, f"{_field(at, 'start')}")
        if s.stop_ns is not None and s.stop_ns < stop_time_ns:
            on_grid(s.stop_ns, f"{_field(at, 'stop')}")
        ends: list[tuple[VariableId, VariableId | None]] = []
        if isinstance(s.target, Connection):
            ok = all(variable(v, f"{_field(at, 'target')}") is not None for v in (s.target.start, s.target.end))
            if ok and into.get(s.target.end) != s.target:
                problems.append(f"{_field(at, 'target')}: no connection {s.target} in the system")
            elif ok:
                v = variables[s.target.end.component][s.target.end.variable]
                if v.type != "Real" or getattr(v, "shape", ()):
                    problems.append(f"{_field(at, 'target')}: {s.target.end} is not a scalar Real; "
                                    "manipulators act on scalar Real signals")
                    continue
                ends.append((s.target.end, s.target.start))
        else:
            v = variable(s.target, f"{_field(at, 'target')}")
            if v is None:
                continue
            if v.causality == "input":
                c = into.get(s.target)
                ends.append((s.target, c.start if c else None))
            elif v.causality == "output":
                if not outof.get(s.target):
                    problems.append(f"{_field(at, 'target')}: output {s.target} feeds no input: nothing "
                                    "would receive the manipulated value")
                ends.extend((c.end, c.start) for c in outof.get(s.target, ()))
            else:
                problems.append(f"{_field(at, 'target')}: {s.target} is a {v.causality}; manipulators act "
                                "on inputs, outputs and connections")
                continue
            if v.type != "Real" or getattr(v, "shape", ()):
                problems.append(f"{_field(at, 'target')}: {s.target} is "
                                f"{'an array' if getattr(v, 'shape', ()) else v.type}; "
                                "manipulators act on scalar Real signals")
                continue
        for end, src in ends:
            sample_ns = step_size_ns * int(multiples.get(end.component, 1))
            delay = s.setting("delay") if s.kind is StageKind.DELAY else None
            if _number(delay) and delay >= 0:
                delay_ns = int(round(delay * 1e9))
                if delay_ns % sample_ns:
                    problems.append(f"{_field(at, 'delay')}: {delay!r} s is not a multiple of the step "
                                    f"{sample_ns * 1e-9:g} s of {end.component} ({end}); "
                                    "delays are exact on the communication grid")
            entry = targets.setdefault(end, [src, sample_ns, []])
            entry[2].append(s)
    for end, (_src, _n, stages) in targets.items():
        overrides = [s for s in stages if s.kind is StageKind.OVERRIDE]
        if len(overrides) > 1:
            problems.append(f"{', '.join(s.where or s.name for s in overrides)}: two overrides "
                            f"on one input {end}")

    names: dict[str, list[ManipulatorSpec]] = {}
    for s in scenario.manipulators:
        names.setdefault(s.name, []).append(s)
    for ev in scenario.events:
        at = ev.where or ev.describe()
        on_grid(ev.time_ns, f"{_field(at, 'time')}")
        if ev.action in (EventAction.SET, EventAction.RAMP):
            try:
                vid = VariableId.parse(ev.target)
            except (ValueError, ConfigurationError):
                continue  # reported while reading
            v = variable(vid, f"{_field(at, ev.action.value)}")
            if v is None:
                continue
            if v.causality not in ("parameter", "input"):
                problems.append(f"{_field(at, ev.action.value)}: {vid} is a {v.causality}; events set "
                                "parameters and unconnected inputs")
            elif v.causality == "input" and vid in into:
                problems.append(f"{_field(at, ev.action.value)}: {vid} is connected from "
                                f"{into[vid].start}: events set unconnected inputs (manipulate "
                                "the connection with an override instead)")
            if (v.causality == "parameter" and getattr(v, "variability", "") in ("fixed", "constant")
                    and (ev.time_ns > start_time_ns or ev.action is EventAction.RAMP)):
                problems.append(f"{_field(at, ev.action.value)}: {vid} is a {v.variability} parameter: "
                                "FMI allows changing it only before initialisation (an event "
                                "at the start time); later, manipulate the signal it drives "
                                "(e.g. an override on an output)")
            if ev.action is EventAction.RAMP and v.type != "Real":
                problems.append(f"{at}: a ramp needs a Real variable, {vid} is {v.type}")
            if (ev.action is EventAction.RAMP
                    and ev.time_ns + ev.duration_ns > stop_time_ns):
                problems.append(f"{_field(at, 'duration')}: the ramp ends after the stop time "
                                f"{stop_time_ns * 1e-9:g} s")
        else:
            found = names.get(ev.target)
            if not found:
                problems.append(f"{_field(at, ev.action.value)}: no manipulator named {ev.target!r} "
                                f"(names: {', '.join(names) or 'none'})")
                continue
            for key, value in ev.settings:
                if not any(key in SETTINGS[s.kind] for s in found):
                    problems.append(f"{_field(at, key)}: manipulator {ev.target!r} has no setting "
                                    f"{key!r}")
            if ev.settings:
                again: list[str] = []
                _check_settings([s.with_settings({k: v for k, v in ev.settings
                                                  if k in SETTINGS[s.kind]}) for s in found],
                                again)
                problems.extend(f"{at}: {p}" for p in again)
    if problems:
        where = ", ".join(scenario.sources) or path
        raise ConfigurationError(f"{len(problems)} problem{'' if len(problems) == 1 else 's'} "
                                 "in the scenario",
                                 path=where, problems=problems)
    return tuple(SignalTarget(end, src, n, tuple(stages))
                 for end, (src, n, stages) in targets.items())
