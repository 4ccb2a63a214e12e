"""A CPU wake-up latency request, held while isolated components run.

A hand-over between the master and a worker process wakes a process that waits on a
pipe. On an idle core that costs as long as the core takes to leave its idle state:
on this project's virtual machines 35-90 us, depending on the host (the virtual CPU
halts and the host must run it again), against 5-10 us for a core that is busy or
polls. Linux's PM QoS interface lets a program ask for a bound on that latency for as
long as it keeps ``/dev/cpu_dma_latency`` open with a value written to it; with 0 the
idle cores poll instead of halting (``cpuidle``'s POLL state), so a wake-up is a few
microseconds, and a core that polls in the kernel's idle loop gives way at once to any
process that has work (a process that polls in user space competes for the core).
Real-time programs hold such a request (``cyclictest``, tuned's latency profiles).

:func:`hold` takes the request when the first isolated component of this process
starts and :func:`release` drops it when the last one is closed; the kernel drops it
too when the process ends, however it ends. Opening the device needs root: without it
(or with ``WALKASSIST_CPU_LATENCY=off`` in the environment) nothing is requested and
the channel's waiters poll instead (see :mod:`.channel`).
"""

from __future__ import annotations

import os
import struct
import threading

__all__ = ["DEVICE", "OPT_OUT", "hold", "release", "held"]

#: The PM QoS device of the CPU wake-up latency (Linux).
DEVICE = "/dev/cpu_dma_latency"
#: Environment variable that turns the request off: ``off``, ``0`` or ``no``.
OPT_OUT = "WALKASSIST_CPU_LATENCY"

_lock = threading.Lock()
_holders = 0
_fd: int | None = None


def hold() -> bool:
    """Take a reference on the request (made with the first one); True when it is in
    force: the device could be opened and written (root), and it was not turned off."""
    global _holders, _fd
    with _lock:
        _holders += 1
        if _holders == 1 and os.environ.get(OPT_OUT, "").strip().lower() not in (
                "off", "0", "no", "false"):
            try:
                fd = os.open(DEVICE, os.O_WRONLY | os.O_CLOEXEC)
            except OSError:
                return False
            try:
                os.write(fd, struct.pack("=i", 0))  # [us]: poll, never halt
            except OSError:
                os.close(fd)
                return False
            _fd = fd
        return _fd is not None


def release() -> None:
    """Drop a reference taken by :func:`hold`; the last one ends the request."""
    global _holders, _fd
    with _lock:
        if _holders == 0:
            return
        _holders -= 1
        if _holders == 0 and _fd is not None:
            fd, _fd = _fd, None
            os.close(fd)


def held() -> bool:
    """Whether this process holds the request now."""
    return _fd is not None
