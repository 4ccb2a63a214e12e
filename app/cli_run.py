"""``walkassist run``: run an SSP system or a named scenario.

    walkassist run (--scenario NAME | SYSTEM.ssp) [--fmu-dir DIR] [--stop-time S]
        [--step S] [--algorithm gauss-seidel|jacobi] [--param comp.var=value ...]
        [--replace comp=PATH.fmu ...] [--out RUN.mcap | --no-log] [--json]
        [--isolate COMP|all ...] [--in-process COMP|all ...] [--step-timeout S|COMP=S]
        [--implementation COMP=me|cs ...] [--solver COMP=cvode[:rtol=R]|euler[:step=S] ...]
        [--loop-solver fixed-point|newton]
        [--realtime [FACTOR]] [--live [[HOST:]PORT]]
        [--events FILE.toml ...] [--delay TARGET=S ...] [--noise TARGET=DIST:LEVEL[:seed=N] ...]
        [--manipulate TYPE:TARGET=ARGS ...] [--at TIME:comp.var=VALUE ...]
        [--checkpoint-every S] [--resume RUN.mcap[@T]]

Every run is logged to MCAP by default (``--out``, default
``runs/<scenario or system>-<timestamp>.mcap``).

A progress bar on a terminal; at the end a summary (goal error, time in each controller
mode, wall time, real-time factor), or with ``--json`` that summary as one JSON object.
Exit status 0 on success, 1 when the run failed, 2 for bad input.

``--realtime`` paces the run to the wall clock (:mod:`walkassist.cosim.live.realtime`);
``--live`` serves the logger's channels and messages to Foxglove WebSocket clients
(:mod:`walkassist.cosim.live.server`), with or without a recording.

``--checkpoint-every S`` stores the whole state of the run every S seconds of simulation
time in the recording; ``--resume RUN.mcap[@T]`` continues a run from its last
checkpoint (or the one at T s), with the recorded command line's system and options
when no system or scenario is given, into ``RUN-resumed.mcap`` by default: the new
recording holds the messages of the first run up to the checkpoint, then the same
messages the first run wrote after it (a killed run: ``walkassist recover`` it first).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

from ..blas import numerics_record, numerics_summary
from ..cosim.algorithm import Algorithm, LoopSolver
from ..cosim.api import Interfaces
from ..cosim.isolation.master import Isolation
from ..cosim.live.realtime import RealTimePacer, check_factor
from ..cosim.live.server import DEFAULT_PORT, LiveServer, overflow_warning, parse_address
from ..cosim.observer.mcap_log import WallClock
from ..cosim.scenario import (Scenario, StageKind, parse_short_event, parse_short_manipulator,
                              read_scenario)
from ..errors import ConfigurationError
from ..recording.reader import parse_checkpoint_ref, recorded_command_line
from .api import run_scenario, run_walkassist
from .visualisation import walk_assist_logger

__all__ = ["add_arguments", "main", "parse_replacements", "format_summary",
           "default_recording_path", "LATCHED_TOPICS", "command_line_events"]

_log = logging.getLogger(__name__)

#: Topics written once (the scene of :mod:`.visualisation`): a live client that connects
#: later gets their last message at once (see ``--live``).
LATCHED_TOPICS = ("/scene",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``walkassist run``."""
    parser.add_argument("system", nargs="?", metavar="SYSTEM",
                        help="an .ssp archive, an SSP folder or an .ssd file")
    parser.add_argument("--scenario", metavar="NAME",
                        help="a named scenario (see `walkassist scenarios`)")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="where scenarios find their FMUs (default $WALKASSIST_FMU_DIR, "
                             "else ./build/fmus, else the user cache, built on first use)")
    parser.add_argument("--stop-time", type=float, metavar="S", help="stop time [s]")
    parser.add_argument("--step", "--step-size", dest="step", type=float, metavar="S",
                        help="communication step [s] (--step-size: fmpy's spelling)")
    parser.add_argument("--algorithm", choices=[a.value for a in Algorithm],
                        help="co-simulation algorithm (default: the system's)")
    parser.add_argument("--param", action="append", default=[], metavar="COMP.VAR=VALUE",
                        help="set a parameter (repeatable)")
    parser.add_argument("--replace", action="append", default=[], metavar="COMP=PATH.fmu",
                        help="swap a component's FMU (repeatable)")
    parser.add_argument("-o", "--out", metavar="RUN.mcap",
                        help="MCAP recording (default runs/<scenario>-<timestamp>.mcap)")
    parser.add_argument("--no-log", action="store_true", help="do not record the run")
    parser.add_argument("--log-digits", type=_log_digits, default=None, metavar="N|exact",
                        help="significant digits of the recorded Reals (default 12; "
                             "'exact': every double as it is)")
    parser.add_argument("--log-zstd-level", type=int, default=None, metavar="LEVEL",
                        help="zstd level of the recording's chunks (default 1)")
    parser.add_argument("--log-wall-clock", choices=("record", "omit"), default=None,
                        help="record the variables that measure the host's wall clock "
                             "(default), or write 0: two runs give identical messages")
    parser.add_argument("--isolate", action="append", default=[], metavar="COMP|all",
                        help="run a component's FMU in a worker process of its own, so "
                             "that its crash fails the run cleanly (repeatable; replaced "
                             "components are isolated by default)")
    parser.add_argument("--in-process", action="append", default=[], metavar="COMP|all",
                        help="run a component in the master's process, also a replaced "
                             "one (repeatable)")
    parser.add_argument("--step-timeout", action="append", default=[], metavar="S|COMP=S",
                        help="fail the run when an FMI call takes more than S s of wall "
                             "time: of every isolated component (all components when "
                             "none is), or of COMP (which it isolates)")
    parser.add_argument("--implementation", action="append", default=[],
                        metavar="COMP=me|cs",
                        help="run COMP's FMU through its Model Exchange interface, the master "
                             "integrating it (me), or its co-simulation interface (cs); "
                             "default: the system's, else co-simulation where the FMU has it "
                             "(repeatable)")
    parser.add_argument("--solver", action="append", default=[], metavar="COMP=SOLVER",
                        help="how the master integrates a Model Exchange component: "
                             "cvode[:rtol=R][:atol=A][:max_step=S] (default cvode:rtol=1e-05) "
                             "or euler[:step=S] (repeatable)")
    parser.add_argument("--loop-solver", choices=[s.value for s in LoopSolver], default=None,
                        help="how algebraic loops are solved in each step: fixed-point "
                             "iteration (default) or Newton's method with a "
                             "finite-difference Jacobian")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    # -- pacing and the live view (issue 16) --
    parser.add_argument("--realtime", type=float, nargs="?", const=1.0, default=None,
                        metavar="FACTOR",
                        help="pace the run to the wall clock: FACTOR simulated seconds per "
                             "second (default 1.0; 0.5 = half speed); the summary gives the "
                             "worst lag")
    parser.add_argument("--live", nargs="?", const=str(DEFAULT_PORT), default=None,
                        metavar="[HOST:]PORT",
                        help="serve the run live to Foxglove/Lichtblick over WebSocket "
                             f"(default 127.0.0.1:{DEFAULT_PORT}; the MCAP is still "
                             "written); best with --realtime")
    # -- checkpoints (issue 23) --
    parser.add_argument("--checkpoint-every", type=float, default=None, metavar="S",
                        help="store the whole state of the run in the recording every S "
                             "seconds of simulation time (for --resume and branched "
                             "studies)")
    parser.add_argument("--resume", metavar="RUN.mcap[@T]",
                        help="continue the run recorded in RUN.mcap from its last "
                             "checkpoint (or the one at T s); without SYSTEM or "
                             "--scenario, with the recorded command line's")
    _add_event_arguments(parser)


#: Options of a recorded command line that a resumed run does not take over (its own
#: recording, and the resume itself), with whether they take a value.
_NOT_RESUMED = {"-o": True, "--out": True, "--resume": True, "--live": False}


def _resumed_arguments(args: argparse.Namespace) -> argparse.Namespace:
    """``--resume`` without a system or scenario: the options of the recorded command
    line, then those given now (which win)."""
    ref = parse_checkpoint_ref(args.resume)
    recorded = recorded_command_line(ref.path)
    if "run" not in recorded:
        raise ConfigurationError("the recording does not say how its run was made (no "
                                 "`walkassist run` command line): give the SYSTEM or "
                                 "--scenario and its options", path=ref.path)
    kept, items = [], recorded[recorded.index("run") + 1:]
    i = 0
    while i < len(items):
        option, eq, _ = items[i].partition("=")
        if option in _NOT_RESUMED:
            takes = _NOT_RESUMED[option] and not eq
            if option == "--live" and i + 1 < len(items) and not items[i + 1].startswith("-"):
                takes = True
            i += 2 if takes else 1
            continue
        kept.append(items[i])
        i += 1
    given = list(getattr(args, "argv", []) or [])
    if "run" in given:
        given = given[given.index("run") + 1:]
    parser = argparse.ArgumentParser(prog="walkassist run")
    add_arguments(parser)
    out = parser.parse_args([*kept, *given])
    out.argv = ["run", *kept, *given]
    return out


class _InOrder(argparse.Action):
    """Appends ``(option, value)`` to ``args.events``: manipulators compose in the order
    written, across the options."""

    def __call__(self, parser, namespace, values, option_string=None):
        namespace.events = [*(namespace.events or []), (self.dest, values)]


def _add_event_arguments(parser: argparse.ArgumentParser) -> None:
    """Manipulators and timed events (docs/scenarios.md), in the order given."""
    group = parser.add_argument_group("manipulators and timed events (docs/scenarios.md)")
    group.set_defaults(events=[])
    group.add_argument("--events", dest="file", action=_InOrder, metavar="FILE.toml",
                       help="a scenario file of manipulators and events (repeatable)")
    group.add_argument("--delay", dest="delay", action=_InOrder, metavar="TARGET=S",
                       help="delay a signal by S seconds, e.g. controller.F=0.08")
    group.add_argument("--noise", dest="noise", action=_InOrder,
                       metavar="TARGET=DIST:LEVEL[:seed=N]",
                       help="add noise, e.g. controller.F=gaussian:1.5:seed=3 (gaussian: "
                            "standard deviation, uniform: half width)")
    group.add_argument("--manipulate", dest="manipulate", action=_InOrder,
                       metavar="TYPE:TARGET=ARGS",
                       help="any manipulator, e.g. quantize:controller.F=0.5, "
                            "override:human.F=0:start=3, saturate:controller.F=-5:20")
    group.add_argument("--at", dest="at", action=_InOrder, metavar="TIME:COMP.VAR=VALUE",
                       help="set a parameter or unconnected input at TIME [s], e.g. "
                            "3.0:human.v_ref=0")


def command_line_events(items: list[tuple[str, str]]) -> Scenario | None:
    """The scenario of the options ``--events``, ``--delay``, ``--noise``,
    ``--manipulate``, ``--at`` (as ``(option, value)`` in the order given); None if none.
    The problems of the short forms are kept for the check against the system."""
    out = Scenario()
    for option, value in items:
        if option == "file":
            out = out + read_scenario(value)
        elif option == "at":
            out = out + parse_short_event(value)
        elif option == "manipulate":
            kind, sep, rest = value.partition(":")
            try:
                out = out + parse_short_manipulator(StageKind(kind), rest)
            except ValueError:
                raise ConfigurationError(
                    f"--manipulate {value!r}: unknown type {kind!r}; choose "
                    f"{', '.join(k.value for k in StageKind)}") from None
        else:
            out = out + parse_short_manipulator(StageKind(option), value)
    return out or None


def _log_digits(text: str):
    """``--log-digits``: an int in 1..17, or ``"exact"`` (the string, kept as such)."""
    if text == "exact":
        return text
    try:
        digits = int(text)
    except ValueError:
        digits = 0
    if not 1 <= digits <= 17:
        raise argparse.ArgumentTypeError(f"{text!r}: give 1..17 or 'exact'")
    return digits


def parse_replacements(items: list[str]) -> dict[str, str]:
    """``["human=other.fmu"]`` -> ``{"human": "other.fmu"}``."""
    out = {}
    for item in items:
        comp, sep, path = item.partition("=")
        if not sep or not comp or not path:
            raise ConfigurationError(f"--replace {item!r}: expected COMPONENT=PATH.fmu")
        out[comp.strip()] = path.strip()
    return out


class _Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, stream) -> None:
        self.stream = stream

    def __call__(self, time_ns: int, stop_ns: int) -> None:
        frac = min(1.0, time_ns / stop_ns) if stop_ns else 1.0
        n = int(frac * 30)
        self.stream.write(f"\r[{'#' * n}{'.' * (30 - n)}] {frac * 100:5.1f}%  "
                          f"t = {time_ns * 1e-9:7.2f} s")
        self.stream.flush()

    def done(self, stop_reason: str | None = None) -> None:
        """End the bar's line (full, with the reason, when the run ended early)."""
        if stop_reason is not None and stop_reason != "stop_time":
            self.stream.write(f"\r[{'#' * 30}] {stop_reason.replace('_', ' '):<24}")
        self.stream.write("\n")
        self.stream.flush()


def format_summary(summary: dict) -> str:
    """The human-readable summary of a run."""
    lines = [f"{summary['scenario'] or summary['system']}: stopped by "
             f"{summary['stop_reason'].replace('_', ' ')} at t = {summary['end_time']:.2f} s "
             f"({summary['n_steps']} steps of {summary['step_size']:g} s, "
             f"{summary['algorithm']})"]
    if summary["goal_error_position"] is not None:
        lines.append(f"goal error: {summary['goal_error_position'] * 100:.2f} cm, "
                     f"{summary['goal_error_heading_deg']:+.2f} deg"
                     + ("" if summary["reached_goal"] is None else
                        ("  (goal reached)" if summary["reached_goal"] else
                         "  (goal NOT reached: > 5 cm or > 2 deg)")))
    if summary["mode_time"]:
        lines.append("time in mode: " + ", ".join(
            f"{k} {v:.2f} s" for k, v in summary["mode_time"].items()))
    if summary.get("loop"):
        loop = summary["loop"]
        lines.append(f"algebraic loop ({loop['solver']}): {loop['iterations']} iterations, "
                     f"{loop['evaluations']} FMU passes over {loop['steps']} steps, largest "
                     f"residual {loop['max_residual']:.2g}"
                     + (f", {loop['unconverged_steps']} steps NOT converged"
                        if loop["unconverged_steps"] else ""))
    rtf = summary["real_time_factor"]
    lines.append(f"wall time {summary['wall_time']:.2f} s, real-time factor "
                 f"{rtf:.1f}" if math.isfinite(rtf) else "real-time factor inf")
    if summary.get("realtime"):
        pace = summary["realtime"]
        lines.append(f"paced x{pace['factor']:g}: {pace['wall_time']:.3f} s wall for "
                     f"{pace['simulated_time']:.3f} s simulated, worst lag "
                     f"{pace['worst_lag'] * 1e3:.1f} ms ({pace['late_steps']} of "
                     f"{pace['steps']} steps late by > 1 ms)")
    if summary.get("live"):
        live = summary["live"]
        lines.append(f"live: {live['address']}, {live['clients']} client(s), "
                     f"{live['messages']} messages published")
        if warning := overflow_warning(live["overflows"]):
            lines.append(f"warning: {warning}")
    if summary.get("recording"):
        lines.append(f"recording: {summary['recording']}")
    for w in summary["warnings"]:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def default_recording_path(name: str) -> Path:
    """``runs/<name>-<UTC timestamp>.mcap`` (``name``: a scenario or a system path)."""
    stem = Path(str(name).rstrip("/")).stem or "run"
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    return Path("runs") / f"{stem}-{stamp}.mcap"


def main(args: argparse.Namespace) -> int:
    """Run; return the exit status."""
    resume = None
    if args.resume is not None:
        resume = parse_checkpoint_ref(args.resume)
        if args.scenario is None and args.system is None:
            args = _resumed_arguments(args)
        if args.out is None and not args.no_log:
            source = Path(resume.path)
            args.out = str(source.with_name(f"{source.stem}-resumed.mcap"))
        if args.out is not None and Path(args.out).resolve() == Path(resume.path).resolve():
            raise ConfigurationError("--out must not be the recording resumed from",
                                     path=args.out)
    if args.checkpoint_every is not None and not (math.isfinite(args.checkpoint_every)
                                                   and args.checkpoint_every > 0):
        raise ConfigurationError(f"--checkpoint-every {args.checkpoint_every:g}: give a "
                                 "period > 0 [s]")
    if (args.scenario is None) == (args.system is None):
        raise ConfigurationError("give either --scenario NAME or a SYSTEM file, not both "
                                 "or neither")
    replacements = parse_replacements(args.replace)
    events = command_line_events(args.events)
    observers = []
    pacer = None
    if args.realtime is not None:
        pacer = RealTimePacer(check_factor(args.realtime))
    live = None
    if args.live is not None:  # bound before the FMUs load: a port in use fails at once
        host, port = parse_address(args.live)
        live = LiveServer(host, port, latched_topics=LATCHED_TOPICS).start()
        print(f"live: {live.url} (Foxglove WebSocket)", file=sys.stderr, flush=True)
    out = None
    if not args.no_log or live is not None:
        if not args.no_log:
            out = args.out or default_recording_path(args.scenario or args.system)
        options = {"sinks": () if live is None else (live,)}
        if args.log_digits is not None:
            options["significant_digits"] = (None if args.log_digits == "exact"
                                             else args.log_digits)
        if args.log_zstd_level is not None:
            options["zstd_level"] = args.log_zstd_level
        if args.log_wall_clock is not None:
            options["wall_clock"] = WallClock(args.log_wall_clock)
        command_line = ["walkassist", *getattr(args, "argv", sys.argv[1:])]
        observers.append(walk_assist_logger(out, command_line=command_line, **options))
    if pacer is not None:  # last: its clock starts when the others are set up
        observers.append(pacer)
    progress = None
    if not args.no_progress and not args.json and sys.stderr.isatty():
        progress = _Progress(sys.stderr)
    common = dict(parameters=args.param, replacements=replacements,
                  stop_time=args.stop_time, step_size=args.step, algorithm=args.algorithm,
                  progress=progress, observers=observers,
                  isolation=Isolation.from_options(isolate=args.isolate,
                                                   in_process=args.in_process,
                                                   step_timeout=args.step_timeout),
                  events=events, checkpoint_every=args.checkpoint_every, resume=resume,
                  interfaces=Interfaces.from_options(implementation=args.implementation,
                                                     solver=args.solver),
                  loop_solver=args.loop_solver)
    _log.debug("run: %s, stop time %s, step %s, algorithm %s, %d parameter(s), "
               "%d manipulator/event option(s)",
               f"scenario {args.scenario}" if args.scenario else f"system {args.system}",
               "the system's" if args.stop_time is None else f"{args.stop_time:g} s",
               "the system's" if args.step is None else f"{args.step:g} s",
               args.algorithm or "the system's", len(args.param), len(args.events))
    _log.debug("recording: %s", "none (--no-log)" if out is None else out)
    _log.debug("numerics: %s", numerics_summary(numerics_record()))
    result = None
    try:
        if args.scenario is not None:
            result = run_scenario(args.scenario, fmu_dir=args.fmu_dir, **common)
        else:
            result = run_walkassist(args.system, **common)
    finally:
        if progress is not None:
            progress.done(None if result is None else result.stop_reason)
        if live is not None:
            live.close()
    summary = result.summary()
    _log.debug("ended at t = %g s: %s", summary.get("end_time", math.nan),
               summary.get("stop_reason"))
    summary["recording"] = None if out is None else str(out)
    if resume is not None:
        summary["resumed_from"] = str(resume)
    if pacer is not None:
        summary["realtime"] = pacer.report.summary()
    if live is not None:
        summary["live"] = live.stats.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        print(format_summary(summary))
    return 0
