"""How long a process that blocked takes to wake, with and without the CPU wake-up
latency request of ``cosim/isolation/cpu_latency.py`` (what an isolated component's hand-over
costs when the side it wakes has blocked).

Two processes pass a byte back and forth through two pipes, each blocking in ``poll``
until the byte comes: the median round trip [us] of ``--trips`` of them is two wake-ups.
Printed without the request, with it (when it can be held: root), and without again.

    .venv/bin/python bench/wakeup.py [--trips 3000]
"""

from __future__ import annotations

import argparse
import os
import select
import statistics
import sys
import time

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

from walkassist.cosim.isolation import cpu_latency


def ping_pong(trips: int) -> float:
    """Median round trip [us] of a byte between two processes that block."""
    a_r, a_w = os.pipe()
    b_r, b_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the other process: answer each byte
        try:
            waiter = select.poll()
            waiter.register(a_r, select.POLLIN)
            for _ in range(trips):
                waiter.poll()
                os.read(a_r, 1)
                os.write(b_w, b"y")
        finally:
            os._exit(0)
    waiter = select.poll()
    waiter.register(b_r, select.POLLIN)
    times = []
    for _ in range(trips):
        t0 = time.perf_counter_ns()
        os.write(a_w, b"x")
        waiter.poll()
        os.read(b_r, 1)
        times.append(time.perf_counter_ns() - t0)
    os.waitpid(pid, 0)
    for fd in (a_r, a_w, b_r, b_w):
        os.close(fd)
    return statistics.median(times) / 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trips", type=int, default=3000)
    args = parser.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores, shared machine)")
    print(f"blocking ping-pong, no latency request: {ping_pong(args.trips):.1f} us per "
          "round trip (two wake-ups)")
    if cpu_latency.hold():
        try:
            print(f"blocking ping-pong, latency request held: {ping_pong(args.trips):.1f} us")
        finally:
            cpu_latency.release()
    else:
        print("latency request: not available (needs root, or "
              f"{cpu_latency.OPT_OUT} is off)")
    print(f"blocking ping-pong, no latency request: {ping_pong(args.trips):.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
