"""walkassist: a co-simulation system model of a walk-assist robot.

Three FMUs (walker plant, human model, flatness-MPC controller) meet only through
FMI, orchestrated by the master in :mod:`walkassist.cosim` and logged to MCAP.

Sub-packages, one concern each:

- :mod:`walkassist.models` -- plain-Python physics and control laws (no FMI).
- :mod:`walkassist.fmu_build` -- thin FMU classes and the build that exports them.
- :mod:`walkassist.cosim` -- the generic co-simulation master (slaves, algorithms,
  observers, manipulators, execution, scenarios); it names no walker.
- :mod:`walkassist.recording` -- the MCAP format of a run (writer, reader, recovery).
- :mod:`walkassist.app` -- the walk-assist application: systems, scenarios, outcome,
  the walker's Foxglove scene, the commands.
- :mod:`walkassist.analysis` -- offline analysis of MCAP runs.
- :mod:`walkassist.sweep` -- parameter studies on Dask.
"""

from . import blas

__all__ = ["__version__"]

__version__ = "0.1.0"

# One BLAS thread and the numerics profile (walkassist/blas.py), before the models import
# numpy: a program that imports walkassist first computes as the walkassist command does.
blas.use_numerics()
