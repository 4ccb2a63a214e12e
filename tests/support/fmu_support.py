"""Test support for the FMU tests (not a conftest, so that other folders' `from conftest
import ...` stay unambiguous): the built FMUs (``build/fmus`` if current, else a fresh build) and a small
fmpy driver addressing variables by name."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from walkassist.fmu_build.build import discover_slaves, ensure_built, is_up_to_date

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def fmu_paths(tmp_path_factory) -> dict:
    """FMU name -> path of a current build of every slave."""
    names = discover_slaves()
    built = REPO / "build" / "fmus"
    if all(is_up_to_date(built / f"{n}.fmu", n) for n in names):
        return {n: built / f"{n}.fmu" for n in names}
    return ensure_built(tmp_path_factory.mktemp("fmus"), names)


class FmuRun:
    """One FMU instance through fmpy, variables by name; a context manager."""

    def __init__(self, path, instance_name="instance", unzip_dir=None):
        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dir = unzip_dir or extract(str(path))
        self.log = []

        def logger(component, instance, status, category, message):
            self.log.append((status, message.decode(errors="replace")))

        from fmpy.fmi2 import fmi2CallbackLoggerTYPE, fmi2CallbackFunctions, \
            fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc, free
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate(loggingOn=True, callbacks=cb)
        self.time = 0.0

    def set(self, **values):
        for name, value in values.items():
            v = self.vars[name]
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            elif v.type == "Integer":
                self.fmu.setInteger([v.valueReference], [int(value)])
            elif v.type == "Boolean":
                self.fmu.setBoolean([v.valueReference], [bool(value)])
            else:
                self.fmu.setString([v.valueReference], [str(value)])

    def get(self, *names):
        out = []
        for name in names:
            v = self.vars[name]
            getter = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger,
                      "Boolean": self.fmu.getBoolean, "String": self.fmu.getString}[v.type]
            out.append(getter([v.valueReference])[0])
        return out[0] if len(out) == 1 else out

    def init(self, start_time=0.0, **params):
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        self.set(**params)
        self.fmu.exitInitializationMode()
        self.time = start_time
        return self

    def step(self, h):
        self.fmu.doStep(currentCommunicationPoint=self.time, communicationStepSize=h)
        self.time += h

    def close(self):
        if self.fmu is not None:
            try:
                self.fmu.terminate()
            except Exception:
                pass
            self.fmu.freeInstance()
            self.fmu = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@pytest.fixture
def fmu_run():
    """Factory: ``fmu_run(path, **kw)`` -> :class:`FmuRun`, closed after the test."""
    runs = []

    def make(path, **kw):
        run = FmuRun(path, **kw)
        runs.append(run)
        return run

    yield make
    for run in runs:
        run.close()


def isfinite_all(values) -> bool:
    return all(math.isfinite(v) for v in values)
