"""The MCAP logger: every signal of a run to an MCAP file, and to any other message sink.

:class:`McapObserver` is one observer among others (:mod:`.observer`). It writes, in
the format of :mod:`walkassist.recording.format`,

- one JSON channel per component, topic ``/<component>``, schema
  ``walkassist.<component>`` generated from the component's variables, one message at
  initialisation and one per communication step with every input, output and local
  variable plus ``"t"`` [s];
- ``/log`` (``foxglove.Log``): the master's events and how the run ended;
- the metadata records ``walkassist.provenance`` (:func:`provenance`: what made the
  run, the coupling included), ``walkassist.parameters`` and ``walkassist.components``;
- the channels and messages of its *extensions* (:class:`LoggerExtension`), which an
  application attaches, e.g. a 3D scene of its robot: the logger itself names no
  component.

It writes through :class:`~walkassist.recording.sink.MessageSink` s: the MCAP file
(:class:`~walkassist.recording.sink.McapSink`) and any other sink given (a live view),
which get the same channels, messages and metadata.

Chunks are zstd-compressed and closed at least once per ``chunk_period_ns`` of
simulation time, and the sinks flushed then, so that a killed process leaves every
closed chunk readable by a streaming reader (see :mod:`walkassist.recording.recover`).
A normal or failed run ends with indexes and summary. ``log_time`` and ``publish_time``
are simulation time [ns]; the message data depend only on the run's inputs, except the
variables that measure the host's wall clock (``wall_clock_variables``, declared by the
application; see :class:`WallClock`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import platform
import subprocess
import sys
from enum import Enum
from importlib import metadata as importlib_metadata
from operator import itemgetter
from pathlib import Path
from typing import Any, Mapping, Sequence

from ... import __version__ as _WALKASSIST_VERSION
from ...blas import numerics_record
from ...errors import RecordingError
from ...recording import format as fmt
from ...recording.reader import recorded_messages
from ...recording.sink import McapSink, MessageSink
from . import ComponentInfo, EventLevel, ExecutionView, Observer, reader

__all__ = [
    "McapObserver",
    "LoggerExtension",
    "Publisher",
    "WallClock",
    "provenance",
]

_PACKAGES = ("walkassist", "fmpy", "pythonfmu", "mcap", "zstandard", "numpy", "scipy",
             "control", "jsonschema", "orjson")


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
    ``command_line`` (JSON list), ``python``, ``platform``, the numerics that ran in the
    master's process (``numerics``, ``numerics.blas``, ... of
    :func:`walkassist.blas.numerics_record`; isolated workers inherit its environment),
    ``step_size_ns``,
    ``start_time_ns``, ``stop_time_ns``, and the coupling as the master ran it:
    ``algorithm`` (``"gauss-seidel"`` or ``"jacobi"``), ``coupling_order`` (JSON list of
    the component names in stepping order) and ``connections`` (JSON list of
    ``"a.x -> b.u"``), ``step_multiples`` (JSON object: component -> communication steps
    per step of it) and ``algebraic_loops`` (JSON object: ``loops``, lists of component
    names, and ``iterated``, whether they are iterated to a fixed point), ``manipulators``
    and ``events`` (JSON lists of the scenario's tables, :meth:`.scenario.Scenario.record`;
    only when the run has a scenario), each left out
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
    record.update(numerics_record())  # at the run: the libraries loaded by then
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
    manipulation = getattr(view, "manipulation", None)
    if manipulation is not None:  # the run's scenario (cosim/scenario.py)
        for key, items in manipulation.items():
            record[key] = json.dumps(items, default=str)
    plan = getattr(view, "plan", None)
    if plan is not None:
        record["algebraic_loops"] = json.dumps(
            {"loops": [list(loop) for loop in plan.loops], "iterated": bool(plan.iterate)})
    return record


class WallClock(Enum):
    """What to write for the variables that measure the host's wall clock (the
    logger's ``wall_clock_variables``, e.g. a controller's solver time)."""

    #: The measured values: the message data of two runs differ in these variables.
    RECORD = "record"
    #: Zero instead: two runs of the same input give byte-identical message data.
    OMIT = "omit"


class Publisher:
    """What an extension writes with (handed to its hooks; see :class:`LoggerExtension`).

    :meth:`publish` writes a message to a channel the extension declared, :meth:`log`
    a line to ``/log``. Times are simulation time [ns]; an earlier time than the last
    message's is written as that time (``log_time`` is monotonic in a recording).
    """

    __slots__ = ("_logger",)

    def __init__(self, logger: "McapObserver") -> None:
        self._logger = logger

    def publish(self, topic: str, time_ns: int, message: Mapping[str, Any] | bytes) -> None:
        """Write ``message`` (a JSON-able mapping, or JSON text) on ``topic``.

        Raises
        ------
        RecordingError
            ``topic`` is not a channel that an extension declared.
        """
        self._logger._publish(topic, time_ns, message)

    def log(self, time_ns: int, level: int, source: str, message: str) -> None:
        """Write ``message`` from ``source`` at ``level`` (:class:`.observer.EventLevel`)
        to ``/log``."""
        self._logger._write_log(int(time_ns), level, source, message)


class LoggerExtension:
    """Channels of an application's own, written by the logger alongside the components'.

    An extension reads the execution's view, never writes it (it is part of an
    observer). The logger calls, in this order:

    1. :meth:`channels` once at initialisation, after the component channels: the
       channels the extension writes (none: it stays silent for this run);
    2. :meth:`initialized` once, before the first step messages (e.g. a static scene);
    3. :meth:`sampled` after the component messages of every time written: the initial
       values at the start time, then every communication step.

    The base class declares nothing and writes nothing; override what you need.
    """

    def channels(self, view: ExecutionView) -> Sequence[fmt.Channel]:
        """The channels to declare for this run (topics unique among all channels)."""
        return ()

    def initialized(self, view: ExecutionView, time_ns: int, out: Publisher) -> None:
        """The run starts at ``time_ns``; ``view`` shows the initial values."""

    def checkpoint_state(self):
        """The extension's own state for a checkpoint of the run (picklable), or None
        (the default: none)."""
        return None

    def restore(self, view: ExecutionView, state) -> None:
        """A resumed run: called instead of :meth:`initialized`, after :meth:`channels`,
        with what :meth:`checkpoint_state` returned (the default: nothing to do)."""

    def sampled(self, view: ExecutionView, time_ns: int, out: Publisher) -> None:
        """The component messages of ``time_ns`` are written; ``view`` shows the values."""


class _Channel:
    """One component channel: its logged variables as :class:`~walkassist.recording.
    format.Segment` s, runs of consecutive variables of one type and one rounding. The
    first is written anew at every step; the others only when one of their values
    changed (e.g. a plan preview that changes at re-plans only; NaN != NaN: every
    time)."""

    __slots__ = ("channel_id", "head", "tail")

    def __init__(self, view: ExecutionView, component: ComponentInfo, channel_id: int, *,
                 zeroed: frozenset = frozenset(), digits: int | None = None,
                 overrides: Mapping[str, int] | None = None) -> None:
        self.channel_id = channel_id
        # (name, (type, format, zeroed)) of every logged variable
        fields = []
        for i in fmt.logged_variables(component):
            v = component.variables[i]
            key = f"{component.name}.{v.name}"
            real = fmt.value_format(v, key, digits, overrides)
            fields.append((v.name, (v.type, real, key in zeroed)))
        fingerprint = getattr(view, "fingerprint", None)
        segments: list[fmt.Segment] = []
        for (type_, real, zero), run in itertools.groupby(fields, key=itemgetter(1)):
            names = [name for name, _ in run]
            if zero:
                zeros = (0.0,) * len(names)
                segments.append(fmt.Segment(names, lambda zeros=zeros: zeros, type_, real))
            else:
                segments.append(fmt.Segment(
                    names, reader(view, component.name, names), type_, real,
                    fingerprint and fingerprint(component.name, names)))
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
    path : str or os.PathLike or None
        The ``.mcap`` file to write; its folder is created if missing. An existing
        file is replaced. None: no file, only ``sinks``.
    command_line : sequence of str, optional
        The command line to record in the provenance; default ``sys.argv``.
    chunk_period_ns : int, default 1_000_000_000
        A chunk is closed and the sinks flushed whenever this much simulation time [ns]
        has passed since the last time, so a killed run loses at most this much.
    wall_clock : WallClock, default ``WallClock.RECORD``
        Whether the ``wall_clock_variables`` are written as measured or as zero. All
        other message data depend only on the run's inputs.
    wall_clock_variables : sequence of str, default ()
        The ``"component.variable"`` s that measure the host's wall clock (e.g. a
        solver's time), as the application declares them; recorded in the provenance.
    significant_digits : int or None, default ``recording.format.SIGNIFICANT_DIGITS`` (12)
        Reals are written rounded to this many significant digits (relative error
        <= 0.5 * 10**(1 - digits), 5e-12 at 12); ``None`` writes every Real as the
        shortest text that reads back as the exact double.
    digits_overrides : mapping of str to int, optional
        Fewer digits for some variables, by ``fnmatch`` pattern on
        ``"component.variable"`` (e.g. a plan preview that is a picture of the plan).
        Default none.
    zstd_level : int, default 1
        Compression level of the chunks. On ``paper-flat-16`` (``bench/recording.py
        --zstd-level L``) level 1 gave 1.78 MB per simulated minute at 9 % of the run's
        time in the observer, 3 gave 1.92 MB at 10 %, 9 gave 1.79 MB at 13 %, 15 gave
        1.57 MB at 33 %.
    chunk_size : int, default 4 MiB
        Uncompressed chunk size [bytes] that also closes a chunk.
    extensions : sequence of LoggerExtension, default ()
        Channels of the application's own (see :class:`LoggerExtension`).
    sinks : sequence of MessageSink, default ()
        More sinks that receive the same channels, messages and metadata as the file;
        closed with it.

    Raises
    ------
    RecordingError
        When the file cannot be created, or an option is out of range.
    """

    def __init__(self, path: str | os.PathLike | None, *,
                 command_line: Sequence[str] | None = None,
                 chunk_period_ns: int = 1_000_000_000,
                 wall_clock: WallClock = WallClock.RECORD,
                 wall_clock_variables: Sequence[str] = (),
                 significant_digits: int | None = fmt.SIGNIFICANT_DIGITS,
                 digits_overrides: Mapping[str, int] | None = None, zstd_level: int = 1,
                 chunk_size: int = 4 * 1024 * 1024,
                 extensions: Sequence[LoggerExtension] = (),
                 sinks: Sequence[MessageSink] = ()) -> None:
        where = str(path) if path is not None else None
        if chunk_period_ns <= 0:
            raise RecordingError("chunk_period_ns must be > 0", path=where)
        if significant_digits is not None and not 1 <= int(significant_digits) <= 17:
            raise RecordingError("significant_digits must be in 1..17 or None", path=where)
        if path is None and not sinks:
            raise RecordingError("nothing to write to: give a path or sinks")
        self.path = None if path is None else Path(path)
        self.command_line = None if command_line is None else list(command_line)
        self.chunk_period_ns = int(chunk_period_ns)
        self.wall_clock = WallClock(wall_clock)
        self.wall_clock_variables = tuple(str(v) for v in wall_clock_variables)
        self.significant_digits = (None if significant_digits is None
                                   else int(significant_digits))
        self.digits_overrides = dict(digits_overrides or {})
        self.extensions = tuple(extensions)
        #: the extensions' sampled, looked up once (one call per step and extension)
        self._sampled = tuple(extension.sampled for extension in self.extensions)
        own = () if path is None else (McapSink(
            path, library=f"walkassist/{_WALKASSIST_VERSION}", zstd_level=zstd_level,
            chunk_size=chunk_size),)
        self._sinks: tuple[MessageSink, ...] = (*own, *sinks)
        #: the sinks' add_messages, looked up once (one call per step and sink)
        self._emitters = tuple(sink.add_messages for sink in self._sinks)
        self._closed = False
        self._initialized = False
        self._topics: dict[str, int] = {}
        #: topic -> channel id of the extensions' channels
        self._extension_topics: dict[str, int] = {}
        self._publisher = Publisher(self)
        # /log first, so that events and errors before initialisation have a channel
        self._log_id = self._add_channel(fmt.log_channel())
        #: ``git describe`` of the provenance, started now so that it runs while the
        #: execution loads the FMUs; read in simulation_initialized
        self._git = _start_git_describe()
        self._channels: list[_Channel] = []
        self._last_time_ns = 0
        self._next_flush_ns = 0
        #: Messages written so far (all channels).
        self.messages_written = 0
        #: (checkpoint, state) of a resumed run, until its messages are copied
        self._resume = None
        #: Simulation time [ns] up to which every message is on disk (-1: none yet).
        self.flushed_until_ns = -1

    # -- lifecycle --------------------------------------------------------------

    def simulation_initialized(self, view: ExecutionView, time_ns: int) -> None:
        """Write the metadata, declare the channels, write the first messages."""
        if self._closed or self._initialized:
            return
        record = provenance(view, self.command_line, git_process=self._git)
        self._git = None
        record["wall_clock"] = self.wall_clock.value
        if self._resume is not None:
            record["resumed_from"] = f"{self._resume[0].source}@{self._resume[0].time_ns * 1e-9:.9g}"
        record["wall_clock_variables"] = json.dumps(list(self.wall_clock_variables))
        for name, data in ((fmt.PROVENANCE, record),
                           (fmt.PARAMETERS, fmt.encode_parameters(view.parameters)),
                           (fmt.COMPONENTS, fmt.encode_components(view.components))):
            for sink in self._sinks:
                sink.add_metadata(name, data)
        zeroed = (frozenset(self.wall_clock_variables)
                  if self.wall_clock is WallClock.OMIT else frozenset())
        for comp in view.components.values():
            channel_id = self._add_channel(fmt.component_channel(comp))
            self._channels.append(_Channel(view, comp, channel_id, zeroed=zeroed,
                                           digits=self.significant_digits,
                                           overrides=self.digits_overrides))
        for extension in self.extensions:
            for channel in extension.channels(view):
                self._extension_topics[channel.topic] = self._add_channel(channel)
        self._initialized = True
        if self._resume is not None:
            self._copy_resumed(view)
            self._flush()
            return
        self._last_time_ns = int(time_ns)
        self._next_flush_ns = int(time_ns) + self.chunk_period_ns
        for extension in self.extensions:
            extension.initialized(view, int(time_ns), self._publisher)
        self._write_step(view, int(time_ns))
        self._flush()  # channels and the first step are on disk at once

    # -- checkpoints ------------------------------------------------------------

    def checkpoint_state(self) -> dict:
        """How far the recording is (messages written, times) and the extensions'
        states, for a checkpoint of the run."""
        return {"messages": self.messages_written, "last_time_ns": self._last_time_ns,
                "next_flush_ns": self._next_flush_ns,
                "extensions": [e.checkpoint_state() for e in self.extensions]}

    def checkpoint_saved(self, view: ExecutionView, checkpoint) -> None:
        """Store the checkpoint in the file (an attachment after the messages so far)."""
        if self._closed or not self._initialized:
            return
        data = fmt.encode_checkpoint(checkpoint)
        for sink in self._sinks:
            add = getattr(sink, "add_attachment", None)
            if add is not None:
                add(fmt.CHECKPOINT, fmt.CHECKPOINT_MEDIA_TYPE, checkpoint.time_ns, data)
        self.flushed_until_ns = self._last_time_ns

    def resumed(self, view: ExecutionView, checkpoint, state) -> None:
        """The run continues from ``checkpoint``: the recording will start with the
        messages its run had written by then, copied from the checkpoint's file."""
        if state is None or checkpoint.source is None:
            raise RecordingError("the checkpoint holds no state of an MCAP recording: "
                                 "it cannot be continued into one",
                                 path=checkpoint.source)
        self._resume = (checkpoint, state)

    def _copy_resumed(self, view: ExecutionView) -> None:
        """Write the messages of the run resumed from (the first ``messages`` of its
        file, on the topics this recording has) and take up its state."""
        checkpoint, state = self._resume
        found = written = 0
        batch: list = []  # the messages of one log time, handed over together
        batch_time = None
        for topic, log_time, data in recorded_messages(checkpoint.source, state["messages"]):
            found += 1
            channel_id = self._topics.get(topic)
            if channel_id is None:  # a topic this run does not have
                continue
            if log_time != batch_time and batch:
                for emit in self._emitters:
                    emit(batch_time, batch)
                batch = []
            batch_time = log_time
            batch.append((channel_id, data))
            written += 1
        if batch:
            for emit in self._emitters:
                emit(batch_time, batch)
        if found < state["messages"]:
            raise RecordingError(f"the recording holds {found} messages before the "
                                 f"checkpoint, not {state['messages']}",
                                 path=checkpoint.source)
        self.messages_written = written
        self._last_time_ns = int(state["last_time_ns"])
        self._next_flush_ns = int(state["next_flush_ns"])
        for extension, ext_state in zip(self.extensions, state["extensions"]):
            extension.restore(view, ext_state)

    def step_complete(self, view: ExecutionView, step_size_ns: int, time_ns: int) -> None:
        """Write one message per component (and the extensions' messages)."""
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
        """Log how the run ended, then close the sinks (the file with indexes and
        summary)."""
        if self._closed:
            return
        if error is None:
            self._write_log(int(time_ns), EventLevel.INFO, "master",
                            fmt.run_ended(getattr(view, "stop_reason", None)))
        else:
            self._write_log(int(time_ns), EventLevel.ERROR, "master", fmt.run_failed(error))
        self.close()

    def close(self) -> None:
        """Close every sink (the file: indexes, summary, footer). Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._git is not None:  # closed before initialisation: reap git
            _git_commit(self._git)
            self._git = None
        errors = []
        for sink in self._sinks:
            try:
                sink.close()
            except Exception as err:  # noqa: BLE001 - close the others, then raise
                errors.append(err)
        if errors:
            raise errors[0]

    # -- writing ----------------------------------------------------------------

    def _add_channel(self, channel: fmt.Channel) -> int:
        if channel.topic in self._topics:
            raise RecordingError(f"two channels on topic {channel.topic}",
                                 path=None if self.path is None else str(self.path))
        channel_id = self._topics[channel.topic] = len(self._topics) + 1
        for sink in self._sinks:
            sink.add_channel(channel_id, channel)
        return channel_id

    def _flush(self) -> None:
        """Close the chunk in progress and hand everything to the operating system."""
        for sink in self._sinks:
            sink.flush()
        self.flushed_until_ns = self._last_time_ns

    def _add(self, channel_id: int, time_ns: int, data: bytes) -> None:
        t = self._last_time_ns = max(time_ns, self._last_time_ns)  # monotonic
        batch = ((channel_id, data),)
        for emit in self._emitters:
            emit(t, batch)
        self.messages_written += 1

    def _publish(self, topic: str, time_ns: int, message: Mapping[str, Any] | bytes) -> None:
        channel_id = self._extension_topics.get(topic)
        if channel_id is None:
            raise RecordingError(f"no channel {topic} declared by an extension",
                                 path=None if self.path is None else str(self.path))
        if self._closed:
            return
        data = message if isinstance(message, bytes) else fmt.dumps(message)
        self._add(channel_id, int(time_ns), data)

    def _write_step(self, view: ExecutionView, time_ns: int) -> None:
        time_text = b'{"t":' + fmt.dumps(time_ns * 1e-9)
        # one log time for the step's messages, monotonic in the file
        log_time = self._last_time_ns = max(time_ns, self._last_time_ns)
        batch = [(ch.channel_id, ch.encode(time_text)) for ch in self._channels]
        for emit in self._emitters:
            emit(log_time, batch)
        self.messages_written += len(batch)
        if self._sampled:
            publisher = self._publisher
            for sampled in self._sampled:
                sampled(view, time_ns, publisher)

    def _write_log(self, time_ns: int, level: int, source: str, message: str) -> None:
        self._add(self._log_id, time_ns,
                  fmt.dumps(fmt.log_message(max(time_ns, 0), level, source, message)))
