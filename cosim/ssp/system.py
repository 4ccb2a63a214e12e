"""The system of an SSP 1.0 system structure description, as frozen dataclasses.

A :class:`System` holds its components (:class:`Component`, with their SSD
:class:`Connector` s), the :class:`Connection` s between ``component.variable`` s
(:class:`VariableId`), the parameter values bound to them (:class:`ParameterValue`) and
the master's settings (step size, algorithm, stop signal, step multiples). The reader
(:mod:`.reader`) builds one from SSP files, the writer (:mod:`.writer`) writes one back,
:mod:`.checks` checks one against its FMUs and :mod:`.units` converts between the units
of its connections.

The master's own settings travel in ``org.walkassist.cosim`` annotations (:data:`NS`
``wa``, :data:`ANNOTATION_TYPE`) that other SSP tools ignore (see
``docs/architecture.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Iterable, Mapping
from xml.etree import ElementTree as ET

from ...errors import ConfigurationError
from ..fmi.description import Implementation
from ..fmi.solvers import SolverSpec

__all__ = ["NS", "ANNOTATION_TYPE", "SOLVER_ATTRIBUTES", "VariableId", "Connector",
           "Connection", "ParameterValue", "Component", "System"]

#: XML namespaces of SSP 1.0, and walkassist's annotation namespace.
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "wa": "urn:walkassist:cosim:1",
}
#: ``type`` of the ``ssc:Annotation`` elements holding walkassist's settings.
ANNOTATION_TYPE = "org.walkassist.cosim"
#: The attributes of a component's ``<wa:Solver method=".."/>`` by SolverSpec field.
SOLVER_ATTRIBUTES = {"rtol": "rtol", "atol": "atol", "max_step": "maxStep", "step": "step"}
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")

for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


@dataclass(frozen=True, order=True)
class VariableId:
    """A variable of a component: ``component.variable``."""

    component: str
    variable: str

    def __str__(self) -> str:
        return f"{self.component}.{self.variable}"

    @classmethod
    def parse(cls, text: str) -> "VariableId":
        """``"walker.x"`` -> ``VariableId("walker", "x")`` (split at the first dot)."""
        comp, sep, var = text.partition(".")
        if not sep or not comp or not var:
            raise ConfigurationError(f"expected component.variable, got {text!r}")
        return cls(comp, var)


@dataclass(frozen=True)
class Connector:
    """A connector of a component as the SSD declares it.

    Attributes
    ----------
    name : str
    kind : str
        ``"input"``, ``"output"``, ``"parameter"``, ``"calculatedParameter"``,
        ``"inout"``.
    type : str or None
        ``"Real"``, ``"Integer"``, ``"Boolean"``, ``"String"``, ``"Enumeration"``, or
        ``None`` when the SSD leaves it to the FMU.
    unit : str or None
    """

    name: str
    kind: str
    type: str | None = None
    unit: str | None = None


@dataclass(frozen=True)
class Connection:
    """A connection from an output (``start``) to an input (``end``)."""

    start: VariableId
    end: VariableId

    def __str__(self) -> str:
        return f"{self.start} -> {self.end}"


@dataclass(frozen=True)
class ParameterValue:
    """A value applied to a variable before initialisation.

    Attributes
    ----------
    target : VariableId
    type : str
        SSP type of the value element (``"Real"``, ...).
    value : object
        ``float``, ``int``, ``bool`` or ``str``.
    unit : str or None
    source : str
        The file the value comes from (for messages).
    """

    target: VariableId
    type: str
    value: Any
    unit: str | None = None
    source: str = ""


@dataclass(frozen=True)
class Component:
    """A component (FMU instance) of a system.

    Attributes
    ----------
    name : str
    source : str
        Path of the FMU (resolved against the SSD's folder).
    connectors : tuple of Connector
    step_multiple : int
        The component steps every ``step_multiple`` communication steps (multirate).
    isolated : bool
        Its FMU runs in a worker process of its own (:mod:`.isolation`).
    step_timeout : float or None
        [s] of wall time an FMI call of it may take (isolated components only).
    implementation : Implementation
        The FMI interface it runs through (SSP's ``implementation``; ``ANY``:
        co-simulation where the FMU has it, else Model Exchange).
    solver : SolverSpec or None
        Model Exchange: how the master integrates it (``<wa:Solver/>``; default CVODE).
    """

    name: str
    source: str
    connectors: tuple[Connector, ...] = ()
    step_multiple: int = 1
    isolated: bool = False
    step_timeout: float | None = None
    implementation: Implementation = Implementation.ANY
    solver: SolverSpec | None = None

    def connector(self, name: str) -> Connector | None:
        """The connector called ``name``, or ``None``."""
        for c in self.connectors:
            if c.name == name:
                return c
        return None


@dataclass(frozen=True)
class System:
    """A system of FMU components, their connections and parameter values.

    Attributes
    ----------
    name : str
    path : str
        The file or folder it was read from.
    components : tuple of Component
    connections : tuple of Connection
    parameters : tuple of ParameterValue
        In application order (a later value for the same variable wins).
    start_time : float
        [s]
    stop_time : float or None
        [s]
    step_size : float
        Communication step [s].
    algorithm : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    stop_signal : VariableId or None
        A Boolean output that ends the run when it turns true.
    units : Mapping[str, dict]
        Unit definitions of the SSD (name -> base-unit exponents and factor).
    scenario_text : str or None
        A scenario (manipulators and timed events) as TOML text, carried in the
        annotation ``<wa:Scenario>`` of ``ssd:DefaultExperiment``
        (:func:`walkassist.cosim.scenario.system_scenario` reads it).
    """

    name: str
    path: str
    components: tuple[Component, ...]
    connections: tuple[Connection, ...] = ()
    parameters: tuple[ParameterValue, ...] = ()
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float = 0.01
    algorithm: str = "gauss-seidel"
    stop_signal: VariableId | None = None
    units: Mapping[str, dict] = field(default_factory=dict)
    scenario_text: str | None = None

    def component(self, name: str) -> Component | None:
        """The component called ``name``, or ``None``."""
        for c in self.components:
            if c.name == name:
                return c
        return None

    def parameter_map(self) -> dict[VariableId, ParameterValue]:
        """The effective parameter values (later ones win)."""
        out: dict[VariableId, ParameterValue] = {}
        for p in self.parameters:
            out[p.target] = p
        return out

    def with_parameters(self, values: Iterable[ParameterValue]) -> "System":
        """A copy with ``values`` appended (they win over the existing ones)."""
        return replace(self, parameters=self.parameters + tuple(values))
