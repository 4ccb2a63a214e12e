"""What a recorded run is: provenance, components, duration and how it ended.

    walkassist info RUN.mcap [--json]

Read from the file alone: the ``walkassist.provenance`` and ``walkassist.components``
metadata, the component channels (:func:`~.export.load_all_components`) and the
master's last word on ``/log`` (:func:`~.format.run_ended`, ``simulation ended
(REASON)``, or :func:`~.format.run_failed`, ``simulation failed: ...``, written when the
run ends; files of earlier versions say ``simulation ended`` alone). How the run ended
(:class:`Ending`):

- ``stop_time``: ended at the recorded stop time;
- ``stopped_early``: ended cleanly before it (a stop signal, or an FMU that asked to
  terminate);
- ``failed``: the master logged the failure (the message says which component,
  variable and time);
- ``unfinished``: no end record: the process was killed (or is still running);
  ``walkassist recover`` gives such a file its indexes.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
from dataclasses import asdict, dataclass
from enum import Enum

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message
from mcap.stream_reader import StreamReader

from ..blas import numerics_summary
from .export import load_all_components
from .format import LOG_TOPIC, RUN_ENDED, RUN_FAILED, parse_stop_reason
from .reader import Run

__all__ = ["Ending", "RunInfo", "run_info", "format_info", "add_arguments", "main"]


class Ending(str, Enum):
    """How a recorded run ended."""

    STOP_TIME = "stop_time"
    STOPPED_EARLY = "stopped_early"
    FAILED = "failed"
    UNFINISHED = "unfinished"


@dataclass(frozen=True)
class RunInfo:
    """The facts :func:`run_info` reads.

    Attributes
    ----------
    path : str
    scenario, system : str or None
        From the provenance (None when not recorded).
    provenance : dict of str to str
        The whole ``walkassist.provenance`` record.
    components : dict of str to dict
        Per component channel: ``model_name``, ``fmi_version``, ``n_variables``,
        ``n_samples``.
    start_time, end_time : float
        First and last sample time of the run [s] (NaN without samples).
    stop_time : float or None
        The stop time the run was given [s] (None: none recorded).
    ending : Ending
    stop_reason : str or None
        Why a cleanly ended run stopped, as the master recorded it (``stop_time``,
        ``stop_signal``: the system's stop signal, ``terminated``: a component asked
        to); None for a failed or unfinished run and for files that did not record it.
    end_message : str or None
        The master's last ``/log`` message (``None`` when there is none).
    finished_file : bool
        The file has its footer (closed by the writer, not cut off).
    """

    path: str
    scenario: str | None
    system: str | None
    provenance: dict
    components: dict
    start_time: float
    end_time: float
    stop_time: float | None
    ending: Ending
    stop_reason: str | None
    end_message: str | None
    finished_file: bool


def _last_master_log(path: str) -> tuple[tuple[int, str] | None, bool]:
    """(log time [ns], text) of the last ``simulation ...`` message on ``/log``, and
    whether the file has its footer. A file cut in a record gives what came before."""
    log_channels: set[int] = set()
    last = None
    footer = False
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream, record_size_limit=1 << 30).records:
                if isinstance(record, Channel) and record.topic == LOG_TOPIC:
                    log_channels.add(record.id)
                elif isinstance(record, Message) and record.channel_id in log_channels:
                    try:
                        entry = json.loads(record.data)
                    except ValueError:
                        continue
                    text = entry.get("message") if isinstance(entry, dict) else None
                    if isinstance(text, str) and (text.startswith(RUN_ENDED) or
                                                  text.startswith(RUN_FAILED)):
                        last = (record.log_time, text)
                elif isinstance(record, Footer):
                    footer = True
        except (McapError, ValueError, EOFError, OSError, struct.error):
            pass  # a cut file: the records before the cut (mcap's reader raises
            # struct.error when the cut falls in a record's fixed-size fields)
    return last, footer


def _count(n: int, noun: str) -> str:
    """``1 variable``, ``18 variables``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _float(text: str | None, scale: float = 1.0) -> float | None:
    try:
        return float(text) * scale if text not in (None, "") else None
    except ValueError:
        return None


def run_info(path: str | os.PathLike, *, run: Run | None = None) -> RunInfo:
    """What the recording at ``path`` is (``run``: the file already loaded).

    Raises
    ------
    RecordingError
        Not a walkassist recording (see :func:`~.reader.load_run`).
    """
    path = os.fspath(path)
    run = load_all_components(path) if run is None else run
    prov = dict(run.metadata.get("walkassist.provenance", {}))
    declared = run.metadata.get("walkassist.components", {})
    components = {}
    for name, series in run.components.items():
        try:
            record = json.loads(declared.get(name, "{}"))
        except ValueError:
            record = {}
        record = record if isinstance(record, dict) else {}
        components[name] = {"model_name": record.get("model_name"),
                            "fmi_version": record.get("fmi_version"),
                            "n_variables": len(series.signals),
                            "n_samples": len(series)}
    times = [s.time for s in run.components.values() if len(s)]
    start = min(float(t[0]) for t in times) if times else float("nan")
    end = max(float(t[-1]) for t in times) if times else float("nan")
    stop = _float(prov.get("stop_time_ns"), 1e-9)
    step = _float(prov.get("step_size_ns"), 1e-9) or run.step_size
    last, footer = _last_master_log(path)
    stop_reason = None
    if last is None:
        ending = Ending.UNFINISHED
    elif last[1].startswith(RUN_FAILED):
        ending = Ending.FAILED
    else:
        stop_reason = parse_stop_reason(last[1])
        if stop_reason is None:  # a file from before the master recorded it
            early = stop is not None and end < stop - 0.5 * step
        else:
            early = stop_reason != "stop_time"
        ending = Ending.STOPPED_EARLY if early else Ending.STOP_TIME
    return RunInfo(path=path, scenario=prov.get("scenario") or None,
                   system=prov.get("system") or None, provenance=prov,
                   components=components, start_time=start, end_time=end, stop_time=stop,
                   ending=ending, stop_reason=stop_reason,
                   end_message=None if last is None else last[1], finished_file=footer)


_ENDINGS = {
    Ending.STOP_TIME: "at the stop time",
    Ending.STOPPED_EARLY: "before the stop time (a stop signal or an FMU's request)",
    Ending.FAILED: "FAILED",
    Ending.UNFINISHED: "unfinished: no end record (killed or still running)",
}
#: The text of each recorded stop reason before the stop time.
_EARLY_REASONS = {
    "stop_signal": "before the stop time: the system's stop signal",
    "terminated": "before the stop time: a component asked to terminate",
}


def format_info(info: RunInfo) -> str:
    """The text ``walkassist info`` prints."""
    prov = info.provenance
    lines = [info.path]
    if info.scenario:
        lines.append(f"scenario:   {info.scenario}")
    if info.system:
        lines.append(f"system:     {info.system}")
    made = [f"walkassist {prov['version.walkassist']}" if "version.walkassist" in prov
            else None, f"git {prov['git_commit']}" if prov.get("git_commit") else None,
            prov.get("python") and f"Python {prov['python']}", prov.get("platform")]
    if any(made):
        lines.append("made by:    " + ", ".join(m for m in made if m))
    if prov.get("numerics"):
        lines.append(f"numerics:   {numerics_summary(prov)}")
    try:
        command = " ".join(json.loads(prov["command_line"]))
    except (KeyError, TypeError, ValueError):
        command = None
    if command:
        lines.append(f"command:    {command}")
    step = _float(prov.get("step_size_ns"), 1e-9)
    master = [prov.get("algorithm"), step is not None and f"step {step:g} s",
              info.stop_time is not None and f"stop time {info.stop_time:g} s"]
    if any(master):
        lines.append("master:     " + ", ".join(m for m in master if m))
    lines.append("components:")
    for name, c in info.components.items():
        model = ", ".join(str(x) for x in (c["model_name"], c["fmi_version"] and
                                           f"FMI {c['fmi_version']}") if x)
        lines.append(f"  {name:<12} {model + ', ' if model else ''}"
                     f"{_count(c['n_variables'], 'variable')}, "
                     f"{_count(c['n_samples'], 'sample')}")
    lines.append(f"duration:   {info.end_time - info.start_time:g} s simulated "
                 f"(t = {info.start_time:g} .. {info.end_time:g} s)")
    ended = f"ended:      {_EARLY_REASONS.get(info.stop_reason, _ENDINGS[info.ending])}"
    if info.ending is Ending.FAILED:
        ended += f": {info.end_message[len(RUN_FAILED):]}"
    lines.append(ended)
    if not info.finished_file:
        lines.append("file:       no footer (cut off); `walkassist recover` rewrites it "
                     "with indexes")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``walkassist info``."""
    parser.add_argument("recording", metavar="RUN.mcap", help="a recorded run")
    parser.add_argument("--json", action="store_true", help="print the facts as JSON")


def main(args: argparse.Namespace) -> int:
    """Print what the recording is."""
    info = run_info(args.recording)
    if args.json:
        record = asdict(info)
        record["ending"] = info.ending.value
        print(json.dumps(record))
    else:
        print(format_info(info))
    return 0
