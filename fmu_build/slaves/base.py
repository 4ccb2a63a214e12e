"""The base of every walkassist FMU class: declared variables, checked inputs, FMI logging.

A slave module in this package (one per FMU, named after the FMU: ``walker.py`` makes
``walker.fmu``) defines exactly one subclass of :class:`SlaveBase` that

- lists its FMI interface in the class attribute ``variables`` (a tuple of
  :class:`Variable`, made with :func:`parameter`, :func:`input_` and :func:`output`);
  each variable is a Python attribute of the same name on the instance;
- implements :meth:`SlaveBase.initialize` (called on leaving initialization mode, after
  all parameters and start values are set) and :meth:`SlaveBase.step` (one communication
  step), both calling plain functions of :mod:`walkassist.models`.

The base class registers the variables with pythonfmu (value reference = position in
``variables``), rejects a non-finite input or parameter and a parameter outside its
declared range with an FMI error whose log message names the variable, and never lets a
non-finite output out (the step fails instead, naming the output). The build
(:mod:`walkassist.fmu_build.build`) writes the modelDescription from the same
declarations: units, descriptions, start values and the input -> output dependencies
(``depends_on``) of the ModelStructure.

This module is vendored into each FMU: relative imports and the standard library only
(plus pythonfmu, which runs every FMU of this kind).
"""

from __future__ import annotations

import math
import pickle
from dataclasses import dataclass
from enum import Enum
from typing import Any, ClassVar

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

from ... import blas
from ...errors import FMUError, NonFiniteValueError, ParameterError, WalkassistError

# The numerics profile (walkassist/blas.py), before the models import numpy: in a process
# that imported it first (a tool that loads the FMU) it is too late, and each instance
# logs a warning naming what runs instead (_numerics_warning).
blas.use_numerics()

__all__ = [
    "VarType",
    "Causality",
    "Variability",
    "Check",
    "Variable",
    "parameter",
    "input_",
    "output",
    "SlaveBase",
    "retain_namespace",
]


class VarType(Enum):
    """FMI 2.0 scalar variable types."""

    REAL = "Real"
    INTEGER = "Integer"
    BOOLEAN = "Boolean"
    STRING = "String"


class Causality(Enum):
    """The FMI 2.0 causalities this project exposes."""

    PARAMETER = "parameter"
    INPUT = "input"
    OUTPUT = "output"


class Variability(Enum):
    """FMI 2.0 variabilities (constant is not used)."""

    FIXED = "fixed"
    TUNABLE = "tunable"
    DISCRETE = "discrete"
    CONTINUOUS = "continuous"


class Check(Enum):
    """Admissible range of a Real parameter or input (all also reject NaN and inf)."""

    FINITE = "finite"
    POSITIVE = "positive"
    NONNEGATIVE = "nonnegative"


@dataclass(frozen=True)
class Variable:
    """One FMI variable of a slave, as declared (and as written to the modelDescription).

    Parameters
    ----------
    name : str
        FMI name, also the instance attribute holding the value; a Python identifier.
    type : VarType
    causality : Causality
    variability : Variability
    start : float, int, bool or str, optional
        Start value; required for parameters and inputs, forbidden for outputs.
    unit : str, optional
        SI unit in FMI notation (``"m/s"``, ``"N.m"``); ``None`` for dimensionless.
    description : str
        One line, stating the unit in words where it helps.
    check : Check, optional
        Admissible range (Real parameters and inputs).
    depends_on : tuple of str, optional
        Outputs only: the inputs this output depends on *directly* (within the same
        communication point, without a step). ``()`` means none.
    min, max : float or int, optional
        Bounds (inclusive, FMI's ``min``/``max``) of a Real or Integer parameter or
        input, written to the modelDescription for importers (the master checks them
        before instantiating; the model's own checks stay where they are). A Real's
        ``check`` also declares one: ``min="0"`` for ``POSITIVE`` and ``NONNEGATIVE``
        (FMI has no exclusive bound; ``POSITIVE`` still rejects 0 itself).
    """

    name: str
    type: VarType
    causality: Causality
    variability: Variability
    start: Any = None
    unit: str | None = None
    description: str = ""
    check: Check | None = None
    depends_on: tuple[str, ...] = ()
    min: float | int | None = None
    max: float | int | None = None

    def bounds(self) -> tuple[float | int | None, float | int | None]:
        """``(min, max)`` as declared in the modelDescription (``None``: unbounded)."""
        lo = self.min
        if lo is None and self.check in (Check.POSITIVE, Check.NONNEGATIVE):
            lo = 0.0
        return lo, self.max


def parameter(name: str, start, unit: str | None, description: str, *,
              type: VarType = VarType.REAL, check: Check | None = Check.FINITE,
              variability: Variability = Variability.FIXED,
              min: float | int | None = None, max: float | int | None = None) -> Variable:
    """Declare a parameter (set before initialization; ``fixed`` by default), with
    optional inclusive bounds ``min``/``max`` (Real and Integer)."""
    if type is not VarType.REAL:
        check = None
    return Variable(name, type, Causality.PARAMETER, variability, start, unit,
                    description, check, min=min, max=max)


def input_(name: str, start, unit: str | None, description: str, *,
           type: VarType = VarType.REAL, check: Check | None = Check.FINITE,
           min: float | int | None = None, max: float | int | None = None) -> Variable:
    """Declare an input (continuous if Real, discrete otherwise), with optional
    inclusive bounds ``min``/``max`` (Real and Integer)."""
    variability = Variability.CONTINUOUS if type is VarType.REAL else Variability.DISCRETE
    if type is not VarType.REAL:
        check = None
    return Variable(name, type, Causality.INPUT, variability, start, unit, description, check,
                    min=min, max=max)


def output(name: str, unit: str | None, description: str, *,
           type: VarType = VarType.REAL, depends_on: tuple[str, ...] = ()) -> Variable:
    """Declare an output; ``depends_on`` lists the inputs with direct feedthrough."""
    variability = Variability.CONTINUOUS if type is VarType.REAL else Variability.DISCRETE
    return Variable(name, type, Causality.OUTPUT, variability, None, unit, description,
                    None, tuple(depends_on))


_PYTHONFMU_TYPE = {VarType.REAL: Real, VarType.INTEGER: Integer,
                   VarType.BOOLEAN: Boolean, VarType.STRING: String}
_PYTHONFMU_CAUSALITY = {Causality.PARAMETER: Fmi2Causality.parameter,
                        Causality.INPUT: Fmi2Causality.input,
                        Causality.OUTPUT: Fmi2Causality.output}
_PYTHONFMU_VARIABILITY = {Variability.FIXED: Fmi2Variability.fixed,
                          Variability.TUNABLE: Fmi2Variability.tunable,
                          Variability.DISCRETE: Fmi2Variability.discrete,
                          Variability.CONTINUOUS: Fmi2Variability.continuous}
#: References held for :func:`retain_namespace`.
_NAMESPACE_REFERENCES: list = []
#: the warning of :func:`_numerics_warning`, found once per process ("" for none)
_NUMERICS_WARNING: list[str] = []


def _numerics_warning() -> str:
    """What this process computes with that the numerics profile does not ask for (the
    portable profile could not pin a process that imported numpy before this FMU), as
    one message; "" when nothing."""
    if not _NUMERICS_WARNING:
        problems = blas.numerics_problems()
        _NUMERICS_WARNING.append(
            "numerics: not the portable profile (numpy was loaded before this FMU), results "
            f"may differ from other machines in the last bits: {'; '.join(problems)} (set "
            f"{blas.PROFILE_VARIABLE}=native to accept the process's own, or load the FMU "
            "in a process that imports numpy after it)" if problems else "")
    return _NUMERICS_WARNING[0]



def retain_namespace(namespace: dict) -> None:
    """Hold one more reference to an FMU entry module's namespace (``globals()``).

    pythonfmu 0.7's loader (``libpythonfmu-export``, constructor of PySlaveInstance)
    executes the entry module's source again on every ``fmi2Instantiate`` with the
    module's ``__dict__`` as globals, and then releases the *borrowed* reference it got
    from ``PyModule_GetDict``: one reference too few per instance, so the namespace is
    freed after the first few instances and the process crashes (heap corruption, seen
    from the second instance on). The generated entry module calls this function at its
    top level, which runs on import and again in each of those executions, so every
    release is matched by one more reference.
    """
    _NAMESPACE_REFERENCES.append(namespace)

_CONVERT = {VarType.REAL: float, VarType.INTEGER: int, VarType.BOOLEAN: bool,
            VarType.STRING: str}


class SlaveBase(Fmi2Slave):
    """Base class of the walkassist FMU classes (see the module docstring).

    Class attributes
    ----------------
    model_name : str
        FMI ``modelName`` (the FMU's file name is the slave module's name).
    model_description : str
        One-line description of the model.
    variables : tuple of Variable
        The FMI interface; value reference = position in this tuple.
    can_get_and_set_fmu_state : bool
        True if :meth:`get_state` / :meth:`set_state` capture the whole internal state
        (beyond the variables' values, which the base saves itself); the build then
        declares ``canGetAndSetFMUstate`` and ``canSerializeFMUstate``.
    state_attributes : tuple of str
        Instance attributes that hold the model's state as Python objects (a
        controller's plan, solver and counters): the default :meth:`get_state` saves a
        pickled copy of each, :meth:`set_state` restores fresh copies. A slave whose
        state is a few numbers overrides the two methods instead.
    restore_failed_step : bool
        A step that fails is undone (the state saved before it restored), so the
        outputs stay those of the last good step; costs a :meth:`get_state` per step.
    """

    model_name: ClassVar[str] = ""
    model_description: ClassVar[str] = ""
    variables: ClassVar[tuple[Variable, ...]] = ()
    can_get_and_set_fmu_state: ClassVar[bool] = False
    state_attributes: ClassVar[tuple[str, ...]] = ()
    restore_failed_step: ClassVar[bool] = True

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.modelName = self.model_name or type(self).__name__
        self.description = self.model_description
        self._initialized = False
        self._failed: str | None = None
        self._getters = {kind: {} for kind in VarType}
        self._setters = {kind: {} for kind in VarType}
        self._real_output_getters = []
        for vr, var in enumerate(self.variables):
            setattr(self, var.name, _default_value(var))
            getter, setter = self._make_getter(var), self._make_setter(var)
            pyvar = _PYTHONFMU_TYPE[var.type](
                var.name,
                start=var.start,
                causality=_PYTHONFMU_CAUSALITY[var.causality],
                variability=_PYTHONFMU_VARIABILITY[var.variability],
                description=var.description or None,
                getter=getter,
                setter=setter,
            )
            self.register_variable(pyvar, nested=False)  # value reference = vr
            self._getters[var.type][vr] = getter
            if setter is not None:
                self._setters[var.type][vr] = setter
            if var.causality is Causality.OUTPUT and var.type is VarType.REAL:
                self._real_output_getters.append((var.name, getter))
        self._real_getters = self._getters[VarType.REAL]

    # -- the slave's own work (override) ---------------------------------------------

    def initialize(self) -> None:
        """Check parameters and compute the initial outputs (override).

        Raise :class:`~walkassist.errors.ParameterError` naming the bad variable.
        """

    def step(self, current_time: float, step_size: float) -> None:
        """Advance from ``current_time`` by ``step_size`` [s] and update the outputs."""
        raise NotImplementedError

    def get_state(self) -> dict:
        """The internal state beyond the variables' values, as a picklable dict that
        later steps do not change (a copy): by default a pickled copy of each of
        :attr:`state_attributes` (override with ``can_get_and_set_fmu_state = True``
        for a cheaper one)."""
        if not self.can_get_and_set_fmu_state:
            raise FMUError("this FMU cannot save its state", component=self.modelName)
        return {name: pickle.dumps(getattr(self, name), protocol=pickle.HIGHEST_PROTOCOL)
                for name in self.state_attributes}

    def set_state(self, state: dict) -> None:
        """Restore a state returned by :meth:`get_state` (after the variables' values)."""
        if not self.can_get_and_set_fmu_state:
            raise FMUError("this FMU cannot restore a state", component=self.modelName)
        for name in self.state_attributes:
            setattr(self, name, pickle.loads(state[name]))

    def start(self, start_time: float) -> None:
        """Called by ``fmi2SetupExperiment`` with the start time [s] (override if needed)."""

    # -- FMI calls (pythonfmu's loader calls these; every one goes through _call) ------

    def setup_experiment(self, start_time, stop_time=None, tolerance=None) -> None:
        self._call(self.start, float(start_time))

    def enter_initialization_mode(self) -> None:
        pass

    def exit_initialization_mode(self) -> None:
        self._call(self._exit_initialization_mode)

    def do_step(self, current_time: float, step_size: float) -> bool:
        return self._call(self._do_step, current_time, step_size)

    def get_real(self, vrs):
        return self._call(self._get, self._real_getters, vrs, VarType.REAL)

    def get_integer(self, vrs):
        return self._call(self._get, self._getters[VarType.INTEGER], vrs, VarType.INTEGER)

    def get_boolean(self, vrs):
        return self._call(self._get, self._getters[VarType.BOOLEAN], vrs, VarType.BOOLEAN)

    def get_string(self, vrs):
        return self._call(self._get, self._getters[VarType.STRING], vrs, VarType.STRING)

    def set_real(self, vrs, values) -> None:
        self._call(self._set, self._setters[VarType.REAL], vrs, values, VarType.REAL)

    def set_integer(self, vrs, values) -> None:
        self._call(self._set, self._setters[VarType.INTEGER], vrs, values, VarType.INTEGER)

    def set_boolean(self, vrs, values) -> None:
        self._call(self._set, self._setters[VarType.BOOLEAN], vrs, values, VarType.BOOLEAN)

    def set_string(self, vrs, values) -> None:
        self._call(self._set, self._setters[VarType.STRING], vrs, values, VarType.STRING)

    def _get_fmu_state(self) -> dict:
        return self._call(self._save)

    def _set_fmu_state(self, state: dict) -> None:
        self._call(self._restore, state)

    # pythonfmu calls these two on the class (fmi2SerializeFMUstate and
    # fmi2DeSerializeFMUstate); its own JSON cannot hold the models' objects
    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict:
        return pickle.loads(state)

    # -- implementation -------------------------------------------------------------------

    def _exit_initialization_mode(self) -> None:
        warning = _numerics_warning()
        if warning:
            self.log(warning, Fmi2Status.warning)
        self.initialize()
        self._check_outputs(None)
        self._initialized = True

    def _do_step(self, current_time: float, step_size: float) -> bool:
        if self._failed is not None:
            raise FMUError(f"stepping after an error ({self._failed})",
                           component=self.modelName, time=current_time)
        if not (step_size > 0.0 and math.isfinite(step_size)):
            raise ParameterError(f"communication step size {step_size!r} must be > 0",
                                 component=self.modelName, time=current_time)
        if not (self.can_get_and_set_fmu_state and self.restore_failed_step):
            self.step(current_time, step_size)
            self._check_outputs(current_time + step_size)
            return True
        before = self.get_state()
        try:
            self.step(current_time, step_size)
            self._check_outputs(current_time + step_size)
        except Exception:
            self.set_state(before)  # the outputs stay those of the last good step
            raise
        return True

    def _get(self, getters, vrs, kind):
        try:
            if kind is VarType.REAL:
                return [float(getters[vr]()) for vr in vrs]
            return [getters[vr]() for vr in vrs]
        except KeyError as err:
            raise FMUError(f"value reference {err.args[0]} is not a {kind.value} variable",
                           component=self.modelName) from None

    def _set(self, setters, vrs, values, kind) -> None:
        for vr, value in zip(vrs, values):
            try:
                setter = setters[vr]
            except KeyError:
                raise FMUError(f"value reference {vr} is not a settable {kind.value} "
                               "variable", component=self.modelName) from None
            setter(value)

    def _save(self) -> dict:
        """The FMU state: every variable's value (parameters, inputs, outputs: tunable
        parameters and inputs set since are part of it), the model's state, and
        whether it is initialised."""
        if not self.can_get_and_set_fmu_state:
            raise FMUError("this FMU cannot save its state", component=self.modelName)
        return {"values": {var.name: getattr(self, var.name) for var in self.variables},
                "walkassist_state": self.get_state(), "initialized": self._initialized}

    def _restore(self, state: dict) -> None:
        if not self.can_get_and_set_fmu_state:
            raise FMUError("this FMU cannot restore a state", component=self.modelName)
        for name, value in state["values"].items():
            setattr(self, name, value)
        self.set_state(state["walkassist_state"])
        self._initialized = bool(state["initialized"])
        self._failed = None

    def _make_getter(self, var: Variable):
        name = var.name
        return lambda: getattr(self, name)

    def _make_setter(self, var: Variable):
        name = var.name
        if var.causality is Causality.OUTPUT:
            return None
        convert = _CONVERT[var.type]
        is_param = var.causality is Causality.PARAMETER
        if var.type is not VarType.REAL:
            return lambda value: setattr(self, name, convert(value))
        check = var.check or Check.FINITE

        def set_real(value):
            value = float(value)
            problem = None
            if not math.isfinite(value):
                problem = f"= {value!r} is not finite"
            elif check is Check.POSITIVE and not value > 0.0:
                problem = f"= {value!r} must be > 0"
            elif check is Check.NONNEGATIVE and not value >= 0.0:
                problem = f"= {value!r} must be >= 0"
            if problem is not None:
                kind = ParameterError if is_param else NonFiniteValueError
                raise kind(f"{name} {problem}; value rejected",
                           component=self.modelName, variable=name)
            setattr(self, name, value)
        return set_real

    def _check_outputs(self, time: float | None) -> None:
        for name, getter in self._real_output_getters:
            value = getter()
            if not math.isfinite(value):
                raise NonFiniteValueError(f"output {name} became {value!r}",
                                          component=self.modelName, variable=name,
                                          time=time)

    def _call(self, fn, *args):
        """Run one FMI call; any exception is logged through FMI and re-raised."""
        try:
            return fn(*args)
        except WalkassistError as err:
            self._fail(err)
        except Exception as err:  # a bug: still an FMI error, never a crash
            self._fail(FMUError(f"{type(err).__name__}: {err}", component=self.modelName))

    def _fail(self, err: WalkassistError):
        """Make the current FMI call fail with ``err``, whose message names the variable.

        pythonfmu's loader turns any exception into ``fmi2Fatal`` and logs
        ``"Fatal py exception encountered: <call>\\n<repr(err)>"`` through the FMI logger,
        so the message reaches the importer. Two pythonfmu 0.7 bugs are worked around
        here: (1) it releases its references to this instance (twice), its class and its
        log queue once in the error path and again in ``fmi2FreeInstance``; the extra
        references below keep them valid (so the instance can still be inspected and
        freed, and nothing is freed twice); (2) messages still queued when an exception
        leaves a call corrupt the heap, so the queue is emptied first.
        """
        self._failed = str(err)
        _NAMESPACE_REFERENCES.extend((self, self, type(self), type(self),
                                      self.log_queue, self.log_queue))
        self.log_queue.clear()
        raise err


def _default_value(var: Variable):
    if var.start is not None:
        return _CONVERT[var.type](var.start)
    return {VarType.REAL: 0.0, VarType.INTEGER: 0, VarType.BOOLEAN: False,
            VarType.STRING: ""}[var.type]
