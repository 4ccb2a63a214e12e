"""Observers: read-only watchers of an execution.

An observer is told, in this order: :meth:`Observer.simulation_initialized` once after
the slaves are initialised, :meth:`Observer.step_complete` after every communication
step, :meth:`Observer.event_logged` whenever the master or a component reports an event,
and :meth:`Observer.simulation_ended` exactly once, also when the run failed (then with
the error). :meth:`Observer.close` may be called any number of times. A run that takes
checkpoints asks each observer for its :meth:`Observer.checkpoint_state` and tells it
:meth:`Observer.checkpoint_saved`; a resumed run tells it :meth:`Observer.resumed` before
:meth:`Observer.simulation_initialized`.

Observers get an :class:`ExecutionView`: they may read, never write. The base class has
no-op methods so an observer overrides only the events it needs.

This package holds the interface (here) and the master's observers: :mod:`.mcap_log`
(the MCAP logger, its extensions and sinks) and :mod:`.recorder` (in memory). The live
view and real-time pacing are in :mod:`walkassist.cosim.live`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from operator import itemgetter
from typing import Any, Callable, Mapping, Protocol, Sequence

__all__ = [
    "VariableInfo",
    "ComponentInfo",
    "ExecutionView",
    "Observer",
    "EventLevel",
    "ns_to_s",
    "reader",
    "values_reader",
    "s_to_ns",
]


def s_to_ns(seconds: float) -> int:
    """Seconds to integer nanoseconds, rounded to the nearest nanosecond."""
    return int(round(seconds * 1e9))


def ns_to_s(time_ns: int) -> float:
    """Integer nanoseconds to seconds."""
    return time_ns * 1e-9


class EventLevel:
    """Levels of logged events (the numbers of ``foxglove.Log``)."""

    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


@dataclass(frozen=True)
class VariableInfo:
    """One variable of a component as its modelDescription declares it.

    Attributes
    ----------
    name : str
    type : str
        ``"Real"``, ``"Integer"``, ``"Boolean"``, ``"String"``, ``"Enumeration"`` or
        ``"Binary"``, the kind of the type (FMI 3.0 ``Float32``/``Float64`` are
        ``"Real"``, ``Int8`` ... ``UInt64`` ``"Integer"``; the type itself is ``fmi_type``).
    causality : str
        ``"parameter"``, ``"calculatedParameter"``, ``"input"``, ``"output"``,
        ``"local"`` or ``"independent"``.
    variability : str
    unit : str or None
        Unit symbol, e.g. ``"m/s"``.
    description : str or None
    start : object or None
        Start value from the modelDescription.
    fmi_type : str or None
        The type as declared (FMI 3.0 ``"Float32"``, ``"UInt64"``, ``"Binary"`` ...;
        FMI 2.0 the same as ``type``); ``None``: the same as ``type``.
    shape : tuple of int
        FMI 3.0 arrays: the size of each dimension (the value is then a flat list of
        ``prod(shape)`` values, row-major); ``()`` for a scalar.
    """

    name: str
    type: str
    causality: str
    variability: str = "continuous"
    unit: str | None = None
    description: str | None = None
    start: Any = None
    fmi_type: str | None = None
    shape: tuple[int, ...] = ()


@dataclass(frozen=True)
class ComponentInfo:
    """A component (FMU instance) of the running system.

    Attributes
    ----------
    name : str
        Instance name in the system, e.g. ``"walker"``.
    fmu_path : str
        Path of the ``.fmu`` file.
    model_name, fmi_version, guid, generation_tool : str
    variables : tuple of VariableInfo
        The observed variables, in the order of :meth:`ExecutionView.values`.
    """

    name: str
    fmu_path: str
    model_name: str
    fmi_version: str
    guid: str = ""
    generation_tool: str = ""
    variables: tuple[VariableInfo, ...] = field(default_factory=tuple)


class ExecutionView(Protocol):
    """Read-only view of an execution, handed to observers.

    Attributes
    ----------
    components : Mapping[str, ComponentInfo]
        Components by instance name, in the system's order.
    system_path : str
        The system file (``.ssp``/``.ssd``/folder) that was loaded.
    scenario : str or None
        Name of the scenario, when run as one.
    parameters : Mapping[str, object]
        Every parameter's value, by ``"component.variable"``: those applied before
        initialisation (system, scenario, command line) and the FMUs' own defaults,
        as read back after initialisation.
    step_size_ns : int
        Communication step [ns].
    start_time_ns : int
    stop_time_ns : int or None

    Optional attributes (a view may lack them; observers read them with ``getattr``):

    algorithm_kind : Algorithm or str
        The coupling algorithm as the master runs it (``"gauss-seidel"`` or
        ``"jacobi"``).
    coupling_order : sequence of str
        The component names in the order the algorithm steps them.
    connections : sequence of Connection
        The system's connections, output to input; ``str()`` of each is
        ``"a.x -> b.u"``.
    step_multiples : Mapping[str, int]
        Communication steps per step of each component (multirate; 1 for most).
    plan : CouplingPlan
        The stepping order and the algebraic loops found in the ModelStructure, and
        whether the loops are iterated (:class:`.algorithm.CouplingPlan`).
    stop_reason : str or None
        Why the run ended (:class:`.execution.StopReason`), once it has; None before
        and when it failed.
    """

    components: Mapping[str, ComponentInfo]
    system_path: str
    scenario: str | None
    parameters: Mapping[str, Any]
    step_size_ns: int
    start_time_ns: int
    stop_time_ns: int | None

    def values(self, component: str) -> Sequence[Any]:
        """Current values of ``component``'s observed variables, aligned with
        ``components[component].variables``. The sequence must not be modified."""
        ...

    # Optional, cheaper paths for observers that read the same variables at every step:
    # ``reader(component, names) -> Callable[[], tuple]``, a function of no arguments
    # returning the current values of ``names`` as :meth:`values` has them (see
    # :func:`reader`, which falls back on :meth:`values` for views without it), and
    # ``fingerprint(component, names) -> Callable[[], bytes] | None``, bytes that are
    # equal between two calls exactly when none of the values changed (None when the
    # view cannot tell).


def reader(view: ExecutionView, component: str, names: Sequence[str]) -> Callable[[], tuple]:
    """The view's own ``reader`` of ``names`` of ``component``, else
    :func:`values_reader`."""
    own = getattr(view, "reader", None)
    return own(component, names) if own is not None else values_reader(view, component,
                                                                        names)


def values_reader(view: ExecutionView, component: str,
                  names: Sequence[str]) -> Callable[[], tuple]:
    """A reader of ``names`` of ``component`` built on :meth:`ExecutionView.values`."""
    order = [v.name for v in view.components[component].variables]
    where = [order.index(n) for n in names]
    if len(where) == 1:
        return lambda: (view.values(component)[where[0]],)
    pick = itemgetter(*where)
    return lambda: pick(view.values(component))


class Observer:
    """Base class of observers; every method is a no-op. Usable as a context manager."""

    def simulation_initialized(self, view: ExecutionView, time_ns: int) -> None:
        """The slaves have left initialisation mode; ``view`` shows the values at ``time_ns``."""

    def step_complete(self, view: ExecutionView, step_size_ns: int, time_ns: int) -> None:
        """A communication step of ``step_size_ns`` ended at ``time_ns``."""

    def event_logged(self, time_ns: int, level: int, source: str, message: str) -> None:
        """An event (see :class:`EventLevel`) from ``source`` (a component or ``"master"``)."""

    def simulation_ended(self, view: ExecutionView, time_ns: int,
                         error: BaseException | None) -> None:
        """The run ended at ``time_ns``: normally (``error is None``) or by ``error``."""

    def checkpoint_state(self) -> Any:
        """This observer's own state, for a checkpoint of the run (picklable; taken
        after the step's :meth:`step_complete`), or None: it has none (the default)."""
        return None

    def checkpoint_saved(self, view: ExecutionView, checkpoint: Any) -> None:
        """A checkpoint of the run (a ``recording.format.Checkpoint``) was taken at
        ``checkpoint.time_ns``, after that step's :meth:`step_complete`."""

    def resumed(self, view: ExecutionView, checkpoint: Any, state: Any) -> None:
        """The run continues from ``checkpoint``, before :meth:`simulation_initialized`
        (then at the checkpoint's time); ``state`` is what :meth:`checkpoint_state`
        returned when it was taken (None if this observer was not in that run)."""

    def close(self) -> None:
        """Release resources. Safe to call more than once."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
