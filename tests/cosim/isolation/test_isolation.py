"""Isolated components (cosim/isolation/: master.py, worker.py, channel.py): the real
master with C FMUs built here and the project's FMUs, out of process.

A fault of an isolated FMU (segfault, abort, exit(3), a hang with a step timeout) fails
the run with exit 1 and one line; the recording is complete up to the last finished step
and opens in the TypeScript reader as is; no worker survives. An isolated run is the
same run as in process, value for value.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

import mcap_cfmus
import mcap_npm
from cfmu import CModel, CVar, build_fmu, with_fault
from mcap.reader import make_reader

from walkassist.cosim.isolation import master as isolation_module
from walkassist.cosim import run_system
from walkassist.cosim.algorithm import Algorithm
from walkassist.cosim.isolation.master import (Isolation, IsolatedSlave, apply_isolation,
                                               load_isolated_slave)
from walkassist.cosim.fmi.importer import load_slave
from walkassist.cosim.observer.mcap_log import McapObserver, WallClock
from walkassist.cosim.observer import Observer
from walkassist.cosim.ssp.reader import read_system
from walkassist.cosim.ssp.system import Component, Connection, System, VariableId
from walkassist.cosim.ssp.writer import write_ssd, write_ssp
from walkassist.errors import (ComponentCrashError, ConfigurationError, FMICallError,
                               StepTimeoutError)

FAULT_AT = 2.0  # [s] simulation time of the faults


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    return mcap_cfmus.build(tmp_path_factory.mktemp("cfmus"))


@pytest.fixture(scope="module")
def cwalk_ssp(fmus, tmp_path_factory) -> Path:
    return write_ssp(mcap_cfmus.system(fmus, stop_time=4.0),
                     tmp_path_factory.mktemp("ssp") / "cwalk.ssp")


def _workers_alive(marker: str) -> list[int]:
    """Processes whose command line holds ``marker`` (a forked worker has its master's)."""
    found = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{name}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if marker in cmdline and int(name) != os.getpid():
            found.append(int(name))
    return found


EXPECTED = {
    "segfault": "human: fmi2DoStep crashed the worker process (SIGSEGV: Segmentation fault) "
                "at t = 2.00 s",
    "abort": "human: fmi2DoStep crashed the worker process (SIGABRT: Aborted) at t = 2.00 s",
    "exit": "human: fmi2DoStep ended the worker process with exit status 3 at t = 2.00 s",
    "hang": "human: fmi2DoStep did not return within 1 s at t = 2.00 s",
}


@pytest.mark.parametrize("kind", list(EXPECTED))
def test_a_fault_of_an_isolated_fmu_fails_the_run_cleanly(kind, cwalk_ssp, tmp_path):
    bad = build_fmu(with_fault(mcap_cfmus.human_model(), kind, FAULT_AT), tmp_path)
    out = tmp_path / f"crash-{kind}.mcap"
    # --replace isolates by default; the hang needs a timeout
    cmd = [sys.executable, "-m", "walkassist.cli", "run", str(cwalk_ssp),
           "--replace", f"human={bad}", "--out", str(out), "--no-progress"]
    if kind == "hang":
        cmd += ["--step-timeout", "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr == f"walkassist run: error: {EXPECTED[kind]}\n"
    assert proc.stdout == ""
    assert _workers_alive(str(out)) == []
    # closed normally: the TypeScript reader opens it indexed, every step to the fault
    mcap_npm.install()
    result = json.loads(mcap_npm.node("read_mcap.js", str(out)))
    for mode in ("indexed", "streaming"):
        topics = result[mode]["topics"]
        for topic in ("/walker", "/human", "/controller"):
            assert topics[topic]["count"] == 201, (mode, topic)  # t = 0, 0.01, ..., 2.00
            assert int(topics[topic]["last"]) == 2_000_000_000, (mode, topic)
    assert result["streaming"]["done"] is True
    assert result["indexed"]["statistics"]["messageCount"] == result["indexed"]["messages"]


def test_a_crash_names_the_call_in_progress_and_frees_the_others(fmus, tmp_path,
                                                                 monkeypatch):
    # abort inside fmi2ExitInitializationMode: the call named is that one, at t = 0
    bad = build_fmu(dataclasses.replace(mcap_cfmus.human_model(), name="human_init_abort",
                                        init="abort();"), tmp_path)
    system = mcap_cfmus.system({**fmus, "human": bad})
    system = apply_isolation(system, Isolation(isolate=("all",)))
    pids: list[int] = []
    original = IsolatedSlave._start_worker

    def spy(self):
        original(self)
        pids.append(self.pid)

    monkeypatch.setattr(IsolatedSlave, "_start_worker", spy)
    with pytest.raises(ComponentCrashError) as info:
        run_system(system)
    err = info.value
    assert (err.component, err.function, err.signal, err.time) == (
        "human", "fmi2ExitInitializationMode", "SIGABRT", 0.0)
    assert len(pids) == 3
    for pid in pids:  # every worker ended and reaped: none is our child any more
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)


@pytest.mark.parametrize("crash", [False, True], ids=["load", "crash"])
def test_workers_load_at_once_and_a_crash_while_loading_names_the_instantiation(
        crash, fmus, monkeypatch, tmp_path):
    # instantiate() sends the request and returns: every worker loads at the same time,
    # and the outcome comes with the next call that needs an answer
    from walkassist.cosim.isolation import worker

    def slow_loading(name, *args, **kwargs):  # runs in the forked worker
        if crash and name == "human":
            os.abort()
        begin = time.monotonic()  # the system's clock: the same in every process
        time.sleep(0.5)
        (tmp_path / f"{name}.load").write_text(f"{begin!r} {time.monotonic()!r}")
        return original(name, *args, **kwargs)

    original = worker.load_slave
    monkeypatch.setattr(worker, "load_slave", slow_loading)
    system = apply_isolation(mcap_cfmus.system(fmus, stop_time=0.1),
                             Isolation(isolate=("all",)))
    if crash:
        with pytest.raises(ComponentCrashError) as info:
            run_system(system)
        err = info.value
        assert (err.component, err.function, err.signal, err.time) == (
            "human", "fmi2Instantiate", "SIGABRT", 0.0)
        return
    result = run_system(system)
    assert result.stop_reason == "stop_time"
    # three loads of 0.5 s at once, not in turn: each began before any had ended (an
    # order of events, whatever the machine's speed)
    loads = [tuple(map(float, p.read_text().split())) for p in tmp_path.glob("*.load")]
    assert len(loads) == 3
    assert max(begin for begin, _ in loads) < min(end for _, end in loads)


def _messages(path: Path) -> list:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]


def _variants(fmus, tmp_path):
    """Systems covering FMI 3.0, Jacobi and multirate (with the C walker/human/controller)."""
    human3 = build_fmu(dataclasses.replace(mcap_cfmus.human_model(), name="human3",
                                           fmi_version=3), tmp_path)
    base = mcap_cfmus.system(fmus, stop_time=3.0)
    fmi3 = mcap_cfmus.system({**fmus, "human": human3}, stop_time=3.0)
    multirate = dataclasses.replace(base, components=tuple(
        dataclasses.replace(c, step_multiple=3) if c.name == "controller" else c
        for c in base.components))
    return {"fmi2-gauss-seidel": (base, None), "fmi3": (fmi3, None),
            "jacobi": (base, Algorithm.JACOBI), "multirate": (multirate, None)}


@pytest.mark.parametrize("variant", ["fmi2-gauss-seidel", "fmi3", "jacobi", "multirate"])
def test_isolated_run_records_the_same_messages(variant, fmus, tmp_path):
    system, algorithm = _variants(fmus, tmp_path)[variant]
    paths = {}
    for how, iso in (("in", Isolation(in_process=("all",))), ("out", Isolation(isolate=("all",)))):
        paths[how] = tmp_path / f"{how}.mcap"
        r = run_system(system, algorithm=algorithm, isolation=iso, observers=(
            McapObserver(paths[how], wall_clock=WallClock.OMIT),))
        assert r.n_steps == 300
    assert _messages(paths["in"]) == _messages(paths["out"])


def _loop_models():
    """Two FMUs with direct feedthrough both ways (an algebraic loop), logging at t = 1."""
    a = CModel("loop_a", (CVar("u", causality="input", start=0.0),
                          CVar("y", causality="output", start=0.0),
                          CVar("s", causality="local", start=0.0)),
               calc="V(y) = 0.5 * V(u) + 1.0 + V(s);",
               step="V(s) += h * 0.1; if (t >= 1.0 - 1e-9 && t < 1.0 + 1e-9) "
                    "logerr(c, \"loop_a: one second\");",
               dependencies={"y": ["u"]})
    b = CModel("loop_b", (CVar("u", causality="input", start=0.0),
                          CVar("y", causality="output", start=0.0),
                          CVar("n", type="Integer", causality="output", start=0),
                          CVar("on", type="Boolean", causality="output", start=False)),
               calc="V(y) = -0.25 * V(u);", step="V(n) += 1; V(on) = V(n) % 2;",
               dependencies={"y": ["u"], "n": [], "on": []})
    return a, b


class _Log(Observer):
    def __init__(self) -> None:
        self.events = []

    def event_logged(self, time_ns, level, source, message):
        self.events.append((time_ns, level, source, message))


def test_an_algebraic_loop_iterates_with_isolated_states_and_logs_reach_observers(tmp_path):
    a, b = (build_fmu(m, tmp_path) for m in _loop_models())
    v = VariableId
    system = System("loop", str(tmp_path), (Component("a", str(a)), Component("b", str(b))),
                    (Connection(v("a", "y"), v("b", "u")), Connection(v("b", "y"), v("a", "u"))),
                    (), stop_time=2.0, step_size=0.1)
    runs = {}
    for how, iso in (("in", None), ("out", Isolation(isolate=("all",)))):
        log = _Log()
        r = run_system(system, isolation=iso, record=True, observers=(log,))
        runs[how] = (r, [e for e in log.events if e[2] == "a"])
    (r_in, log_in), (r_out, log_out) = runs["in"], runs["out"]
    assert any("iterated to a fixed point" in w for w in r_out.warnings)
    assert r_out.final == r_in.final
    # the fixed point of y_a = 0.5 y_b + 1 + s, y_b = -0.25 y_a
    s = r_out.final["a.s"]
    assert r_out.final["a.y"] == pytest.approx((1.0 + s) / 1.125, rel=1e-9)
    assert r_out.final["b.n"] == 20 and r_out.final["b.on"] is False
    # logged in each iteration of the step at t = 1 s, the same in and out of process
    assert log_out == log_in and {e[3] for e in log_out} == {"loop_a: one second"}
    assert {e[0] for e in log_out} == {1_100_000_000}  # told after the step from 1 s


def test_an_fmi_error_of_an_isolated_fmu_is_the_same_error(fmus, tmp_path):
    bad = build_fmu(dataclasses.replace(
        mcap_cfmus.human_model(), name="human_error",
        step="if (t >= 1.0 - 1e-9) { logerr(c, \"too tired\"); return fmi2Error; }"),
        tmp_path)
    system = mcap_cfmus.system({**fmus, "human": bad})
    errors = []
    for iso in (Isolation(in_process=("all",)), Isolation(isolate=("human",))):
        with pytest.raises(FMICallError) as info:
            run_system(system, isolation=iso)
        errors.append(info.value)
    assert str(errors[0]) == str(errors[1])
    assert "too tired" in str(errors[1]) and errors[1].function == "fmi2DoStep"
    assert errors[1].time == pytest.approx(1.0)


def test_step_timeout_in_the_api_kills_the_worker(fmus, tmp_path):
    bad = build_fmu(with_fault(mcap_cfmus.human_model(), "hang", 0.5), tmp_path)
    system = mcap_cfmus.system({**fmus, "human": bad})
    with pytest.raises(StepTimeoutError) as info:
        # a timeout for a component in process isolates it
        run_system(system, isolation=Isolation(step_timeouts=(("human", 0.5),)))
    err = info.value
    assert (err.component, err.function, err.timeout) == ("human", "fmi2DoStep", 0.5)
    assert err.time == pytest.approx(0.5)
    assert str(err) == "human: fmi2DoStep did not return within 0.5 s at t = 0.50 s"


def test_one_isolated_slave_by_hand(fmus, tmp_path):
    slave = load_isolated_slave("human", fmus["human"], unpack_dir=str(tmp_path / "h"))
    with slave:
        slave.set_values({"f_m": 20.0})
        v, f = slave.block(["v"], "Real"), slave.block(["F"], "Real")
        slave.enter_initialization(0.0, 1.0)
        slave.exit_initialization()
        assert f.read()[0] == 20.0
        v.values[0] = 2.0  # above 1.2 m/s: the push is halved
        v.write()
        assert slave.do_step(0.0, 1.0) is False
        assert f.read()[0] == pytest.approx(20.0 * (1.0 + 0.2 * 1.0) * 0.5)
        assert slave.get_values(["f_m", "v"]) == {"f_m": 20.0, "v": 2.0}
        state = slave.get_state()
        slave.do_step(1.0, 1.0)
        slave.set_state(state)
        slave.free_state(state)
        assert f.read()[0] == pytest.approx(12.0)
        slave.terminate()
        pid = slave.pid
    slave.close()  # twice is safe
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


# -- which components are isolated ------------------------------------------------------

def _abc(tmp_path) -> System:
    return System("s", str(tmp_path), tuple(Component(n, f"{n}.fmu") for n in "abc"), (), ())


def _iso(system: System) -> dict:
    return {c.name: (c.isolated, c.step_timeout) for c in system.components}


def test_apply_isolation_rules(tmp_path):
    s = _abc(tmp_path)
    assert _iso(apply_isolation(s)) == {n: (False, None) for n in "abc"}
    assert _iso(apply_isolation(s, foreign=("b",))) == {
        "a": (False, None), "b": (True, None), "c": (False, None)}
    assert _iso(apply_isolation(s, Isolation(in_process=("b",)), foreign=("b",)))["b"] == (
        False, None)
    assert _iso(apply_isolation(s, Isolation(isolate=("all",)))) == {
        n: (True, None) for n in "abc"}
    # a bare timeout: the isolated components', else every component's
    assert _iso(apply_isolation(s, Isolation(isolate=("a",), step_timeout=2.0))) == {
        "a": (True, 2.0), "b": (False, None), "c": (False, None)}
    assert _iso(apply_isolation(s, Isolation(step_timeout=2.0))) == {
        n: (True, 2.0) for n in "abc"}
    assert _iso(apply_isolation(s, Isolation(step_timeouts=(("c", 0.5),)))) == {
        "a": (False, None), "b": (False, None), "c": (True, 0.5)}
    assert Isolation.from_options(isolate=["a"], step_timeout=["3", "b=0.5"]) == Isolation(
        ("a",), (), 3.0, (("b", 0.5),))


def test_bad_isolation_options_are_one_error(tmp_path):
    with pytest.raises(ConfigurationError) as info:
        apply_isolation(_abc(tmp_path), Isolation(
            isolate=("a", "zz"), in_process=("a", "b"), step_timeout=-1.0,
            step_timeouts=(("b", 1.0),)))
    text = str(info.value)
    for part in ("--isolate zz: no component zz", "a: both --isolate and --in-process",
                 "b: a step timeout needs an isolated component",
                 "--step-timeout -1.0: give a positive number"):
        assert part in text
    with pytest.raises(ConfigurationError, match="expected S or COMPONENT=S"):
        Isolation.from_options(step_timeout=["human=soon"])


def test_isolation_annotation_round_trips_through_ssp(fmus, tmp_path):
    system = mcap_cfmus.system(fmus)
    comps = tuple(dataclasses.replace(c, isolated=True, step_timeout=2.5) if c.name == "human"
                  else dataclasses.replace(c, isolated=c.name == "walker")
                  for c in system.components)
    write_ssd(dataclasses.replace(system, components=comps), tmp_path / "SystemStructure.ssd")
    text = (tmp_path / "SystemStructure.ssd").read_text()
    assert text.count("Isolation") == 2 and 'stepTimeout="2.5"' in text
    back = read_system(tmp_path / "SystemStructure.ssd")
    assert _iso(back) == {"walker": (True, None), "human": (True, 2.5),
                          "controller": (False, None)}
    # and it decides the run: --in-process overrides it, a timeout goes with it
    assert _iso(apply_isolation(back, Isolation(in_process=("human",))))["human"] == (
        False, None)
    bad = re.sub(r'stepTimeout="2.5"', 'stepTimeout="soon"', text)
    (tmp_path / "SystemStructure.ssd").write_text(bad)
    with pytest.raises(ConfigurationError, match="step timeout 'soon'"):
        read_system(tmp_path / "SystemStructure.ssd")


def test_in_process_opts_a_replaced_fmu_out_of_isolation(cwalk_ssp, tmp_path):
    # the same segfault in process takes the whole master down: what isolation prevents
    bad = build_fmu(with_fault(mcap_cfmus.human_model(), "segfault", 0.5), tmp_path)
    proc = subprocess.run([sys.executable, "-m", "walkassist.cli", "run", str(cwalk_ssp),
                           "--replace", f"human={bad}", "--in-process", "human", "--no-log",
                           "--no-progress"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -11, proc.stderr


def test_string_values_cross_to_an_isolated_slave_and_back(paper_walker, tmp_path):
    table = "0 0; 5 0.2; 10 0.5"
    seen = {}
    for label, loader in (("in", load_slave), ("out", load_isolated_slave)):
        with loader("walker", paper_walker, unpack_dir=str(tmp_path / label)) as slave:
            blk = slave.block(["slope_table"], "String")
            blk.values[0] = table.encode()
            blk.write()
            slave.enter_initialization(0.0, 1.0)
            slave.exit_initialization()
            blk.values[0] = b"stale"
            assert blk.python_values() == ["stale"]
            assert list(blk.read()) == [table.encode()]
            blk.values[0] = b"stale"
            slave.do_step(0.0, 0.01)
            seen[label] = blk.read()[0]  # isolated: got with the step
            assert slave.get_values(["slope_table"]) == {"slope_table": table}
    assert seen == {"in": table.encode(), "out": table.encode()}


def test_string_and_binary_outputs_follow_the_steps_of_an_isolated_slave(tmp_path):
    # both travel in the replies, in the order of the blocks: each must get its own
    step = ("int k = (int)(t / h + 0.5) + 1; snprintf(V(s), 256, \"step %d\", k); "
            "V(b)[0] = (unsigned char)k; V(b)[1] = 0xff; N(b) = 2; V(x) = k;")
    model = CModel("texts", (CVar("x", type="Float64", causality="output", start=0.0),
                             CVar("b", type="Binary", causality="output", start="00"),
                             CVar("s", type="String", causality="output", start="none")),
                   step="extern int snprintf(char *, unsigned long, const char *, ...); "
                        + step, dependencies={"x": [], "b": [], "s": []}, fmi_version=3)
    fmu = build_fmu(model, tmp_path)
    seen = {}
    for label, loader in (("in", load_slave), ("out", load_isolated_slave)):
        with loader("texts", fmu, unpack_dir=str(tmp_path / label)) as slave:
            blocks = [slave.block(["b"], "Binary"), slave.block(["s"], "String"),
                      slave.block(["x"], "Float64")]
            slave.enter_initialization(0.0, 1.0)
            slave.exit_initialization()
            rows = []
            for k in range(3):
                for blk in blocks:
                    blk.read()
                rows.append(tuple(v for blk in blocks for v in blk.python_values()))
                slave.do_step(k * 0.1, 0.1)
            seen[label] = rows
    assert seen["in"][1:] == [(b"\x01\xff", "step 1", 1.0), (b"\x02\xff", "step 2", 2.0)]
    assert seen["out"] == seen["in"]


def test_messages_longer_than_the_pipe_buffer_cross_both_ways(tmp_path):
    """300 Strings of 255 characters in and out of a step: the request and the reply,
    pickled, are longer than the shared memory's areas and than a pipe's buffer."""
    n = 300
    step = ("extern char *strncpy(char *, const char *, unsigned long); "
            f"for (int k = 0; k < {n}; ++k) {{ strncpy(V(o)[k], V(i)[k], 255); "
            "V(o)[k][0] = 'o'; }")
    model = CModel("echo", (CVar("i", type="String", causality="input", start="", shape=(n,)),
                            CVar("o", type="String", causality="output", start="",
                                 shape=(n,))),
                   step=step, dependencies={"o": []}, fmi_version=3)
    fmu = build_fmu(model, tmp_path)
    texts = [f"i{k:03d}" + "x" * 251 for k in range(n)]
    seen = {}
    for label, loader in (("in", load_slave), ("out", load_isolated_slave)):
        with loader("echo", fmu, unpack_dir=str(tmp_path / label)) as slave:
            inputs, outputs = slave.block(["i"], "String"), slave.block(["o"], "String")
            slave.enter_initialization(0.0, 1.0)
            slave.exit_initialization()
            inputs.assign(0, texts)
            inputs.write()
            outputs.read()
            slave.do_step(0.0, 0.1)
            outputs.read()
            seen[label] = outputs.python_values()
    assert seen["in"] == [["o" + t[1:] for t in texts]]
    assert seen["out"] == seen["in"]


@pytest.fixture(scope="module")
def paper_walker(tmp_path_factory) -> Path:
    from walkassist.fmu_build.build import ensure_built, is_up_to_date

    built = Path(__file__).resolve().parents[3] / "build" / "fmus" / "walker.fmu"
    if is_up_to_date(built, "walker"):
        return built
    return ensure_built(tmp_path_factory.mktemp("walker"), ["walker"])["walker"]


def _rendezvous(name: str, other: str, folder: Path) -> CModel:
    """A component whose doStep k marks ``folder/<name>-k`` and waits (up to 2 s) for
    ``folder/<other>-k``: it can finish only if ``other`` steps at the same time."""
    step = f"""
    extern void *fopen(const char *, const char *); extern int fclose(void *);
    extern int access(const char *, int); extern int usleep(unsigned int);
    extern int snprintf(char *, unsigned long, const char *, ...);
    char mine[600], theirs[600]; int k = (int)(t / h + 0.5);
    snprintf(mine, 600, "{folder}/{name}-%d", k);
    snprintf(theirs, 600, "{folder}/{other}-%d", k);
    fclose(fopen(mine, "w"));
    for (int i = 0; i < 2000 && access(theirs, 0) != 0; ++i) usleep(1000);
    if (access(theirs, 0) != 0) {{ logerr(c, "{name}: alone at step"); return fmi2Error; }}
    V(y) = V(u) + 1.0;
    """
    return CModel(f"meet_{name}", (CVar("u", causality="input", start=0.0),
                                   CVar("y", causality="output", start=0.0)),
                  step=step, dependencies={"y": []})


def test_jacobi_steps_isolated_components_at_once_gauss_seidel_in_order(tmp_path):
    v = VariableId
    results = {}
    for algorithm in (Algorithm.JACOBI, Algorithm.GAUSS_SEIDEL):
        folder = tmp_path / algorithm.value
        folder.mkdir()
        a = build_fmu(_rendezvous("a", "b", folder), folder)
        b = build_fmu(_rendezvous("b", "a", folder), folder)
        system = System("meet", str(folder), (Component("a", str(a)), Component("b", str(b))),
                        (Connection(v("a", "y"), v("b", "u")),
                         Connection(v("b", "y"), v("a", "u"))),
                        (), stop_time=0.3, step_size=0.1)
        try:
            results[algorithm] = run_system(system, algorithm=algorithm,
                                            isolation=Isolation(isolate=("all",)))
        except FMICallError as err:
            results[algorithm] = err
    jacobi, gauss_seidel = results[Algorithm.JACOBI], results[Algorithm.GAUSS_SEIDEL]
    assert jacobi.n_steps == 3  # both stepped together, each from the other's outputs
    assert jacobi.final["a.y"] == jacobi.final["b.y"] == 3.0
    assert isinstance(gauss_seidel, FMICallError)  # one after the other: a waits alone
    assert "a: alone at step" in str(gauss_seidel) and gauss_seidel.component == "a"
    # no step is left counted as in flight (it would keep later masters from polling)
    assert not isolation_module._STEPPING


def test_workers_die_with_a_killed_master(fmus, tmp_path):
    # the master blocked on a hung worker (no timeout) is killed: no worker outlives it

    bad = build_fmu(with_fault(mcap_cfmus.human_model(), "hang", 0.1), tmp_path)
    marker = f"master-{tmp_path.name}"
    script = f"""
import sys
sys.path.insert(0, {str(Path(mcap_cfmus.__file__).parent)!r})
import mcap_cfmus
from pathlib import Path
from walkassist.cosim.isolation import master as isolation_module
from walkassist.cosim import run_system
from walkassist.cosim.isolation.master import Isolation
fmus = {{k: Path(v) for k, v in {({k: str(p) for k, p in fmus.items()})!r}.items()}}
fmus["human"] = Path({str(bad)!r})
run_system(mcap_cfmus.system(fmus), isolation=Isolation(isolate=("all",)))  # {marker}
"""
    master = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.monotonic() + 60
    while len(_workers_alive(marker)) < 4 and time.monotonic() < deadline:
        assert master.poll() is None
        time.sleep(0.05)
    assert len(_workers_alive(marker)) == 4  # the master and its three workers
    time.sleep(0.5)  # the human's worker is asleep in its doStep at t = 0.1 s by now
    master.kill()
    master.wait()
    deadline = time.monotonic() + 10
    while _workers_alive(marker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _workers_alive(marker) == []


def test_a_spawned_worker_starts_without_a_runpy_warning(fmus, tmp_path):
    # a master running threads (a Dask worker) spawns its workers as
    # `python -m walkassist.cosim.isolation`; runpy's "found in sys.modules" warning
    # came with every isolated run of a sweep (issue 24)
    script = f"""
import subprocess, sys, threading
sys.path.insert(0, {str(Path(mcap_cfmus.__file__).parent)!r})
import mcap_cfmus
from pathlib import Path
from walkassist.cosim import run_system
from walkassist.cosim.isolation import master
from walkassist.cosim.isolation.master import Isolation
spawned = []
class Popen(subprocess.Popen):
    def __init__(self, argv, *a, **kw):
        spawned.append(argv[1:3])
        super().__init__(argv, *a, **kw)
master.subprocess.Popen = Popen
stop = threading.Event()
threading.Thread(target=stop.wait, daemon=True).start()  # as a Dask worker: threads run
fmus = {{k: Path(v) for k, v in {({k: str(p) for k, p in fmus.items()})!r}.items()}}
res = run_system(mcap_cfmus.system(fmus, stop_time=0.5), isolation=Isolation(isolate=("all",)))
stop.set()
print(res.n_steps, spawned)
"""
    done = subprocess.run([sys.executable, "-W", "default", "-c", script], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    steps, spawned = done.stdout.split(" ", 1)
    assert int(steps) > 1
    assert spawned.strip() == str([["-m", "walkassist.cosim.isolation"]] * 3)
    assert "Warning" not in done.stderr, done.stderr
