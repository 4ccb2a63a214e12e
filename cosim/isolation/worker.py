"""The worker process of an isolated component: loads one FMU and serves the master's
FMI calls over the :mod:`.channel`.

Started by :mod:`.master`, forked from the master (which then has the modules an FMU
imports loaded already) or, when the master runs threads, as ``python -m
walkassist.cosim.isolation`` (the package's ``__main__``, which calls :func:`main`). It
loads the FMU through the in-process binding
(:func:`~walkassist.cosim.fmi.importer.load_slave`), so an isolated component makes the
same FMI calls with the same values as an in-process one; a crash of the FMU's code ends
only this process. The worker

- dies with its parent (``PR_SET_PDEATHSIG``) and ends when the request pipe closes,
  so it never outlives the master;
- ignores ``SIGINT`` (a Ctrl-C in the terminal reaches the whole process group: the
  master decides and closes its workers);
- writes the index of the operation it is executing into the shared memory before each
  one, which names the FMI call when it crashes or hangs;
- answers every request with one reply, carrying the FMU's new log messages, the
  values asked for, or the error an FMI call raised (as the in-process slave raises it).
"""

from __future__ import annotations

import ctypes
import faulthandler
import gc
import mmap
import os
import pickle
import signal
import sys
from typing import Callable

from ...errors import SimulationError, WalkassistError
from ..fmi.importer import load_slave
from .channel import (OP_HEADER, REPLIES, REPLY_ERROR, REPLY_HEADER, REPLY_OK, REQUESTS, STAY_AWAKE,
                      STEP_ARGS, STEP_AT, Mailbox, Op)

__all__ = ["serve", "run", "main"]

_PR_SET_PDEATHSIG = 1


def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to kill this process when its parent ends (no orphans)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if os.getppid() != parent_pid:  # the parent ended before the prctl
        os._exit(1)


class _Server:
    """One FMU instance and its value blocks, driven by requests."""

    def __init__(self, memory: mmap.mmap) -> None:
        self.memory = memory
        self.slave = None
        self.blocks: dict[int, object] = {}    # number -> the String/Binary ValueBlocks
        self.states: dict[int, object] = {}
        #: the hot path: (op, argument) -> function(), for the operations of every step
        #: (write or read a block whose values are in the shared memory, ``doStep``),
        #: which carry no payload; the others go through :meth:`execute`
        self.fast: dict[tuple[int, int], Callable[[], object]] = {}
        #: whether the FMU asked to terminate in the request being executed
        #: (``fmi3DoStep``'s ``terminateSimulation``)
        self.terminate = False

    def execute(self, op: int, argument: int, payload: bytes, results: list) -> None:
        """Execute one operation of the slow path."""
        if op == Op.SET:  # String/Binary block: the values come pickled
            blk = self.blocks[argument]
            for i, value in enumerate(pickle.loads(payload)):
                blk.assign(i, value)
            blk.write()
        elif op == Op.GET:  # String/Binary block: the values go back in the reply
            blk = self.blocks[argument]
            blk.read()
            results.append(blk.python_values())
        elif op == Op.REGISTER:
            names, type_, offset, ctype_name = pickle.loads(payload)
            if type_ in ("String", "Binary"):
                self.blocks[argument] = self.slave.block(names, type_)
                return
            ctype = self.slave.ACCESSORS[type_][0]
            if ctype.__name__ != ctype_name:
                raise SimulationError(
                    f"isolation: the binding holds {type_} values as {ctype.__name__}, "
                    f"the master as {ctype_name}", component=self.slave.name)
            n = sum(self.slave.description.variable(nm).size for nm in names)
            blk = self.slave.block(names, type_,
                                   values=(ctype * n).from_buffer(self.memory, offset))
            self.fast[(Op.SET, argument)] = blk.write
            self.fast[(Op.GET, argument)] = blk.read
        elif op == Op.INSTANTIATE:
            name, description, unpack_dir, solver = pickle.loads(payload)
            self.slave = load_slave(name, description, unpack_dir=unpack_dir, solver=solver)
            self.fast[(Op.STEP, 0)] = _stepper(self)
        elif op == Op.ENTER_INIT:
            self.slave.enter_initialization(*pickle.loads(payload))
        elif op == Op.EXIT_INIT:
            self.slave.exit_initialization()
        elif op == Op.SET_VALUES:
            self.slave.set_values(pickle.loads(payload))
        elif op == Op.GET_VALUES:
            results.append(self.slave.get_values(pickle.loads(payload)))
        elif op == Op.GET_STATE:
            self.states[argument] = self.slave.get_state()
        elif op == Op.SET_STATE:
            self.slave.set_state(self.states[argument])
        elif op == Op.FREE_STATE:
            self.slave.free_state(self.states.pop(argument))
        elif op == Op.SERIALIZE_STATE:
            results.append(self.slave.serialize_state(self.states[argument]))
        elif op == Op.DESERIALIZE_STATE:
            self.states[argument] = self.slave.deserialize_state(payload)
        elif op == Op.TERMINATE:
            self.slave.terminate()
        elif op == Op.CLOSE:
            self.close()
            raise SystemExit(0)
        else:  # pragma: no cover - a bug in the master
            raise SimulationError(f"isolation: unknown operation {op}")

    def close(self) -> None:
        if self.slave is not None:
            self.slave.close()
            self.slave = None

    def drain_messages(self) -> list:
        slave = self.slave
        if slave is None or not slave.messages:
            return []
        messages, slave.messages = slave.messages, []
        return messages


def _stepper(server: _Server) -> Callable[[], None]:
    """STEP: ``doStep`` at the time and for the step in the shared memory's header."""
    do_step, unpack, memory = server.slave.do_step, STEP_ARGS.unpack_from, server.memory

    def step() -> None:
        if do_step(*unpack(memory, STEP_AT)):
            server.terminate = True
    return step


#: Requests whose handlers a worker keeps (a step's, with or without each write).
_PROGRAMS = 64


def _execute(server: _Server, batch: bytes, progress, results: list) -> list | None:
    """Execute a request's operations in order, writing each one's index to
    ``progress`` first. Returns the operations' handlers when all of them are of the hot
    path (the request can be executed again by calling them), else None."""
    unpack_op, op_size, fast = OP_HEADER.unpack_from, OP_HEADER.size, server.fast.get
    program: list | None = []
    pos, n, index = 1, len(batch), 0  # after the request's flags
    while pos < n:
        op, argument, size = unpack_op(batch, pos)
        pos += op_size
        payload = batch[pos:pos + size] if size else b""
        pos += size
        progress.value = index
        index += 1
        handler = fast((op, argument)) if not size else None
        if handler is not None:
            handler()
            if program is not None:
                program.append(handler)
        else:
            server.execute(op, argument, payload, results)
            program = None
    return program


def serve(memory: mmap.mmap, request_pipe: int, reply_pipe: int, request_bell: int,
          reply_bell: int, alarm: int) -> None:
    """Answer requests until the master is gone (end of file on the request pipe) or a
    CLOSE operation. The pipes, doorbells and alarm are the worker's ends of the
    :class:`~.channel.Mailbox` of each direction. After a reply the worker polls for
    the next request if the request said so (:data:`~.channel.STAY_AWAKE`), else it
    blocks until the request or the master's nudge."""
    server = _Server(memory)
    progress = ctypes.c_uint32.from_buffer(memory, 0)
    requests = Mailbox(memory, REQUESTS, request_bell, request_pipe, alarm)
    replies = Mailbox(memory, REPLIES, reply_bell, reply_pipe)
    # a step's request is the same bytes at every step (its time is in the header): the
    # handlers of its operations, looked up once, are kept by request
    programs: dict[bytes, list] = {}
    done = REPLY_HEADER.pack(REPLY_OK, 0)
    wait, take, post = requests.wait, requests.take, replies.post
    spin = None  # as the waits go: the first request comes at once
    try:
        while True:
            wait(spin=spin)
            batch = take()
            if batch is None:
                return
            spin = None if batch[0] & STAY_AWAKE else False
            results: list = []
            server.terminate = False
            error = None
            try:
                program = programs.get(batch)
                if program is not None:
                    index = 0
                    for handler in program:
                        progress.value = index
                        index += 1
                        handler()
                else:
                    program = _execute(server, batch, progress, results)
                    if program is not None:
                        if len(programs) >= _PROGRAMS:
                            programs.clear()
                        programs[batch] = program
            except WalkassistError as err:
                error = err
            except SystemExit:
                raise
            except Exception as err:  # a fault of fmpy or of the binding: say what it was
                error = SimulationError(f"isolation: {type(err).__name__}: {err}",
                                        component=getattr(server.slave, "name", None))
            messages = server.drain_messages()
            terminate = server.terminate
            if error is None and not results and not messages and not terminate:
                post(done)
                continue
            kind = REPLY_OK if error is None else REPLY_ERROR
            body = pickle.dumps({"results": results, "messages": messages, "error": error,
                                 "terminate_time_s": getattr(server.slave, "terminate_time_s",
                                                             None)},
                                protocol=pickle.HIGHEST_PROTOCOL)
            post(REPLY_HEADER.pack(kind, terminate) + body)
    finally:
        server.close()


def run(memory: mmap.mmap, fds: tuple[int, ...], parent_pid: int):
    """Be the worker: serve until told to close or the master is gone, then end the
    process (never returns). ``fds``: the request pipe, the reply pipe, the request
    doorbell, the reply doorbell, the alarm (see :func:`serve`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    faulthandler.disable()  # a crash of the FMU is the master's to report, in one line
    _die_with_parent(parent_pid)
    # a forked worker holds its master's objects: the collector need not walk them
    # (nor copy their pages by touching them)
    gc.freeze()
    try:
        serve(memory, *fds)
    except (BrokenPipeError, SystemExit):
        pass
    # no interpreter teardown: the instance is freed, and an FMU's library destructors
    # (PythonFMU's among them) must not run a second time at exit
    os._exit(0)


def main(argv: list[str] | None = None) -> None:
    """Entry point of a spawned worker process (``python -m walkassist.cosim.isolation
    SHM_FD SHM_SIZE PARENT_PID REQUEST_PIPE REPLY_PIPE REQUEST_BELL REPLY_BELL
    ALARM``)."""
    argv = sys.argv[1:] if argv is None else argv
    shm_fd, shm_size, parent_pid, *fds = (int(a) for a in argv)
    memory = mmap.mmap(shm_fd, shm_size)
    os.close(shm_fd)
    run(memory, tuple(fds), parent_pid)
