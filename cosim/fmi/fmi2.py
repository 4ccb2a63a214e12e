"""The FMI 2.0 binding: :class:`FMI2Slave` (co-simulation, through fmpy's ``FMU2Slave``)
and :class:`FMI2ModelExchange` (Model Exchange, ``FMU2Model``, stepped by the master).

One of the modules that call FMI (with :mod:`.slave`, :mod:`.model_exchange` and
:mod:`.fmi3`); the lifecycle
and the status checks are :class:`~walkassist.cosim.fmi.slave.Slave`'s and
:class:`~walkassist.cosim.fmi.slave.FMUSlave`'s.

Log messages are routed by the instance's ``componentEnvironment``, a number of its own:
fmpy's printf-formatting proxy keeps one logger per process, so every instance has the
same logger function, and instance names need not be unique in a process (two runs of one
system in two threads).
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import weakref

from fmpy import calloc, free
from fmpy.fmi2 import (FMU2Model, FMU2Slave, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2EventInfo)
from fmpy.logging import addLoggerProxy

from .description import SlaveDescription
from .model_exchange import ModelExchangeSlave
from .slave import DISCARD, FMUSlave

__all__ = ["FMI2Slave", "FMI2ModelExchange"]

_log = logging.getLogger(__name__)

#: fmi2StatusKind values
_LAST_SUCCESSFUL_TIME = 2
_TERMINATED = 3


class FMI2Slave(FMUSlave):
    """One FMI 2.0 co-simulation FMU instance (see :class:`~walkassist.cosim.fmi.slave.Slave`).

    Parameters
    ----------
    name : str
        Instance name in the system.
    description : SlaveDescription
        An FMI 2.0 FMU's, from :func:`~walkassist.cosim.fmi.description.describe_fmu`.
    unpack_dir : str
        Folder the FMU is (or will be) unpacked into.
    """

    PREFIX = "fmi2"
    VR_TYPE = ctypes.c_uint
    ACCESSORS = {
        "Real": (ctypes.c_double, "fmi2GetReal", "fmi2SetReal"),
        "Integer": (ctypes.c_int, "fmi2GetInteger", "fmi2SetInteger"),
        "Enumeration": (ctypes.c_int, "fmi2GetInteger", "fmi2SetInteger"),
        "Boolean": (ctypes.c_int, "fmi2GetBoolean", "fmi2SetBoolean"),
        "String": (ctypes.c_char_p, "fmi2GetString", "fmi2SetString"),
    }

    def __init__(self, name: str, description: SlaveDescription, unpack_dir: str) -> None:
        super().__init__(name, description, unpack_dir)
        self._env: int | None = None   # routes this instance's log messages
        self._callbacks = None          # the FMU may keep the pointer: kept alive
        self._do_step = None

    def _load(self, unzip_dir: str):
        d = self.description
        return FMU2Slave(guid=d.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=d.model_identifier, instanceName=self.name)

    def _instantiate(self, logging_on: bool) -> None:
        env = next(_ENVIRONMENTS)
        _LOG_TARGETS[env] = weakref.ref(self)
        self._env = env
        self._callbacks = _callbacks(env)
        self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)

    def _bind_step(self) -> None:
        self._do_step = self._fmu._functions["fmi2DoStep"]

    def _block_args(self, vr_arr, block) -> tuple:
        return (self._fmu.component, vr_arr, len(vr_arr), block.values)

    def _forget_logger(self) -> None:
        _LOG_TARGETS.pop(self._env, None)

    def enter_initialization(self, start_time_s: float, stop_time_s: float | None = None) -> None:
        """``fmi2SetupExperiment`` and ``fmi2EnterInitializationMode``."""
        self.time_s = start_time_s
        self._call("setupExperiment", "fmi2SetupExperiment", startTime=start_time_s,
                   stopTime=stop_time_s)
        self._call("enterInitializationMode", "fmi2EnterInitializationMode")

    def do_step(self, time_s: float, step_s: float) -> bool:
        """``fmi2DoStep``; ``True`` when it returns ``fmi2Discard`` and
        ``fmi2GetBooleanStatus(fmi2Terminated)`` is true (the FMU asks to end the
        simulation, at ``fmi2GetRealStatus(fmi2LastSuccessfulTime)``). A discard
        without it is a failed step."""
        self.time_s = time_s
        status = self._do_step(self._fmu.component, time_s, step_s, 1)
        if status:
            if status == DISCARD and self._asks_to_terminate(time_s + step_s):
                return True
            self._check(status, "fmi2DoStep")
        return False

    def _asks_to_terminate(self, end_s: float) -> bool:
        """After a discarded step: whether the FMU asks to terminate; if so set
        :attr:`terminate_time_s` (its last successful time, else ``end_s``)."""
        fns, comp = self._fmu._functions, self._fmu.component
        flag, last = ctypes.c_int(0), ctypes.c_double(end_s)
        if fns["fmi2GetBooleanStatus"](comp, _TERMINATED, ctypes.byref(flag)) or not flag.value:
            return False
        if fns["fmi2GetRealStatus"](comp, _LAST_SUCCESSFUL_TIME, ctypes.byref(last)):
            last.value = end_s
        self.terminate_time_s = min(max(last.value, self.time_s), end_s)
        return True

    def get_state(self):
        """``fmi2GetFMUstate``."""
        return self._call("getFMUstate", "fmi2GetFMUstate")

    def set_state(self, state) -> None:
        """``fmi2SetFMUstate``."""
        self._call("setFMUstate", "fmi2SetFMUstate", state)

    def free_state(self, state) -> None:
        """``fmi2FreeFMUstate``."""
        self._call("freeFMUstate", "fmi2FreeFMUstate", state)

    def serialize_state(self, state) -> bytes:
        """``fmi2SerializedFMUstateSize`` and ``fmi2SerializeFMUstate``."""
        return self._call("serializeFMUstate", "fmi2SerializeFMUstate", state)

    def deserialize_state(self, data: bytes):
        """``fmi2DeSerializeFMUstate``."""
        return self._call("deSerializeFMUstate", "fmi2DeSerializeFMUstate", bytes(data))


class FMI2ModelExchange(ModelExchangeSlave, FMI2Slave):
    """One FMI 2.0 Model Exchange FMU instance, stepped by the master
    (:class:`~walkassist.cosim.fmi.model_exchange.ModelExchangeSlave`), through fmpy's
    ``FMU2Model``."""

    CALLS = {"set_time": "fmi2SetTime", "set_states": "fmi2SetContinuousStates",
             "get_states": "fmi2GetContinuousStates", "derivatives": "fmi2GetDerivatives",
             "indicators": "fmi2GetEventIndicators",
             "nominals": "fmi2GetNominalsOfContinuousStates",
             "enter_event_mode": "fmi2EnterEventMode",
             "enter_continuous_time_mode": "fmi2EnterContinuousTimeMode",
             "completed_integrator_step": "fmi2CompletedIntegratorStep"}
    EVENT_INFO = fmi2EventInfo

    def _load(self, unzip_dir: str):
        d = self.description
        return FMU2Model(guid=d.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=d.model_identifier, instanceName=self.name)

    def _me_counts(self) -> tuple[int, int]:
        return self.description.n_states, self.description.n_event_indicators

    def _me_update_discrete_states(self):
        """``fmi2NewDiscreteStates``."""
        info = self._event_info
        self._me_call_named("fmi2NewDiscreteStates", ctypes.byref(info))
        return (bool(info.newDiscreteStatesNeeded), bool(info.terminateSimulation),
                bool(info.valuesOfContinuousStatesChanged
                     or info.nominalsOfContinuousStatesChanged),
                info.nextEventTime if info.nextEventTimeDefined else None)


_LOG_TARGETS: dict[int, "weakref.ref[FMI2Slave]"] = {}
_ENVIRONMENTS = itertools.count(1)
_FUNCTIONS = None


def _logger(component_environment, instance_name, status, category, message):
    ref = _LOG_TARGETS.get(component_environment or 0)
    slave = ref() if ref is not None else None
    if slave is not None:
        slave._record(int(status), category, message)
    else:
        name = instance_name.decode("utf-8", "replace") if instance_name else ""
        _log.info("[%s] %s", name, message.decode("utf-8", "replace") if message else "")


def _callbacks(environment: int):
    """A callbacks structure with the process's shared logger and memory functions and
    ``environment`` as its ``componentEnvironment``."""
    global _FUNCTIONS
    if _FUNCTIONS is None:  # ctypes callbacks made once, alive as long as the process
        _FUNCTIONS = (fmi2CallbackLoggerTYPE(_logger),
                      fmi2CallbackAllocateMemoryTYPE(calloc),
                      fmi2CallbackFreeMemoryTYPE(free))
    cb = fmi2CallbackFunctions()
    cb.logger, cb.allocateMemory, cb.freeMemory = _FUNCTIONS
    cb.componentEnvironment = environment
    try:
        addLoggerProxy(ctypes.byref(cb))
    except Exception:  # pragma: no cover - the proxy only formats printf arguments
        pass
    return cb
