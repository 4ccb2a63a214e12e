"""The channel between the master and the worker process of an isolated component.

Two pipes carry the *signals*: a request (a batch of operations) from the master, a
reply from the worker; one shared memory segment (a ``memfd``, mapped by both
processes) carries the *values*. Each value block of the slave (see
:class:`~walkassist.cosim.slave.ValueBlock`) has a region of the segment: the master
writes inputs there and asks the worker to set them, the worker gets outputs into it.
So a step is one request and one reply of a few dozen bytes, whatever the number of
variables; nothing is pickled on the hot path (only setup, parameters, strings, errors
and log messages travel pickled).

Layout of the segment: bytes 0..3 hold the index, within the current request, of the
operation the worker is executing (written by the worker before each one; the master
reads it when the worker dies or hangs, to name the FMI call); bytes 8..23
(:data:`STEP_AT`) the time and step of a STEP operation, so that a step's request is
the same bytes at every step (the worker keeps its handlers by request); value regions
start at :data:`HEADER_SIZE`, 8-byte aligned.

Frames (little endian)::

    request = u32 length, then operations: u8 opcode, u16 argument, u32 payload
              length, payload
    reply   = u8 kind (REPLY_OK, REPLY_ERROR, REPLY_READY), u8 terminate flag,
              u32 payload length, payload (a pickled dict; empty when nothing to say)

The worker reads requests with a :class:`FrameReader`, the master replies with
:func:`read_exactly`; both return ``None`` at end of file (the other process is gone).
Each side waits for the other's signal with a :class:`Waiter`, which polls (yielding
the core) while the waits are short and blocks otherwise; while the master holds a CPU
wake-up latency request (:mod:`.cpu_latency`), a side that blocks wakes up quickly.
"""

from __future__ import annotations

import os
import select
import time
import struct
from enum import IntEnum

__all__ = [
    "Op",
    "HEADER_SIZE",
    "NO_OPERATION",
    "REPLY_OK",
    "REPLY_ERROR",
    "REPLY_READY",
    "OP_HEADER",
    "REPLY_HEADER",
    "STEP_ARGS",
    "STEP_AT",
    "SPIN_S",
    "CROWDED_S",
    "Waiter",
    "encode",
    "frame",
    "FrameReader",
    "read_exactly",
    "write_all",
]


class Op(IntEnum):
    """Operations of a request. The argument is a block or state number, else 0."""

    INSTANTIATE = 1     # payload: pickled (name, SlaveDescription, unpack_dir)
    REGISTER = 2        # argument: block; payload: pickled (names, type, offset, ctype)
    SET = 3             # argument: block (Strings: payload pickled list of str)
    GET = 4             # argument: block (Strings: the values come back in the reply)
    STEP = 5            # its STEP_ARGS (time [s], step [s]) are at STEP_AT
    ENTER_INIT = 6      # payload: pickled (start time [s], stop time [s] or None)
    EXIT_INIT = 7
    SET_VALUES = 8      # payload: pickled {name: value}
    GET_VALUES = 9      # payload: pickled [name, ...]; the values come back
    GET_STATE = 10      # argument: state number to save under
    SET_STATE = 11      # argument: state number
    FREE_STATE = 12     # argument: state number
    TERMINATE = 13
    CLOSE = 14          # free the instance and exit


#: Bytes before the first value region.
HEADER_SIZE = 64
#: Offset of a STEP operation's :data:`STEP_ARGS` in the segment.
STEP_AT = 8
#: The progress index's value when no operation of a request has started.
NO_OPERATION = 0xFFFFFFFF

REPLY_OK = 0
REPLY_ERROR = 1
REPLY_READY = 2

OP_HEADER = struct.Struct("<BHI")
REPLY_HEADER = struct.Struct("<BBI")
STEP_ARGS = struct.Struct("<dd")
_LENGTH = struct.Struct("<I")


def encode(op: Op, argument: int = 0, payload: bytes = b"") -> bytes:
    """One operation of a request, as bytes."""
    return OP_HEADER.pack(op, argument, len(payload)) + payload


def frame(operations: bytes) -> bytes:
    """A request: the operations with their length in front."""
    return _LENGTH.pack(len(operations)) + operations


#: Longest a side polls for the other's signal before it blocks [s], and the longest
#: mean wait it polls through. A process that blocks in ``read`` on an idle virtual
#: machine takes 40-80 us to wake up (its core has gone to sleep); a signal that comes
#: while the process polls is read at once, and a polling process keeps its core awake
#: for the next hand-over. 2 ms: longer than most of a model-predictive controller's
#: re-plans (1-2 ms; paper-flat-16's controller: 89 of 945 steps above 1 ms, 5 above 2).
SPIN_S = 2e-3
#: A ``sched_yield`` that returns after longer than this [s] let another process run on
#: this core (a worker of the run, or another program): the poller blocks then, so that
#: it does not take its share of the core from that process (the scheduler gives a
#: poller that has used little CPU its turns, however often it yields).
CROWDED_S = 50e-6
#: Weight of the newest wait in a :class:`Waiter`'s running mean (1/8).
_LEARN = 0.125


class Waiter:
    """Waits until a pipe end is readable: polls, yielding the core at each turn
    (``sched_yield``: any other runnable process, the one doing the work among them, goes
    first), while the waits of this side are short, then blocks.

    It learns how long its waits take (a running mean): while they average below
    :data:`SPIN_S` it polls for up to :data:`SPIN_S` before it blocks; when they are
    longer (a long FMI call, a master busy elsewhere, a component stepped every tenth
    step) it blocks at once, since waking up costs little next to such a wait and a
    poller would only take CPU from the processes that work. It blocks too as soon as a
    ``sched_yield`` comes back later than :data:`CROWDED_S` (another process needed the
    core).

    Parameters
    ----------
    fd : int
        The pipe end to wait on.
    """

    __slots__ = ("_poll", "expected_s")

    def __init__(self, fd: int) -> None:
        self._poll = select.poll()
        self._poll.register(fd, select.POLLIN)
        #: running mean of the waits [s]
        self.expected_s = 0.0

    def wait(self, timeout_s: float | None = None, *, spin: bool = True) -> bool:
        """Wait until the pipe is readable (or closed by the writer: the next read then
        returns end of file); False if ``timeout_s`` [s] passed first (None: no limit).
        ``spin=False``: block at once (the caller knows the cores are busy)."""
        poll, clock, yield_ = self._poll.poll, time.perf_counter, os.sched_yield
        start = clock()
        ready = bool(poll(0))
        if not ready and spin and self.expected_s < SPIN_S:
            deadline = start + (SPIN_S if timeout_s is None else min(SPIN_S, timeout_s))
            while True:
                before = clock()
                yield_()
                if poll(0):
                    ready = True
                    break
                now = clock()
                if now >= deadline or now - before > CROWDED_S:
                    break  # another process needed this core: leave it to it
        if not ready:
            if timeout_s is None:
                poll()
            else:
                remaining = timeout_s - (clock() - start)
                if remaining <= 0.0 or not poll(remaining * 1000.0):
                    return False
        waited = min(clock() - start, 4 * SPIN_S)  # a long wait counts as 4 SPIN_S
        self.expected_s += (waited - self.expected_s) * _LEARN
        return True


class FrameReader:
    """Reads requests from a pipe, one ``read`` each when it holds a whole one (the
    master writes a request at once and waits for its reply before the next).

    Parameters
    ----------
    fd : int
    """

    #: Position of a request's first operation in what :meth:`read` returns.
    START = _LENGTH.size
    _CHUNK = 1 << 16

    __slots__ = ("_fd", "_rest")

    def __init__(self, fd: int) -> None:
        self._fd = fd
        self._rest = b""

    def read(self) -> bytes | None:
        """The next request, its length in front (the operations start at
        :attr:`START`); blocks until it is complete; ``None`` at end of file."""
        data = self._rest or os.read(self._fd, self._CHUNK)
        while len(data) < _LENGTH.size or len(data) < _LENGTH.size + _LENGTH.unpack_from(data)[0]:
            more = os.read(self._fd, self._CHUNK)
            if not more:
                return None
            data += more
        end = _LENGTH.size + _LENGTH.unpack_from(data)[0]
        if len(data) > end:  # the master sends one at a time; keep any next one
            data, self._rest = data[:end], data[end:]
        else:
            self._rest = b""
        return data


def read_exactly(fd: int, n: int) -> bytes | None:
    """``n`` bytes from ``fd`` (blocking), or ``None`` when the writer closed it first."""
    data = os.read(fd, n)
    if len(data) == n:
        return data
    if not data:
        return None
    parts = [data]
    got = len(data)
    while got < n:
        more = os.read(fd, n - got)
        if not more:
            return None
        parts.append(more)
        got += len(more)
    return b"".join(parts)


def write_all(fd: int, data: bytes) -> None:
    """Write all of ``data`` to ``fd`` (raises ``BrokenPipeError`` if the reader is gone)."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]
