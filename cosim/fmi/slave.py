"""Slaves: the interface of a loaded model instance, and the code its FMI bindings share.

:class:`Slave` is what the algorithm and the execution see of a model: one instance, with
this lifecycle, in this order::

    slave = load_slave("walker", "build/fmus/walker.fmu", unpack_dir=tmp)  # instantiated
    slave.set_values({...})             # parameters and start values
    slave.enter_initialization(start_time_s, stop_time_s)
    slave.exit_initialization()
    blk = slave.block(names, "Real")    # value buffers, made once
    slave.do_step(t_s, h_s)             # repeated; blk.read() / blk.write() around it
    slave.get_state() / set_state(s) / free_state(s)   # optional (algebraic loops)
    slave.terminate()
    slave.close()                       # frees the instance; safe to call twice

A :class:`Slave` is a context manager (leaving it calls :meth:`Slave.close`). Values
move through :class:`ValueBlock` buffers: a fixed list of variables of one type, a ctypes
array the algorithm copies between, one :meth:`~ValueBlock.read` or
:meth:`~ValueBlock.write` per list. :meth:`Slave.set_values` and :meth:`Slave.get_values`
(by name, not for the hot path) are built on blocks.

One binding per FMI version implements it (as FMPy does, on a shared :class:`FMUSlave`):
:class:`~walkassist.cosim.fmi.fmi2.FMI2Slave`, :class:`~walkassist.cosim.fmi.fmi3.FMI3Slave`;
:func:`~walkassist.cosim.fmi.importer.load_slave` picks the one an FMU needs. These three
modules are the only ones of walkassist that call FMI. :class:`FMUSlave` checks every
status: ``warning`` is logged (:attr:`Slave.messages`), ``discard``, ``error`` and
``fatal`` raise :class:`~walkassist.errors.FMICallError` carrying the component, the FMI
function, the status and the simulation time, with the FMU's last log messages in the text.
"""

from __future__ import annotations

import abc
import ctypes
import itertools
import logging
import os
from typing import Any, ClassVar, Sequence

from fmpy import extract
from fmpy.fmi1 import FMICallException

from ...errors import ConfigurationError, FMICallError, FMUError
from ..observer import EventLevel
from .description import SlaveDescription

__all__ = ["Slave", "ValueBlock", "FMUSlave", "FMUBlock", "DISCARD"]

_log = logging.getLogger(__name__)

#: FMI status names by code (FMI 2.0; FMI 3.0 uses the first five).
_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_WARNING = 1
#: The FMI status code of ``discard`` (FMI 2.0 and 3.0).
DISCARD = 2


class ValueBlock(abc.ABC):
    """Buffer for a fixed list of variables of one type of one slave.

    Attributes
    ----------
    names : tuple of str
    type : str
        The variables' type as declared (``"Real"`` in FMI 2.0, ``"Float32"`` in
        FMI 3.0, ...): one get/set call family.
    values : ctypes array, shape (sum(sizes),)
        The values, an array variable's (row-major) in consecutive elements:
        :meth:`read` fills it, :meth:`write` sends it. The algorithm copies between the
        blocks' arrays and reads their bytes (fingerprints), so it is a ctypes array of
        the type's C type (``c_double`` for ``Float64``, ``POINTER(c_uint8)`` for
        ``Binary``).
    sizes : tuple of int
        Number of values of each variable (1 for a scalar).
    offsets : tuple of int
        Position of each variable's first value in :attr:`values`.
    lengths : ctypes array of c_size_t or None
        ``Binary``: the length of each value [bytes]; else ``None``.
    """

    __slots__ = ("names", "type", "values", "sizes", "offsets", "lengths", "arrays", "_keep")

    def _layout(self, names: Sequence[str], type_: str, sizes: Sequence[int], ctype, *,
                arrays: Sequence[int] = (), values=None) -> None:
        """Set the attributes of a block of ``names`` of ``sizes`` values of ``ctype``,
        the variables at the positions ``arrays`` being arrays; ``values``: a ctypes
        array of ``sum(sizes)`` of them to use (default: a new one)."""
        self.names = tuple(names)
        self.arrays = frozenset(arrays)
        self.type = type_
        self.sizes = tuple(sizes)
        self.offsets = tuple(itertools.accumulate((0,) + self.sizes[:-1]))
        n = sum(self.sizes)
        self.values = (ctype * n)() if values is None else values
        self.lengths = (ctypes.c_size_t * n)() if type_ == "Binary" else None
        self._keep: dict[int, Any] = {}  # Binary values written: alive until replaced

    @abc.abstractmethod
    def read(self):
        """Read the variables from the slave into :attr:`values`; return :attr:`values`."""

    @abc.abstractmethod
    def write(self) -> None:
        """Write :attr:`values` to the slave."""

    def assign(self, position: int, value: Any) -> None:
        """Put the Python ``value`` of the variable at ``position`` (of :attr:`names`)
        into :attr:`values`: a number, ``bool``, ``str``, ``bytes`` (Binary), or for an
        array a sequence of :attr:`sizes` ``[position]`` of them (row-major).

        Raises
        ------
        ConfigurationError
            An array value of another length.
        """
        size, off = self.sizes[position], self.offsets[position]
        if position not in self.arrays:
            items = (value,)
        else:
            items = tuple(value)
            if len(items) != size:
                raise ConfigurationError(f"{len(items)} values for an array of {size}",
                                         variable=self.names[position])
        for k, item in enumerate(items, start=off):
            if self.lengths is not None:
                data = _to_c("Binary", item)
                buf = ctypes.create_string_buffer(data, len(data))
                self._keep[k] = buf
                self.values[k] = ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8))
                self.lengths[k] = len(data)
            else:
                self.values[k] = _to_c(self.type, item)

    def python_values(self) -> list:
        """One Python value per variable: ``float``, ``int``, ``bool``, ``str``, ``bytes``
        (Binary), or for an array a list of them (row-major)."""
        vals = self.values
        if self.type == "String":
            flat = [b.decode("utf-8") if b is not None else "" for b in vals]
        elif self.type == "Boolean":
            flat = [bool(b) for b in vals]
        elif self.lengths is not None:
            flat = [ctypes.string_at(p, n) if p else b"" for p, n in zip(vals, self.lengths)]
        else:
            flat = vals[:]
        if not self.arrays:
            return flat
        return [flat[o:o + n] if i in self.arrays else flat[o]
                for i, (o, n) in enumerate(zip(self.offsets, self.sizes))]


class Slave(abc.ABC):
    """One model instance, as the master drives it. A context manager.

    Lifecycle in the module docstring. Every method but :meth:`close` may raise a
    :class:`~walkassist.errors.WalkassistError` (:class:`~walkassist.errors.FMICallError`
    for a failed call) carrying :attr:`name` as its component.

    Attributes
    ----------
    name : str
        Instance name in the system.
    description : SlaveDescription
        The model's variables (:func:`~walkassist.cosim.fmi.description.describe_fmu`).
    fmi_version : str
        ``"2.0"`` or ``"3.0"``.
    time_s : float
        Simulation time the master last stepped this slave to [s] (for messages).
    messages : list of (int, str)
        The model's log messages (:class:`~walkassist.cosim.observer.EventLevel`, text)
        not yet handed to observers; the execution empties it.
    terminate_time_s : float or None
        Set when :meth:`do_step` returned ``True``: the time [s] up to which the model
        computed before asking to end (its last successful time); ``None`` before.
    """

    def __init__(self, name: str, description: SlaveDescription) -> None:
        self.name = name
        self.description = description
        self.fmi_version = description.fmi_version
        self.time_s: float = 0.0
        self.messages: list[tuple[int, str]] = []
        self.terminate_time_s: float | None = None

    # -- lifecycle ----------------------------------------------------------------
    @abc.abstractmethod
    def instantiate(self, *, logging_on: bool = True) -> None:
        """Create the instance (load its binary); done by ``load_slave``."""

    @abc.abstractmethod
    def enter_initialization(self, start_time_s: float, stop_time_s: float | None = None) -> None:
        """Set up the experiment [s] and enter initialisation mode."""

    @abc.abstractmethod
    def exit_initialization(self) -> None:
        """Leave initialisation mode (ready to step)."""

    @abc.abstractmethod
    def do_step(self, time_s: float, step_s: float) -> bool:
        """One communication step from ``time_s`` of ``step_s`` [s].

        Returns
        -------
        bool
            ``True`` when the model asks to terminate the simulation (then
            :attr:`terminate_time_s` says up to when it computed).
        """

    @abc.abstractmethod
    def terminate(self) -> None:
        """End the simulation of this instance; once (further calls do nothing)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Free the instance. Safe to call more than once, and after a failure
        (errors while freeing are logged, not raised)."""

    def __enter__(self) -> "Slave":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- values -------------------------------------------------------------------
    @abc.abstractmethod
    def block(self, names: Sequence[str], type_: str) -> ValueBlock:
        """A :class:`ValueBlock` for ``names`` (all of the declared type ``type_``, the
        variables' ``fmi_type``)."""

    def set_values(self, values: dict[str, Any]) -> None:
        """Set variables by name (parameters, start values; Python values as
        :meth:`ValueBlock.assign` takes them); one write per type. Not for the hot path."""
        by_type: dict[str, list[tuple[str, Any]]] = {}
        for name, value in values.items():
            v = self.description.variable(name)
            by_type.setdefault(v.fmi_type, []).append((name, value))
        for type_, items in by_type.items():
            blk = self.block([n for n, _ in items], type_)
            for i, (_, value) in enumerate(items):
                blk.assign(i, value)
            blk.write()

    def get_values(self, names: Sequence[str]) -> dict[str, Any]:
        """Read variables by name (as :meth:`ValueBlock.python_values` gives them); one
        read per type. Not for the hot path."""
        by_type: dict[str, list[str]] = {}
        for name in names:
            by_type.setdefault(self.description.variable(name).fmi_type, []).append(name)
        out: dict[str, Any] = {}
        for type_, ns in by_type.items():
            blk = self.block(ns, type_)
            blk.read()
            out.update(zip(ns, blk.python_values()))
        return {n: out[n] for n in names}

    # -- state (only when description.can_get_and_set_state) -------------------------
    @abc.abstractmethod
    def get_state(self):
        """Save the model's state; returns a handle for :meth:`set_state`."""

    @abc.abstractmethod
    def set_state(self, state) -> None:
        """Restore a state saved by :meth:`get_state`."""

    @abc.abstractmethod
    def free_state(self, state) -> None:
        """Free a state saved by :meth:`get_state`."""

    # -- serialised states (only when description.can_serialize_state) ---------------
    @abc.abstractmethod
    def serialize_state(self, state) -> bytes:
        """The bytes of a state saved by :meth:`get_state` (the state stays valid)."""

    @abc.abstractmethod
    def deserialize_state(self, data: bytes):
        """A state made from :meth:`serialize_state`'s bytes (of an instance of the same
        FMU); restore it with :meth:`set_state`, free it with :meth:`free_state`."""


def _to_c(type_: str, value: Any):
    """The ctypes-ready value of a Python ``value`` for a variable of ``type_``."""
    if type_ == "String":
        return str(value).encode("utf-8")
    if type_ == "Binary":
        if isinstance(value, str):
            return bytes.fromhex(value)
        return bytes(value)
    if type_ == "Boolean":
        if isinstance(value, str):
            return value.strip().lower() in ("true", "1")
        return bool(value)
    if type_ in ("Float32", "Float64", "Real"):
        return float(value)
    return int(value)


class FMUBlock(ValueBlock):
    """A :class:`ValueBlock` of an FMU: a precomputed ctypes array of value references
    and the value buffer, handed to fmpy's low-level ``fmi2GetReal``/``fmi3GetFloat64``-
    family functions in one call. Built by :meth:`FMUSlave.block`."""

    __slots__ = ("_get", "_set", "_args", "_fname_get", "_fname_set", "_slave")

    def __init__(self, slave: "FMUSlave", names: Sequence[str], type_: str,
                 values=None) -> None:
        self._slave = slave
        variables = [slave.description.variable(nm) for nm in names]
        ctype, fget, fset = slave.ACCESSORS[type_]
        self._layout(names, type_, [v.size for v in variables], ctype,
                     arrays=[i for i, v in enumerate(variables) if v.shape], values=values)
        vr_arr = (slave.VR_TYPE * len(variables))(*(v.value_reference for v in variables))
        fns = slave._fmu._functions
        self._fname_get, self._fname_set = fget, fset
        self._get = fns[fget]
        self._set = fns[fset]
        self._args = slave._block_args(vr_arr, self)

    def read(self):
        """Read the variables from the FMU; return :attr:`values`."""
        status = self._get(*self._args)
        if status:
            self._slave._check(status, self._fname_get)
        return self.values

    def write(self) -> None:
        """Write :attr:`values` to the FMU."""
        status = self._set(*self._args)
        if status:
            self._slave._check(status, self._fname_set)


class FMUSlave(Slave):
    """What the FMI bindings share (FMPy's ``_FMU``): loading through fmpy, the status
    checks, the typed errors, the log routing, the value blocks, freeing.

    A binding sets the class attributes and implements the version's calls.

    Parameters
    ----------
    name : str
        Instance name in the system.
    description : SlaveDescription
        From :func:`~walkassist.cosim.fmi.description.describe_fmu`.
    unpack_dir : str
        Folder the FMU is (or will be) unpacked into.
    """

    #: ``"fmi2"`` or ``"fmi3"``: the prefix of the function names and statuses.
    PREFIX: ClassVar[str]
    #: ctypes type of a value reference.
    VR_TYPE: ClassVar[type]
    #: folded type -> (ctypes type, get function, set function)
    ACCESSORS: ClassVar[dict[str, tuple[type, str, str]]]

    def __init__(self, name: str, description: SlaveDescription, unpack_dir: str) -> None:
        super().__init__(name, description)
        self.unpack_dir = unpack_dir
        self._fmu = None
        self._instantiated = False
        self._closed = False
        self._terminated = False
        self._last_log: list[str] = []

    # -- lifecycle ----------------------------------------------------------------
    def instantiate(self, *, logging_on: bool = True) -> None:
        """Load the binary and create the instance.

        ``logging_on`` is FMI's ``loggingOn``: some exporters (pythonfmu) say why a call
        failed only with it; messages of status OK are dropped, warnings and errors go to
        :attr:`messages` and into the text of the error raised."""
        d = self.description
        try:
            unzip = d.path if os.path.isdir(d.path) else extract(d.path, unzipdir=self.unpack_dir)
            self._fmu = self._load(unzip)
        except Exception as err:  # fmpy raises plain Exception on a bad library
            raise FMUError(f"cannot load the FMU's binary ({err})", path=d.path,
                           component=self.name) from err
        try:
            self._instantiate(logging_on)
        except FMUError:
            raise
        except Exception as err:
            self._free_library()
            raise FMUError(f"instantiation failed ({err}){self._log_tail()}", path=d.path,
                           component=self.name) from err
        self._instantiated = True
        self._bind_step()

    @abc.abstractmethod
    def _load(self, unzip_dir: str):
        """The fmpy FMU object for the unpacked FMU (binary loaded, not instantiated)."""

    @abc.abstractmethod
    def _instantiate(self, logging_on: bool) -> None:
        """Instantiate :attr:`_fmu` with this binding's logger."""

    @abc.abstractmethod
    def _bind_step(self) -> None:
        """Precompute the hot ``doStep`` call after instantiation."""

    @abc.abstractmethod
    def _block_args(self, vr_arr, block: FMUBlock) -> tuple:
        """The arguments of the get/set functions for ``block`` (value references
        ``vr_arr``)."""

    def exit_initialization(self) -> None:
        """Leave initialisation mode (FMI 3.0: enter step mode)."""
        self._call_status(f"{self.PREFIX}ExitInitializationMode")

    def terminate(self) -> None:
        """End the simulation of this instance (once)."""
        if self._instantiated and not self._terminated:
            self._terminated = True
            self._call_status(f"{self.PREFIX}Terminate")

    def close(self) -> None:
        """Free the instance and unload the binary. Safe to call more than once, and
        after a failure (errors while freeing are logged, not raised)."""
        if self._closed:
            return
        self._closed = True
        if self._fmu is None:
            return
        try:
            if self._instantiated:
                self._instantiated = False
                self._fmu._functions[f"{self.PREFIX}FreeInstance"](self._fmu.component)
        except Exception as err:  # pragma: no cover - freeing a broken FMU
            _log.warning("%s: freeing the instance failed: %s", self.name, err)
        self._forget_logger()
        self._release_pythonfmu_state()
        self._free_library()

    def _forget_logger(self) -> None:
        """Stop routing log messages to this instance (after freeing it)."""

    def _release_pythonfmu_state(self) -> None:
        """Drop the interpreter state that a PythonFMU binary holds, now.

        PythonFMU 0.7's binary keeps it in a static ``shared_ptr`` and resets that again in
        a library destructor. glibc never unloads the binary (it has unique symbols), so
        both run at process exit, in that order: a double free, which aborts the process
        ("free(): corrupted unsorted chunks") after any run made in a thread other than
        the main one (Dask workers). The binary exports the reset as
        ``finalizePythonInterpreter``: called once its instance is freed, it leaves
        nothing for the exit to free twice.
        """
        reset = getattr(getattr(self._fmu, "dll", None), "finalizePythonInterpreter", None)
        if reset is None:
            return
        reset.restype = None
        try:
            reset()
        except Exception as err:  # pragma: no cover
            _log.warning("%s: releasing the PythonFMU state failed: %s", self.name, err)

    def _free_library(self) -> None:
        try:
            self._fmu.freeLibrary()
        except Exception as err:  # pragma: no cover
            _log.warning("%s: unloading the binary failed: %s", self.name, err)

    # -- values -------------------------------------------------------------------
    def block(self, names: Sequence[str], type_: str, *, values=None) -> FMUBlock:
        """A :class:`FMUBlock` for ``names`` (all of type ``type_``); ``values``: a
        ctypes array of the binding's type (``ACCESSORS``) to hold them, default a new
        one (an isolated component's worker gives one in the shared memory)."""
        return FMUBlock(self, names, type_, values)

    # -- status checks ------------------------------------------------------------
    def _call(self, method: str, fmi_name: str, *args, **kwargs):
        """Call fmpy's ``method`` of the FMU (which calls ``fmi_name``), checked: fmpy
        raises for the statuses above warning; a warning comes back as the method's
        result where fmpy returns the status (FMI 2.0's setup and initialisation; not the
        state calls, whose status it drops) and is logged as :meth:`_check` logs it."""
        try:
            result = getattr(self._fmu, method)(*args, **kwargs)
            if type(result) is int and result == _WARNING:
                self._check(result, fmi_name)
            return result
        except FMICallException as err:
            self._raise(int(err.status), fmi_name)
        except Exception as err:
            raise FMICallError(f"{fmi_name} failed ({err}){self._log_tail()}",
                               function=fmi_name, status="exception",
                               component=self.name, time=self.time_s) from err

    def _call_status(self, fmi_name: str) -> None:
        """Call the FMI function ``fmi_name(instance)`` itself, checked (fmpy's FMI 3.0
        methods drop a warning)."""
        status = self._fmu._functions[fmi_name](self._fmu.component)
        if status:
            self._check(status, fmi_name)

    def _check(self, status: int, fmi_name: str) -> None:
        """Handle a status other than OK returned by ``fmi_name``."""
        if status == _WARNING:
            self.messages.append((EventLevel.WARNING, f"{fmi_name} returned warning"))
            return
        self._raise(status, fmi_name)

    def _raise(self, status: int, fmi_name: str):
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        raise FMICallError(f"{fmi_name} returned {label.lower()}{self._log_tail()}",
                           function=fmi_name, status=self.PREFIX + label,
                           component=self.name, time=self.time_s)

    # -- log messages -------------------------------------------------------------
    def _log_tail(self) -> str:
        if not self._last_log:
            return ""
        text = " | ".join(m.strip().replace("\n", " ") for m in self._last_log[-3:])
        if len(text) > 400:
            text = text[-400:]
        return f": {text}"

    def _record(self, status: int, category: bytes | None, message: bytes | None) -> None:
        """A log message of the FMU (the bindings' loggers call this)."""
        text = message.decode("utf-8", "replace") if message else ""
        if status >= 2:
            self._last_log.append(text)
            del self._last_log[:-5]
        if status == 0:
            return  # debug chatter (logging is on so that errors come with their reason)
        level = EventLevel.WARNING if status == 1 else EventLevel.ERROR
        self.messages.append((level, text))
        del self.messages[:-1000]

