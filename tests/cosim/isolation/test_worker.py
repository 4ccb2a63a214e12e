"""cosim/isolation/worker.py and the master's side of its replies (master.py): every FMI
status and request an FMU can make reaches the master exactly as from an FMU in process.

One C FMU (FMI 2.0 and 3.0) does, by its parameter ``mode``, one of them in the step
from t = AT (or in initialisation, or when an input is set after AT): a log message, a
warning, a discard, an error, a fatal error, a request to terminate. The same run in
process and isolated must give the same outcome (the run's result or its FMICallError,
field by field, with the same text) and the same log events, and both what is written
here by hand from the documented semantics (cosim/fmi/slave.py: warnings are logged,
discard, error and fatal raise; a request to terminate ends the run cleanly at the
FMU's last successful time).
"""

from __future__ import annotations

import pytest

from cfmu import CModel, CVar, build_fmu
from cosim_fixtures import fmu_dir, linear_model  # noqa: F401 (fixture)
from walkassist.cosim import run_system
from walkassist.cosim.isolation.master import Isolation
from walkassist.cosim.observer import EventLevel, Observer
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId
from walkassist.errors import FMICallError

AT = 0.3  # [s]
MODES = {"log": 1, "warning": 2, "discard": 3, "error": 4, "fatal": 5, "terminate": 6,
         "set-error": 7, "init-warning": 8, "init-error": 9}
INFO, WARNING, ERROR = int(EventLevel.INFO), int(EventLevel.WARNING), int(EventLevel.ERROR)


def statuses_model(version: int) -> CModel:
    """``S``: y = t + h; u an input (fed by ``L``); by ``mode``, one status or request."""
    p = f"fmi{version}"

    def say(status: str, text: str) -> str:  # a log message of that status
        if version == 2:
            return (f'c->cb.logger(c->cb.componentEnvironment, c->name, fmi2{status}, '
                    f'"{status.lower()}", "{text}");')
        return f'c->log(c->env, fmi3{status}, "{status.lower()}", "{text}");'

    terminate = ("c->terminated = 1; c->time = t + 0.5 * h; return fmi2Discard;" if version == 2
                 else "*term = fmi3True; c->time = t + 0.5 * h; *last = c->time; return fmi3OK;")
    step = ("V(y) = t + h; if (t > V(at) - 1e-9 && t < V(at) + 1e-9) switch (V(mode)) {\n"
            f"  case 1: {say('Warning', 'statuses: a message')} break;\n"
            f"  case 2: {say('Warning', 'statuses: careful')} c->time = t + h; return {p}Warning;\n"
            f"  case 3: {say('Error', 'statuses: cannot')} return {p}Discard;\n"
            f"  case 4: {say('Error', 'statuses: failed')} return {p}Error;\n"
            f"  case 5: {say('Error', 'statuses: broken')} return {p}Fatal;\n"
            f"  case 6: {terminate}\n}}")
    init = (f"if (V(mode) == 8) {{ {say('Warning', 'statuses: odd start')} return {p}Warning; }}"
            f" if (V(mode) == 9) {{ {say('Error', 'statuses: no start')} return {p}Error; }}")
    return CModel(f"statuses{version}", (
        CVar("mode", "Integer" if version == 2 else "Int32", "parameter", start=0),
        CVar("at", causality="parameter", start=AT),
        CVar("u", causality="input", start=0.0),
        CVar("y", causality="output", start=0.0)),
        step=step, init=init, fmi_version=version, dependencies={"y": []},
        set_check=("if (V(mode) == 7 && c->time > V(at) - 1e-9) "
                   "{ logerr(c, \"statuses: bad input\"); return fmi2Error; }"
                   if version == 2 else ""))


@pytest.fixture(scope="module")
def systems(fmu_dir):  # noqa: F811
    lin = build_fmu(linear_model("statuses_lin"), fmu_dir)
    v = VariableId
    return {version: System(f"statuses{version}", "statuses", (
        Component("L", str(lin)), Component("S", str(build_fmu(statuses_model(version),
                                                               fmu_dir)))),
        (Connection(v("L", "y"), v("S", "u")), Connection(v("S", "y"), v("L", "u"))),
        (), stop_time=1.0, step_size=0.1) for version in (2, 3)}


class _Log(Observer):
    def __init__(self):
        self.events = []

    def event_logged(self, time_ns, level, source, message):
        if source == "S":
            self.events.append((time_ns, int(level), message))


def _outcome(system, mode, isolated):
    log = _Log()
    isolation = Isolation(isolate=("S",)) if isolated else Isolation(in_process=("all",))
    try:
        r = run_system(system, parameters={"S.mode": MODES[mode]}, isolation=isolation,
                       observers=[log])
    except FMICallError as err:
        return ("error", err.function, err.status, err.component, err.time, str(err)), log.events
    return ("ok", r.stop_reason, r.end_time, r.n_steps), log.events


def _expected(mode, version):
    """(outcome, events) as the documented semantics say, worked out by hand."""
    p = f"fmi{version}"
    ran = ("ok", "stop_time", 1.0, 10)
    if mode == "log":  # after the step from 0.3 s
        return ran, [(400_000_000, WARNING, "statuses: a message")]
    if mode == "warning":
        return ran, [(400_000_000, WARNING, "statuses: careful"),
                     (400_000_000, WARNING, f"{p}DoStep returned warning")]
    if mode in ("discard", "error", "fatal"):
        text = {"discard": "cannot", "error": "failed", "fatal": "broken"}[mode]
        return (("error", f"{p}DoStep", f"{p}{mode.capitalize()}", "S", pytest.approx(AT),
                 f"S: t=0.3 s: {p}DoStep returned {mode}: statuses: {text}"),
                [(300_000_000, ERROR, f"statuses: {text}")])
    if mode == "terminate":  # at its last successful time, half the step
        return (("ok", "terminated", pytest.approx(0.35), 4),
                [(300_000_000, INFO, "asks to terminate the simulation at t = 0.35 s")])
    if mode == "set-error":  # the input of the step from 0.3 s, set while S is at 0.2 s
        return (("error", "fmi2SetReal", "fmi2Error", "S", pytest.approx(0.2),
                 "S: t=0.2 s: fmi2SetReal returned error: statuses: bad input"),
                [(300_000_000, ERROR, "statuses: bad input")])
    if mode == "init-warning":
        return ran, [(0, WARNING, "statuses: odd start"),
                     (0, WARNING, f"{p}ExitInitializationMode returned warning")]
    assert mode == "init-error"
    return (("error", f"{p}ExitInitializationMode", f"{p}Error", "S", 0.0,
             f"S: t=0 s: {p}ExitInitializationMode returned error: statuses: no start"),
            [(0, ERROR, "statuses: no start")])


@pytest.mark.parametrize("isolated", [False, True], ids=["in-process", "isolated"])
@pytest.mark.parametrize("mode, version", [
    (m, v) for m in MODES for v in (2, 3)
    if not (m == "set-error" and v == 3)],  # cfmu's FMI 3.0 FMUs have no setter hook
    ids=lambda x: x if isinstance(x, str) else f"fmi{x}")
def test_every_status_and_request_reaches_the_master_as_in_process(systems, mode, version,
                                                                  isolated):
    outcome, events = _outcome(systems[version], mode, isolated)
    expected, expected_events = _expected(mode, version)
    assert outcome == expected
    assert events == expected_events
