"""Load a recorded run (MCAP) into time series by ``component.variable``.

The layout is the one of ``docs/architecture.md``: one JSON channel per component,
topic ``/<component>``, one message per communication step holding every variable by
its FMI name plus ``"t"`` [s]; a JSON Schema per channel whose properties carry the
unit (``x-unit``), the causality (``x-causality``) and a description. Every other
channel (Foxglove topics, ``/log``, channels of other tools) is ignored.

The file is read linearly, record by record, so a file without summary or indexes (a
recovered or truncated one) loads as well as a finished one: a file cut in the middle
of a record yields the messages before the cut, and :attr:`Run.truncated` is set.
"""

from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np
import orjson

from ..errors import RecordingError
from . import format as fmt
from .format import VariableMeta
from .writer import MAGIC

__all__ = [
    "VariableMeta",
    "ComponentSeries",
    "Run",
    "load_run",
    "CheckpointRef",
    "parse_checkpoint_ref",
    "checkpoint_times",
    "load_checkpoint",
    "recorded_messages",
    "recorded_command_line",
]

_MCAP_MAGIC = MAGIC


@dataclass(frozen=True)
class ComponentSeries:
    """The samples of one component's channel.

    Attributes
    ----------
    name : str
        Component (instance) name, e.g. ``"walker"``.
    time : ndarray, shape (n_samples,)
        Simulation time of each message [s] (field ``t``; else ``log_time``).
    signals : Mapping[str, ndarray]
        Every variable by its FMI name, shape (n_samples,). Numbers and booleans as
        float arrays (NaN where a message lacked the field), strings as object arrays.
    meta : Mapping[str, VariableMeta]
        Schema information by variable name (empty entries when the schema lacks it).
    """

    name: str
    time: np.ndarray
    signals: Mapping[str, np.ndarray]
    meta: Mapping[str, VariableMeta] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.time.size)


@dataclass(frozen=True)
class Run:
    """A recorded run: time series per component, metadata, units.

    Index it by ``"component.variable"``: ``run["walker.v"]`` is the heading speed
    [m/s] at ``run.time("walker")``.

    Attributes
    ----------
    path : str
        The file it was read from.
    components : Mapping[str, ComponentSeries]
        The components loaded, by name, in the order asked for (every component
        channel: in the order of the file, i.e. of the system).
    metadata : Mapping[str, Mapping[str, str]]
        MCAP metadata records by name (``walkassist.provenance``, ...).
    truncated : bool
        The file ended inside a record (an unfinished or cut recording).
    ignored_topics : tuple of str
        Topics present in the file and not used.
    schemas : Mapping[str, dict]
        The JSON Schema of each component channel found, parsed, by component: of the
        channels loaded (also without messages) and of any other ``/<name>`` with
        schema ``walkassist.<name>``; empty where the schema is not JSON.
    """

    path: str
    components: Mapping[str, ComponentSeries]
    metadata: Mapping[str, Mapping[str, str]]
    truncated: bool = False
    ignored_topics: tuple[str, ...] = ()
    schemas: Mapping[str, dict] = field(default_factory=dict)

    # -- access ---------------------------------------------------------------
    def _split(self, key: str) -> tuple[str, str]:
        component, _, variable = key.partition(".")
        if not variable:
            raise KeyError(f"{key!r}: expected 'component.variable'")
        return component, variable

    def __getitem__(self, key: str) -> np.ndarray:
        component, variable = self._split(key)
        try:
            return self.components[component].signals[variable]
        except KeyError:
            raise KeyError(f"{key!r} is not in the recording {self.path}") from None

    def __contains__(self, key: object) -> bool:
        if not isinstance(key, str):
            return False
        component, _, variable = key.partition(".")
        series = self.components.get(component)
        return series is not None and variable in series.signals

    def has(self, *keys: str) -> bool:
        """True if every ``"component.variable"`` in ``keys`` was recorded."""
        return all(k in self for k in keys)

    def time(self, component: str | None = None) -> np.ndarray:
        """Sample times of ``component`` [s] (default the first component loaded),
        shape (n_samples,)."""
        if component is None:
            component = next(iter(self.components))
        return self.components[component].time

    def unit(self, key: str) -> str | None:
        """Unit of ``"component.variable"`` from the channel's schema, or None."""
        component, variable = self._split(key)
        series = self.components.get(component)
        if series is None:
            return None
        meta = series.meta.get(variable)
        return None if meta is None else meta.unit

    def first(self, key: str, default: float = math.nan) -> float:
        """The first finite recorded value of a numeric variable (a parameter), else ``default``.

        Looks in the component's channel, then in the ``walkassist.parameters``
        metadata (values applied before initialisation), then at the variable's start
        value in the ``walkassist.components`` metadata (the FMU's default).
        """
        if key in self:
            values = self[key]
            if values.dtype != object:
                finite = values[np.isfinite(values)]
                if finite.size:
                    return float(finite[0])
        value = self.parameter(key)
        if value is None:
            return default
        try:
            value = float(value)
        except (TypeError, ValueError):
            return default
        return value if math.isfinite(value) else default

    def parameter(self, key: str) -> Any:
        """A parameter's value: from the ``walkassist.parameters`` metadata (decoded
        JSON), else the start value in ``walkassist.components``, else None."""
        params = self.metadata.get(fmt.PARAMETERS, {})
        if key in params:
            return fmt.decode_parameter(params[key])
        component, _, variable = key.partition(".")
        for var in self.declared(component):
            if var.get("name") == variable:
                return var.get("start")
        return None

    def declared(self, component: str) -> list[dict]:
        """The component's variables as its FMU declares them, from the
        ``walkassist.components`` metadata; empty when the recording lacks it.

        Each is a dict with ``name`` and, where declared, ``type``, ``causality``,
        ``variability``, ``unit``, ``description`` and ``start`` (fields with no value
        left out), the same for a lean record as for a full one of an older recording:
        a field missing from a lean record takes the value of the channel schema's
        property of the variable's name for the fields of the record's ``from_schema``
        (field -> schema keyword), else the record's ``defaults`` entry
        ``"<field>.<causality>"``, else ``"<field>"``; ``null`` is no value.
        """
        return fmt.decode_component(self.metadata.get(fmt.COMPONENTS, {}).get(component),
                                    self.schemas.get(component))

    def inputs(self, component: str) -> tuple[str, ...]:
        """Names of the component's inputs, from its channel schema or its declaration."""
        series = self.components.get(component)
        names = [n for n, m in (series.meta.items() if series else ()) if m.causality == "input"]
        if not names:
            names = [v["name"] for v in self.declared(component)
                     if v.get("causality") == "input" and "name" in v]
        return tuple(names)

    def at(self, key: str, time: np.ndarray, *, hold: bool = True) -> np.ndarray:
        """``key`` resampled at ``time`` [s].

        Parameters
        ----------
        key : str
            ``"component.variable"`` (numeric).
        time : ndarray, shape (n,)
            Times [s].
        hold : bool, default True
            Zero-order hold (the last sample at or before each time; the first sample
            before the recording starts). False: linear interpolation.
        """
        component, _ = self._split(key)
        t_src = self.time(component)
        values = self[key]
        time = np.asarray(time, dtype=float)
        if t_src.size == 0:
            return np.full(time.shape, math.nan)
        if not hold:
            return np.interp(time, t_src, values)
        # A tolerance of 1 ns: samples of two channels at "the same" time compare equal.
        idx = np.searchsorted(t_src, time + 1e-9, side="right") - 1
        return values[np.clip(idx, 0, t_src.size - 1)]

    @property
    def step_size(self) -> float:
        """The communication step [s]: from the metadata if recorded, else the median
        spacing of the first component's samples (NaN with fewer than two)."""
        for record in (fmt.PROVENANCE, fmt.PARAMETERS):
            md = self.metadata.get(record, {})
            for name in ("step_size", "step_size_s", "step_size_ns"):
                if name in md:
                    try:
                        value = float(json.loads(md[name]))
                    except (TypeError, ValueError):
                        continue
                    return value * 1e-9 if name.endswith("_ns") else value
        t = self.time()
        if t.size < 2:
            return math.nan
        return float(np.median(np.diff(t)))

    @property
    def scenario(self) -> str | None:
        """The scenario name, if the provenance metadata records one."""
        for record in (fmt.PROVENANCE, fmt.PARAMETERS):
            name = self.metadata.get(record, {}).get("scenario")
            if name:
                return name
        return None

    def to_pandas(self, component: str | None = None):
        """One component's signals (default the first component loaded) as a
        ``pandas.DataFrame`` indexed by time [s]."""
        import pandas as pd  # optional dependency

        series = self.components[component or next(iter(self.components))]
        return pd.DataFrame(dict(series.signals), index=pd.Index(series.time, name="t"))


# -- reading ---------------------------------------------------------------------

def _to_array(values: list) -> np.ndarray:
    """A column: floats (None: NaN); integers beyond a double's 53 bits exact (int64,
    uint64 or Python ints); arrays' values as rows of floats, or of exact integers as
    for scalars; else objects."""
    if all(v is None or isinstance(v, (bool, int, float)) for v in values):
        return _numbers(values, values)
    if values and all(isinstance(v, list) for v in values) and len({len(v) for v in values}) == 1:
        flat = [x for v in values for x in v]
        if all(x is None or isinstance(x, (bool, int, float)) for x in flat):
            return _numbers(values, flat)
    return np.array(values, dtype=object)


def _numbers(values: list, flat: list) -> np.ndarray:
    """``values`` (numbers, or equal-length lists of numbers whose elements are
    ``flat``) as floats, NaN for None; as int64/uint64 (else objects) when an integer
    is beyond a double's 53 bits and all are integers."""
    if any(type(x) is int and abs(x) > _EXACT_IN_DOUBLE for x in flat):
        if all(type(x) is int for x in flat):
            for dtype in (np.int64, np.uint64):
                try:
                    return np.array(values, dtype=dtype)
                except OverflowError:
                    pass
        return np.array(values, dtype=object)
    if flat is values:
        return np.array([math.nan if v is None else float(v) for v in values], dtype=float)
    return np.array([[math.nan if x is None else x for x in v] for v in values], dtype=float)


def _loads(data: bytes) -> Any:
    """JSON by orjson (several times faster), else by the standard library, which also
    reads what orjson refuses (integers beyond 64 bits, from other tools)."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return json.loads(data)


#: Integers up to this magnitude are exact as doubles.
_EXACT_IN_DOUBLE = 2**53


def _columns(rows: list[dict], log_times: list[int]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    names: dict[str, None] = {}
    for row in rows:
        for key in row:
            names.setdefault(key, None)
    signals = {name: _to_array([row.get(name) for row in rows]) for name in names}
    if "t" in signals and signals["t"].dtype != object and np.all(np.isfinite(signals["t"])):
        time = signals.pop("t")
    else:
        signals.pop("t", None)
        time = np.asarray(log_times, dtype=float) * 1e-9
    order = np.argsort(time, kind="stable")
    if np.any(order != np.arange(order.size)):
        time = time[order]
        signals = {k: v[order] for k, v in signals.items()}
    return time, signals


def _truncation_errors() -> tuple[type[BaseException], ...]:
    from mcap.exceptions import McapError

    errors: list[type[BaseException]] = [McapError, struct.error, EOFError, ValueError,
                                         KeyError, OSError]
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover - zstandard is a dependency
        pass
    return tuple(errors)


def _check_path(path: str) -> None:
    if not os.path.exists(path):
        raise RecordingError("no such file", path=path)
    if os.path.isdir(path):
        raise RecordingError("is a directory, not an MCAP file", path=path)
    with open(path, "rb") as f:
        head = f.read(len(_MCAP_MAGIC))
    if head != _MCAP_MAGIC:
        raise RecordingError("not an MCAP file (the file does not start with the MCAP magic)",
                             path=path)


def load_run(path: str | os.PathLike, *, components: Iterable[str] | None = None,
             required: Iterable[str] = ()) -> Run:
    """Read a recorded run.

    Parameters
    ----------
    path : str or path-like
        An MCAP file written by walkassist (finished, recovered or truncated).
    components : iterable of str, optional
        The component channels to load (topics ``/<name>``); default every component
        channel (topic ``/<name>`` with schema ``walkassist.<name>``).
    required : iterable of str, default ()
        Components whose channel must have messages (an application's, e.g. the
        walk-assist analysis's walker); with none, at least one component channel
        must have messages.

    Returns
    -------
    Run

    Raises
    ------
    RecordingError
        The file is missing, is not MCAP, cannot be decoded, or lacks a ``required``
        channel (any component channel, when none is required).
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    path = os.fspath(path)
    _check_path(path)
    wanted = ({} if components is None
              else {fmt.component_topic(name): name for name in components})
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    rows: dict[str, list[dict]] = {}
    log_times: dict[str, list[int]] = {}
    parsed: dict[str, dict] = {}
    metadata: dict[str, dict[str, str]] = {}
    topics: dict[str, None] = {}
    truncated = False
    with open(path, "rb") as stream:
        reader = StreamReader(stream, record_size_limit=1 << 30)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    topics.setdefault(record.topic, None)
                    # the schemas of the components not loaded too: their
                    # walkassist.components records refer to them (Run.declared)
                    schema = schemas.get(record.schema_id)
                    name = record.topic[1:]
                    if components is None and schema is not None and \
                            fmt.is_component_channel(record.topic, schema.name):
                        wanted.setdefault(record.topic, name)
                    if name not in parsed and (record.topic in wanted or (
                            schema is not None and fmt.is_component_channel(record.topic, schema.name))):
                        parsed[name] = fmt.parse_schema(schema.data) if schema else {}
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None or channel.topic not in wanted:
                        continue
                    name = wanted[channel.topic]
                    if channel.message_encoding != "json":
                        raise RecordingError(
                            f"channel {channel.topic} has message encoding "
                            f"{channel.message_encoding!r}, expected 'json'", path=path)
                    try:
                        row = _loads(record.data)
                    except (UnicodeDecodeError, ValueError) as err:
                        raise RecordingError(
                            f"message on {channel.topic} is not JSON ({err})", path=path,
                            component=name, time=record.log_time * 1e-9) from err
                    if not isinstance(row, dict):
                        raise RecordingError(f"message on {channel.topic} is not a JSON object",
                                             path=path, component=name,
                                             time=record.log_time * 1e-9)
                    rows.setdefault(name, []).append(row)
                    log_times.setdefault(name, []).append(record.log_time)
        except _truncation_errors() as err:
            # The recording stops inside a record (a killed or cut recording), or its
            # last bytes are garbage: keep the complete records before.
            if not rows and not isinstance(err, (McapError, struct.error)):
                raise RecordingError(f"cannot read the MCAP records ({err})", path=path) from err
            truncated = True
    required = tuple(required)
    missing = [name for name in required if name not in rows]
    if not required and not rows:
        found = ", ".join(sorted(topics)) or "none"
        raise RecordingError(f"not a walkassist recording: no messages on component "
                             f"channels (topics found: {found})", path=path)
    if missing:
        found = ", ".join(sorted(topics)) or "none"
        raise RecordingError(
            f"not a walkassist recording: no messages on "
            f"{', '.join('/' + m for m in missing)} (topics found: {found})", path=path)
    series = {}
    for name in (wanted.values() if components is None else components):
        if name in rows:
            time, signals = _columns(rows[name], log_times[name])
            series[name] = ComponentSeries(name=name, time=time, signals=signals,
                                           meta=fmt.schema_meta(parsed.get(name, {})))
    ignored = tuple(t for t in topics if t not in wanted)
    return Run(path=path, components=series, metadata=metadata, truncated=truncated,
               ignored_topics=ignored, schemas=parsed)


# -- checkpoints -----------------------------------------------------------------------

@dataclass(frozen=True)
class CheckpointRef:
    """``RUN.mcap`` or ``RUN.mcap@T``: a recording and the time [s] of one of its
    checkpoints (``None``: its last)."""

    path: str
    time_s: float | None = None

    def __str__(self) -> str:
        return self.path if self.time_s is None else f"{self.path}@{self.time_s:g}"


def parse_checkpoint_ref(text: str) -> CheckpointRef:
    """``"runs/a.mcap@30"`` -> ``CheckpointRef("runs/a.mcap", 30.0)``; a
    :class:`RecordingError` when the time is not a number."""
    path, at, time_text = str(text).rpartition("@")
    if not at or not path:
        return CheckpointRef(str(text))
    try:
        time_s = float(time_text)
    except ValueError:
        raise RecordingError(f"checkpoint time {time_text!r} is not a number of seconds "
                             "(RUN.mcap@T)", path=path) from None
    if not math.isfinite(time_s) or time_s < 0:
        raise RecordingError(f"checkpoint time {time_text!r} must be >= 0", path=path)
    return CheckpointRef(path, time_s)


def _attachment_indexes(path: str) -> list:
    from mcap.reader import make_reader

    _check_path(path)
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except _truncation_errors():
            summary = None
    if summary is None:
        raise RecordingError("the recording has no summary (the run was killed?): run "
                             "`walkassist recover` on it first", path=path)
    return sorted((a for a in summary.attachment_indexes if a.name == fmt.CHECKPOINT),
                  key=lambda a: a.log_time)


def checkpoint_times(path: str | os.PathLike) -> list[int]:
    """Times [ns] of the checkpoints a finished (or recovered) recording holds."""
    return [a.log_time for a in _attachment_indexes(str(path))]


def load_checkpoint(ref: CheckpointRef | str) -> fmt.Checkpoint:
    """Read one checkpoint of a finished (or recovered) recording: the one at
    ``ref.time_s`` (the nearest within 1 us), else the last.

    Raises
    ------
    RecordingError
        No such file, no summary (a killed run: recover it first), no checkpoint (at
        that time: the message lists the times there are), or a damaged one.
    """
    ref = ref if isinstance(ref, CheckpointRef) else parse_checkpoint_ref(ref)
    indexes = _attachment_indexes(ref.path)
    if not indexes:
        raise RecordingError("the recording holds no checkpoint (run with "
                             "--checkpoint-every S)", path=ref.path)
    if ref.time_s is None:
        chosen = indexes[-1]
    else:
        want = round(ref.time_s * 1e9)
        found = [a for a in indexes if abs(a.log_time - want) <= 1000]
        if not found:
            times = [a.log_time * 1e-9 for a in indexes]
            shown = ", ".join(f"{t:g}" for t in times[:8]) + (" ..." if len(times) > 8 else "")
            raise RecordingError(f"no checkpoint at t = {ref.time_s:g} s; there are "
                                 f"{len(times)} at t = {shown} s", path=ref.path)
        chosen = min(found, key=lambda a: abs(a.log_time - want))
    from mcap.records import Attachment
    from mcap.data_stream import ReadDataStream

    with open(ref.path, "rb") as f:
        f.seek(chosen.offset + 1 + 8)
        try:
            record = Attachment.read(ReadDataStream(f))
            return fmt.decode_checkpoint(record.data, source=ref.path)
        except (ValueError, KeyError, struct.error, EOFError) as err:
            raise RecordingError(f"damaged checkpoint at t = {chosen.log_time * 1e-9:g} s: "
                                 f"{err}", path=ref.path) from err


def recorded_messages(path: str | os.PathLike, count: int):
    """The first ``count`` messages of a recording in file order (the order they were
    written), as ``(topic, log_time [ns], data)``; fewer when the file has fewer (or is
    cut: the messages before the cut).

    A plain record walk (``struct`` and zstd; a resumed run copies many thousands of
    messages: several times faster than the ``mcap`` stream reader)."""
    path = str(path)
    _check_path(path)
    if count <= 0:
        return
    import zstandard

    decompress = zstandard.ZstdDecompressor().decompress
    topics: dict[int, str] = {}
    n = 0
    with open(path, "rb") as f:
        data = f.read()
    for opcode, body in _records(data, len(_MCAP_MAGIC)):
        if opcode == _OP_CHANNEL:
            _channel_topic(body, topics)
        elif opcode == _OP_CHUNK:
            (size,) = _U64.unpack_from(body, 16)
            (clen,) = _U32.unpack_from(body, 28)
            at = 32 + clen
            compression = bytes(body[32:at]).decode()
            (rlen,) = _U64.unpack_from(body, at)
            records = body[at + 8:at + 8 + rlen]
            if compression == "zstd":
                records = decompress(records, max_output_size=size)
            elif compression:
                raise RecordingError(f"chunk compression {compression!r} not supported",
                                     path=path)
            for op, inner in _records(records, 0):
                if op == _OP_CHANNEL:
                    _channel_topic(inner, topics)
                elif op == _OP_MESSAGE:
                    channel_id, _seq, log_time = _MESSAGE_FIELDS.unpack_from(inner)
                    yield topics[channel_id], log_time, bytes(inner[22:])
                    n += 1
                    if n >= count:
                        return
        elif opcode == _OP_MESSAGE:
            channel_id, _seq, log_time = _MESSAGE_FIELDS.unpack_from(body)
            yield topics[channel_id], log_time, bytes(body[22:])
            n += 1
            if n >= count:
                return
        elif opcode == _OP_FOOTER:
            return


_U32, _U64 = struct.Struct("<I"), struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")
_MESSAGE_FIELDS = struct.Struct("<HIQ")  # channel id, sequence, log time (publish time next)
_OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_FOOTER = 0x04, 0x05, 0x06, 0x02


def _records(data, at: int):
    """``(opcode, body)`` of the records of ``data`` from ``at``, up to a cut."""
    view = memoryview(data)
    end = len(data)
    while at + 9 <= end:
        opcode, length = _RECORD.unpack_from(data, at)
        stop = at + 9 + length
        if stop > end:
            return
        yield opcode, view[at + 9:stop]
        at = stop


def _channel_topic(body, topics: dict[int, str]) -> None:
    channel_id = int.from_bytes(body[0:2], "little")  # then the schema id (uint16)
    (n,) = _U32.unpack_from(body, 4)
    topics[channel_id] = bytes(body[8:8 + n]).decode()


def recorded_command_line(path: str | os.PathLike) -> list[str]:
    """The command line a run was made with (its provenance's ``command_line``: the
    program name first); ``[]`` when the recording does not say."""
    from mcap.reader import make_reader

    path = str(path)
    _check_path(path)
    with open(path, "rb") as f:
        try:
            for record in make_reader(f).iter_metadata():
                if record.name == fmt.PROVENANCE and "command_line" in record.metadata:
                    return [str(a) for a in json.loads(record.metadata["command_line"])]
        except _truncation_errors() as err:
            raise RecordingError(f"cannot read the provenance: {err}", path=path) from err
    return []
