"""Algorithms: connect the slaves' variables and step them over one communication step.

:func:`plan_coupling` derives the Gauss-Seidel order from the FMUs' declared
ModelStructure dependencies and finds algebraic loops; :class:`FixedStepAlgorithm`
steps the slaves with a fixed communication step, Gauss-Seidel or Jacobi, each
component every ``step_multiple`` steps (multirate).

Lifecycle, in this order: ``FixedStepAlgorithm(...)``, :meth:`~FixedStepAlgorithm.initialize`,
:meth:`~FixedStepAlgorithm.do_step` (repeated). Values move through precomputed
:class:`~walkassist.cosim.fmi.slave.ValueBlock` buffers: per FMU and step, one write per
input type and one read per observed type.
"""

from __future__ import annotations

import ctypes
import functools
from array import array
from dataclasses import dataclass
from enum import Enum, StrEnum
from operator import itemgetter
from typing import Callable, Mapping, Sequence

import numpy as np

from ..errors import ConfigurationError, NonFiniteValueError
from .fmi.description import SlaveDescription
from .fmi.slave import Slave
from .ssp.system import Connection, System, VariableId

__all__ = ["Algorithm", "LoopSolver", "CouplingPlan", "plan_coupling", "FixedStepAlgorithm"]

#: The order of the observed blocks: by the type's kind (Real, Integer, Enumeration,
#: Boolean, String, Binary), FMI 3.0's types of a kind in this order.
_TYPES = ("Real", "Float64", "Float32", "Integer", "Int8", "UInt8", "Int16", "UInt16",
          "Int32", "UInt32", "Int64", "UInt64", "Enumeration", "Boolean", "String", "Binary")
#: Types whose values are floating-point numbers (checked for NaN/Inf on connections).
_FLOATS = frozenset(("Real", "Float64", "Float32"))
#: Types whose buffers hold pointers (no fingerprints, no tuple readers).
_POINTERS = frozenset(("String", "Binary"))


class Algorithm(str, Enum):
    """Co-simulation algorithms."""

    GAUSS_SEIDEL = "gauss-seidel"
    JACOBI = "jacobi"

    @classmethod
    def parse(cls, value: "Algorithm | str") -> "Algorithm":
        """``"jacobi"`` -> ``Algorithm.JACOBI``; :class:`ConfigurationError` otherwise."""
        return _parse(cls, value, "algorithm")


def _parse(cls, value, what: str):
    """The member of the Enum ``cls`` of ``value``, or a ConfigurationError naming
    ``what`` and the choices."""
    try:
        return cls(value)
    except ValueError:
        raise ConfigurationError(f"unknown {what} {value!r}; choose "
                                 f"{' or '.join(m.value for m in cls)}") from None


class LoopSolver(StrEnum):
    """How an algebraic loop's coupled inputs are solved within a communication step."""

    #: Gauss-Seidel repeated from the saved states until the inputs stop changing
    FIXED_POINT = "fixed-point"
    #: Newton's method on the residual "input - the value its connection gives", with a
    #: Jacobian by forward differences (one step of the loop's FMUs per coupled input)
    NEWTON = "newton"

    @classmethod
    def parse(cls, value: "LoopSolver | str") -> "LoopSolver":
        """``"newton"`` -> ``LoopSolver.NEWTON``; :class:`ConfigurationError` otherwise."""
        return _parse(cls, value, "loop solver")


@dataclass(frozen=True)
class CouplingPlan:
    """How the components are coupled.

    Attributes
    ----------
    order : tuple of str
        Gauss-Seidel stepping order (component names).
    loops : tuple of tuple of str
        Algebraic loops: cycles of components joined by declared direct feedthrough,
        each as the component names in the cycle.
    undeclared_loops : tuple of tuple of str
        Cycles that exist only because an FMU declares no output dependencies (FMI
        then assumes every output depends on every input); broken with a one-step
        delay.
    iterate : bool
        Whether the loops are iterated to a fixed point (every FMU in them can get and
        set its state).
    """

    order: tuple[str, ...]
    loops: tuple[tuple[str, ...], ...] = ()
    undeclared_loops: tuple[tuple[str, ...], ...] = ()
    iterate: bool = False

    def messages(self) -> list[str]:
        """One line per algebraic loop, for the run's warnings."""
        out = []
        for loop in self.loops:
            how = "iterated to a fixed point" if self.iterate else \
                "not iterated (an FMU cannot get/set its state): broken with a one-step delay"
            out.append(f"algebraic loop {' -> '.join(loop + loop[:1])}: {how}")
        return out

    def notes(self) -> list[str]:
        """One line per possible loop (undeclared dependencies), for the run's log."""
        out = []
        for loop in self.undeclared_loops:
            out.append(f"possible algebraic loop {' -> '.join(loop + loop[:1])}: FMUs declare "
                       "no output dependencies; broken by the Gauss-Seidel order")
        return out


def _sccs(nodes: Sequence[str], edges: Mapping[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ()), key=nodes.index):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            out.append(sorted(comp, key=nodes.index))

    for v in nodes:
        if v not in index:
            visit(v)
    return out


def plan_coupling(system: System, descriptions: Mapping[str, SlaveDescription]) -> CouplingPlan:
    """Derive the stepping order and the algebraic loops from the ModelStructure.

    An edge A -> B exists when an output of A drives an input of B on which some output
    of B depends directly. Gauss-Seidel steps A before B. Ties keep the system's order.
    """
    names = [c.name for c in system.components]
    declared: dict[str, set[str]] = {n: set() for n in names}
    assumed: dict[str, set[str]] = {n: set() for n in names}
    for c in system.connections:
        d = descriptions[c.end.component]
        outputs = d.by_causality("output")
        undeclared = any(o.dependencies is None for o in outputs)
        feeds = any(o.dependencies is not None and c.end.variable in o.dependencies
                    for o in outputs)
        if feeds:
            declared[c.start.component].add(c.end.component)
        elif undeclared and outputs:
            assumed[c.start.component].add(c.end.component)
    both = {n: declared[n] | assumed[n] for n in names}
    loops, undeclared_loops = [], []
    for comp in _sccs(names, declared):
        if len(comp) > 1 or comp[0] in declared[comp[0]]:
            loops.append(tuple(comp))
    for comp in _sccs(names, both):
        if (len(comp) > 1 or comp[0] in both[comp[0]]) and not any(
                set(comp) <= set(lp) for lp in loops):
            undeclared_loops.append(tuple(comp))
    # Kahn's algorithm on declared edges; cycles broken in system order.
    indeg = {n: 0 for n in names}
    for a in names:
        for b in declared[a]:
            if b != a:
                indeg[b] += 1
    order: list[str] = []
    remaining = list(names)
    while remaining:
        ready = [n for n in remaining if indeg[n] == 0]
        pick = ready[0] if ready else remaining[0]
        order.append(pick)
        remaining.remove(pick)
        for b in declared[pick]:
            if b in remaining:
                indeg[b] -= 1
    in_loops = {n for lp in loops for n in lp}
    iterate = bool(loops) and all(descriptions[n].can_get_and_set_state for n in in_loops)
    return CouplingPlan(tuple(order), tuple(loops), tuple(undeclared_loops), iterate)


def _relative(current: Sequence[float], previous: Sequence[float]) -> float:
    """The largest change from ``previous`` to ``current``, relative as the loop
    tolerance is (``|a - b| / (1 + |b|)``)."""
    return max((abs(a - b) / (1.0 + abs(b)) for a, b in zip(current, previous)), default=0.0)


def _is_float(buffer) -> bool:
    return getattr(buffer, "_type_", None) in (ctypes.c_double, ctypes.c_float)


def _converted(src, j: int, factor: float, offset: float) -> float:
    return src[j] * factor + offset


def _single(buffer, position: int) -> tuple:
    return (buffer[position],)


class _Port:
    """Per-component buffers: observed blocks (read) and input blocks (write)."""

    __slots__ = ("slave", "name", "multiple", "observed", "observed_names", "inputs",
                 "links", "real_links", "strings", "static_values", "value_time", "copies",
                 "conversions",
                 "real_inputs", "reads", "writes", "concurrent", "modified")

    def __init__(self, slave: Slave, multiple: int) -> None:
        self.slave = slave
        self.name = slave.name
        self.multiple = multiple
        d = slave.description
        self.observed: list = []      # ValueBlocks read every step
        self.strings = None           # ValueBlock of string outputs/locals
        self.observed_names: list[str] = []
        by_type: dict[str, list[str]] = {}
        for v in d.variables:
            if v.fmi_type in _POINTERS and v.causality not in ("output", "local"):
                continue
            by_type.setdefault(v.fmi_type, []).append(v.name)
        for t in _TYPES:
            if t in by_type:
                blk = slave.block(by_type[t], t)
                self.observed.append(blk)
                if t == "String":
                    self.strings = blk
        self.inputs: list = []
        self.links: list = []         # (input block, [(i, src values, j), ...])
        self.real_links: list = []    # (dst values, i, start, end, src port) for NaN checks
        self.static_values = None
        self.value_time = 0.0         # simulation time of the values in ``observed`` [s]
        self.copies: list = []        # flat (dst values, i, src values, j)
        self.conversions: list = []   # (dst values, i, src values, j, factor, offset)
        self.real_inputs: list = []   # the float input buffers (NaN/Inf check in one sum each)
        self.reads: list = []         # bound ValueBlock.read of the observed blocks
        self.writes: list = []        # bound ValueBlock.write of the input blocks
        self.modified: list = []      # (dst values, i, src values, j, modify): manipulated
        # steps split in begin_step/end_step (an isolated slave): Jacobi overlaps them
        self.concurrent = hasattr(slave, "begin_step")


class FixedStepAlgorithm:
    """Fixed-step co-simulation algorithm (Gauss-Seidel or Jacobi, multirate).

    Parameters
    ----------
    system : System
    slaves : Mapping[str, Slave]
        Instantiated slaves by component name.
    plan : CouplingPlan
    algorithm : Algorithm
    step_size_ns : int
        Communication step [ns].
    conversions : Mapping[Connection, (float, float)], optional
        Connections whose value is converted on the way (units, SSP 1.0):
        ``end = factor * start + offset`` (see :func:`.system.connection_conversions`).
    loop_solver : LoopSolver
        How algebraic loops are solved (when the plan iterates them).
    max_iterations, tolerance
        Of the loop solver: at most this many iterations per step; converged when every
        coupled input changes by at most ``tolerance * (1 + |value|)`` (fixed point) or
        its residual is that small (Newton).

    Attributes
    ----------
    iterations : int
        Iterations of the loop solver over the run (fixed point: passes; Newton: Newton
        steps).
    evaluations : int
        Steps of the loop's FMUs the loop solver made (a Newton step costs one per
        coupled input more than a pass).
    loop_steps, unconverged_steps : int
        Communication steps in which the loop was solved, and those of them that ended
        at ``max_iterations`` without converging.
    max_residual : float
        The largest residual (relative, as ``tolerance``) a step ended with.
    """

    def __init__(self, system: System, slaves: Mapping[str, Slave], plan: CouplingPlan, *,
                 algorithm: Algorithm, step_size_ns: int, max_iterations: int = 20,
                 tolerance: float = 1e-10,
                 conversions: Mapping[Connection, tuple[float, float]] | None = None,
                 loop_solver: LoopSolver | str = LoopSolver.FIXED_POINT) -> None:
        self.system = system
        self.algorithm = Algorithm.parse(algorithm)
        self.step_size_ns = int(step_size_ns)
        self.plan = plan
        conversions = conversions or {}
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        self.loop_solver = LoopSolver.parse(loop_solver)
        self.iterations = self.evaluations = 0
        self.loop_steps = self.unconverged_steps = 0
        self.max_residual = 0.0
        mult = {c.name: c.step_multiple for c in system.components}
        order = plan.order if self.algorithm is Algorithm.GAUSS_SEIDEL else \
            tuple(c.name for c in system.components)
        self.ports: dict[str, _Port] = {n: _Port(slaves[n], mult[n]) for n in order}
        self._order = [self.ports[n] for n in order]
        self._index = 0
        # locate every variable's slot (block, first value, number of values)
        slot: dict[VariableId, tuple] = {}
        for port in self._order:
            for blk in port.observed:
                for nm, off, size in zip(blk.names, blk.offsets, blk.sizes):
                    slot[VariableId(port.name, nm)] = (blk, off, size)
        self._slot = slot
        self._links: dict[VariableId, tuple] = {}  # input -> (port, its copy)
        by_end: dict[str, dict[str, list]] = {}
        for c in system.connections:
            t = slaves[c.end.component].description.variable(c.end.variable).fmi_type
            by_end.setdefault(c.end.component, {}).setdefault(t, []).append(c)
        for port in self._order:
            for t, conns in by_end.get(port.name, {}).items():
                blk = port.slave.block([c.end.variable for c in conns], t)
                links = []
                for c, off in zip(conns, blk.offsets):
                    src_blk, j, size = slot[c.start]
                    conversion = conversions.get(c)
                    if size == 1:  # a scalar input: manipulators may modify it
                        self._links[c.end] = (port, (blk.values, off, src_blk.values, j))
                    for k in range(size):  # an array connected whole, value by value
                        if conversion is not None:
                            port.conversions.append((blk.values, off + k, src_blk.values,
                                                     j + k, *conversion))
                        else:
                            links.append((off + k, src_blk.values, j + k))
                        if blk.lengths is not None:
                            port.copies.append((blk.lengths, off + k, src_blk.lengths, j + k))
                        if t in _FLOATS:
                            port.real_links.append((blk.values, off + k, c.start, c.end,
                                                    self.ports[c.start.component]))
                port.inputs.append(blk)
                port.links.append((blk, links))
                port.copies.extend((blk.values, i, src, j) for i, src, j in links)
                port.writes.append(blk.write)
                if t in _FLOATS:
                    port.real_inputs.append(blk.values)
        for port in self._order:
            port.reads = [blk.read for blk in port.observed]
        self._gauss_seidel = self.algorithm is Algorithm.GAUSS_SEIDEL

    @property
    def order(self) -> tuple[str, ...]:
        """The component names in stepping order: the plan's for Gauss-Seidel, the
        system's for Jacobi (whose components all read the outputs of the step before)."""
        return tuple(port.name for port in self._order)

    # -- initialisation -------------------------------------------------------------
    def initialize(self, start_time_ns: int, stop_time_ns: int | None) -> None:
        """Enter and leave initialisation mode, propagating connected values.

        The parameters must already be set (the execution does that)."""
        t0 = start_time_ns * 1e-9
        t1 = None if stop_time_ns is None else stop_time_ns * 1e-9
        for port in self._order:
            port.slave.enter_initialization(t0, t1)
        for _ in range(2):  # two passes settle values through feedback connections
            for port in self._order:
                self._read(port)
            for port in self._order:
                self._transfer(port, t0, check=False)
        for port in self._order:
            port.slave.exit_initialization()
        for port in self._order:
            self._read(port)
        # Many FMUs (pythonfmu's among them) calculate their outputs only on leaving
        # initialisation: hand those to the connected inputs now, so that the values at
        # t0 are consistent and Jacobi's first step uses the initial outputs.
        for port in self._order:
            self._transfer(port, t0)
        for port in self._order:
            self._read(port)
            port.value_time = t0
        self._index = 0

    # -- stepping -------------------------------------------------------------------
    def do_step(self, time_ns: int) -> bool:
        """One communication step from ``time_ns``.

        Returns
        -------
        bool
            ``True`` when a slave asked to terminate the simulation.
        """
        h_ns = self.step_size_ns
        k = self._index
        self._index += 1
        if self.plan.iterate:
            if self.loop_solver is LoopSolver.NEWTON:
                return self._newton_step(time_ns, k)
            return self._iterated_step(time_ns, k)
        t = time_ns * 1e-9
        terminate = False
        transfer = self._transfer
        if self._gauss_seidel:
            for i, port in enumerate(self._order):
                m = port.multiple
                if k % m:
                    continue
                transfer(port, t)
                if port.concurrent:
                    # the next isolated slave to step polls while this one steps; this
                    # one's worker blocks after its step unless it is that next one
                    after = self._next_concurrent(i, k)
                    port.slave.begin_step(t, (h_ns * m) * 1e-9, stay_awake=after is port)
                    if after is not None and after is not port:
                        after.slave.wake()
                    terminate |= port.slave.end_step()
                else:
                    terminate |= port.slave.do_step(t, (h_ns * m) * 1e-9)
                for read in port.reads:
                    read()
                port.value_time = (time_ns + h_ns * m) * 1e-9
        else:
            active = [p for p in self._order if not k % p.multiple]
            for port in active:
                transfer(port, t)
            # slaves that can step concurrently (isolated ones) start, the others step,
            # then the started ones are waited for
            started = [p for p in active if p.concurrent]
            for port in started:
                port.slave.begin_step(t, (h_ns * port.multiple) * 1e-9)
            for port in active:
                if not port.concurrent:
                    terminate |= port.slave.do_step(t, (h_ns * port.multiple) * 1e-9)
            for port in started:
                terminate |= port.slave.end_step()
            for port in active:
                for read in port.reads:
                    read()
                port.value_time = (time_ns + h_ns * port.multiple) * 1e-9
        return terminate

    def _next_concurrent(self, i: int, k: int) -> "_Port | None":
        """The port of the next slave stepped concurrently (isolated) after port ``i``
        in step ``k`` of Gauss-Seidel: later in step ``k``, else in step ``k + 1``
        (possibly port ``i`` itself); None if there is none."""
        order = self._order
        for port in order[i + 1:]:
            if port.concurrent and not k % port.multiple:
                return port
        for port in order:
            if port.concurrent and not (k + 1) % port.multiple:
                return port
        return None

    def _iterated_step(self, time_ns: int, k: int) -> bool:
        """Gauss-Seidel repeated from saved states until the coupled inputs converge."""
        t = time_ns * 1e-9
        active = [p for p in self._order if not k % p.multiple]
        states = [(p, p.slave.get_state()) for p in active]
        try:
            previous = None
            change = 0.0
            for it in range(self.max_iterations):
                terminate = self._pass(active, time_ns)
                current = [v for p in active for blk in p.inputs if blk.type in _FLOATS
                           for v in blk.values]
                self.iterations += 1
                self.evaluations += 1
                if previous is not None:
                    change = _relative(current, previous)
                    if change <= self.tolerance:
                        break
                previous = current
                if it + 1 < self.max_iterations:
                    for p, s in states:
                        p.slave.set_state(s)
            self._solved(change)
            return terminate
        finally:
            for p, s in states:
                p.slave.free_state(s)

    def _pass(self, active: Sequence[_Port], time_ns: int, values=None) -> bool:
        """Step ``active`` once from ``time_ns`` in order, each with its inputs
        transferred, and the coupled ones of ``values`` (``{port: [(buffer, index,
        value)]}``) over them."""
        t = time_ns * 1e-9
        terminate = False
        for port in active:
            self._transfer(port, t)
            if values and port in values:
                for dst, i, value in values[port]:
                    dst[i] = value
                for write in port.writes:
                    write()
            terminate |= port.slave.do_step(t, (self.step_size_ns * port.multiple) * 1e-9)
            for blk in port.observed:
                blk.read()
            port.value_time = (time_ns + self.step_size_ns * port.multiple) * 1e-9
        return terminate

    def _coupled(self, active: Sequence[_Port]) -> list[tuple]:
        """The coupled inputs of an algebraic loop: the float inputs of the loops'
        components whose connection starts at another of them, as ``(port, buffer,
        index, value)`` with ``value()`` what the connection gives it now."""
        in_loops = {n for lp in self.plan.loops for n in lp}
        ports = [p for p in active if p.name in in_loops]
        sources = {id(blk.values) for p in ports for blk in p.observed}
        out = []
        for port in ports:
            for dst, i, src, j in port.copies:
                if id(src) in sources and _is_float(dst):
                    out.append((port, dst, i, functools.partial(src.__getitem__, j)))
            for dst, i, src, j, factor, offset in port.conversions:
                if id(src) in sources and _is_float(dst):
                    out.append((port, dst, i, functools.partial(_converted, src, j, factor,
                                                                offset)))
        return out

    def _newton_step(self, time_ns: int, k: int) -> bool:
        """Newton's method on the coupled inputs ``u``: ``r(u) = G(u) - u``, ``G`` the
        values the connections give after a step of every active component with the
        inputs ``u``; the Jacobian of ``G`` by forward differences."""
        active = [p for p in self._order if not k % p.multiple]
        coupled = self._coupled(active)
        states = [(p, p.slave.get_state()) for p in active]

        def evaluate(u, restore: bool):
            if restore:
                for p, s in states:
                    p.slave.set_state(s)
            values: dict = {}
            for (port, dst, i, _), value in zip(coupled, u):
                values.setdefault(port, []).append((dst, i, value))
            self.evaluations += 1
            terminate = self._pass(active, time_ns, values)
            return terminate, np.array([get() for *_, get in coupled])

        try:
            u = np.array([get() for *_, get in coupled])  # the outputs at the step's start
            n = len(u)
            restore = False
            residual = 0.0
            for it in range(self.max_iterations):
                terminate, g = evaluate(u, restore)
                restore = True
                self.iterations += 1
                r = g - u
                residual = float(np.max(np.abs(r) / (1.0 + np.abs(u)))) if n else 0.0
                if residual <= self.tolerance or it + 1 == self.max_iterations:
                    break
                jac = np.empty((n, n))
                for j in range(n):
                    du = 1e-7 * max(1.0, abs(u[j]))
                    up = u.copy()
                    up[j] += du
                    jac[:, j] = (evaluate(up, True)[1] - g) / du
                try:
                    u = u + np.linalg.solve(np.eye(n) - jac, r)
                except np.linalg.LinAlgError:  # singular: a fixed-point update instead
                    u = g
            self._solved(residual)
            return terminate
        finally:
            for p, s in states:
                p.slave.free_state(s)

    def _solved(self, residual: float) -> None:
        """Count a step whose loop ended with ``residual``."""
        self.loop_steps += 1
        self.max_residual = max(self.max_residual, residual)
        if residual > self.tolerance:
            self.unconverged_steps += 1

    def loop_report(self) -> dict | None:
        """The loop solver's figures over the run (JSON-ready), or None without an
        iterated loop."""
        if not self.plan.iterate:
            return None
        return {"solver": self.loop_solver.value, "steps": self.loop_steps,
                "iterations": self.iterations, "evaluations": self.evaluations,
                "unconverged_steps": self.unconverged_steps,
                "max_residual": self.max_residual}

    # -- checkpoints ----------------------------------------------------------------
    def save_state(self) -> dict:
        """The algorithm's own state between two steps (for a checkpoint; the slaves'
        states are saved by their FMUs): the step counter of multirate, every
        component's observed values (the outputs the next step hands on) and their
        time. Plain Python values."""
        return {"index": self._index, "iterations": self.iterations,
                "loop_counts": (self.evaluations, self.loop_steps, self.unconverged_steps,
                                self.max_residual),
                "ports": {port.name: (port.value_time,
                                      [None if blk.type in _POINTERS else list(blk.values)
                                       for blk in port.observed])
                          for port in self._order}}

    def restore_state(self, state: dict) -> None:
        """Restore :meth:`save_state`'s state, after the slaves' states were restored
        (String and Binary values are read from the slaves again)."""
        self._index = int(state["index"])
        self.iterations = int(state["iterations"])
        (self.evaluations, self.loop_steps, self.unconverged_steps,
         self.max_residual) = state["loop_counts"]
        for port in self._order:
            value_time, blocks = state["ports"][port.name]
            port.value_time = value_time
            for blk, values in zip(port.observed, blocks):
                if values is None:
                    blk.read()
                else:
                    blk.values[:] = values

    # -- values ---------------------------------------------------------------------
    @staticmethod
    def _read(port: _Port) -> None:
        for blk in port.observed:
            blk.read()

    @staticmethod
    def _transfer(port: _Port, t: float, check: bool = True) -> None:
        for dst, i, src, j in port.copies:
            dst[i] = src[j]
        for dst, i, src, j, factor, offset in port.conversions:
            dst[i] = src[j] * factor + offset
        for dst, i, src, j, modify in port.modified:
            dst[i] = modify(src[j])
        if check:
            for buffer in port.real_inputs:
                total = sum(buffer)  # NaN and Inf survive the sum: one check
                if total - total != 0.0:
                    for dst, i, start, end, src in port.real_links:
                        x = dst[i]
                        if x - x != 0.0:
                            raise NonFiniteValueError(
                                f"non-finite value {x} on connection {start} -> {end}",
                                component=start.component, variable=start.variable,
                                time=src.value_time)
        for write in port.writes:
            write()

    def modify_input(self, variable: VariableId, modify: Callable[[float], float], *,
                     initial: float = 0.0):
        """From now on, hand the Real input ``variable`` ``modify(value)`` instead of its
        connection's value (a manipulator's modifier, :mod:`.manipulator`).

        Parameters
        ----------
        variable : VariableId
            A Real input, connected or not (once per input).
        modify : callable(float) -> float
        initial : float
            For an unconnected input: the value set on it so far.

        Returns
        -------
        array or None
            For an unconnected input, the one-element buffer holding the value set on it
            (what ``modify`` receives; setting the input writes there); else None.
        """
        found = self._links.get(variable)
        if found is not None:
            port, copy = found
            if copy in port.copies:
                port.copies.remove(copy)
                port.modified.append((*copy, modify))
                return None
            # a connection converting units: the modifier gets the converted value
            dst, i, src, j = copy
            conv = next(e for e in port.conversions if e[0] is dst and e[1] == i)
            port.conversions.remove(conv)
            factor, offset = conv[4], conv[5]
            port.modified.append((dst, i, src, j, lambda x: modify(x * factor + offset)))
            return None
        port = self.ports[variable.component]
        blk = port.slave.block([variable.variable],
                               port.slave.description.variable(variable.variable).fmi_type)
        held = array("d", [float(initial)])
        port.modified.append((blk.values, 0, held, 0, modify))
        port.writes.append(blk.write)
        return held

    def values(self, component: str) -> list:
        """Observed values of ``component`` (aligned with :meth:`observed_names`; an
        array's as a list, Binary as ``bytes``)."""
        port = self.ports[component]
        out: list = []
        for blk in port.observed:
            if blk.arrays or blk.type in ("String", "Boolean", "Binary"):
                out.extend(blk.python_values())
            else:
                out += blk.values[:]  # a ctypes slice is a list at once, not per item
        return out

    def reader(self, component: str, names: Sequence[str]) -> Callable[[], tuple] | None:
        """A function of no arguments that returns the current values of ``names``
        (observed variables of ``component``) as a tuple, as :meth:`values` has them,
        straight from their buffer (by one C-level call for numbers); None unless the
        names are all scalars in one block, or for Strings and Binaries."""
        slots = [self._slot[VariableId(component, n)] for n in names]
        blk = slots[0][0]
        if (any(b is not blk for b, _, _ in slots) or blk.type in _POINTERS
                or any(blk.names.index(n) in blk.arrays for n in names)):
            return None
        buffer = blk.values
        positions = [j for _, j, _ in slots]
        pick = (functools.partial(_single, buffer, positions[0]) if len(positions) == 1
                else functools.partial(itemgetter(*positions), buffer))
        if blk.type == "Boolean":  # fmi2Boolean is an int
            return lambda: tuple(map(bool, pick()))
        return pick

    def fingerprint(self, component: str, names: Sequence[str]) -> Callable[[], bytes] | None:
        """A function of no arguments returning the bytes of the buffer that holds
        ``names``: equal between two calls exactly when no value changed (a NaN
        included). None unless the names are one consecutive run of one buffer (in
        order), or for Strings and Binaries (buffers of pointers)."""
        slots = [self._slot[VariableId(component, n)] for n in names]
        blk, start, _ = slots[0]
        end = start
        for b, j, size in slots:
            if b is not blk or j != end:
                return None
            end = j + size
        if blk.type in _POINTERS:
            return None
        raw = memoryview(blk.values).cast("B")
        size = raw.nbytes // len(blk.values)
        region = slice(start * size, end * size)
        return lambda: raw[region].tobytes()

    def observed_names(self, component: str) -> list[str]:
        """Names of ``component``'s observed variables, in :meth:`values` order."""
        return [n for blk in self.ports[component].observed for n in blk.names]

    def value_slot(self, vid: VariableId):
        """``(ctypes array, index)`` holding ``vid``'s current value (its first, for an
        array)."""
        blk, j, _ = self._slot[vid]
        return blk.values, j
