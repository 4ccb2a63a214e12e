"""Isolated components: a slave whose FMU runs in a worker process of its own.

:class:`IsolatedSlave` is a proxy with the interface of the in-process
:class:`~walkassist.cosim.fmi.slave.Slave` (lifecycle, value blocks, states, log messages),
so the algorithm and the execution see no difference; the FMU itself is loaded by
:mod:`.worker` in a child process, through the same binding. A crash of the FMU's code
(segfault, abort, ``exit()``, the OS killing it) ends only the worker: the proxy raises
:class:`~walkassist.errors.ComponentCrashError` naming the component, the signal or exit
status, the FMI call in progress and the simulation time, and the run ends as after
any FMI error (observers told, recording closed, other slaves freed). With a
``step_timeout``, an FMI call that does not return within that many seconds of wall
time kills the worker and raises :class:`~walkassist.errors.StepTimeoutError`.

The values travel through shared memory (:mod:`.channel`): a value block's ``values``
are a ctypes array in the segment the worker maps too. Calls are batched: writes
(``ValueBlock.write``, ``set_values``, ``set_state``, ...) are queued and sent with the
next call that needs an answer, and a step's request is "set the written inputs,
``doStep``, get every block read since" -- one request and one reply per component and
step. Reads of those blocks after the step cost nothing. :meth:`IsolatedSlave.begin_step`
and :meth:`IsolatedSlave.end_step` split a step so that several workers step at once
(Jacobi).

:func:`apply_isolation` decides which components of a system run isolated.
"""

from __future__ import annotations

import ctypes
import itertools
import mmap
import os
import pickle
import select
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, replace
from typing import Any, Iterable, Mapping, Sequence

from ...errors import (ComponentCrashError, ConfigurationError, SimulationError,
                      StepTimeoutError)
from ..fmi.description import FMIVersion, SlaveDescription, describe_fmu
from ..fmi.importer import binding
from ..fmi.slave import Slave, ValueBlock
from ..fmi.solvers import SolverSpec
from ..ssp.system import System
from . import cpu_latency
from .channel import (HEADER_SIZE, NO_OPERATION, REPLIES, REPLY_ERROR, REQUESTS, STAY_AWAKE,
                      STEP_ARGS, STEP_AT, Mailbox, Op, encode)
from .worker import run as run_worker

__all__ = ["Isolation", "IsolatedSlave", "apply_isolation", "load_isolated_slave"]

#: Wall time [s] a worker may take to start (interpreter, imports) before its first call.
STARTUP_TIMEOUT_S = 120.0
#: Wall time [s] a worker may take to free its instance and exit when closed.
CLOSE_TIMEOUT_S = 10.0

#: The isolated slaves of this process whose step is in flight (sent by ``begin_step``,
#: not yet taken by ``end_step``): with as many as this process has cores (Jacobi), the
#: cores are busy with their workers and the master blocks instead of polling.
_STEPPING: set = set()
#: Cores this process may run on.
_CORES = len(os.sched_getaffinity(0))

_STEP_OP = encode(Op.STEP)
_STEP_ARGS = STEP_ARGS.pack_into
_AWAKE, _ASLEEP = bytes((STAY_AWAKE,)), bytes((0,))  # a request's flags
_STEP_NAME = "{p}DoStep"

_FUNCTIONS = {  # FMI function of each operation, for messages; {p}: fmi2 or fmi3
    Op.INSTANTIATE: "{p}Instantiate*", Op.STEP: _STEP_NAME,
    Op.ENTER_INIT: "{p}EnterInitializationMode", Op.EXIT_INIT: "{p}ExitInitializationMode",
    Op.SET_VALUES: "{p}Set*", Op.GET_VALUES: "{p}Get*", Op.TERMINATE: "{p}Terminate",
    Op.CLOSE: "{p}FreeInstance", Op.REGISTER: "",
}


@dataclass(frozen=True)
class Isolation:
    """Which components run in worker processes, and their step timeouts.

    Attributes
    ----------
    isolate : tuple of str
        Components to isolate; ``"all"`` for every one.
    in_process : tuple of str
        Components to keep in process (overrides the default isolation of replaced
        components and the system's annotation); ``"all"`` for every one.
    step_timeout : float or None
        [s] of wall time for each FMI call of every isolated component; when no
        component is isolated, every component is isolated with this timeout.
    step_timeouts : tuple of (str, float)
        Per-component timeouts [s]; a component given one is isolated.
    """

    isolate: tuple[str, ...] = ()
    in_process: tuple[str, ...] = ()
    step_timeout: float | None = None
    step_timeouts: tuple[tuple[str, float], ...] = ()

    @classmethod
    def from_options(cls, *, isolate: Iterable[str] = (), in_process: Iterable[str] = (),
                     step_timeout: Iterable[str] = ()) -> "Isolation":
        """From command-line style options: component names (or ``"all"``), and
        timeouts as ``"S"`` (every isolated component) or ``"COMP=S"`` [s].

        Raises
        ------
        ConfigurationError
            A timeout that is not a number.
        """
        default = None
        per = []
        for item in step_timeout:
            comp, sep, text = str(item).rpartition("=")
            try:
                value = float(text)
            except ValueError:
                raise ConfigurationError(f"--step-timeout {item!r}: expected S or "
                                         "COMPONENT=S (seconds)") from None
            if sep:
                per.append((comp.strip(), value))
            else:
                default = value
        return cls(tuple(isolate), tuple(in_process), default, tuple(per))


def apply_isolation(system: System, isolation: Isolation | None = None, *,
                    foreign: Iterable[str] = ()) -> System:
    """The system with each component's ``isolated`` and ``step_timeout`` decided.

    In order: the system's own (SSP annotation), then ``foreign`` components (swapped
    in with ``--replace``: foreign code) isolated, then ``isolation.isolate``, then
    ``isolation.in_process``; then the timeouts, which isolate the components they name.

    Raises
    ------
    ConfigurationError
        An unknown component, a component both isolated and kept in process, a timeout
        that is not positive or that names a component kept in process.
    """
    iso = isolation or Isolation()
    names = [c.name for c in system.components]
    problems = []

    def expand(items: Iterable[str], option: str) -> set[str]:
        out = set()
        for n in items:
            if n == "all":
                out.update(names)
            elif n in names:
                out.add(n)
            else:
                problems.append(f"{option} {n}: no component {n} in the system")
        return out

    isolated = {c.name for c in system.components if c.isolated}
    timeouts = {c.name: c.step_timeout for c in system.components
                if c.step_timeout is not None}
    asked = expand(iso.isolate, "--isolate")
    kept = expand(iso.in_process, "--in-process")
    per = dict(iso.step_timeouts)
    expand(per, "--step-timeout")
    for n in sorted(asked & kept):
        problems.append(f"{n}: both --isolate and --in-process")
    for n in sorted(set(per) & kept):
        problems.append(f"{n}: a step timeout needs an isolated component "
                        "(it cannot be enforced in process); drop --in-process")
    for value in [iso.step_timeout, *per.values()]:
        if value is not None and not value > 0:
            problems.append(f"--step-timeout {value}: give a positive number of seconds")
    if problems:
        raise ConfigurationError("isolation options cannot be used", path=system.path,
                                 problems=problems)
    isolated |= set(foreign) & set(names)
    isolated |= asked
    isolated -= kept
    for n in list(timeouts):
        if n in kept:  # the system's timeout goes with its isolation
            del timeouts[n]
    if iso.step_timeout is not None:
        targets = isolated or (set(names) - kept)
        for n in targets:
            timeouts[n] = iso.step_timeout
    timeouts.update(per)
    isolated |= set(timeouts)
    comps = tuple(replace(c, isolated=c.name in isolated,
                          step_timeout=timeouts.get(c.name)) for c in system.components)
    return replace(system, components=comps)


#: Types whose values are pointers: they travel in the messages, not the shared memory.
_IN_MESSAGES = frozenset(("String", "Binary"))


class _SharedBlock(ValueBlock):
    """A value block of an isolated slave: ``values`` lives in the shared memory
    (Strings: in this process; they travel in the messages)."""

    __slots__ = ("epoch", "auto", "_slave", "_number", "_set_op", "_get_op", "_set_name",
                 "_get_name")

    def __init__(self, slave: "IsolatedSlave", number: int, names: Sequence[str],
                 type_: str, values, set_name: str, get_name: str) -> None:
        variables = [slave.description.variable(n) for n in names]
        self._layout(names, type_, [v.size for v in variables], values._type_,
                     arrays=[i for i, v in enumerate(variables) if v.shape], values=values)
        self.epoch = -1          # the slave's epoch when ``values`` were last got
        self.auto = False        # got after every step (it has been read once)
        self._slave = slave
        self._number = number
        self._set_op = encode(Op.SET, number)
        self._get_op = encode(Op.GET, number)
        self._set_name, self._get_name = set_name, get_name

    def read(self):
        """The variables' current values (asks the worker unless they are fresh)."""
        slave = self._slave
        if self.epoch != slave._epoch:
            if not self.auto:
                self.auto = True
                slave._auto.append(self)
                if self.type in _IN_MESSAGES:
                    slave._auto_strings.append(self)
                slave._auto_ops.append(self._get_op)
                slave._auto_names.append(self._get_name)
            slave._queue(self._get_op, self._get_name, mutates=False)
            results = slave._flush()
            if self.type in _IN_MESSAGES:
                self._take_strings(results[-1])
            self.epoch = slave._epoch
        return self.values

    def write(self) -> None:
        """Send :attr:`values` to the FMU (with the slave's next request)."""
        if self.type in _IN_MESSAGES:
            payload = pickle.dumps(self.python_values())
            self._slave._queue(encode(Op.SET, self._number, payload), self._set_name)
        else:
            self._slave._queue(self._set_op, self._set_name)

    def _take_strings(self, texts: list) -> None:
        for i, text in enumerate(texts):
            self.assign(i, text)


class IsolatedSlave(Slave):
    """One FMU instance in a worker process, behind the :class:`~walkassist.cosim.fmi.slave.Slave`
    interface; a context manager, closing twice is safe.

    Parameters
    ----------
    name : str
        Instance name in the system.
    description : SlaveDescription
    unpack_dir : str
        Folder the worker unpacks the FMU into.
    step_timeout : float, optional
        [s] of wall time each FMI call may take; default: no limit.
    solver : SolverSpec, optional
        Model Exchange: how the worker integrates it.

    Attributes
    ----------
    name, description, fmi_version, time_s, messages, terminate_time_s
        As :class:`~walkassist.cosim.fmi.slave.Slave`'s.
    unpack_dir : str
    pid : int
        The worker process's id. The worker is forked from this process (so the
        modules an FMU imports are loaded already) unless threads run here, then it is
        a new interpreter (``python -m walkassist.cosim.isolation``).
    low_latency : bool
        Whether this process holds the CPU wake-up latency request while the worker
        runs (root only; see :mod:`.cpu_latency`): a side that blocks wakes up in a few
        microseconds instead of tens.
    """

    def __init__(self, name: str, description: SlaveDescription, unpack_dir: str, *,
                 step_timeout: float | None = None, solver: SolverSpec | None = None) -> None:
        super().__init__(name, description)
        self.unpack_dir = unpack_dir
        self.step_timeout = step_timeout
        self.solver = solver
        self._accessors = binding(description).ACCESSORS
        self._prefix = "fmi2" if self.fmi_version == FMIVersion.FMI2 else "fmi3"
        self._pending: list[bytes] = []
        self._pending_names: list[str] = []
        self._in_flight: list[str] | None = None
        self._epoch = 0
        self._auto: list[_SharedBlock] = []
        self._auto_ops: list[bytes] = []
        self._auto_names: list[str] = []
        self._auto_strings: list[_SharedBlock] = []   # those of _auto in the messages
        self._blocks = itertools.count()
        self._states = itertools.count(1)
        self._loaded = False
        self._terminate_asked = False
        self._broken = False
        self._closed = False
        self._closing = False    # begin_close called
        self._close_sent = False
        self._instantiated = False
        self._terminated = False
        n_values = max(1, len(description.variables))
        self._size = HEADER_SIZE + 4 * 8 * n_values + 4096
        self._used = HEADER_SIZE
        self.low_latency = cpu_latency.hold()
        try:
            self._start_worker()
        except BaseException:
            cpu_latency.release()
            raise

    # -- the worker process ---------------------------------------------------------
    def _start_worker(self) -> None:
        request_r, self._request = os.pipe()
        self._reply, reply_w = os.pipe()
        # the requests' and the replies' doorbells, the alarm
        self._bells = (Mailbox.doorbell(), Mailbox.doorbell(), Mailbox.new_alarm())
        worker_fds = (request_r, reply_w, *self._bells)
        shm = os.memfd_create(f"walkassist-{self.name}")
        try:
            os.ftruncate(shm, self._size)
            self._memory = mmap.mmap(shm, self._size)
            self._progress = ctypes.c_uint32.from_buffer(self._memory, 0)
            self._popen = None
            if threading.active_count() == 1:
                self.pid = self._fork(worker_fds)
            else:  # forking a threaded process (a Dask worker) is not safe: spawn
                self._popen = subprocess.Popen(  # kept: subprocess must not reap it
                    [sys.executable, "-m", "walkassist.cosim.isolation", str(shm),
                     str(self._size), str(os.getpid()), *map(str, worker_fds)],
                    pass_fds=(shm, *worker_fds), stdin=subprocess.DEVNULL,
                    stdout=2)  # an FMU's printing must not mix with the master's output
                self.pid = self._popen.pid
        finally:
            for fd in (request_r, reply_w, shm):
                os.close(fd)
        self._status: int | None = None
        self._requests = Mailbox(self._memory, REQUESTS, self._bells[0], self._request,
                                 self._bells[2])
        self._replies = Mailbox(self._memory, REPLIES, self._bells[1], self._reply)

    def _fork(self, worker_fds: tuple[int, ...]) -> int:
        parent = os.getpid()
        pid = os.fork()
        if pid:
            return pid
        try:  # the worker: keep only its own descriptors (not another worker's pipes)
            os.dup2(2, 1)
            for name in os.listdir("/proc/self/fd"):
                fd = int(name)
                if fd > 2 and fd not in worker_fds:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            run_worker(self._memory, worker_fds, parent)
        finally:
            os._exit(70)

    def _wait(self, timeout: float | None) -> int | None:
        """The worker's exit code (negative: killed by that signal), reaping it; None
        if it still runs after ``timeout`` [s] (None: wait as long as it takes)."""
        if self._status is not None:
            return self._status
        if timeout:  # a pidfd is readable once the process has ended
            try:
                pidfd = os.pidfd_open(self.pid)
            except ProcessLookupError:  # pragma: no cover - reaped by someone else
                pidfd = None
            if pidfd is not None:
                try:
                    if not select.select([pidfd], [], [], timeout)[0]:
                        return None
                finally:
                    os.close(pidfd)
        try:
            pid, status = os.waitpid(self.pid, 0 if timeout is None else os.WNOHANG)
        except ChildProcessError:  # pragma: no cover - reaped by someone else
            self._status = 0
            return 0
        if not pid:
            return None
        self._status = os.waitstatus_to_exitcode(status)
        if self._popen is not None:
            self._popen.returncode = self._status
        return self._status

    def _queue(self, op: bytes, function: str, *, mutates: bool = True) -> None:
        self._pending.append(op)
        self._pending_names.append(function)
        if mutates:
            self._epoch += 1

    def _send(self, flags: bytes = _AWAKE) -> None:
        if self._broken:
            raise SimulationError("the worker process is gone", component=self.name,
                                  time=self.time_s)
        if self._in_flight is not None:  # the instantiation's reply first
            self._receive()
        ops, self._in_flight = self._pending, self._pending_names
        self._pending, self._pending_names = [], []
        self._progress.value = NO_OPERATION
        try:
            self._requests.post(flags + b"".join(ops))
        except BrokenPipeError:
            self._died()

    def _receive(self) -> list:
        """The reply to the request in flight: the results; raises its error."""
        # starting and loading (instantiation: a PythonFMU starts an interpreter) are
        # not timed by the step timeout
        reply = self._read(self.step_timeout if self._loaded else STARTUP_TIMEOUT_S)
        self._loaded = True
        if reply[1]:
            self._terminate_asked = True
        self._in_flight = None
        if len(reply) == 2:  # nothing to say
            return []
        kind, body = reply[0], pickle.loads(reply[2:])
        if body["messages"]:
            self.messages.extend(body["messages"])
        if body.get("terminate_time_s") is not None:
            self.terminate_time_s = body["terminate_time_s"]
        if kind == REPLY_ERROR:
            raise body["error"]
        return body["results"]

    def _flush(self) -> list:
        if not self._pending:
            if self._in_flight is not None:
                self._receive()
            return []
        self._send()
        return self._receive()

    def _read(self, timeout: float | None) -> bytes:
        """The worker's next reply; it died or hung (``timeout`` [s]) otherwise."""
        # poll while the waits are short (learnt), block at once while as many steps
        # are in flight as there are cores (the workers have them)
        spin = None if len(_STEPPING) < _CORES else False
        if not self._replies.wait(timeout, spin=spin):
            self._hung(timeout)
        reply = self._replies.take()
        if reply is None:
            self._died()
        return reply

    def _function_in_progress(self) -> str:
        names = self._in_flight or ()
        index = self._progress.value
        if index == NO_OPERATION and not self._loaded:
            return "the worker's start-up"  # it has not begun the first request
        if index < len(names):
            name = names[index].format(p=self._prefix)
            return name.replace("*", "" if self._prefix == "fmi2" else "CoSimulation") \
                if name.endswith("Instantiate*") else name
        return ""

    def _died(self):
        function = self._function_in_progress()
        self._broken = True
        status = self._wait(CLOSE_TIMEOUT_S)
        if status is None:  # its reply pipe closed, yet it lives: end it
            self._kill()
            status = self._status
        if status < 0:
            sig = signal.Signals(-status)
            what = f"crashed the worker process ({sig.name}: {signal.strsignal(sig)})"
            raise ComponentCrashError(what, function=function, signal=sig.name,
                                      component=self.name, time=self.time_s)
        raise ComponentCrashError(f"ended the worker process with exit status {status}",
                                  function=function, exit_code=status,
                                  component=self.name, time=self.time_s)

    def _hung(self, timeout: float):
        function = self._function_in_progress()
        self._broken = True
        self._kill()
        raise StepTimeoutError(f"did not return within {timeout:g} s", timeout=timeout,
                               function=function, component=self.name, time=self.time_s)

    def _kill(self) -> None:
        if self._wait(0) is None:
            os.kill(self.pid, signal.SIGKILL)
            self._wait(None)

    # -- lifecycle (the interface of Slave) -------------------------------------------
    def instantiate(self, *, logging_on: bool = True) -> None:
        """Have the worker load the binary and create the instance, and return at once:
        the workers of a system load at the same time, and while the master sets up;
        the outcome is known at the next call that needs an answer."""
        self._queue(encode(Op.INSTANTIATE, 0, pickle.dumps(
            (self.name, self.description, self.unpack_dir, self.solver))),
            _FUNCTIONS[Op.INSTANTIATE])
        self._instantiated = True
        self._send()

    def sync(self) -> None:
        """Send what is queued and wait for the worker's answer: its instantiation's
        outcome among them (the execution calls it at the end of its setup, so that the
        workers load while the master sets up, and loading ends within setup, as it
        does in process)."""
        self._flush()

    def enter_initialization(self, start_time_s: float, stop_time_s: float | None = None) -> None:
        """Set up the experiment and enter initialisation mode."""
        self.time_s = start_time_s
        self._queue(encode(Op.ENTER_INIT, 0, pickle.dumps((start_time_s, stop_time_s))),
                    _FUNCTIONS[Op.ENTER_INIT])
        self._flush()

    def exit_initialization(self) -> None:
        """Leave initialisation mode."""
        self._queue(encode(Op.EXIT_INIT), _FUNCTIONS[Op.EXIT_INIT])
        self._flush()

    def do_step(self, time_s: float, step_s: float) -> bool:
        """One communication step; returns ``True`` when the FMU asks to terminate."""
        self.begin_step(time_s, step_s)
        return self.end_step()

    def begin_step(self, time_s: float, step_s: float, *, stay_awake: bool = True) -> None:
        """Send the step (with the queued writes and the reads after it) and return at
        once; :meth:`end_step` waits for it. ``stay_awake=False``: the worker blocks
        after the step (another component steps next: :meth:`wake` wakes it in time)."""
        self.time_s = time_s
        _STEP_ARGS(self._memory, STEP_AT, time_s, step_s)
        self._pending.append(_STEP_OP)
        self._pending_names.append(_STEP_NAME)
        self._pending += self._auto_ops
        self._pending_names += self._auto_names
        self._epoch += 1
        self._send(_AWAKE if stay_awake else _ASLEEP)
        _STEPPING.add(self)

    def wake(self) -> None:
        """Have the worker poll for a request that comes soon, instead of waking up
        when it comes (a Gauss-Seidel step wakes the next component while the one before
        steps). A worker that is gone is reported at its next call."""
        if not self._broken:
            self._requests.nudge()

    def end_step(self) -> bool:
        """Wait for the step sent by :meth:`begin_step`; returns ``True`` when the FMU
        asks to terminate (:attr:`terminate_time_s` says until when it computed)."""
        self._terminate_asked = False
        try:
            results = self._receive()  # the String/Binary blocks' values, in order
        finally:
            _STEPPING.discard(self)
        epoch = self._epoch
        for blk in self._auto:
            blk.epoch = epoch
        for blk, texts in zip(self._auto_strings, results):
            blk._take_strings(texts)
        return self._terminate_asked

    def terminate(self) -> None:
        """End the simulation of this instance (once)."""
        if self._instantiated and not self._terminated and not self._broken:
            self._terminated = True
            self._queue(encode(Op.TERMINATE), _FUNCTIONS[Op.TERMINATE])
            self._flush()

    def begin_close(self) -> None:
        """Ask the worker to free the instance and end, and return at once; :meth:`close`
        waits for it (the workers of a system end at the same time)."""
        if self._closing:
            return
        self._closing = True
        _STEPPING.discard(self)
        try:
            if not self._broken and self._wait(0) is None:
                # a step in flight (the run failed elsewhere): its reply first
                if self._in_flight is None or self._read_quietly():
                    self._requests.post(_AWAKE + encode(Op.CLOSE))
                    self._close_sent = True
        except (OSError, SimulationError):
            pass

    def close(self) -> None:
        """Free the instance and end the worker (killed if it does not end within
        :data:`CLOSE_TIMEOUT_S`). Safe to call more than once, and after a failure."""
        if self._closed:
            return
        self.begin_close()
        self._closed = True
        try:
            if self._close_sent:
                self._wait(CLOSE_TIMEOUT_S)
        except OSError:  # pragma: no cover
            pass
        finally:
            self._broken = True
            self._kill()
            for fd in (self._request, self._reply, *self._bells):
                try:
                    os.close(fd)
                except OSError:  # pragma: no cover
                    pass
            cpu_latency.release()

    def _read_quietly(self) -> bool:
        """Take the reply in flight, whatever it says; False if none came in time."""
        try:
            if self._replies.wait(CLOSE_TIMEOUT_S, spin=False):
                self._receive()
                return True
        except SimulationError:
            pass
        return False

    def __enter__(self) -> "IsolatedSlave":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- values -----------------------------------------------------------------------
    def block(self, names: Sequence[str], type_: str) -> _SharedBlock:
        """A value block for ``names`` (all of type ``type_``), in shared memory."""
        ctype, get_name, set_name = self._accessors[type_]
        number = next(self._blocks)
        n = sum(self.description.variable(nm).size for nm in names)
        if type_ in _IN_MESSAGES:
            values = (ctype * n)()
            offset = 0
        else:
            offset = self._used
            size = ctypes.sizeof(ctype) * n
            if offset + size > self._size:  # pragma: no cover - more blocks than foreseen
                raise SimulationError("isolation: the shared memory is full",
                                      component=self.name)
            self._used = (offset + size + 7) & ~7
            values = (ctype * n).from_buffer(self._memory, offset)
        payload = pickle.dumps((tuple(names), type_, offset, ctype.__name__))
        self._queue(encode(Op.REGISTER, number, payload), _FUNCTIONS[Op.REGISTER],
                    mutates=False)
        return _SharedBlock(self, number, names, type_, values, set_name, get_name)

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Set variables by name (parameters, start values). Not for the hot path."""
        self._queue(encode(Op.SET_VALUES, 0, pickle.dumps(dict(values))),
                    _FUNCTIONS[Op.SET_VALUES])

    def get_values(self, names: Sequence[str]) -> dict[str, Any]:
        """Read variables by name. Not for the hot path."""
        self._queue(encode(Op.GET_VALUES, 0, pickle.dumps(list(names))),
                    _FUNCTIONS[Op.GET_VALUES], mutates=False)
        return self._flush()[-1]

    # -- state ------------------------------------------------------------------------
    def get_state(self) -> int:
        """Save the FMU state in the worker; returns its number."""
        number = next(self._states)
        self._queue(encode(Op.GET_STATE, number), "{p}GetFMUstate" if self._prefix == "fmi2"
                    else "{p}GetFMUState", mutates=False)
        self._flush()
        return number

    def set_state(self, state: int) -> None:
        """Restore a state saved by :meth:`get_state`."""
        self._queue(encode(Op.SET_STATE, state), "{p}SetFMUstate" if self._prefix == "fmi2"
                    else "{p}SetFMUState")

    def free_state(self, state: int) -> None:
        """Free a state saved by :meth:`get_state`."""
        if not self._broken:
            self._queue(encode(Op.FREE_STATE, state), "{p}FreeFMUstate"
                        if self._prefix == "fmi2" else "{p}FreeFMUState", mutates=False)

    def serialize_state(self, state: int) -> bytes:
        """The bytes of a state saved by :meth:`get_state` (serialised in the worker)."""
        self._queue(encode(Op.SERIALIZE_STATE, state), "{p}SerializeFMUstate"
                    if self._prefix == "fmi2" else "{p}SerializeFMUState", mutates=False)
        return self._flush()[-1]

    def deserialize_state(self, data: bytes) -> int:
        """A state made from serialised bytes, in the worker; returns its number."""
        number = next(self._states)
        self._queue(encode(Op.DESERIALIZE_STATE, number, bytes(data)), "{p}DeSerializeFMUstate"
                    if self._prefix == "fmi2" else "{p}DeserializeFMUState", mutates=False)
        return number


def load_isolated_slave(name: str, path: str | os.PathLike | SlaveDescription, *,
                        unpack_dir: str, step_timeout: float | None = None,
                        solver: SolverSpec | None = None) -> IsolatedSlave:
    """Describe and check an FMU, start its worker process and instantiate it there.

    Parameters are those of :func:`~walkassist.cosim.fmi.importer.load_slave`, and
    ``step_timeout`` [s] (see :class:`IsolatedSlave`). The instantiation's outcome is
    known at the next call that needs an answer.

    Returns
    -------
    IsolatedSlave
        The caller owns it (``with`` or :meth:`IsolatedSlave.close`).
    """
    desc = path if isinstance(path, SlaveDescription) else describe_fmu(path, component=name)
    slave = IsolatedSlave(name, desc, unpack_dir, step_timeout=step_timeout, solver=solver)
    try:
        slave.instantiate()
    except BaseException:
        slave.close()
        raise
    return slave
