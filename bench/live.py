"""Cost of the live view (``walkassist run --live``) at full speed on ``paper-flat-16``.

Runs the scenario with the application's MCAP logger, alternately without and with a
:class:`walkassist.cosim.live.server.LiveServer` as its second sink, one Foxglove WebSocket
client connected (a child process on 127.0.0.1 that subscribes to every channel and
reads everything), ``--repeat`` pairs, and prints

- the time spent in the live sink's calls as a share of the run's wall time (measured
  within one run; the goal is <= 10 %), and the master thread's CPU time in them as a
  share of its CPU time in the run (the calls' own cost: on a busy 2-core machine the
  wall-clock share also holds the time the thread waited for a core while
  foxglove-sdk's threads and the client ran);
- the wall time of the runs without and with the live view (medians; noisy here);
- the messages the client received of those published (at full speed a client may
  fall behind; foxglove-sdk then drops its oldest messages).

The run waits for the client's subscriptions after the channels are advertised, and
the clock of a run starts after that wait.

Usage: ``python bench/live.py [--repeat 5] [--fmu-dir DIR]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

from walkassist.app import run_scenario  # noqa: E402
from walkassist.app.cli_run import LATCHED_TOPICS  # noqa: E402
from walkassist.app.visualisation import walk_assist_logger  # noqa: E402
from walkassist.cosim.live.server import LiveServer  # noqa: E402
from walkassist.cosim.observer import Observer  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

#: The client: the tests' Foxglove WebSocket client, subscribed to every channel,
#: reading until the server closes; prints the number of messages it received.
_CLIENT = """
import sys
sys.path.insert(0, {support!r})
from foxglove_ws import FoxgloveClient
with FoxgloveClient(sys.argv[1]) as c:
    c.wait_channels(["/walker", "/human", "/controller"], 60)
    c.subscribe(sorted(c.channels))
    c.pump(120, until=lambda: False)
    print(len(c.received), flush=True)
""".format(support=str(REPO / "tests" / "support"))


class _TimedSink:
    """Forwards a sink's calls and adds up the wall time spent in them [s]."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.seconds = 0.0
        #: CPU time of the calling (master) thread in the calls [s]
        self.cpu_seconds = 0.0

    def _timed(self, name, *args):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return getattr(self.inner, name)(*args)
        finally:
            self.seconds += time.perf_counter() - t0
            self.cpu_seconds += time.thread_time() - c0

    def add_channel(self, *args):
        self._timed("add_channel", *args)

    def add_metadata(self, *args):
        self._timed("add_metadata", *args)

    def add_messages(self, *args):
        self._timed("add_messages", *args)

    def flush(self):
        self._timed("flush")

    def close(self):
        self._timed("close")


class _Clock(Observer):
    """Waits for a live client after initialisation (when given), then times the run."""

    def __init__(self, live: LiveServer | None = None) -> None:
        self.live = live
        self.start = self.end = 0.0
        self.cpu_start = self.cpu_end = 0.0

    def simulation_initialized(self, view, time_ns):
        if self.live is not None and self.live.wait_for_subscriber(60):
            time.sleep(0.3)  # the rest of the client's subscriptions
        self.start, self.cpu_start = time.perf_counter(), time.thread_time()

    def simulation_ended(self, view, time_ns, error):
        self.end, self.cpu_end = time.perf_counter(), time.thread_time()


def _run(scenario: str, fmu_dir, out: Path, *, live: bool):
    """One run; (wall [s], share of it in the live sink, share of the master thread's
    CPU time in it, published, received)."""
    if not live:
        clock = _Clock()
        run_scenario(scenario, fmu_dir=fmu_dir,
                     observers=[walk_assist_logger(out), clock])
        return clock.end - clock.start, 0.0, 0.0, 0, 0
    server = LiveServer("127.0.0.1", 0, latched_topics=LATCHED_TOPICS).start()
    client = subprocess.Popen([sys.executable, "-c", _CLIENT, server.url],
                              stdout=subprocess.PIPE, text=True)
    try:
        sink = _TimedSink(server)
        clock = _Clock(server)
        # the logger closes its sinks at the end: the server stops, the client ends
        run_scenario(scenario, fmu_dir=fmu_dir,
                     observers=[walk_assist_logger(out, sinks=(sink,)), clock])
        received = int(client.communicate(timeout=60)[0].strip() or 0)
    finally:
        server.close()
        if client.poll() is None:
            client.kill()
            client.communicate()
    wall = clock.end - clock.start
    return (wall, sink.seconds / wall, sink.cpu_seconds / (clock.cpu_end - clock.cpu_start),
            server.stats.messages, received)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-flat-16")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--fmu-dir", default=None)
    args = parser.parse_args(argv)
    bare, with_live, shares, cpu_shares, delivered = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.mcap"
        _run(args.scenario, args.fmu_dir, out, live=False)  # warm-up
        for _ in range(args.repeat):
            bare.append(_run(args.scenario, args.fmu_dir, out, live=False)[0])
            wall, share, cpu_share, published, received = _run(args.scenario, args.fmu_dir,
                                                               out, live=True)
            with_live.append(wall)
            shares.append(share)
            cpu_shares.append(cpu_share)
            delivered.append(received / published if published else 0.0)
    print(f"{args.scenario}, MCAP logger, full speed, {args.repeat} pairs")
    print(f"time in the live sink (1 client): median {statistics.median(shares):.1%} "
          f"of the run's wall time (min {min(shares):.1%}, max {max(shares):.1%}); "
          "goal <= 10 %")
    print(f"CPU time of the master thread in the live sink: median "
          f"{statistics.median(cpu_shares):.1%} of its CPU time in the run (the calls' own "
          "cost, without the time the thread waited for a core)")
    print(f"wall time without / with --live: median {statistics.median(bare):.3f} / "
          f"{statistics.median(with_live):.3f} s "
          f"({statistics.median(with_live) / statistics.median(bare) - 1:+.1%})")
    print(f"messages the client received of those published: median "
          f"{statistics.median(delivered):.1%} (min {min(delivered):.1%})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
