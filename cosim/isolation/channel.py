"""The channel between the master and the worker process of an isolated component.

One shared memory segment (a ``memfd``, mapped by both processes) carries the messages
and the *values*: each value block of the slave (see
:class:`~walkassist.cosim.fmi.slave.ValueBlock`) has a region of the segment, where the
master writes inputs and asks the worker to set them, and the worker gets outputs. A
step is one request of a few dozen bytes and one reply of two, whatever the number of
variables; nothing is pickled on the hot path (only setup, parameters, Strings, errors
and log messages travel pickled).

A :class:`Mailbox` carries the messages of one direction (requests from the master,
replies from the worker): the message goes into the segment (through a pipe when it is
too long for its area), then the sender increments the direction's sequence number in
the segment and rings a doorbell (an ``eventfd``, one count per message). The receiver
polls the sequence number while its waits are short -- a read of memory, no system
call: it sees a message as soon as it is written -- and blocks on the doorbell and the
pipe otherwise. It takes the doorbell's count of each message before it reads it: that
system call orders the reads after the sender's writes on every processor, and keeps
the count at zero between messages. The pipes also say when the other process is gone
(end of file: the worker crashed, or the master ended).

Layout of the segment (little endian)::

    0   u32 index, within the current request, of the operation the worker is
            executing (written before each one; names the FMI call when it dies)
    8   f64 time [s], f64 step [s] of a STEP operation (STEP_AT): a step's request is
            the same bytes at every step (the worker keeps its handlers by request)
    24  u32 request sequence number, u32 request length
    32  u32 reply sequence number, u32 reply length
    64  the requests' area (AREA_SIZE bytes), then the replies' (AREA_SIZE)
    HEADER_SIZE  the value regions, 8-byte aligned

Each direction holds one message at a time: the master sends a request only when it
has taken the reply to the one before, and the worker replies once to each request.

Messages::

    request = u8 flags (STAY_AWAKE), then operations: u8 opcode, u16 argument,
              u32 payload length, payload
    reply   = u8 kind (REPLY_OK, REPLY_ERROR), u8 terminate flag, then a
              pickled dict (nothing when there is nothing to say)

While the master holds a CPU wake-up latency request (:mod:`.cpu_latency`), a side that
blocks wakes up in microseconds.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import select
import struct
import time
from enum import IntEnum

__all__ = [
    "Op",
    "HEADER_SIZE",
    "AREA_SIZE",
    "STEP_AT",
    "NO_OPERATION",
    "REQUESTS",
    "REPLIES",
    "REPLY_OK",
    "REPLY_ERROR",
    "STAY_AWAKE",
    "OP_HEADER",
    "REPLY_HEADER",
    "STEP_ARGS",
    "SPIN_S",
    "CROWDED_S",
    "Mailbox",
    "encode",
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
    SERIALIZE_STATE = 15    # argument: state number; its bytes come back
    DESERIALIZE_STATE = 16  # argument: state number to save under; payload: the bytes


#: Offset of a STEP operation's :data:`STEP_ARGS` in the segment.
STEP_AT = 8
#: Bytes of a direction's area: a longer message goes through the pipe.
AREA_SIZE = 2048
#: The two directions: offsets of (sequence number, length, area) and the area's size.
REQUESTS = (24, 28, 64, AREA_SIZE)
REPLIES = (32, 36, 64 + AREA_SIZE, AREA_SIZE)
#: Bytes before the first value region.
HEADER_SIZE = 64 + 2 * AREA_SIZE
#: The progress index's value when no operation of a request has started.
NO_OPERATION = 0xFFFFFFFF

REPLY_OK = 0
REPLY_ERROR = 1

#: Request flag: after replying, the worker polls for the next request (it comes soon);
#: without it the worker blocks, and the master nudges it when its turn comes near.
STAY_AWAKE = 1

OP_HEADER = struct.Struct("<BHI")
REPLY_HEADER = struct.Struct("<BB")
STEP_ARGS = struct.Struct("<dd")


def encode(op: Op, argument: int = 0, payload: bytes = b"") -> bytes:
    """One operation of a request, as bytes."""
    return OP_HEADER.pack(op, argument, len(payload)) + payload


#: Longest a side polls for the other's message before it blocks [s], and the longest
#: mean wait it polls through. A process that blocks on an idle core of a virtual
#: machine takes 35-90 us to wake up (without :mod:`.cpu_latency`); a message that comes
#: while the process polls is read at once, and a polling process keeps its core awake
#: for the next hand-over. 2 ms: longer than most of a model-predictive controller's
#: re-plans (1-2 ms; paper-flat-16's controller: 89 of 945 steps above 1 ms, 5 above 2).
SPIN_S = 2e-3
#: A ``sched_yield`` that returns after longer than this [s] let another process run on
#: this core (a worker of the run, or another program): the poller blocks then, so that
#: it does not take its share of the core from that process (the scheduler gives a
#: poller that has used little CPU its turns, however often it yields).
CROWDED_S = 50e-6
#: Weight of the newest wait in a :class:`Mailbox`'s running mean (1/8).
_LEARN = 0.125


class Mailbox:
    """One direction of the channel: messages from a sender process to a receiver.

    Both processes make one over the same new (zeroed) segment and direction; the
    sender calls :meth:`post`, the receiver :meth:`wait` and :meth:`take`.

    The receiver polls (the sequence number, yielding the core at each turn with
    ``sched_yield``: any other runnable process, the one doing the work among them, goes
    first) while its waits are short, then blocks. It learns how long its waits take (a
    running mean): while they average below :data:`SPIN_S` it polls for up to
    :data:`SPIN_S` before it blocks; when they are longer (a long FMI call, a master
    busy elsewhere, a component stepped every tenth step) it blocks at once, since
    waking up costs little next to such a wait and a poller would only take CPU from
    the processes that work. It blocks too as soon as a ``sched_yield`` comes back later
    than :data:`CROWDED_S` (another process needed the core).

    Parameters
    ----------
    memory : mmap.mmap
        The segment.
    direction : tuple
        :data:`REQUESTS` or :data:`REPLIES`.
    doorbell : int
        The direction's ``eventfd`` (semaphore mode, non-blocking).
    pipe : int
        The direction's pipe end: the write end for the sender, the read end for the
        receiver.
    alarm : int, optional
        An ``eventfd`` (non-blocking) with which the sender wakes a blocked receiver
        to poll for a message that comes soon (:meth:`nudge`).
    """

    __slots__ = ("_memory", "_seq", "_length", "_area", "_area_size", "_doorbell",
                 "_pipe", "_alarm", "_poll", "_count", "expected_s")

    def __init__(self, memory: mmap.mmap, direction: tuple, doorbell: int,
                 pipe: int, alarm: int | None = None) -> None:
        seq_at, length_at, self._area, self._area_size = direction
        self._memory = memory
        self._seq = ctypes.c_uint32.from_buffer(memory, seq_at)
        self._length = ctypes.c_uint32.from_buffer(memory, length_at)
        self._doorbell = doorbell
        self._pipe = pipe
        self._alarm = alarm
        self._poll = select.poll()
        for fd in (doorbell, pipe) if alarm is None else (doorbell, pipe, alarm):
            self._poll.register(fd, select.POLLIN)
        # messages posted (sender) or taken (receiver): none yet, the segment is new (the
        # other process may post before this one makes its mailbox)
        self._count = 0
        #: running mean of the receiver's waits [s]
        self.expected_s = 0.0

    @staticmethod
    def doorbell() -> int:
        """A new doorbell (an ``eventfd`` both processes keep open)."""
        return os.eventfd(0, os.EFD_SEMAPHORE | os.EFD_NONBLOCK | os.EFD_CLOEXEC)

    @staticmethod
    def new_alarm() -> int:
        """A new alarm (an ``eventfd`` both processes keep open)."""
        return os.eventfd(0, os.EFD_NONBLOCK | os.EFD_CLOEXEC)

    # -- sender -------------------------------------------------------------------------
    def post(self, message: bytes) -> None:
        """Send ``message`` (raises ``BrokenPipeError`` if the receiver is gone and the
        message needed the pipe)."""
        n = len(message)
        self._length.value = n
        if n <= self._area_size:
            self._memory[self._area:self._area + n] = message
        self._count = (self._count + 1) & 0xFFFFFFFF
        self._seq.value = self._count
        os.eventfd_write(self._doorbell, 1)
        if n > self._area_size:  # after the doorbell: the receiver reads while it comes
            write_all(self._pipe, message)

    def nudge(self) -> None:
        """Wake the receiver if it blocks, to poll for the message that comes soon."""
        os.eventfd_write(self._alarm, 1)

    # -- receiver -----------------------------------------------------------------------
    def wait(self, timeout_s: float | None = None, *, spin: bool | None = None) -> bool:
        """Wait until a message came (or the sender is gone: :meth:`take` then returns
        ``None``); False if ``timeout_s`` [s] passed first (None: no limit).
        ``spin``: None polls while the waits are short (learnt), True polls for up to
        :data:`SPIN_S` (the message comes soon), False blocks at once (the cores are
        busy, or the message comes late). A :meth:`nudge` makes a blocked receiver poll
        again."""
        seq, count = self._seq, self._count
        if seq.value != count:  # there already: a wait of 0
            self.expected_s -= self.expected_s * _LEARN
            return True
        clock = time.perf_counter
        start = clock()
        deadline = None if timeout_s is None else start + timeout_s
        ready = (spin or spin is None and self.expected_s < SPIN_S) and self._spin(deadline)
        while not ready:
            if deadline is None:
                events = self._poll.poll()
            else:
                remaining = deadline - clock()
                events = self._poll.poll(remaining * 1000.0) if remaining > 0.0 else []
                if not events:
                    return False
            if self._alarm is None or seq.value != count or \
                    not any(fd == self._alarm for fd, _ in events):
                break  # a message, or the sender gone
            try:
                os.eventfd_read(self._alarm)
            except BlockingIOError:  # pragma: no cover - taken with an earlier one
                pass
            ready = self._spin(deadline)  # nudged: the message comes soon
        waited = min(clock() - start, 4 * SPIN_S)  # a long wait counts as 4 SPIN_S
        self.expected_s += (waited - self.expected_s) * _LEARN
        return True

    def _spin(self, deadline: float | None) -> bool:
        """Poll the sequence number, yielding the core, for up to :data:`SPIN_S` (and
        until ``deadline``); True when a message came."""
        seq, count = self._seq, self._count
        clock, yield_ = time.perf_counter, os.sched_yield
        now = clock()
        end = now + SPIN_S if deadline is None else min(now + SPIN_S, deadline)
        while True:
            before = now
            yield_()
            if seq.value != count:
                return True
            now = clock()
            if now >= end or now - before > CROWDED_S:
                return False  # another process needed this core: leave it to it

    def take(self) -> bytes | None:
        """The message :meth:`wait` saw (blocks until it is all there); ``None`` when the
        sender is gone first (end of file on its pipe)."""
        doorbell = self._doorbell
        while True:
            try:
                os.eventfd_read(doorbell)  # this message's count: it is written
                break
            except BlockingIOError:
                pass
            # the doorbell comes just after the sequence number; or the sender is gone
            events = dict(self._poll.poll())
            if doorbell not in events and events.get(self._pipe, 0) & _GONE:
                return None
        self._count = (self._count + 1) & 0xFFFFFFFF
        n = self._length.value
        if n <= self._area_size:
            return self._memory[self._area:self._area + n]
        return read_exactly(self._pipe, n)


#: poll events of a pipe whose other end is closed
_GONE = select.POLLHUP | select.POLLERR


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
