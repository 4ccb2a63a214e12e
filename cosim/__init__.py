"""The co-simulation master, in libcosim's vocabulary.

- *slave* (:mod:`.slave`): the interface of one loaded model instance; one binding per
  FMI version implements it (:mod:`.fmi2`, :mod:`.fmi3`, chosen by :mod:`.importer`
  from the FMU's :mod:`.description`), the only modules that call FMI.
- *algorithm* (:mod:`.algorithm`): connects variables and steps the slaves
  (Gauss-Seidel or Jacobi, multirate).
- *observer* (:mod:`.observer`): reads values after each step (MCAP logger, recorder).
- *manipulator* (:mod:`.manipulator`): may change values before a step (scenarios).
- *execution* (:mod:`.execution`): owns all of the above and drives time.
- *scenario* (:mod:`.scenario`): plain data, events at times.

Master time is integer nanoseconds; seconds appear only at the edges. The master knows
no application: the walk-assist robot's scenarios, outcome and Foxglove scene are in
:mod:`walkassist.app`.
"""

from .algorithm import Algorithm
from .api import RunResult, run_system
from .execution import Execution, StopReason
from .observer import Observer
from .recorder import Recorder, Recording
from .system import System, VariableId, read_system

__all__ = [
    "Algorithm",
    "Execution",
    "Observer",
    "Recorder",
    "Recording",
    "RunResult",
    "StopReason",
    "System",
    "VariableId",
    "read_system",
    "run_system",
]
