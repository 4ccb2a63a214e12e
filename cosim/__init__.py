"""The co-simulation master, in libcosim's vocabulary.

- *slave* (:mod:`.fmi`): the interface of one loaded model instance (:mod:`.fmi.slave`);
  one binding per FMI version implements it (:mod:`.fmi.fmi2`, :mod:`.fmi.fmi3`, chosen
  by :mod:`.fmi.importer` from the FMU's :mod:`.fmi.description`), the only modules
  that call FMI; an isolated slave runs its FMU in a worker process (:mod:`.isolation`).
- *system* (:mod:`.ssp`): the SSP 1.0 system (:mod:`.ssp.system`), its reader, writer,
  unit algebra and checks.
- *algorithm* (:mod:`.algorithm`): connects variables and steps the slaves
  (Gauss-Seidel or Jacobi, multirate).
- *observer* (:mod:`.observer`): reads values after each step (MCAP logger, recorder);
  live view and real-time pacing in :mod:`.live`.
- *manipulator* (:mod:`.manipulator`): may change values before a step (scenarios).
- *execution* (:mod:`.execution`): owns all of the above and drives time;
  :mod:`.api` (:func:`run_system`) builds one from a system and runs it.
- *scenario* (:mod:`.scenario`): plain data, events at times.

Master time is integer nanoseconds; seconds appear only at the edges. The master knows
no application: the walk-assist robot's scenarios, outcome and Foxglove scene are in
:mod:`walkassist.app`.
"""

from .algorithm import Algorithm
from .api import RunResult, run_system
from .execution import Execution, StopReason
from .observer import Observer
from .observer.recorder import Recorder, Recording
from .ssp.reader import read_system
from .ssp.system import System, VariableId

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
