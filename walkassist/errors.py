"""The one error family of walkassist.

Every error a user can cause or meet derives from :class:`WalkassistError` and also
from the builtin that fits it, so callers may catch either. Errors carry the context
that locates the fault (``path``, ``component``, ``variable``, ``time``) as fields;
the message is formatted from them. The CLI turns any of them into one line and the
error's ``exit_status``; a traceback means a bug.

This module has no dependency beyond the standard library: it is vendored into the
FMUs together with :mod:`walkassist.models`.
"""

from __future__ import annotations

__all__ = [
    "WalkassistError",
    "ConfigurationError",
    "ParameterError",
    "SystemStructureError",
    "ModelBuildError",
    "FMUError",
    "FMICallError",
    "SimulationError",
    "NonFiniteValueError",
    "ComponentCrashError",
    "StepTimeoutError",
    "RecordingError",
    "PlanningError",
    "PlanningTimeout",
]

#: Exit status for bad input (files, parameters, systems).
EXIT_BAD_INPUT = 2
#: Exit status for a run that started and failed.
EXIT_RUN_FAILED = 1


class WalkassistError(Exception):
    """Root of all walkassist errors.

    Parameters
    ----------
    message : str
        What went wrong, in one sentence.
    path : str, optional
        The file concerned.
    component : str, optional
        The component (FMU instance) concerned, e.g. ``"walker"``.
    variable : str, optional
        The variable concerned, e.g. ``"K_r"``.
    time : float, optional
        Simulation time of the fault [s].
    problems : list of str, optional
        Further problems gathered by a validation; each becomes one line of the message.
    """

    exit_status = EXIT_RUN_FAILED

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        component: str | None = None,
        variable: str | None = None,
        time: float | None = None,
        problems: list[str] | tuple[str, ...] | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else str(path)
        self.component = component
        self.variable = variable
        self.time = time
        self.problems = tuple(problems or ())
        super().__init__(self._format())

    def _format(self) -> str:
        where = []
        if self.path:
            where.append(self.path)
        if self.component and self.variable:
            where.append(f"{self.component}.{self.variable}")
        elif self.component:
            where.append(self.component)
        elif self.variable:
            where.append(self.variable)
        if self.time is not None:
            where.append(f"t={self.time:.6g} s")
        text = f"{': '.join(where)}: {self.message}" if where else self.message
        if self.problems:
            text += "".join(f"\n  - {p}" for p in self.problems)
        return text

    def __reduce__(self):
        # Errors cross process boundaries in sweeps (dask pickles them).
        return (_rebuild, (type(self), str(self), self.__dict__))


def _rebuild(cls, text, state):
    err = cls.__new__(cls)
    Exception.__init__(err, text)
    err.__dict__.update(state)
    return err


class ConfigurationError(WalkassistError, ValueError):
    """Bad input: a file, option, parameter or system that cannot be used."""

    exit_status = EXIT_BAD_INPUT


class ParameterError(ConfigurationError):
    """A parameter value outside its physical or admissible range."""


class SystemStructureError(ConfigurationError):
    """A system description (SSP) that is malformed or inconsistent."""


class ModelBuildError(ConfigurationError):
    """A model that cannot be exported as an FMU (inconsistent variables, ...)."""


class RecordingError(ConfigurationError):
    """A recording (MCAP file) that is missing, unreadable or lacks expected channels."""


class FMUError(WalkassistError, RuntimeError):
    """An FMU that cannot be loaded or used."""

    exit_status = EXIT_BAD_INPUT


class SimulationError(WalkassistError, RuntimeError):
    """A run that started and then failed."""

    exit_status = EXIT_RUN_FAILED


class FMICallError(SimulationError):
    """An FMI function returned error, discard or fatal.

    Parameters
    ----------
    function : str
        The FMI function, e.g. ``"fmi2DoStep"``.
    status : str
        The returned status, e.g. ``"fmi2Error"``.
    """

    def __init__(self, message: str, *, function: str, status: str, **context) -> None:
        self.function = function
        self.status = status
        super().__init__(message, **context)


class NonFiniteValueError(SimulationError):
    """A NaN or infinite value crossed a connection."""


class ComponentCrashError(SimulationError):
    """The worker process of an isolated component died during an FMI call.

    The message is ``"<component>: <function> <what happened> at t = <time> s"``.

    Parameters
    ----------
    function : str
        The FMI function in progress, e.g. ``"fmi2DoStep"`` (``"no FMI call"`` when
        the worker died between calls).
    signal : str or None
        The signal that killed the worker, e.g. ``"SIGSEGV"``.
    exit_code : int or None
        The worker's exit status when it exited instead (not :attr:`exit_status`, the
        CLI's).
    """

    def __init__(self, message: str, *, function: str, signal: str | None = None,
                 exit_code: int | None = None, **context) -> None:
        self.function = function
        self.signal = signal
        self.exit_code = exit_code
        super().__init__(message, **context)

    def _format(self) -> str:
        when = "" if self.time is None else f" at t = {self.time:.2f} s"
        who = f"{self.component}: " if self.component else ""
        what = f"{self.function} {self.message}" if self.function else self.message
        return f"{who}{what}{when}"


class StepTimeoutError(ComponentCrashError):
    """An FMI call of an isolated component did not return within its step timeout
    (the worker process was killed).

    Parameters
    ----------
    timeout : float
        The timeout [s] of wall time.
    """

    def __init__(self, message: str, *, timeout: float, **context) -> None:
        self.timeout = timeout
        super().__init__(message, **context)


class PlanningError(WalkassistError, ArithmeticError):
    """The trajectory planner could not produce a plan (used inside the controller)."""


class PlanningTimeout(PlanningError):
    """The trajectory planner ran out of its time budget (``.decision``: its last iterate)."""
