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
reads it when the worker dies or hangs, to name the FMI call); value regions start at
:data:`HEADER_SIZE`, 8-byte aligned.

Frames (little endian)::

    request = u32 length, then operations: u8 opcode, u16 argument, u32 payload
              length, payload
    reply   = u8 kind (REPLY_OK, REPLY_ERROR, REPLY_READY), u8 terminate flag,
              u32 payload length, payload (a pickled dict; empty when nothing to say)

Both sides use :func:`read_exactly`, which returns ``None`` at end of file (the other
process is gone).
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
    "encode",
    "frame",
    "read_length",
    "read_exactly",
    "write_all",
]


class Op(IntEnum):
    """Operations of a request. The argument is a block or state number, else 0."""

    INSTANTIATE = 1     # payload: pickled (name, SlaveDescription, unpack_dir)
    REGISTER = 2        # argument: block; payload: pickled (names, type, offset, ctype)
    SET = 3             # argument: block (Strings: payload pickled list of str)
    GET = 4             # argument: block (Strings: the values come back in the reply)
    STEP = 5            # payload: STEP_ARGS (time [s], step [s])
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


def read_length(fd: int) -> int | None:
    """The length of the next request, or ``None`` at end of file."""
    head = read_exactly(fd, 4)
    return None if head is None else _LENGTH.unpack(head)[0]


#: How long a side polls for the other's signal before it blocks [s]. A process that
#: blocks in ``read`` on an idle virtual machine takes 40-80 us to wake up (its core
#: has gone to sleep); a reply that comes within the spin is read at once. Short, so
#: that a waiting master does not take a core from the workers for long.
SPIN_S = 50e-6


def spin_until_readable(poller: "select.poll", spin_s: float = SPIN_S) -> bool:
    """Poll ``poller`` without blocking for up to ``spin_s`` seconds; True as soon as it
    reports an event (the caller's next read then does not block)."""
    deadline = time.perf_counter() + spin_s
    while True:
        if poller.poll(0):
            return True
        if time.perf_counter() >= deadline:
            return False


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
