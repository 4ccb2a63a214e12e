"""``walkassist serve``: replay a recording to live Foxglove clients.

    walkassist serve RUN.mcap [--live [HOST:]PORT] [--realtime [FACTOR]] [--wait]

Publishes every channel of the recording, with its schema, on a Foxglove WebSocket
server (:class:`~walkassist.cosim.live.server.LiveServer`, loopback port 8765 by default),
and then its messages at the pace of their log times (``--realtime``, default 1.0: as
they were simulated). A channel with a single message in the recording (a scene) is
latched: a client that subscribes late gets it at once. Useful to demonstrate the live
view without the FMUs. Exit status 0, 2 for bad input (no such file, port in use).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from ...recording.replay import open_replay
from .realtime import WallClockPacer, check_factor
from .server import DEFAULT_PORT, LiveServer, overflow_warning, parse_address

__all__ = ["add_arguments", "main", "serve"]

#: How long ``--wait`` waits for a first client [s].
WAIT_TIMEOUT_S = 600.0
#: How long ``--wait`` lets a client's first subscriptions settle before replaying [s].
WAIT_GRACE_S = 0.3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``walkassist serve``."""
    parser.add_argument("recording", metavar="RUN.mcap", help="the recording to replay")
    parser.add_argument("--live", default=str(DEFAULT_PORT), metavar="[HOST:]PORT",
                        help=f"where to listen (default 127.0.0.1:{DEFAULT_PORT}; "
                             "port 0: any free port)")
    parser.add_argument("--realtime", type=float, default=1.0, nargs="?", const=1.0,
                        metavar="FACTOR",
                        help="simulated seconds per wall-clock second (default 1.0)")
    parser.add_argument("--wait", action="store_true",
                        help="start the replay when the first client subscribes")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def serve(path, *, host: str, port: int, factor: float = 1.0, wait: bool = False,
          announce=None) -> dict:
    """Replay ``path`` to live clients; return the summary.

    Parameters
    ----------
    path : str or path-like
        The recording.
    host, port :
        Where to listen (port 0: a free one).
    factor : float, default 1.0
        Simulated seconds per wall-clock second (> 0).
    wait : bool
        Wait (up to :data:`WAIT_TIMEOUT_S`) for a client's first subscription.
    announce : callable(str), optional
        Told the server's URL once it listens.

    Raises
    ------
    RecordingError, LiveServerError, ConfigurationError
    """
    factor = check_factor(factor)
    replay = open_replay(path)
    latched = {c.topic for c in replay.channels.values() if c.messages == 1}
    pacer = WallClockPacer(factor)
    with LiveServer(host, port, latched_topics=latched) as live:
        for channel in replay.channels.values():
            live.add_channel(channel.id, channel)
        if announce is not None:
            announce(live.url)
        if wait and live.wait_for_subscriber(WAIT_TIMEOUT_S):
            time.sleep(WAIT_GRACE_S)  # the rest of the client's subscriptions
        wall0 = time.perf_counter()
        for message in replay.messages():
            pacer.wait_until(message.log_time)
            live.add_messages(message.log_time, ((message.channel_id, message.data),))
        wall = time.perf_counter() - wall0
        report = pacer.report()
        stats = live.stats.summary()
    return {"recording": str(path), "live": stats, "realtime": report.summary(),
            "wall_time": wall, "truncated": replay.truncated}


def main(args: argparse.Namespace) -> int:
    """Serve; return the exit status."""
    host, port = parse_address(args.live)
    factor = check_factor(args.realtime)
    summary = serve(args.recording, host=host, port=port, factor=factor, wait=args.wait,
                    announce=lambda url: print(f"serving {args.recording} on {url}",
                                               file=sys.stderr, flush=True))
    if args.json:
        print(json.dumps(summary))
    else:
        live, pace = summary["live"], summary["realtime"]
        print(f"{summary['recording']}: {live['messages']} messages to "
              f"{live['clients']} client(s) in {summary['wall_time']:.2f} s "
              f"(x{pace['factor']:g}; worst lag {pace['worst_lag'] * 1e3:.1f} ms)")
        if warning := overflow_warning(live["overflows"]):
            print(f"warning: {warning}")
    return 0
