"""Mutation check: plant chosen bugs in the core modules, one at a time, and run the
matching test modules against each; a mutant is *killed* when they fail.

    make mutants                           # every mutant (CI runs it: .ci/run)
    .venv/bin/python tests/mutants/run.py -k metrics      # mutants of matching modules
    .venv/bin/python tests/mutants/run.py --list
    .venv/bin/python tests/mutants/run.py -j 1            # one mutant at a time

Each mutant is one operator (a relational or arithmetic operator swapped, a sign
flipped, a statement removed, a constant changed, ...) applied to one chosen line of a
core module: the coupling algorithm, the manipulators and scenarios, the isolation
worker and its master side, the SSP units, the planner's constraints, the walker's
braking law and integrator, the MCAP logger, writer and reader, the export and info
commands, the metrics and the stability checks. The bugs planted by hand in issues 15
and 26 are among them (``planted``). A mutant no test can tell from the original is
marked ``equivalent``, with the reason; it is run anyway, and reported if a test kills
it after all.

The mutated code lives in a copy of the package in a temporary folder, first on
``PYTHONPATH`` (with ``PYTHONSAFEPATH`` so that the working directory does not come
first): the worktree is never modified, and an interrupted run leaves nothing behind.
``--jobs`` mutants are tested side by side, each job in its own copy and with its own
pytest ``--basetemp``. The test modules of a mutant must not build the project's FMUs
(an FMU vendors its model sources when it is built, so a mutant would end up in
``build/fmus``): they use ``build/fmus`` (current after ``make test``) or C FMUs
compiled in the test.

Exit status: 0 when every mutant not marked equivalent was killed, 1 otherwise (or when
a mutant's line is no longer in its module: the table below is stale), 2 when the tests
fail without any mutant.
"""

from __future__ import annotations

import argparse
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: The test modules run against the mutants of each module (repository paths).
TESTS = {
    "cosim/algorithm.py": ("tests/cosim/test_algorithm.py", "tests/cosim/test_execution.py"),
    # (the manipulators' tests but their long noise statistics, 100 000 steps)
    "cosim/manipulator.py": ("tests/cosim/test_execution.py", "tests/cosim/test_manipulator.py",
                             "-k", "not seeded_noise"),
    "cosim/scenario.py": ("tests/cosim/test_scenario.py", "tests/cosim/test_manipulator.py",
                          "-k", "not seeded_noise"),
    "cosim/isolation/worker.py": ("tests/cosim/isolation/test_worker.py",),
    "cosim/isolation/master.py": ("tests/cosim/isolation/test_worker.py",),
    "cosim/ssp/units.py": ("tests/cosim/ssp/test_units.py",),
    "cosim/ssp/reader.py": ("tests/cosim/ssp/test_units.py",),
    "cosim/observer/mcap_log.py": ("tests/cosim/observer/test_mcap_log.py",
                                   "tests/recording/test_recover.py"),
    "recording/writer.py": ("tests/recording/test_writer.py", "tests/recording/test_recover.py"),
    "recording/reader.py": ("tests/recording/test_reader.py",),
    "models/controller/planner.py": ("tests/models/controller/test_planner.py",),
    "models/walker/dynamics.py": ("tests/models/walker/test_dynamics.py",),
    "analysis/metrics.py": ("tests/analysis/test_metrics.py",),
    "analysis/stability.py": ("tests/analysis/test_stability.py",),
    "app/cli_run.py": ("tests/app/test_cli_run.py",),
    "recording/export.py": ("tests/recording/test_export.py",),
    "recording/info.py": ("tests/recording/test_info.py", "tests/cosim/fmi/test_fmi2.py"),
}


@dataclass(frozen=True)
class Mutant:
    """One planted bug: ``old`` (exactly once in ``path``) replaced by ``new``."""

    path: str
    operator: str
    old: str
    new: str
    planted: bool = False
    equivalent: str = ""
    #: the tests to run (pytest arguments) when not all of ``TESTS[path]`` are needed
    tests: tuple[str, ...] = ()


def _m(path, operator, old, new, **kw) -> Mutant:
    return Mutant(path, operator, old, new, **kw)


ALG, MAN, LOG, WRI, REA = ("cosim/algorithm.py", "cosim/manipulator.py",
                           "cosim/observer/mcap_log.py", "recording/writer.py",
                           "recording/reader.py")
PLA, DYN, MET, STA, CLI = ("models/controller/planner.py", "models/walker/dynamics.py",
                           "analysis/metrics.py", "analysis/stability.py", "app/cli_run.py")
EXP, INF = "recording/export.py", "recording/info.py"
SCE, WOR, MAS = "cosim/scenario.py", "cosim/isolation/worker.py", "cosim/isolation/master.py"
UNI, SSR = "cosim/ssp/units.py", "cosim/ssp/reader.py"
#: the manipulators' tests (C FMUs) but the long noise statistics
_EDGES = ("tests/cosim/test_manipulator.py", "-k", "not seeded_noise")
_CELLS = ("tests/recording/test_export.py", "-k", "cell")

MUTANTS = (
    # -- the coupling algorithm -------------------------------------------------------
    _m(ALG, "Gauss-Seidel reads the outputs only after every slave stepped", """\
                terminate |= port.slave.do_step(t, (h_ns * m) * 1e-9)
                for read in port.reads:
                    read()
                port.value_time = (time_ns + h_ns * m) * 1e-9
""", """\
                terminate |= port.slave.do_step(t, (h_ns * m) * 1e-9)
                port.value_time = (time_ns + h_ns * m) * 1e-9
            for port in self._order:
                if not k % port.multiple:
                    for read in port.reads:
                        read()
""", planted=True),
    _m(ALG, "Jacobi hands each slave the outputs of those stepped before it", """\
            for port in active:
                if not port.concurrent:
                    terminate |= port.slave.do_step(t, (h_ns * port.multiple) * 1e-9)
""", """\
            for port in active:
                if not port.concurrent:
                    terminate |= port.slave.do_step(t, (h_ns * port.multiple) * 1e-9)
                    for read in port.reads:
                        read()
                    for other in active:
                        transfer(other, t)
"""),
    _m(ALG, "a step multiple's slave steps one base step", """\
                terminate |= port.slave.do_step(t, (h_ns * m) * 1e-9)""", """\
                terminate |= port.slave.do_step(t, h_ns * 1e-9)"""),
    _m(ALG, "the order's ties go to the last ready component",
       "pick = ready[0] if ready else remaining[0]", "pick = ready[-1] if ready else remaining[0]"),
    _m(ALG, "iteration stops after the first pass", """\
                if previous is not None:
                    change = _relative(current, previous)
                    if change <= self.tolerance:
                        break""", """\
                if previous is None or _relative(current, previous) <= self.tolerance:
                    break"""),
    _m(ALG, "a non-finite input is passed on unchecked",
       "                if total - total != 0.0:", "                if False:"),
    # -- manipulators -----------------------------------------------------------------
    _m(MAN, "an event is applied one step late (<= to <)",
       "self._events[self._next][0] <= time_ns", "self._events[self._next][0] < time_ns"),
    _m(MAN, "events kept in the scenario's order, not in time order",
       "self._events = sorted(events, key=lambda e: e[0])", "self._events = list(events)"),
    # (issue 26: the manipulators at the edges of their settings)
    _m(MAN, "a bound of exactly 0 treated as unset (min)",
       "self.lo = -math.inf if lo is None else float(lo)",
       "self.lo = -math.inf if not lo else float(lo)", planted=True, tests=_EDGES),
    _m(MAN, "a bound of exactly 0 treated as unset (max)",
       "self.hi = math.inf if hi is None else float(hi)",
       "self.hi = math.inf if not hi else float(hi)", tests=_EDGES),
    _m(MAN, "a periodic dropout counted from t = 0, not from its start",
       "self.origin_ns = spec.start_ns or 0", "self.origin_ns = 0", planted=True,
       tests=_EDGES),
    _m(MAN, "a ramp's from ignored", """\
            start = ev.start_value
            if start is None:""", """\
            start = None
            if start is None:""", planted=True, tests=_EDGES),
    _m(MAN, "a stuck value of 0 treated as unset", """\
        self.value = None if value is None else float(value)
        if not hasattr(self, "at"):""", """\
        self.value = None if not value else float(value)
        if not hasattr(self, "at"):""", tests=_EDGES),
    _m(MAN, "a dropout's value of 0 treated as unset", """\
            if self.value is not None:
                y = self.value""", """\
            if self.value:
                y = self.value""", tests=_EDGES),
    _m(MAN, "quantisation rounds half to even (round), not up",
       "return self.step * math.floor(x / self.step + 0.5)",
       "return self.step * round(x / self.step)", tests=_EDGES),
    _m(MAN, "a delay keeps no history while it is not active", """\
        buf[self.idx] = x
        if not self.active:
            return x""", """\
        if not self.active:
            return x
        buf[self.idx] = x""", tests=_EDGES),
    _m(MAN, "stages advance only while active (noise draws and delays stand still)", """\
            for s in self._stateful:
                s.advance(now)""", """\
            for s in self._stateful:
                if s.active:
                    s.advance(now)""", tests=_EDGES),
    _m(MAN, "a retune of the noise draws afresh",
       'if old is None or old.setting("seed") != spec.setting("seed") or \\',
       "if True or \\", tests=_EDGES),
    _m(MAN, "a retune changes nothing",
       "        self.configure(self.spec.with_settings(settings))", "        pass",
       tests=_EDGES),
    _m(MAN, "a rate limit started late jumps to the value (no history while inactive)",
       """\
            y = prev + d if x > prev + d else prev - d if x < prev - d else x
        self.last = y""", """\
            y = prev + d if x > prev + d else prev - d if x < prev - d else x
        if self.active:
            self.last = y""", tests=_EDGES),
    _m(MAN, "enabled = false ignored", "self.enabled = spec.enabled", "self.enabled = True",
       tests=_EDGES),
    _m(MAN, "a stage acts in the step at its stop time (< to <=)",
       "and (spec.stop_ns is None or time_ns < spec.stop_ns))",
       "and (spec.stop_ns is None or time_ns <= spec.stop_ns))", tests=_EDGES),
    _m(MAN, "a set event at the start time waits for the first step",
       "while (self._next < len(self._events) and self._events[self._next].time_ns <= time_ns",
       "while (self._next < len(self._events) and self._events[self._next].time_ns < time_ns",
       tests=_EDGES),
    # -- scenarios (issue 26) ------------------------------------------------------------
    _m(SCE, "a ramp's optional from ignored when read", 'start_value = item.get("from")',
       "start_value = None", tests=_EDGES),
    _m(SCE, "an event's time_ns read as seconds", """\
    elif "time_ns" in item:
        time_ns = item["time_ns"]""", """\
    elif "time_ns" in item:
        time_ns = int(item["time_ns"] * 1e9)""", tests=_EDGES),
    _m(SCE, "a manipulator's enabled = false ignored when read",
       'enabled = item.get("enabled", True)', "enabled = True", tests=_EDGES),
    _m(SCE, "the default name is the type alone",
       'name = item.get("name", f"{kind.value}:{target}")',
       'name = item.get("name", f"{kind.value}")', tests=_EDGES),
    _m(SCE, "a delay of 0 rejected as negative",
       'elif key in ("delay", "std", "half_width", "duration") and value < 0:',
       'elif key in ("delay", "std", "half_width", "duration") and value <= 0:'),
    _m(SCE, "equal saturation bounds rejected (> to >=)",
       "lo is not None and hi is not None and _number(lo) and _number(hi) and lo > hi:",
       "lo is not None and hi is not None and _number(lo) and _number(hi) and lo >= hi:"),
    _m(SCE, "a step, rate or period of 0 accepted",
       'elif key in ("step", "rate", "period") and not value > 0:',
       'elif key in ("step", "rate", "period") and not value >= 0:'),
    # (issue 26: a unit conversion on a manipulated connection)
    _m(ALG, "a manipulated connection loses its unit conversion",
       "port.modified.append((dst, i, src, j, lambda x: modify(x * factor + offset)))",
       "port.modified.append((dst, i, src, j, lambda x: modify(x)))",
       tests=("tests/cosim/ssp/test_units.py",)),
    _m(ALG, "a unit conversion without its offset", "dst[i] = src[j] * factor + offset",
       "dst[i] = src[j] * factor", tests=("tests/cosim/ssp/test_units.py",)),
    # -- the isolation worker and the master's side of its replies (issue 26) ------------
    _m(WOR, "a terminate request in a quiet step is lost",
       "if error is None and not results and not messages and not terminate:",
       "if error is None and not results and not messages:", planted=True),
    _m(WOR, "the FMU's log messages are not sent", "messages = server.drain_messages()",
       "messages = []"),
    _m(WOR, "the time a terminating FMU computed to is not sent", """\
                                 "terminate_time_s": getattr(server.slave, "terminate_time_s",
                                                             None)},""", """\
                                 "terminate_time_s": None},"""),
    _m(WOR, "doStep's terminate request is not noted", "server.terminate = True",
       "server.terminate = False"),
    _m(WOR, "an FMI error crosses as a plain simulation error", """\
            except WalkassistError as err:
                error = err""", """\
            except WalkassistError as err:
                error = SimulationError(str(err))"""),
    _m(WOR, "an error is replied as OK",
       "kind = REPLY_OK if error is None else REPLY_ERROR", "kind = REPLY_OK"),
    _m(MAS, "the worker's terminate flag is ignored", """\
        if reply[1]:
            self._terminate_asked = True""", """\
        if False:
            self._terminate_asked = True"""),
    _m(MAS, "the worker's log messages are dropped", """\
        if body["messages"]:
            self.messages.extend(body["messages"])""", """\
        if False:
            self.messages.extend(body["messages"])"""),
    _m(MAS, "the terminate time is dropped", """\
        if body.get("terminate_time_s") is not None:""", """\
        if False:"""),
    _m(MAS, "the worker's error is not raised", """\
        if kind == REPLY_ERROR:
            raise body["error"]""", """\
        if False:
            raise body["error"]"""),
    # -- SSP units and .ssm mappings (issue 26) -------------------------------------------
    _m(UNI, "the offset not divided by the target's factor",
       "factor, offset = ka[0] / kb[0], (ka[1] - kb[1]) / kb[0]",
       "factor, offset = ka[0] / kb[0], (ka[1] - kb[1])"),
    _m(UNI, "the factor inverted", "factor, offset = ka[0] / kb[0], (ka[1] - kb[1]) / kb[0]",
       "factor, offset = kb[0] / ka[0], (ka[1] - kb[1]) / kb[0]"),
    _m(UNI, "the radian exponent ignored (Hz fed to rad/s)",
       "if not (isinstance(ka, tuple) and isinstance(kb, tuple)) or ka[2:] != kb[2:]:",
       "if not (isinstance(ka, tuple) and isinstance(kb, tuple)) or ka[2:-1] != kb[2:-1]:"),
    _m(UNI, "a defined unit's offset ignored", 'float(bu.get("offset", 0))', "0.0"),
    _m(UNI, "equal unknown units are a mismatch",
       "if a is None or b is None or a == b:", "if a is None or b is None:"),
    _m(SSR, "a LinearTransformation without its offset",
       "return self.factor * float(value) + self.offset",
       "return self.factor * float(value)"),
    _m(SSR, "a mapping table ignored", "return self.table.get(value, value)", "return value"),
    _m(SSR, "a Boolean mapping's targets read as integers",
       'table[key] = parse_value("Boolean" if kind == "Boolean" else "Integer",',
       'table[key] = parse_value("Integer",'),
    # -- the MCAP logger, writer and reader --------------------------------------------
    _m(LOG, "chunk closing >= to >", """\
        if time_ns >= self._next_flush_ns:
            self._flush()""", """\
        if time_ns > self._next_flush_ns:
            self._flush()""", planted=True),
    _m(LOG, "the chunk period counts from the previous deadline plus a step", """\
            self._next_flush_ns = int(time_ns) + self.chunk_period_ns

    def event_logged""", """\
            self._next_flush_ns = int(time_ns) + self.chunk_period_ns + step_size_ns

    def event_logged"""),
    _m(LOG, "no flush after initialisation", """\
        self._flush()  # channels and the first step are on disk at once""", """\
        pass"""),
    _m(LOG, "a late event's log time goes back in time",
       "t = self._last_time_ns = max(time_ns, self._last_time_ns)  # monotonic",
       "t = self._last_time_ns = time_ns  # monotonic"),
    _m(LOG, "the run's end is not logged", """\
        if error is None:
            self._write_log(int(time_ns), EventLevel.INFO, "master",
                            fmt.run_ended(getattr(view, "stop_reason", None)))""", """\
        if error is None:
            pass"""),
    _m(LOG, "flushed_until_ns not advanced", """\
            sink.flush()
        self.flushed_until_ns = self._last_time_ns""", """\
            sink.flush()"""),
    _m(WRI, "ChunkedWriter.flush leaves the stream's buffer", """\
        self._close_chunk()
        self._stream.flush()

    # -- chunks""", """\
        self._close_chunk()

    # -- chunks""", planted=True),
    _m(WRI, "the chunk's CRC is off by one bit", "uncompressed_crc=zlib.crc32(raw),",
       "uncompressed_crc=zlib.crc32(raw) ^ 1,"),
    _m(WRI, "a chunk's end time keeps its first message's (> to <)",
       "if log_time > self._chunk_end:", "if log_time < self._chunk_end:"),
    _m(WRI, "the message index offsets all point at the first index", """\
            position += len(parts[-1])""", """\
            pass"""),
    _m(WRI, "a chunk is closed only at flush (size limit ignored)",
       "if len(buf) > self._chunk_size:", "if False:"),
    _m(REA, "a held value is looked up without the 1 ns tolerance",
       'idx = np.searchsorted(t_src, time + 1e-9, side="right") - 1',
       'idx = np.searchsorted(t_src, time, side="left") - 1'),
    _m(REA, "step_size_ns read as seconds", 'return value * 1e-9 if name.endswith("_ns") else value',
       "return value"),
    _m(REA, "messages kept in file order", "if np.any(order != np.arange(order.size)):",
       "if False:"),
    _m(REA, "a cut recording is not marked truncated", """\
            truncated = True
    required""", """\
            truncated = False
    required"""),
    _m(REA, "a null value read as 0", "math.nan if v is None else float(v)",
       "0.0 if v is None else float(v)"),
    # -- the planner's constraints -------------------------------------------------------
    _m(PLA, "passivity on the right wheel only", """\
            if self.mode != PlanMode.ACTIVE:
                parts.append(-tau * wh / (self.tau_max * self.w_ref))""", """\
            if self.mode != PlanMode.ACTIVE and tau is tr.tau_r:
                parts.append(-tau * wh / (self.tau_max * self.w_ref))""", planted=True),
    _m(PLA, "torque limit sqrt(2) tau_max", "parts.append(_cmin(1.0, K2 * wh * wh)",
       "parts.append(_cmin(2.0, K2 * wh * wh)"),
    _m(PLA, "gain limit dropped", "parts.append(_cmin(1.0, K2 * wh * wh)",
       "parts.append(_cmin(1.0, 1e6 * wh * wh)"),
    _m(PLA, "speed floor sign (- to +)", "parts.append((tr.v - self.v_lo) / self.v_ref)",
       "parts.append((tr.v + self.v_lo) / self.v_ref)"),
    _m(PLA, "wheel speed floor dropped", "parts.append((wh - self.w_lo) / self.w_ref)",
       "parts.append((wh + self.w_lo) / self.w_ref)"),
    _m(PLA, "heading bound dropped",
       "parts.append(tr.theta_cos * self.cg + tr.theta_sin * self.sg - self.heading_lo)",
       "parts.append(tr.theta_cos * self.cg + tr.theta_sin * self.sg + 2.0)"),
    _m(PLA, "verification accepts a violated plan (>= 0 to >= -0.1)",
       "if not check >= 0.0:", "if not check >= -0.1:"),
    _m(PLA, "refinement loosens instead of tightening (- to +)",
       "self._grid, self._margin = 2 * self._grid, self._margin - 1.5 * check",
       "self._grid, self._margin = 2 * self._grid, self._margin + 1.5 * check"),
    # -- the walker: braking law, integrator ------------------------------------------------
    _m(DYN, "braking law sign flipped (integrator)", """\
        tr = -K_r * w_r
""", """\
        tr = K_r * w_r
""", planted=True),
    _m(DYN, "braking law sign flipped (derivatives)", """\
    tau_r = _clip(-K_r * w_r, p.tau_max)
    tau_l = _clip(-K_l * w_l, p.tau_max)
    if p.model""", """\
    tau_r = _clip(K_r * w_r, p.tau_max)
    tau_l = _clip(K_l * w_l, p.tau_max)
    if p.model"""),
    _m(DYN, "brake_torque sign flipped", "return _clip(-K * wheel_speed, tau_max)",
       "return _clip(K * wheel_speed, tau_max)"),
    _m(DYN, "the integrator's torque not saturated", """\
        tr = tau_max if tr > tau_max else (-tau_max if tr < -tau_max else tr)""", """\
        tr = tr"""),
    _m(DYN, "left wheel speed (- to +)", "w_l = (v - b * omega) * inv_r",
       "w_l = (v + b * omega) * inv_r"),
    _m(DYN, "RK4 weights of v (2 to 1)", "v += h6 * (a[3] + 2.0 * (b[3] + c[3]) + d[3])",
       "v += h6 * (a[3] + 1.0 * (b[3] + c[3]) + d[3])"),
    _m(DYN, "the slope force's sign (- to +)",
       "v_dot = (tr + tl) * inv_mr + a_F - g * sin_t * dz * cos_a",
       "v_dot = (tr + tl) * inv_mr + a_F + g * sin_t * dz * cos_a"),
    # -- metrics ----------------------------------------------------------------------
    _m(MET, "passive_time_fraction ignores mode 1",
       "passive = before & ((mode == 0) | (mode == 1))", "passive = before & (mode == 0)",
       planted=True),
    _m(MET, "time_at_torque_limit never true",
       "at_limit |= tau[:-1] >= tau_max * (1.0 - 1e-6)",
       "at_limit |= np.zeros(dt.shape, dtype=bool)", planted=True),
    _m(MET, "torque at the limit taken at the interval's right end",
       "at_limit |= tau[:-1] >= tau_max * (1.0 - 1e-6)",
       "at_limit |= tau[1:] >= tau_max * (1.0 - 1e-6)"),
    _m(MET, "statistics before the goal include the goal's interval (< to <=)",
       "before = t[:-1] < t_goal if", "before = t[:-1] <= t_goal if"),
    _m(MET, "the mode of an interval taken at its right end",
       'mode = run.at("controller.mode", t[:-1])', 'mode = run.at("controller.mode", t[1:])'),
    _m(MET, "energy from the last sample only", "return np.diff(run[key])",
       "return np.diff(run[key], prepend=0.0)"),
    _m(MET, "the goal reached in fallback (4 to 3)",
       'done |= np.round(run["controller.mode"]) == 4',
       'done |= np.round(run["controller.mode"]) == 3'),
    _m(MET, "a re-plan counted where the count stays (> to >=)",
       "replans = np.flatnonzero(increase > 0)", "replans = np.flatnonzero(increase >= 0)"),
    # -- the stability checks ---------------------------------------------------------
    _m(STA, "Gauss-Seidel map: a stepped component's output not updated", """\
                u[i] = ui
                y[i] = output(i, x, u)""", """\
                u[i] = ui"""),
    _m(STA, "zero-order hold input matrix without the step",
       "big[:n, n:] = comp.B * step", "big[:n, n:] = comp.B"),
    _m(STA, "the monolithic coupling's sign (+= to -=)",
       "A[xs[i]:xs[i + 1], xs[j]:xs[j + 1]] += np.outer(ci.B[:, k], cj.C[o])",
       "A[xs[i]:xs[i + 1], xs[j]:xs[j + 1]] -= np.outer(ci.B[:, k], cj.C[o])",
       equivalent="flipping the sign of every coupling term of two components is the "
                  "similarity transform diag(I, -I): the same eigenvalues; the coupled "
                  "part of a run has at most two components (the walker and a "
                  "closed-loop user; the controller is a held source)"),
    _m(STA, "the recorded stepping order ignored", """\
    order = _run_order(run) if algo is Algorithm.GAUSS_SEIDEL else None""", """\
    order = None"""),
    # -- the run command ----------------------------------------------------------------
    _m(CLI, "--replace ignored", "common = dict(parameters=args.param, replacements=replacements,",
       "common = dict(parameters=args.param, replacements={},"),
    _m(CLI, "--param ignored", "common = dict(parameters=args.param, replacements=replacements,",
       "common = dict(parameters=[], replacements=replacements,"),
    # -- export (issue 26): the cell tests run C FMUs only ---------------------------------
    _m(EXP, "a missing cell written as nan, not empty",
       'writer.writerow([_cell(c.values[i], c.kind) if c.present[i] else ""',
       'writer.writerow([_cell(c.values[i], c.kind) if c.present[i] else "nan"',
       planted=True, tests=_CELLS),
    _m(EXP, "a recorded non-finite Real written empty, as if missing",
       "return repr(value)  # nan, inf, -inf: float() reads them back",
       'return ""  # nan, inf, -inf: float() reads them back',
       tests=_CELLS),
    _m(EXP, "64-bit integers go through a double (2**53 + 1 written 2**53)", """\
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):""", """\
    if False:""",
       tests=_CELLS),
    _m(EXP, "Integers written as Reals (-7.0)",
       'if kind in ("integer", "boolean") and value.is_integer():', "if False:",
       tests=_CELLS),
    _m(EXP, "the rows are the first component's times, not the union",
       "time = np.unique(np.concatenate(times)) if times else np.zeros(0)",
       "time = np.asarray(times[-1]) if times else np.zeros(0)",
       tests=_CELLS),
    _m(EXP, "Parquet: a missing Real is NaN, not null",
       "array = pa.array(c.values, type=pa.float64(), mask=mask)",
       "array = pa.array(c.values, type=pa.float64())",
       tests=_CELLS),
    _m(EXP, "Parquet: a UInt64 column written as int64 (2**64 - 1 as -1)",
       "array = pa.array(c.values, type=pa.from_numpy_dtype(c.values.dtype), mask=mask)",
       "array = pa.array(c.values.astype(np.int64), mask=mask)",
       tests=_CELLS),
    # -- info (issue 26) ----------------------------------------------------------------
    _m(INF, "an earlier version's file that ran to its stop time reads as stopped early",
       "early = stop is not None and end < stop - 0.5 * step",
       "early = stop is not None and end < stop + 0.5 * step"),
    _m(INF, "a component's terminate request reads as the stop time",
       'early = stop_reason != "stop_time"', 'early = stop_reason == "stop_signal"'),
    _m(INF, "a failed run reads as ended", "elif last[1].startswith(RUN_FAILED):",
       "elif False:"),
    _m(INF, "a cut file reads as finished", """\
    footer = False
    with open(path, "rb") as stream:""", """\
    footer = True
    with open(path, "rb") as stream:"""),
    _m(INF, "the recorded stop time read in microseconds",
       'stop = _float(prov.get("stop_time_ns"), 1e-9)',
       'stop = _float(prov.get("stop_time_ns"), 1e-6)'),
    _m(INF, "samples counted as variables", '"n_samples": len(series)}',
       '"n_samples": len(series.signals)}'),
)


def _package_dirs() -> list[tuple[str, Path]]:
    """(import name, folder) of every package of pyproject.toml, parents first."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    dirs = config["tool"]["setuptools"]["package-dir"]
    return sorted(((name, ROOT / folder) for name, folder in dirs.items()),
                  key=lambda item: item[0].count("."))


def _shadow(dest: Path) -> dict[str, Path]:
    """Copy the package into ``dest`` as installed (import layout); return the map from
    each mutated module's repository path to its copy."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    packages = _package_dirs()
    for name, folder in packages:
        shutil.copytree(folder, dest / name.replace(".", "/"), ignore=ignore,
                        dirs_exist_ok=True)
    copies = {}
    for path in TESTS:
        source = (ROOT / path).resolve()
        name, folder = max(((n, f) for n, f in packages if source.is_relative_to(f)),
                           key=lambda item: len(item[1].parts))
        copies[path] = dest / name.replace(".", "/") / source.relative_to(folder)
    return copies


def _env(shadow: Path) -> dict[str, str]:
    env = dict(os.environ, PYTHONSAFEPATH="1", PYTHONDONTWRITEBYTECODE="1",
               OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(shadow), env.get("PYTHONPATH")) if p)
    return env


#: The test runs in progress (killed when the check is interrupted).
_RUNNING: set[subprocess.Popen] = set()
_STOPPING: list[bool] = []


def _pytest(tests, env, timeout, basetemp: Path) -> tuple[str, float]:
    """Run ``tests`` (temporary files under ``basetemp``); return ("pass" | "fail" |
    "timeout" | "error <code>", seconds)."""
    start = time.perf_counter()
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "--no-header", "-p", "no:cacheprovider",
           "-o", "addopts=", f"--basetemp={basetemp}", *tests]
    with subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True) as proc:
        _RUNNING.add(proc)
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            return "timeout", time.perf_counter() - start
        finally:
            _RUNNING.discard(proc)
    status = {0: "pass", 1: "fail"}.get(proc.returncode, f"error {proc.returncode}")
    if status.startswith("error") and not _STOPPING:
        sys.stderr.write(out[-2000:] + err[-2000:])
    return status, time.perf_counter() - start


def _interrupted(signum, frame):
    raise KeyboardInterrupt


class _Copy:
    """One copy of the package (a job's own: jobs run side by side)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.copies = _shadow(root / "pkg")
        self.env = _env(root / "pkg")
        self.basetemp = root / "tmp"

    def run(self, tests, timeout) -> tuple[str, float]:
        return _pytest(tests, self.env, timeout, self.basetemp)

    def run_mutant(self, m: Mutant, timeout) -> tuple[str, float]:
        target = self.copies[m.path]
        original = target.read_text()
        target.write_text(original.replace(m.old, m.new))
        try:
            return self.run(m.tests or TESTS[m.path], timeout)
        finally:
            target.write_text(original)


def _verdict(m: Mutant, status: str) -> str:
    killed = status != "pass"
    if killed and m.equivalent:
        return "killed (marked equivalent)"
    return "killed" if killed else "equivalent" if m.equivalent else "SURVIVED"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-k", default="", help="only the mutants of modules whose path "
                        "contains this, or whose operator does")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--timeout", type=float, default=600.0,
                        help="seconds per test run; a mutant that hangs counts as killed")
    parser.add_argument("-j", "--jobs", type=int, default=min(4, os.cpu_count() or 1),
                        help="mutants tested side by side, each in its own copy of the "
                        "package (default: the cores, at most 4)")
    args = parser.parse_args(argv)
    if sys.version_info < (3, 11):
        parser.error("needs Python 3.11 or later (PYTHONSAFEPATH)")
    mutants = [m for m in MUTANTS if args.k in m.path or args.k in m.operator]
    stale = [m for m in mutants if (ROOT / m.path).read_text().count(m.old) != 1]
    for m in stale:
        print(f"STALE {m.path}: {m.operator}: its line is not (once) in the module")
    if args.list or stale:
        for m in mutants:
            print(f"{m.path:32s} {'planted ' if m.planted else ''}{m.operator}")
        return 1 if stale else 0
    signal.signal(signal.SIGTERM, _interrupted)  # CI cancelling: as Ctrl-C
    try:
        return _check(mutants, args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _check(mutants: list[Mutant], args) -> int:
    """Run the baselines and the mutants; print the table; the exit status."""
    started = time.perf_counter()
    results = {}
    jobs = max(1, args.jobs)
    with tempfile.TemporaryDirectory(prefix="walkassist-mutants-") as tmp:
        copies: queue.Queue[_Copy] = queue.Queue()
        for k in range(jobs):
            copies.put(_Copy(Path(tmp) / f"job{k}"))
        first = copies.queue[0]
        where = subprocess.run([sys.executable, "-c", "import walkassist.cosim.algorithm as m;"
                                "print(m.__file__)"], env=first.env, cwd=ROOT,
                               capture_output=True, text=True).stdout.strip()
        if not where.startswith(str(first.root)):
            print(f"the copy of the package is not the one imported ({where})")
            return 2
        modules = sorted({m.path for m in mutants}, key=list(TESTS).index)

        def on_a_copy(work):
            copy = copies.get()
            try:
                return work(copy)
            finally:
                copies.put(copy)

        with ThreadPoolExecutor(jobs) as pool:
            try:
                baselines = pool.map(lambda path: (path, on_a_copy(
                    lambda c: c.run(TESTS[path], args.timeout))), modules)
                for path, (status, seconds) in baselines:
                    print(f"baseline {path}: {status} ({seconds:.1f} s)", flush=True)
                    if status != "pass":
                        return 2
                futures = {pool.submit(on_a_copy, lambda c, m=m: c.run_mutant(m, args.timeout)): m
                           for m in mutants}
                for future in as_completed(futures):
                    m = futures[future]
                    status, seconds = future.result()
                    verdict = results[m] = _verdict(m, status)
                    tag = "[planted] " if m.planted else ""
                    print(f"{verdict:10s} {m.path}: {tag}{m.operator} ({status}, {seconds:.1f} s)",
                          flush=True)
            except KeyboardInterrupt:  # the running tests first, then the pool
                pool.shutdown(wait=False, cancel_futures=True)
                _STOPPING.append(True)
                for proc in list(_RUNNING):
                    proc.kill()
                raise
    results = {m: results[m] for m in mutants}
    print()
    print(f"{'module':32s} {'killed':>6s} {'of':>3s}  survived  equivalent")
    total_killed = total = 0
    for path in modules:
        rows = [(m, v) for m, v in results.items() if m.path == path]
        killed = sum(v.startswith("killed") for _, v in rows)
        print(f"{path:32s} {killed:6d} {len(rows):3d}  {sum(v == 'SURVIVED' for _, v in rows):8d}"
              f"  {sum(v == 'equivalent' for _, v in rows):10d}")
        total_killed += killed
        total += len(rows)
    planted = [v for m, v in results.items() if m.planted]
    print(f"{'total':32s} {total_killed:6d} {total:3d}  "
          f"(planted bugs of issues 15 and 26: {sum(v == 'killed' for v in planted)} of "
          f"{len(planted)} killed; {time.perf_counter() - started:.0f} s, {jobs} job(s))")
    for m, v in results.items():
        if v == "equivalent":
            print(f"equivalent: {m.path}: {m.operator}: {m.equivalent}")
    survivors = [m for m, v in results.items() if v == "SURVIVED"]
    for m in survivors:
        print(f"SURVIVED: {m.path}: {m.operator}")
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main())
