"""Crash driver: run ``paper-flat-16`` with a checkpoint every simulated second into
``OUT.mcap`` (wall clock omitted) and print each checkpoint's time [ns] once it is in the
file, until killed (``crash.kill_after``).

    python checkpoint_driver.py OUT.mcap FMU_DIR
"""

from __future__ import annotations

import sys
import time

from walkassist.app import run_scenario
from walkassist.app.visualisation import walk_assist_logger
from walkassist.cosim.observer import Observer
from walkassist.cosim.observer.mcap_log import WallClock


class _Announce(Observer):
    """Prints a checkpoint's time after the logger (before it in the list) stored it,
    then gives the killer time to act before the run goes on."""

    def checkpoint_saved(self, view, checkpoint) -> None:
        print(checkpoint.time_ns, flush=True)
        time.sleep(0.2)


if __name__ == "__main__":
    out, fmu_dir = sys.argv[1], sys.argv[2]
    run_scenario("paper-flat-16", fmu_dir=fmu_dir, checkpoint_every=1.0,
                 observers=[walk_assist_logger(out, wall_clock=WallClock.OMIT), _Announce()])
    print(-1, flush=True)  # not reached when killed
