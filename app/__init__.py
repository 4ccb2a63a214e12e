"""The walk-assist application on the generic master (:mod:`walkassist.cosim`).

- *scenarios* (:mod:`.scenarios`): the shipped systems (``systems/paper/``) and the
  named scenarios of ``walkassist run --scenario``;
- *outcome* (:mod:`.outcome`): goal error and time in each controller mode of a run;
- *api* (:mod:`.api`): :func:`run_scenario`, :func:`run_walkassist`;
- *visualisation* (:mod:`.visualisation`): the walker's Foxglove topics (pose,
  transforms, force arrow, plan, terrain, goal, controller-mode log), an extension of
  the master's MCAP logger, and :func:`~.visualisation.walk_assist_logger`; the messages
  are built by :mod:`.foxglove`;
- the ``run``, ``scenarios`` and ``export-ssp`` commands (``cli_*.py``).
"""

from .api import run_scenario, run_walkassist
from .outcome import MODE_NAMES, WalkAssistResult

__all__ = ["MODE_NAMES", "WalkAssistResult", "run_scenario", "run_walkassist"]
