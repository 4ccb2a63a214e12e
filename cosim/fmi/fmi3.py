"""The FMI 3.0 binding: :class:`FMI3Slave` (co-simulation, through fmpy's ``FMU3Slave``)
and :class:`FMI3ModelExchange` (Model Exchange, ``FMU3Model``, stepped by the master).

One of the modules that call FMI (with :mod:`.slave`, :mod:`.model_exchange` and
:mod:`.fmi2`); the lifecycle
and the status checks are :class:`~walkassist.cosim.fmi.slave.Slave`'s and
:class:`~walkassist.cosim.fmi.slave.FMUSlave`'s.
"""

from __future__ import annotations

import ctypes

from fmpy.fmi3 import FMU3Model, FMU3Slave

from .description import SlaveDescription
from .model_exchange import ModelExchangeSlave
from .slave import FMUSlave

__all__ = ["FMI3Slave", "FMI3ModelExchange"]


class FMI3Slave(FMUSlave):
    """One FMI 3.0 co-simulation FMU instance (see :class:`~walkassist.cosim.fmi.slave.Slave`).

    Parameters
    ----------
    name : str
        Instance name in the system.
    description : SlaveDescription
        An FMI 3.0 FMU's, from :func:`~walkassist.cosim.fmi.description.describe_fmu`.
    unpack_dir : str
        Folder the FMU is (or will be) unpacked into.
    """

    PREFIX = "fmi3"
    VR_TYPE = ctypes.c_uint32
    ACCESSORS = {
        **{t: (c, f"fmi3Get{t}", f"fmi3Set{t}") for t, c in (
            ("Float32", ctypes.c_float), ("Float64", ctypes.c_double),
            ("Int8", ctypes.c_int8), ("UInt8", ctypes.c_uint8),
            ("Int16", ctypes.c_int16), ("UInt16", ctypes.c_uint16),
            ("Int32", ctypes.c_int32), ("UInt32", ctypes.c_uint32),
            ("Int64", ctypes.c_int64), ("UInt64", ctypes.c_uint64),
            ("Boolean", ctypes.c_bool), ("String", ctypes.c_char_p),
            ("Binary", ctypes.POINTER(ctypes.c_uint8)))},
        "Enumeration": (ctypes.c_int64, "fmi3GetInt64", "fmi3SetInt64"),
    }

    def __init__(self, name: str, description: SlaveDescription, unpack_dir: str) -> None:
        super().__init__(name, description, unpack_dir)
        self._logger = None
        self._do_step = None
        self._terminate_requested = ctypes.c_bool()
        self._step_refs = ()

    def _load(self, unzip_dir: str):
        d = self.description
        return FMU3Slave(guid=d.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=d.model_identifier, instanceName=self.name)

    def _instantiate(self, logging_on: bool) -> None:
        def logger(env, status, category, message):
            self._record(int(status), category, message)
        self._logger = logger  # fmpy wraps it; kept alive with the instance
        self._fmu.instantiate(loggingOn=logging_on, logMessage=logger)

    def _bind_step(self) -> None:
        self._do_step = self._fmu._functions["fmi3DoStep"]
        event, early, last = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()
        self._step_refs = (ctypes.byref(event), ctypes.byref(self._terminate_requested),
                           ctypes.byref(early), ctypes.byref(last))
        self._last_successful_time = last
        self._step_outputs = (event, early)  # alive as long as their references

    def _block_args(self, vr_arr, block) -> tuple:
        if block.lengths is not None:  # Binary: the lengths before the values
            return (self._fmu.component, vr_arr, len(vr_arr), block.lengths, block.values,
                    len(block.values))
        return (self._fmu.component, vr_arr, len(vr_arr), block.values, len(block.values))

    def enter_initialization(self, start_time_s: float, stop_time_s: float | None = None) -> None:
        """``fmi3EnterInitializationMode`` with the experiment's times."""
        self.time_s = start_time_s
        self._call("enterInitializationMode", "fmi3EnterInitializationMode",
                   startTime=start_time_s, stopTime=stop_time_s)

    def do_step(self, time_s: float, step_s: float) -> bool:
        """``fmi3DoStep``; ``True`` when the FMU sets ``terminateSimulation`` (at its
        ``lastSuccessfulTime``)."""
        self.time_s = time_s
        status = self._do_step(self._fmu.component, time_s, step_s, True, *self._step_refs)
        if status:
            self._check(status, "fmi3DoStep")
        if self._terminate_requested.value:
            end_s = time_s + step_s
            self.terminate_time_s = min(max(self._last_successful_time.value, time_s), end_s)
            return True
        return False

    def get_state(self):
        """``fmi3GetFMUState``."""
        return self._call("getFMUState", "fmi3GetFMUState")

    def set_state(self, state) -> None:
        """``fmi3SetFMUState``."""
        self._call("setFMUState", "fmi3SetFMUState", state)

    def free_state(self, state) -> None:
        """``fmi3FreeFMUState``."""
        self._call("freeFMUState", "fmi3FreeFMUState", state)

    def serialize_state(self, state) -> bytes:
        """``fmi3SerializedFMUStateSize`` and ``fmi3SerializeFMUState``."""
        return self._call("serializeFMUState", "fmi3SerializeFMUState", state)

    def deserialize_state(self, data: bytes):
        """``fmi3DeserializeFMUState``."""
        return self._call("deserializeFMUState", "fmi3DeserializeFMUState", bytes(data))


class FMI3ModelExchange(ModelExchangeSlave, FMI3Slave):
    """One FMI 3.0 Model Exchange FMU instance, stepped by the master
    (:class:`~walkassist.cosim.fmi.model_exchange.ModelExchangeSlave`), through fmpy's
    ``FMU3Model``."""

    CALLS = {"set_time": "fmi3SetTime", "set_states": "fmi3SetContinuousStates",
             "get_states": "fmi3GetContinuousStates",
             "derivatives": "fmi3GetContinuousStateDerivatives",
             "indicators": "fmi3GetEventIndicators",
             "nominals": "fmi3GetNominalsOfContinuousStates",
             "enter_event_mode": "fmi3EnterEventMode",
             "enter_continuous_time_mode": "fmi3EnterContinuousTimeMode",
             "completed_integrator_step": "fmi3CompletedIntegratorStep"}

    def _load(self, unzip_dir: str):
        d = self.description
        return FMU3Model(guid=d.guid, unzipDirectory=unzip_dir,
                         modelIdentifier=d.model_identifier, instanceName=self.name)

    def _me_counts(self) -> tuple[int, int]:
        """``fmi3GetNumberOfContinuousStates``, ``fmi3GetNumberOfEventIndicators`` (they
        may depend on structural parameters)."""
        nx, nz = ctypes.c_size_t(), ctypes.c_size_t()
        self._me_call_named("fmi3GetNumberOfContinuousStates", ctypes.byref(nx))
        self._me_call_named("fmi3GetNumberOfEventIndicators", ctypes.byref(nz))
        return nx.value, nz.value

    def _me_update_discrete_states(self):
        """``fmi3UpdateDiscreteStates``."""
        more, terminate, nominals, values, defined, = (ctypes.c_bool() for _ in range(5))
        nxt = ctypes.c_double()
        self._me_call_named("fmi3UpdateDiscreteStates", *map(ctypes.byref, (
            more, terminate, nominals, values, defined, nxt)))
        return (more.value, terminate.value, nominals.value or values.value,
                nxt.value if defined.value else None)
