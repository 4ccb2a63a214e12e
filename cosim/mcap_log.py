"""The MCAP observer: every signal of a run to an MCAP file, ready for Foxglove.

:class:`McapObserver` is one observer among others (:mod:`.observer`). It writes

- one JSON channel per component, topic ``/<component>``, schema ``walkassist.<component>``
  generated from the component's variables (:func:`component_schema`), one message at
  initialisation and one per communication step with every input, output and local
  variable plus ``"t"`` [s];
- Foxglove's well-known messages: ``/tf`` and ``/walker/pose`` (the walker's pose, with
  the rotation of eq. 2) and ``/walker/user_force`` (the push as an arrow) every
  ``viz_period_ns``, ``/controller/plan`` at the first of these ticks after a re-plan
  (``replan_count`` changed, or the preview when there is no ``replan_count``),
  ``/scene`` (terrain, goal and walker body, written once) and ``/log`` (controller
  mode changes, fallbacks, the master's events);
- metadata records ``walkassist.provenance`` (:func:`provenance`: what made the run,
  the coupling included), ``walkassist.parameters`` and ``walkassist.components`` (each
  component's modelDescription summary and variables; lean: a field whose value the
  record's ``defaults`` or the channel schema gives is left out, see
  :func:`_variable_record`).

Chunks are zstd-compressed and closed at least once per ``chunk_period_ns`` of
simulation time, and the file is flushed then, so that a killed process leaves every
closed chunk readable by a streaming reader (see :mod:`.recover`). A normal or failed run
ends with indexes and summary. ``log_time`` and ``publish_time`` are simulation time
[ns]; the message data depend only on the run's inputs, except the variables that
measure the host's wall clock (:data:`WALL_CLOCK_VARIABLES`; see :class:`WallClock`).
"""

from __future__ import annotations

import fnmatch
import functools
import hashlib
import itertools
import json
import math
import os
import platform
import subprocess
import sys
from enum import Enum
from importlib import metadata as importlib_metadata
from operator import itemgetter
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import orjson

from ..app import foxglove  # FIXME(layout): the walker's topics move out of the master
from ..recording.writer import ChunkedWriter
from .observer import (ComponentInfo, EventLevel, ExecutionView, Observer, VariableInfo,
                       reader)
from .. import __version__ as _WALKASSIST_VERSION
from ..errors import RecordingError

__all__ = [
    "McapObserver",
    "WallClock",
    "WALL_CLOCK_VARIABLES",
    "SIGNIFICANT_DIGITS",
    "VIZ_DIGITS",
    "DIGITS_OVERRIDES",
    "component_schema",
    "logged_variables",
    "provenance",
    "MODE_NAMES",
    "PROFILE",
    "LOGGED_CAUSALITIES",
    "COMPONENT_DEFAULTS",
    "SCHEMA_FIELDS",
]

#: MCAP header profile of walkassist recordings.
PROFILE = ""
#: Causalities whose variables are written in every step message; parameters go to
#: the ``walkassist.parameters`` metadata record instead.
LOGGED_CAUSALITIES = ("input", "output", "local")
#: Variables that measure the host's wall clock, not the simulation: their values differ
#: between two runs of the same input (see :class:`WallClock`).
WALL_CLOCK_VARIABLES = ("controller.solve_time",)
#: Default significant digits of the Real values of the component channels: a relative
#: error <= 5e-12, and a file an eighth smaller than with every double exact (None;
#: ``bench/recording.py``).
SIGNIFICANT_DIGITS = 12
#: Significant digits of the floats of the Foxglove messages (pose, plan, arrows): 1 um
#: over 10 m, far below what a 3D view shows.
VIZ_DIGITS = 7
#: Significant digits by variable (``fnmatch`` pattern on ``"component.variable"``)
#: that override ``significant_digits``: the controller's plan preview points.
DIGITS_OVERRIDES = {"controller.plan_[xyt]*_[0-9]*": 6}
#: Field values of the variables of ``walkassist.components`` that are left out of the
#: record (which carries this mapping as ``"defaults"``): FMI's default causality and
#: variability, the commonest type, and the variability of a parameter.
#: ``"<field>.<causality>"`` is the default of ``<field>`` for that causality, over
#: ``"<field>"``.
COMPONENT_DEFAULTS = {"type": "Real", "causality": "local", "variability": "continuous",
                      "variability.parameter": "fixed"}
#: Fields of a variable of ``walkassist.components`` that are left out when the
#: property of the same name in the component's channel schema (:func:`component_schema`)
#: has the same value, by the schema keyword that carries them (the record carries this
#: mapping as ``"from_schema"``): the logged variables' causality, unit and description.
SCHEMA_FIELDS = {"causality": "x-causality", "unit": "x-unit", "description": "description"}
#: ``controller.mode`` codes (docs/architecture.md).
MODE_NAMES = {0: "passive", 1: "passive, free final heading", 2: "active",
              3: "fallback", 4: "done"}

_JSON_TYPES = {"Real": "number", "Integer": "integer", "Boolean": "boolean",
               "String": "string", "Enumeration": "integer"}
_PACKAGES = ("walkassist", "fmpy", "pythonfmu", "mcap", "zstandard", "numpy", "scipy",
             "control", "jsonschema", "orjson")


def logged_variables(component: ComponentInfo) -> list[int]:
    """Indices (into ``component.variables``) of the variables of the step messages."""
    return [i for i, v in enumerate(component.variables)
            if v.causality in LOGGED_CAUSALITIES and v.name != "t"]


def component_schema(component: ComponentInfo) -> dict:
    """JSON Schema of a component's step message.

    Each property is one logged variable (see :data:`LOGGED_CAUSALITIES`) with its JSON
    ``type``, ``description``, and the non-standard keywords ``x-unit`` (unit symbol,
    ``"1"`` when dimensionless or unknown) and ``x-causality``; ``"t"`` is the
    simulation time [s]. A Real that is not finite is written as ``null`` (JSON has no
    NaN), which its ``"number"`` type rejects: such a message records a failed step.
    """
    props: dict[str, Any] = {"t": {"type": "number", "description": "Simulation time",
                                   "x-unit": "s", "x-causality": "independent"}}
    for i in logged_variables(component):
        v = component.variables[i]
        jtype = _JSON_TYPES.get(v.type, "number")
        props[v.name] = {"type": jtype,
                         "description": v.description or v.name,
                         "x-unit": v.unit or "1", "x-causality": v.causality}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": f"walkassist.{component.name}",
            "description": (f"Variables of component '{component.name}' "
                            f"({component.model_name}, FMI {component.fmi_version}) "
                            "at one communication step"),
            "type": "object", "properties": props, "required": list(props)}


def _sha256(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return ""
    return digest.hexdigest()


def _sha256_tree(path: str | os.PathLike) -> str:
    """SHA-256 of a file, or of a folder's files (names and contents, sorted)."""
    p = Path(path)
    if p.is_file():
        return _sha256(p)
    if not p.is_dir():
        return ""
    digest = hashlib.sha256()
    for f in sorted(q for q in p.rglob("*") if q.is_file()):
        digest.update(str(f.relative_to(p)).encode() + b"\0" + _sha256(f).encode())
    return digest.hexdigest()


#: The answer of ``git describe`` for this process, once known: the code a process runs
#: is the code it imported, so one answer serves all its runs (a sweep's worker makes
#: many), and the fork of a process that holds FMUs is not cheap.
_GIT_COMMIT: str | None = None


def _start_git_describe():
    """Start ``git describe`` of the source tree; None when its answer is known or git
    cannot be started."""
    if _GIT_COMMIT is not None:
        return None
    here = Path(__file__).resolve().parent
    try:
        return subprocess.Popen(["git", "describe", "--always", "--dirty", "--abbrev=40"],
                                cwd=here, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True)
    except (OSError, subprocess.SubprocessError):
        return None


def _git_commit(process=None) -> str:
    """The source tree's ``git describe --dirty``, or ``"unknown"``: known once per
    process; from ``process`` (see :func:`_start_git_describe`) when given, else from a
    new one."""
    global _GIT_COMMIT  # noqa: PLW0603
    if process is None and _GIT_COMMIT is None:
        process = _start_git_describe()
    if process is not None:
        try:
            out, _ = process.communicate(timeout=10)
        except subprocess.SubprocessError:
            process.kill()
            process.communicate()
            out = ""
        if _GIT_COMMIT is None:
            _GIT_COMMIT = (out.strip() if process.returncode == 0 and out.strip()
                           else "unknown")
    return _GIT_COMMIT or "unknown"


#: The process's own part of the provenance (package versions, Python, platform),
#: the same for every run of a process: found once, on first use.
_HOST_RECORD: dict | None = None


def _host_record() -> dict:
    global _HOST_RECORD  # noqa: PLW0603
    if _HOST_RECORD is None:
        record = {}
        for package in _PACKAGES:
            try:
                record[f"version.{package}"] = importlib_metadata.version(package)
            except importlib_metadata.PackageNotFoundError:
                record[f"version.{package}"] = "not installed"
        record["python"] = sys.version.split()[0]
        record["platform"] = platform.platform()
        _HOST_RECORD = record
    return _HOST_RECORD


def provenance(view: ExecutionView, command_line: Sequence[str] | None = None, *,
               git_process=None) -> dict:
    """The ``walkassist.provenance`` record: what made this run.

    Keys: ``system`` and ``system.sha256`` (the system file), ``scenario``,
    ``fmu.<component>`` and ``fmu.<component>.sha256``, ``version.<package>``,
    ``git_commit`` (``git describe --dirty`` of the source tree, or ``"unknown"``),
    ``command_line`` (JSON list), ``python``, ``platform``, ``step_size_ns``,
    ``start_time_ns``, ``stop_time_ns``, and the coupling as the master ran it:
    ``algorithm`` (``"gauss-seidel"`` or ``"jacobi"``), ``coupling_order`` (JSON list of
    the component names in stepping order) and ``connections`` (JSON list of
    ``"a.x -> b.u"``), ``step_multiples`` (JSON object: component -> communication steps
    per step of it) and ``algebraic_loops`` (JSON object: ``loops``, lists of component
    names, and ``iterated``, whether they are iterated to a fixed point), each left out
    when the view lacks the attribute it comes from (``algorithm_kind``,
    ``coupling_order``, ``connections``, ``step_multiples``, ``plan``; see
    :class:`.observer.ExecutionView`). The package versions, Python and platform are
    found once per process; ``git_process`` is a ``git describe`` already started (by
    the observer when it is made, so that it runs while the FMUs load), else one is
    started here.
    """
    record = {"system": str(view.system_path),
              "system.sha256": _sha256_tree(view.system_path) if view.system_path else "",
              "scenario": view.scenario or ""}
    for name, comp in view.components.items():
        record[f"fmu.{name}"] = str(comp.fmu_path)
        record[f"fmu.{name}.sha256"] = _sha256(comp.fmu_path)
    host = _host_record()
    for package in _PACKAGES:
        record[f"version.{package}"] = host[f"version.{package}"]
    record["git_commit"] = _git_commit(git_process)
    record["command_line"] = json.dumps(list(sys.argv if command_line is None
                                             else command_line))
    record["python"] = host["python"]
    record["platform"] = host["platform"]
    record["step_size_ns"] = str(view.step_size_ns)
    record["start_time_ns"] = str(view.start_time_ns)
    record["stop_time_ns"] = "" if view.stop_time_ns is None else str(view.stop_time_ns)
    algorithm = getattr(view, "algorithm_kind", None)
    if algorithm is not None:
        record["algorithm"] = str(getattr(algorithm, "value", algorithm))
    order = getattr(view, "coupling_order", None)
    if order is not None:
        record["coupling_order"] = json.dumps([str(name) for name in order])
    connections = getattr(view, "connections", None)
    if connections is not None:
        record["connections"] = json.dumps([str(c) for c in connections])
    multiples = getattr(view, "step_multiples", None)
    if multiples is not None:
        record["step_multiples"] = json.dumps({str(k): int(v) for k, v in multiples.items()})
    plan = getattr(view, "plan", None)
    if plan is not None:
        record["algebraic_loops"] = json.dumps(
            {"loops": [list(loop) for loop in plan.loops], "iterated": bool(plan.iterate)})
    return record


def _json_value(value: Any) -> str:
    try:
        return json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        return json.dumps(_plain(value))


def _plain(value: Any) -> Any:
    """A JSON-safe copy: numpy scalars to Python, non-finite floats to None."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return str(value)


#: Compact JSON of a message (bytes): floats as their shortest round-trip text, NaN and
#: infinities as ``null`` (JSON has neither), numpy scalars and arrays as numbers, any
#: other object as :func:`_plain` has it.
_dumps = functools.partial(orjson.dumps, default=_plain, option=orjson.OPT_SERIALIZE_NUMPY)


class WallClock(Enum):
    """What to write for variables that measure the host's wall clock
    (:data:`WALL_CLOCK_VARIABLES`, e.g. the controller's ``solve_time``)."""

    #: The measured values: the message data of two runs differ in these variables.
    RECORD = "record"
    #: Zero instead: two runs of the same input give byte-identical message data.
    OMIT = "omit"


def _rounded_value(fmt: str, value: Any) -> Any:
    """``value`` to the digits of ``fmt`` (``"%.Ng"``) when it is a finite float."""
    if type(value) is float and value - value == 0.0:
        return float(fmt % value)
    return value


class _Segment:
    """A run of consecutive variables of a step message of one type and one rounding.

    :meth:`pairs` writes their ``"name":value`` pairs: rounded Reals through one
    ``%``-format of them all, anything else (and a NaN or infinity, as ``null``)
    through the JSON encoder.
    """

    __slots__ = ("names", "read", "fingerprint", "fmt", "template", "raw", "text")

    def __init__(self, names: Sequence[str], read: Callable[[], tuple], type_: str,
                 fmt: str | None, fingerprint: Callable[[], bytes] | None = None) -> None:
        self.names = tuple(names)
        #: the segment's current values, as a tuple (see :func:`.observer.reader`)
        self.read = read
        #: bytes that change with the values, when the view can tell (else None)
        self.fingerprint = fingerprint
        self.fmt = fmt
        self.template = (",".join(f"{_dumps(n).decode()}:{fmt}" for n in names)
                         if fmt is not None and type_ == "Real" else None)
        #: the values (or the fingerprint) of :attr:`text` (see :meth:`_Channel.encode`)
        self.raw: Any = None
        self.text = b""

    def pairs(self, raw: tuple) -> bytes:
        """The ``"name":value`` pairs of ``raw`` (from :attr:`read`), comma-separated."""
        if self.template is not None:
            try:
                total = sum(raw)
                if math.isfinite(total):  # "%g" would write nan, inf
                    return (self.template % raw).encode()
            except TypeError:
                pass
        if self.fmt is not None:
            fmt = self.fmt
            raw = [_rounded_value(fmt, value) for value in raw]
        return _dumps(dict(zip(self.names, raw)))[1:-1]


class _Channel:
    """One component channel: its logged variables as :class:`_Segment` s, runs of
    consecutive variables of one type and one rounding. The first is written anew at
    every step; the others only when one of their values changed (e.g. the controller's
    plan preview, which changes at re-plans only; NaN != NaN: every time)."""

    __slots__ = ("channel_id", "head", "tail")

    def __init__(self, view: ExecutionView, component: ComponentInfo, channel_id: int, *,
                 zeroed: frozenset = frozenset(), digits: int | None = None,
                 overrides: Mapping[str, int] | None = None) -> None:
        self.channel_id = channel_id
        # (name, (type, format, zeroed)) of every logged variable; the format of a Real
        # is the override of the first matching pattern, else digits
        fields = []
        for i in logged_variables(component):
            v = component.variables[i]
            key = f"{component.name}.{v.name}"
            d = digits
            for pattern, n in (overrides or {}).items():
                if fnmatch.fnmatchcase(key, pattern):
                    d = n if d is None else min(d, n)
                    break
            fmt = f"%.{d}g" if d is not None and v.type == "Real" else None
            fields.append((v.name, (v.type, fmt, key in zeroed)))
        fingerprint = getattr(view, "fingerprint", None)
        segments: list[_Segment] = []
        for (type_, fmt, zero), run in itertools.groupby(fields, key=itemgetter(1)):
            names = [name for name, _ in run]
            if zero:
                zeros = (0.0,) * len(names)
                segments.append(_Segment(names, lambda zeros=zeros: zeros, type_, fmt))
            else:
                segments.append(_Segment(names, reader(view, component.name, names), type_,
                                         fmt, fingerprint and fingerprint(component.name,
                                                                          names)))
        self.head = segments[0] if segments else None
        self.tail = segments[1:]

    def encode(self, time_text: bytes) -> bytes:
        """The step message: JSON text of ``{"t": t, name: value, ...}``, where
        ``time_text`` is ``{"t":`` and the time [s] (the same for every channel)."""
        head = self.head
        if head is None:
            return time_text + b"}"
        if not self.tail:
            return b"%b,%b}" % (time_text, head.pairs(head.read()))
        texts = [time_text, head.pairs(head.read())]
        for segment in self.tail:
            if segment.fingerprint is not None:  # no values read unless they changed
                token = segment.fingerprint()
                if token != segment.raw:
                    segment.raw = token
                    segment.text = segment.pairs(segment.read())
            else:
                raw = segment.read()
                if raw != segment.raw:  # NaN != NaN: written anew every time
                    segment.raw = raw
                    segment.text = segment.pairs(raw)
            texts.append(segment.text)
        return b",".join(texts) + b"}"


class McapObserver(Observer):
    """Writes every signal of a run to an MCAP file (see the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` file to write; its folder is created if missing. An existing
        file is replaced.
    command_line : sequence of str, optional
        The command line to record in the provenance; default ``sys.argv``.
    chunk_period_ns : int, default 1_000_000_000
        A chunk is closed and the file flushed whenever this much simulation time [ns]
        has passed since the last one, so a killed run loses at most this much.
    viz_period_ns : int, default 200_000_000
        Period [ns] of the derived visualisation messages (``/tf``, ``/walker/pose``,
        ``/walker/user_force``, and ``/controller/plan`` when the plan changed since
        the last one); they are written at the first step at or after each multiple,
        i.e. every step when the step is longer. Foxglove's 3D panel interpolates
        between transforms, so the walker moves smoothly at 5 Hz; the component
        channels get every step regardless.
    wall_clock : WallClock, default ``WallClock.RECORD``
        Whether variables that measure the host's wall clock
        (:data:`WALL_CLOCK_VARIABLES`) are written as measured or as zero. All other
        message data depend only on the run's inputs.
    significant_digits : int or None, default :data:`SIGNIFICANT_DIGITS` (12)
        Reals are written rounded to this many significant digits (relative error
        <= 0.5 * 10**(1 - digits), 5e-12 at 12); ``None`` writes every Real as the
        shortest text that reads back as the exact double.
    digits_overrides : mapping of str to int, optional
        Fewer digits for some variables, by ``fnmatch`` pattern on
        ``"component.variable"``; default :data:`DIGITS_OVERRIDES` (the controller's plan
        preview, a picture of the plan, with 6). ``{}`` for none: every Real then has
        ``significant_digits``.
    zstd_level : int, default 1
        Compression level of the chunks. On ``paper-flat-16`` (``bench/recording.py
        --zstd-level L``) level 1 gave 1.78 MB per simulated minute at 9 % of the run's
        time in the observer, 3 gave 1.92 MB at 10 %, 9 gave 1.79 MB at 13 %, 15 gave
        1.57 MB at 33 %.
    chunk_size : int, default 4 MiB
        Uncompressed chunk size [bytes] that also closes a chunk.

    Raises
    ------
    RecordingError
        When the file cannot be created.
    """

    def __init__(self, path: str | os.PathLike, *, command_line: Sequence[str] | None = None,
                 chunk_period_ns: int = 1_000_000_000, viz_period_ns: int = 200_000_000,
                 wall_clock: WallClock = WallClock.RECORD,
                 significant_digits: int | None = SIGNIFICANT_DIGITS,
                 digits_overrides: Mapping[str, int] | None = None, zstd_level: int = 1,
                 chunk_size: int = 4 * 1024 * 1024) -> None:
        if chunk_period_ns <= 0 or viz_period_ns <= 0:
            raise RecordingError("chunk_period_ns and viz_period_ns must be > 0",
                                 path=str(path))
        self.path = Path(path)
        self.command_line = None if command_line is None else list(command_line)
        self.chunk_period_ns = int(chunk_period_ns)
        self.viz_period_ns = int(viz_period_ns)
        self.wall_clock = WallClock(wall_clock)
        if significant_digits is not None and not 1 <= int(significant_digits) <= 17:
            raise RecordingError("significant_digits must be in 1..17 or None",
                                 path=str(path))
        if not 1 <= int(zstd_level) <= 22:
            raise RecordingError(f"zstd level {zstd_level} is not in 1..22", path=str(path))
        self.significant_digits = (None if significant_digits is None
                                   else int(significant_digits))
        self.digits_overrides = dict(DIGITS_OVERRIDES if digits_overrides is None
                                     else digits_overrides)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as err:
            raise RecordingError(f"cannot create the recording: {err.strerror}",
                                 path=str(path)) from err
        self._writer = ChunkedWriter(self._file, zstd_level=int(zstd_level),
                                     chunk_size=chunk_size)
        self._writer.start(profile=PROFILE, library=f"walkassist/{_WALKASSIST_VERSION}")
        # /log first, so that events and errors before initialisation have a channel
        self._fox_schema_ids = {"foxglove.Log": self._writer.register_schema(
            "foxglove.Log", "jsonschema", foxglove.SCHEMAS["foxglove.Log"].encode())}
        self._topics: dict[str, int] = {
            "/log": self._writer.register_channel("/log", "json",
                                                  self._fox_schema_ids["foxglove.Log"])}
        self._closed = False
        self._initialized = False
        #: ``git describe`` of the provenance, started now so that it runs while the
        #: execution loads the FMUs; read in simulation_initialized
        self._git = _start_git_describe()
        self._channels: list[_Channel] = []
        self._last_time_ns = 0
        self._next_flush_ns = 0
        self._next_viz_ns = 0
        self._mode = None
        self._mode_raw = None
        self._fallbacks = None
        self._plan = None
        #: readers (see :func:`.observer.reader`) of the derived messages' variables
        self._read_pose = self._read_force = self._read_mode = None
        self._read_plan = self._read_replan = None
        self._slope = None
        #: Messages written so far (all channels).
        self.messages_written = 0
        #: Simulation time [ns] up to which every message is on disk (-1: none yet).
        self.flushed_until_ns = -1

    # -- lifecycle --------------------------------------------------------------

    def simulation_initialized(self, view: ExecutionView, time_ns: int) -> None:
        """Register the channels, write the metadata, the scene and the first messages."""
        if self._closed or self._initialized:
            return
        w = self._writer
        record = provenance(view, self.command_line, git_process=self._git)
        self._git = None
        record["wall_clock"] = self.wall_clock.value
        record["wall_clock_variables"] = json.dumps(list(WALL_CLOCK_VARIABLES))
        w.add_metadata("walkassist.provenance", record)
        w.add_metadata("walkassist.parameters",
                       {str(k): _json_value(v) for k, v in view.parameters.items()})
        w.add_metadata("walkassist.components",
                       {name: json.dumps(_component_record(c), separators=(",", ":"))
                        for name, c in view.components.items()})
        for name, comp in view.components.items():
            schema_id = w.register_schema(
                f"walkassist.{name}", "jsonschema",
                _dumps(component_schema(comp)))
            cid = w.register_channel(f"/{name}", "json", schema_id,
                                     {"component": name, "fmu": str(comp.fmu_path)})
            self._channels.append(_Channel(
                view, comp, cid, zeroed=frozenset(WALL_CLOCK_VARIABLES)
                if self.wall_clock is WallClock.OMIT else frozenset(),
                digits=self.significant_digits, overrides=self.digits_overrides))
        fox_ids = self._fox_schema_ids
        for name, text in foxglove.SCHEMAS.items():
            if name not in fox_ids:
                fox_ids[name] = w.register_schema(name, "jsonschema", text.encode())
        for topic, schema in (("/tf", "foxglove.FrameTransform"),
                              ("/walker/pose", "foxglove.PoseInFrame"),
                              ("/controller/plan", "foxglove.PosesInFrame"),
                              ("/scene", "foxglove.SceneUpdate"),
                              ("/walker/user_force", "foxglove.SceneUpdate")):
            self._topics[topic] = w.register_channel(topic, "json", fox_ids[schema])
        self._find_signals(view)
        self._initialized = True
        self._last_time_ns = int(time_ns)
        self._next_flush_ns = int(time_ns) + self.chunk_period_ns
        self._next_viz_ns = int(time_ns)
        self._write_scene(view, int(time_ns))
        self._write_step(view, int(time_ns))
        self._flush()  # schemas, channels and the first step are on disk at once

    def step_complete(self, view: ExecutionView, step_size_ns: int, time_ns: int) -> None:
        """Write one message per component (and the derived visualisation messages)."""
        if self._closed or not self._initialized:
            return
        self._write_step(view, int(time_ns))
        if time_ns >= self._next_flush_ns:
            self._flush()
            self._next_flush_ns = int(time_ns) + self.chunk_period_ns

    def event_logged(self, time_ns: int, level: int, source: str, message: str) -> None:
        """Write the event to ``/log`` as ``foxglove.Log``."""
        if self._closed:
            return
        self._write_log(int(time_ns), level, source, message)

    def simulation_ended(self, view: ExecutionView, time_ns: int,
                         error: BaseException | None) -> None:
        """Log how the run ended, then close the file with indexes and summary."""
        if self._closed:
            return
        if error is None:
            self._write_log(int(time_ns), EventLevel.INFO, "master", "simulation ended")
        else:
            self._write_log(int(time_ns), EventLevel.ERROR, "master",
                            f"simulation failed: {type(error).__name__}: {error}")
        self.close()

    def close(self) -> None:
        """Finish the file (indexes, summary, footer) and close it. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._git is not None:  # closed before initialisation: reap git
            _git_commit(self._git)
            self._git = None
        try:
            self._writer.finish()
        finally:
            self._file.close()

    # -- writing ----------------------------------------------------------------

    def _flush(self) -> None:
        """Close the chunk in progress and hand everything to the operating system."""
        self._writer.flush()
        self.flushed_until_ns = self._last_time_ns

    def _add(self, channel_id: int, time_ns: int, data: bytes) -> None:
        t = max(time_ns, self._last_time_ns)  # log_time monotonic in the file
        self._last_time_ns = t
        self._writer.add_message(channel_id, t, data, t)
        self.messages_written += 1

    def _write_step(self, view: ExecutionView, time_ns: int) -> None:
        time_text = b'{"t":' + _dumps(time_ns * 1e-9)
        # one log time for the step's messages, monotonic in the file
        log_time = self._last_time_ns = max(time_ns, self._last_time_ns)
        self._writer.add_messages(log_time, [(ch.channel_id, ch.encode(time_text))
                                             for ch in self._channels])
        self.messages_written += len(self._channels)
        if self._read_mode is not None:
            self._check_mode(time_ns)
        if time_ns >= self._next_viz_ns:
            self._next_viz_ns = time_ns + self.viz_period_ns
            self._write_viz(time_ns)
            if self._read_plan is not None:
                self._check_plan(time_ns)

    def _write_log(self, time_ns: int, level: int, source: str, message: str) -> None:
        self._add(self._topics["/log"], time_ns,
                  _dumps(foxglove.log(max(time_ns, 0), level, source, message)))

    def _find_signals(self, view: ExecutionView) -> None:
        """Readers of the variables the derived messages need; missing ones disable them."""
        def find(component, *names):
            comp = view.components.get(component)
            if comp is None or not set(names) <= {v.name for v in comp.variables}:
                return None
            return reader(view, component, names)

        self._read_pose = find("walker", "x", "y", "z", "theta", "alpha")
        self._read_force = find("human", "F") or find("walker", "F")
        # mode and fallback_count (a constant 0 stands in for a missing fallback_count)
        self._read_mode = find("controller", "mode", "fallback_count")
        read_mode = find("controller", "mode")
        if self._read_mode is None and read_mode is not None:
            self._read_mode = lambda: (*read_mode(), 0)
        ctrl = view.components.get("controller")
        if ctrl is not None:
            names = {v.name for v in ctrl.variables}
            n = 0
            while f"plan_x_{n}" in names and f"plan_y_{n}" in names:
                n += 1
            if n:
                cols = [f"plan_{q}_{i}" for q in ("x", "y", "theta") for i in range(n)]
                if all(c in names for c in cols):
                    self._read_plan = find("controller", *cols)
                    self._read_replan = find("controller", "replan_count")
        self._slope = _slope_from_parameters(view.parameters)

    def _write_viz(self, time_ns: int) -> None:
        ts = max(time_ns, 0)
        if self._read_pose is not None:
            x, y, z, theta, alpha = (float(v) for v in self._read_pose())
            if all(map(math.isfinite, (x, y, z, theta, alpha))):
                self._add(self._topics["/tf"], time_ns, _dumps(foxglove.frame_transform(
                    ts, x, y, z, theta, alpha, digits=VIZ_DIGITS)))
                self._add(self._topics["/walker/pose"], time_ns, _dumps(foxglove.pose_in_frame(
                    ts, x, y, z, theta, alpha, digits=VIZ_DIGITS)))
        if self._read_force is not None:
            force = float(self._read_force()[0])
            if math.isfinite(force):
                force = float(f"{force:.{VIZ_DIGITS}g}")
                self._add(self._topics["/walker/user_force"], time_ns, _dumps(
                    foxglove.scene_update([foxglove.force_arrow_entity(ts, force)])))

    def _check_mode(self, time_ns: int) -> None:
        raw = self._read_mode()
        if raw == self._mode_raw:
            return
        self._mode_raw = raw
        mode, fallbacks = (int(v) for v in raw)
        if mode != self._mode:
            if self._mode is not None or mode != 0:
                before = "start" if self._mode is None else MODE_NAMES.get(self._mode,
                                                                           str(self._mode))
                level = EventLevel.WARNING if mode == 3 else EventLevel.INFO
                self._write_log(time_ns, level, "controller",
                                f"mode {before} -> {MODE_NAMES.get(mode, str(mode))}")
            self._mode = mode
        if self._fallbacks is not None and fallbacks > self._fallbacks:
            self._write_log(time_ns, EventLevel.WARNING, "controller",
                            f"fallback: planner failed, fallback_count = {fallbacks}")
        self._fallbacks = fallbacks

    def _check_plan(self, time_ns: int) -> None:
        # a new plan when replan_count moves, else whenever the preview changes
        marker = (self._read_replan or self._read_plan)()
        if marker == self._plan:
            return
        self._plan = marker
        plan = self._read_plan()
        n = len(plan) // 3
        if not all(map(math.isfinite, plan)):
            return
        msg = foxglove.poses_in_frame(max(time_ns, 0), plan[:n], plan[n:2 * n],
                                      plan[2 * n:], slope=self._slope, digits=VIZ_DIGITS)
        self._add(self._topics["/controller/plan"], time_ns, _dumps(msg))

    def _write_scene(self, view: ExecutionView, time_ns: int) -> None:
        p = view.parameters
        ts = max(time_ns, 0)

        def par(name, default):
            value = p.get(name, default)
            try:
                return float(value)
            except (TypeError, ValueError):
                return default

        entities = [foxglove.walker_body_entity(ts, r=par("walker.r", 0.075),
                                                b=par("walker.b", 0.4))]
        xs = [par("walker.x_start", 0.0)]
        ys = [par("walker.y_start", 0.0)]
        if "controller.goal_x" in p or "controller.goal_y" in p:
            gx, gy = par("controller.goal_x", 0.0), par("controller.goal_y", 0.0)
            gz = (0.0 if self._slope is None else float(self._slope.height(gy)))
            entities.append(foxglove.goal_entity(ts, gx, gy, gz,
                                                 par("controller.goal_theta", math.pi / 2)))
            xs.append(gx)
            ys.append(gy)
        margin = 2.0
        entities.append(foxglove.terrain_entity(
            ts, self._slope, x_range=(min(xs) - margin, max(xs) + margin),
            y_range=(min(ys) - margin, max(ys) + margin)))
        self._add(self._topics["/scene"], time_ns,
                  _dumps(foxglove.scene_update(entities)))


def _component_record(comp: ComponentInfo) -> dict:
    """The ``walkassist.components`` entry of ``comp``, lean (MCAP metadata is not
    compressed): ``model_name``, ``fmi_version``, ``guid``, ``generation_tool``,
    ``defaults`` (:data:`COMPONENT_DEFAULTS`), ``from_schema`` (:data:`SCHEMA_FIELDS`)
    and ``variables``, one object per variable in the order of the view (see
    :func:`_variable_record`). The FMU's path is not repeated here: it is
    ``fmu.<component>`` of ``walkassist.provenance`` (and the channel's ``fmu``).
    """
    properties = component_schema(comp)["properties"]
    return {"model_name": comp.model_name, "fmi_version": comp.fmi_version,
            "guid": comp.guid, "generation_tool": comp.generation_tool,
            "defaults": COMPONENT_DEFAULTS, "from_schema": SCHEMA_FIELDS,
            "variables": [_variable_record(v, properties.get(v.name))
                          for v in comp.variables]}


def _variable_record(v: VariableInfo, schema_property: Mapping[str, Any] | None) -> dict:
    """One variable of ``walkassist.components``: its ``name``, and each of ``type``,
    ``causality``, ``variability``, ``unit``, ``description`` and ``start`` that differs
    from the value a reader implies when the field is missing (``null`` for none).

    ``schema_property`` is the channel schema's property of the variable's name (None
    when the schema has none). The implied value of a field of :data:`SCHEMA_FIELDS`
    is then that property's keyword; of any other field, or of any field without a
    property, it is the :data:`COMPONENT_DEFAULTS` entry ``"<field>.<causality>"``,
    else ``"<field>"``, else none. A reader that applies the same rules (e.g.
    ``recording.reader.Run.declared``) gets every field back.
    """
    record: dict[str, Any] = {"name": v.name}
    for key, value in (("type", v.type), ("causality", v.causality),
                       ("variability", v.variability), ("unit", v.unit),
                       ("description", v.description), ("start", _plain(v.start))):
        if schema_property is not None and key in SCHEMA_FIELDS:
            implied = schema_property.get(SCHEMA_FIELDS[key])
        else:
            implied = COMPONENT_DEFAULTS.get(f"{key}.{v.causality}",
                                             COMPONENT_DEFAULTS.get(key))
        if value != implied:
            record[key] = value
    return record


def _slope_from_parameters(parameters: Mapping[str, Any]):
    """The walker's ground profile from its parameters, or None (flat / unknown)."""
    from ..models import slope as slope_models  # noqa: PLC0415

    kind = parameters.get("walker.slope_type", 0)
    try:
        kind = int(kind)
        if kind == 1:
            return slope_models.LogisticSlope(
                h=float(parameters.get("walker.slope_h", 0.2)),
                k=float(parameters.get("walker.slope_k", 2.0)),
                y0=float(parameters.get("walker.slope_y0", 3.0)))
        if kind == 2:
            return slope_models.PiecewiseCubicSlope.from_text(
                str(parameters.get("walker.slope_table", "")))
    except (TypeError, ValueError, ArithmeticError):
        return None
    return None
