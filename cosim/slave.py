"""Slaves: loaded FMU instances. The only module of walkassist that calls FMI.

A :class:`Slave` wraps one FMI 2.0 or FMI 3.0 co-simulation FMU, loaded through fmpy,
from any exporter. Lifecycle, in this order::

    slave = load_slave("walker", "build/fmus/walker.fmu", unpack_dir=tmp)
    slave.instantiate()
    slave.set_values(...)          # parameters and start values
    slave.enter_initialization(start_time_s)
    slave.exit_initialization()
    slave.do_step(t_s, h_s)         # repeated
    slave.terminate()
    slave.close()                   # frees the instance; safe to call twice

Every FMI status is checked: ``warning`` is logged, ``discard``, ``error`` and
``fatal`` raise :class:`~walkassist.errors.FMICallError` carrying the component, the FMI
function and the simulation time, with the FMU's last log messages in the text.

The hot path (one read and one write per FMU and per step) goes through
:class:`ValueBlock`: a precomputed ctypes array of value references and a value buffer,
handed to fmpy's low-level ``fmi2GetReal``/``fmi3GetFloat64``-family functions in one
call per type.
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import os
import sys
import weakref
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from ..errors import FMICallError, FMUError
from .observer import EventLevel, VariableInfo

__all__ = [
    "FMIVersion",
    "SlaveVariable",
    "SlaveDescription",
    "ValueBlock",
    "Slave",
    "describe_fmu",
    "load_slave",
    "platform_binary",
]

_log = logging.getLogger(__name__)

#: FMI status names by code (FMI 2.0; FMI 3.0 uses the first five).
_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_WARNING = 1

#: FMI 3.0 variable types folded onto the FMI 2.0 names the rest of the master uses.
_TYPE_FOLD = {
    "Real": "Real", "Float64": "Real", "Float32": "Real",
    "Integer": "Integer", "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer",
    "UInt16": "Integer", "Int32": "Integer", "UInt32": "Integer", "Int64": "Integer",
    "UInt64": "Integer",
    "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration",
}


class FMIVersion:
    """The FMI versions the master loads."""

    FMI2 = "2.0"
    FMI3 = "3.0"


@dataclass(frozen=True)
class SlaveVariable:
    """A variable of an FMU, as the master needs it.

    Attributes
    ----------
    name : str
    value_reference : int
    type : str
        Folded type: ``"Real"``, ``"Integer"``, ``"Boolean"``, ``"String"``,
        ``"Enumeration"``.
    fmi_type : str
        Type as declared (e.g. ``"Float64"`` in FMI 3.0).
    causality, variability : str
    unit : str or None
    description : str or None
    start : str or None
        Start value as written in the modelDescription.
    dependencies : tuple of str or None
        For outputs: the names of the variables the output depends on directly
        (ModelStructure). ``None`` when the FMU does not declare them, which FMI reads
        as "depends on every input".
    """

    name: str
    value_reference: int
    type: str
    fmi_type: str
    causality: str
    variability: str
    unit: str | None = None
    description: str | None = None
    start: str | None = None
    dependencies: tuple[str, ...] | None = None

    def info(self) -> VariableInfo:
        """The observer-facing :class:`~walkassist.cosim.observer.VariableInfo`."""
        return VariableInfo(name=self.name, type=self.type, causality=self.causality,
                            variability=self.variability, unit=self.unit,
                            description=self.description, start=self.start)


@dataclass(frozen=True)
class SlaveDescription:
    """What the master knows of an FMU before loading it (from its modelDescription).

    Attributes
    ----------
    path : str
    fmi_version : str
        ``"2.0"`` or ``"3.0"``.
    model_name, guid, generation_tool, model_identifier : str
    can_get_and_set_state : bool
    variables : tuple of SlaveVariable
        In modelDescription order (scalar variables only).
    """

    path: str
    fmi_version: str
    model_name: str
    guid: str
    generation_tool: str
    model_identifier: str
    can_get_and_set_state: bool
    variables: tuple[SlaveVariable, ...]

    def variable(self, name: str) -> SlaveVariable | None:
        """The variable called ``name``, or ``None``."""
        for v in self.variables:
            if v.name == name:
                return v
        return None

    def by_causality(self, *causalities: str) -> tuple[SlaveVariable, ...]:
        """The variables whose causality is one of ``causalities``."""
        return tuple(v for v in self.variables if v.causality in causalities)


def _platform_dir(fmi_version: str) -> str:
    if fmi_version.startswith("3"):
        machine = "x86_64" if sys.maxsize > 2**32 else "x86"
        system = {"linux": "linux", "darwin": "darwin", "win32": "windows"}.get(
            sys.platform, sys.platform)
        import platform as _pf
        arch = _pf.machine().lower()
        if arch in ("amd64", "x86_64"):
            machine = "x86_64"
        elif arch in ("arm64", "aarch64"):
            machine = "aarch64"
        return f"{machine}-{system}"
    bits = "64" if sys.maxsize > 2**32 else "32"
    system = {"linux": "linux", "darwin": "darwin", "win32": "win"}.get(
        sys.platform, sys.platform)
    return f"{system}{bits}"


def platform_binary(fmi_version: str, model_identifier: str) -> str:
    """Archive path of the shared library this platform needs, e.g.
    ``binaries/linux64/walker.so``."""
    ext = {"win32": ".dll", "darwin": ".dylib"}.get(sys.platform, ".so")
    return f"binaries/{_platform_dir(fmi_version)}/{model_identifier}{ext}"


def describe_fmu(path: str | os.PathLike, *, component: str | None = None) -> SlaveDescription:
    """Read and check an FMU's modelDescription without loading its binary.

    Checks that the file exists and is a ZIP archive, that it is an FMI 2.0 or 3.0
    co-simulation FMU and that it carries a binary for this platform.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file (or an unpacked FMU folder).
    component : str, optional
        Instance name, used in error messages.

    Raises
    ------
    FMUError
        Naming the file and the component.
    """
    from fmpy.model_description import read_model_description

    path = str(path)
    ctx = dict(path=path, component=component)
    if not os.path.exists(path):
        raise FMUError("FMU not found", **ctx)
    if os.path.isdir(path):
        names = set()
        for root, _dirs, files in os.walk(path):
            for f in files:
                names.add(os.path.relpath(os.path.join(root, f), path).replace(os.sep, "/"))
    else:
        if not zipfile.is_zipfile(path):
            raise FMUError("not an FMU: the file is not a ZIP archive", **ctx)
        try:
            with zipfile.ZipFile(path) as zf:
                names = set(zf.namelist())
        except (zipfile.BadZipFile, OSError) as err:
            raise FMUError(f"not an FMU: unreadable ZIP archive ({err})", **ctx) from err
    if "modelDescription.xml" not in names:
        raise FMUError("not an FMU: no modelDescription.xml in the archive", **ctx)
    version = _declared_fmi_version(path)
    if version is not None and not (version.startswith("2") or version.startswith("3")):
        raise FMUError(f"FMI version {version} is not supported (2.0 and 3.0 are)", **ctx)
    try:
        md = read_model_description(path, validate=False)
    except Exception as err:  # fmpy raises plain Exception/ValidationError/XML errors
        raise FMUError(f"unreadable modelDescription.xml ({err})", **ctx) from err
    version = str(md.fmiVersion)
    if version.startswith("2"):
        version = FMIVersion.FMI2
    elif version.startswith("3"):
        version = FMIVersion.FMI3
    else:
        raise FMUError(f"FMI version {md.fmiVersion} is not supported (2.0 and 3.0 are)",
                       **ctx)
    if md.coSimulation is None:
        kinds = [k for k, v in (("model exchange", md.modelExchange),
                                ("scheduled execution", md.scheduledExecution)) if v]
        raise FMUError("not a co-simulation FMU (it supports only "
                       f"{' and '.join(kinds) or 'no interface'}); the master steps "
                       "co-simulation FMUs", **ctx)
    ident = md.coSimulation.modelIdentifier
    binary = platform_binary(version, ident)
    if binary not in names:
        have = sorted(n for n in names if n.startswith("binaries/") and not n.endswith("/"))
        raise FMUError(f"no binary for this platform: {binary} is missing"
                       f" (the FMU has {', '.join(have) or 'no binaries'})", **ctx)
    variables = []
    deps: dict[int, tuple[str, ...] | None] = {}
    for unknown in md.outputs:
        if unknown.variable is None:
            continue
        d = unknown.dependencies
        deps[id(unknown.variable)] = None if d is None else tuple(x.name for x in d)
    for v in md.modelVariables:
        if getattr(v, "dimensions", None):
            continue  # arrays: not connectable in this master
        variables.append(SlaveVariable(
            name=v.name, value_reference=int(v.valueReference),
            type=_TYPE_FOLD.get(v.type, v.type), fmi_type=v.type,
            causality=v.causality or "local", variability=v.variability or "continuous",
            unit=v.unit or (v.declaredType.unit if v.declaredType is not None
                            and getattr(v.declaredType, "unit", None) else None),
            description=v.description, start=v.start,
            dependencies=deps.get(id(v), None) if v.causality == "output" else None,
        ))
    return SlaveDescription(
        path=path, fmi_version=version, model_name=md.modelName or ident,
        guid=(md.guid if version == FMIVersion.FMI2 else md.instantiationToken) or "",
        generation_tool=md.generationTool or "", model_identifier=ident,
        can_get_and_set_state=bool(md.coSimulation.canGetAndSetFMUstate),
        variables=tuple(variables),
    )


def _declared_fmi_version(path: str) -> str | None:
    """The ``fmiVersion`` attribute of the modelDescription (``None`` if unreadable)."""
    from xml.etree import ElementTree as ET
    try:
        if os.path.isdir(path):
            root = ET.parse(os.path.join(path, "modelDescription.xml")).getroot()
        else:
            with zipfile.ZipFile(path) as zf:
                root = ET.fromstring(zf.read("modelDescription.xml"))
    except (ET.ParseError, OSError, KeyError, zipfile.BadZipFile):
        return None
    return root.get("fmiVersion")


class ValueBlock:
    """Precomputed access to a fixed list of variables of one type.

    ``read()`` fills :attr:`values` (a ctypes array, indexable like a list) in one FMI
    call; ``write()`` sends :attr:`values` in one FMI call. Built by
    :meth:`Slave.block`.

    Attributes
    ----------
    names : tuple of str
    type : str
    values : ctypes array, shape (len(names),)
    """

    __slots__ = ("names", "type", "values", "_get", "_set", "_args", "_fname_get",
                 "_fname_set", "_slave", "_to_py")

    def __init__(self, slave: "Slave", names: Sequence[str], type_: str) -> None:
        self._slave = slave
        self.names = tuple(names)
        self.type = type_
        n = len(self.names)
        vrs = [slave.description.variable(nm).value_reference for nm in self.names]
        ctype, fget, fset = slave._accessors(type_)
        vr_arr = (slave._vr_type * n)(*vrs)
        self.values = (ctype * n)()
        fns = slave._fmu._functions
        self._fname_get, self._fname_set = fget, fset
        self._get = fns[fget]
        self._set = fns[fset]
        comp = slave._fmu.component
        if slave.fmi_version == FMIVersion.FMI3:
            self._args = (comp, vr_arr, n, self.values, n)
        else:
            self._args = (comp, vr_arr, n, self.values)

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

    def python_values(self) -> list:
        """The buffer as Python values (``str`` for strings, ``bool`` for Booleans)."""
        if self.type == "String":
            return [b.decode("utf-8") if b is not None else "" for b in self.values]
        if self.type == "Boolean":
            return [bool(b) for b in self.values]
        return list(self.values)


class Slave:
    """One FMU instance (FMI 2.0 or 3.0 co-simulation). A context manager.

    Parameters
    ----------
    name : str
        Instance name in the system.
    description : SlaveDescription
        From :func:`describe_fmu`.
    unpack_dir : str
        Folder the FMU is (or will be) unpacked into.

    Attributes
    ----------
    name : str
    description : SlaveDescription
    fmi_version : str
    time_s : float
        Simulation time the master last stepped this slave to [s] (for messages).
    messages : list of (int, str)
        The FMU's log messages (level, text) not yet handed to observers.
    """

    def __init__(self, name: str, description: SlaveDescription, unpack_dir: str) -> None:
        self.name = name
        self.description = description
        self.fmi_version = description.fmi_version
        self.unpack_dir = unpack_dir
        self.time_s: float = 0.0
        self.messages: list[tuple[int, str]] = []
        self._fmu = None
        self._instantiated = False
        self._closed = False
        self._terminated = False
        self._do_step = None
        self._step_args = None
        self._vr_type = ctypes.c_uint if self.fmi_version == FMIVersion.FMI2 else ctypes.c_uint32
        self._last_log: list[str] = []
        #: FMI 2.0: the number that routes this instance's log messages, and its callbacks
        self._fmi2_env: int | None = None
        self._fmi2_cb = None

    # -- lifecycle ----------------------------------------------------------------
    def instantiate(self, *, logging_on: bool = True) -> None:
        """Load the binary and create the instance.

        ``logging_on`` is FMI's ``loggingOn``: some exporters (pythonfmu) say why a call
        failed only with it; messages of status OK are dropped, warnings and errors go to
        :attr:`messages` and into the text of the error raised."""
        from fmpy import extract
        d = self.description
        try:
            if os.path.isdir(d.path):
                unzip = d.path
            else:
                unzip = extract(d.path, unzipdir=self.unpack_dir)
            if self.fmi_version == FMIVersion.FMI2:
                from fmpy.fmi2 import FMU2Slave
                self._fmu = FMU2Slave(guid=d.guid, unzipDirectory=unzip,
                                      modelIdentifier=d.model_identifier,
                                      instanceName=self.name)
            else:
                from fmpy.fmi3 import FMU3Slave
                self._fmu = FMU3Slave(guid=d.guid, unzipDirectory=unzip,
                                      modelIdentifier=d.model_identifier,
                                      instanceName=self.name)
        except Exception as err:  # fmpy raises plain Exception on a bad library
            raise FMUError(f"cannot load the FMU's binary ({err})", path=d.path,
                           component=self.name) from err
        try:
            if self.fmi_version == FMIVersion.FMI2:
                self._fmu.instantiate(callbacks=self._fmi2_callbacks(), loggingOn=logging_on)
            else:
                self._fmi3_logger = self._make_fmi3_logger()
                self._fmu.instantiate(loggingOn=logging_on, logMessage=self._fmi3_logger)
        except FMUError:
            raise
        except Exception as err:
            self._free_library()
            raise FMUError(f"instantiation failed ({err}){self._log_tail()}", path=d.path,
                           component=self.name) from err
        self._instantiated = True
        fns = self._fmu._functions
        if self.fmi_version == FMIVersion.FMI2:
            self._do_step = fns["fmi2DoStep"]
            self._step_args = None
        else:
            self._do_step = fns["fmi3DoStep"]
            self._ev = ctypes.c_bool()
            self._term = ctypes.c_bool()
            self._early = ctypes.c_bool()
            self._last = ctypes.c_double()
            self._step_refs = (ctypes.byref(self._ev), ctypes.byref(self._term),
                               ctypes.byref(self._early), ctypes.byref(self._last))

    def enter_initialization(self, start_time_s: float, stop_time_s: float | None = None) -> None:
        """Set up the experiment and enter initialisation mode."""
        self.time_s = start_time_s
        if self.fmi_version == FMIVersion.FMI2:
            self._call("setupExperiment", "fmi2SetupExperiment", startTime=start_time_s,
                       stopTime=stop_time_s)
            self._call("enterInitializationMode", "fmi2EnterInitializationMode")
        else:
            self._call("enterInitializationMode", "fmi3EnterInitializationMode",
                       startTime=start_time_s, stopTime=stop_time_s)

    def exit_initialization(self) -> None:
        """Leave initialisation mode (FMI 3.0: enter step mode)."""
        name = "fmi2ExitInitializationMode" if self.fmi_version == FMIVersion.FMI2 \
            else "fmi3ExitInitializationMode"
        self._call("exitInitializationMode", name)

    def do_step(self, time_s: float, step_s: float) -> bool:
        """One communication step from ``time_s`` of ``step_s`` [s].

        Returns
        -------
        bool
            ``True`` when an FMI 3.0 FMU asks to terminate the simulation.
        """
        self.time_s = time_s
        if self.fmi_version == FMIVersion.FMI2:
            status = self._do_step(self._fmu.component, time_s, step_s, 1)
            if status:
                self._check(status, "fmi2DoStep")
            return False
        status = self._do_step(self._fmu.component, time_s, step_s, True, *self._step_refs)
        if status:
            self._check(status, "fmi3DoStep")
        return bool(self._term.value)

    def terminate(self) -> None:
        """End the simulation of this instance (once)."""
        if self._instantiated and not self._terminated:
            self._terminated = True
            name = "fmi2Terminate" if self.fmi_version == FMIVersion.FMI2 else "fmi3Terminate"
            self._call("terminate", name)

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
                fname = "fmi2FreeInstance" if self.fmi_version == FMIVersion.FMI2 \
                    else "fmi3FreeInstance"
                self._fmu._functions[fname](self._fmu.component)
        except Exception as err:  # pragma: no cover - freeing a broken FMU
            _log.warning("%s: freeing the instance failed: %s", self.name, err)
        _FMI2_LOG_TARGETS.pop(self._fmi2_env, None)
        self._release_pythonfmu_state()
        self._free_library()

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

    def __enter__(self) -> "Slave":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- values -------------------------------------------------------------------
    def block(self, names: Sequence[str], type_: str) -> ValueBlock:
        """A :class:`ValueBlock` for ``names`` (all of type ``type_``)."""
        return ValueBlock(self, names, type_)

    def set_values(self, values: dict[str, Any]) -> None:
        """Set variables by name (parameters, start values); one call per type.
        Not for the hot path."""
        by_type: dict[str, list[tuple[str, Any]]] = {}
        for name, value in values.items():
            v = self.description.variable(name)
            by_type.setdefault(v.type, []).append((name, value))
        for type_, items in by_type.items():
            blk = self.block([n for n, _ in items], type_)
            for i, (_, value) in enumerate(items):
                blk.values[i] = _to_c(type_, value)
            blk.write()

    def get_values(self, names: Sequence[str]) -> dict[str, Any]:
        """Read variables by name; one call per type. Not for the hot path."""
        by_type: dict[str, list[str]] = {}
        for name in names:
            by_type.setdefault(self.description.variable(name).type, []).append(name)
        out: dict[str, Any] = {}
        for type_, ns in by_type.items():
            blk = self.block(ns, type_)
            blk.read()
            out.update(zip(ns, blk.python_values()))
        return {n: out[n] for n in names}

    # -- state --------------------------------------------------------------------
    def get_state(self):
        """Save the FMU state (requires ``canGetAndSetFMUstate``); returns a handle."""
        fname = "fmi2GetFMUstate" if self.fmi_version == FMIVersion.FMI2 else "fmi3GetFMUState"
        meth = "getFMUstate" if self.fmi_version == FMIVersion.FMI2 else "getFMUState"
        return self._call(meth, fname)

    def set_state(self, state) -> None:
        """Restore a state saved by :meth:`get_state`."""
        fname = "fmi2SetFMUstate" if self.fmi_version == FMIVersion.FMI2 else "fmi3SetFMUState"
        meth = "setFMUstate" if self.fmi_version == FMIVersion.FMI2 else "setFMUState"
        self._call(meth, fname, state)

    def free_state(self, state) -> None:
        """Free a state saved by :meth:`get_state`."""
        fname = "fmi2FreeFMUstate" if self.fmi_version == FMIVersion.FMI2 else "fmi3FreeFMUState"
        meth = "freeFMUstate" if self.fmi_version == FMIVersion.FMI2 else "freeFMUState"
        self._call(meth, fname, state)

    # -- plumbing -----------------------------------------------------------------
    def _accessors(self, type_: str):
        if self.fmi_version == FMIVersion.FMI2:
            return {
                "Real": (ctypes.c_double, "fmi2GetReal", "fmi2SetReal"),
                "Integer": (ctypes.c_int, "fmi2GetInteger", "fmi2SetInteger"),
                "Enumeration": (ctypes.c_int, "fmi2GetInteger", "fmi2SetInteger"),
                "Boolean": (ctypes.c_int, "fmi2GetBoolean", "fmi2SetBoolean"),
                "String": (ctypes.c_char_p, "fmi2GetString", "fmi2SetString"),
            }[type_]
        return {
            "Real": (ctypes.c_double, "fmi3GetFloat64", "fmi3SetFloat64"),
            "Integer": (ctypes.c_int32, "fmi3GetInt32", "fmi3SetInt32"),
            "Enumeration": (ctypes.c_int64, "fmi3GetInt64", "fmi3SetInt64"),
            "Boolean": (ctypes.c_bool, "fmi3GetBoolean", "fmi3SetBoolean"),
            "String": (ctypes.c_char_p, "fmi3GetString", "fmi3SetString"),
        }[type_]

    def _call(self, method: str, fmi_name: str, *args, **kwargs):
        from fmpy.fmi1 import FMICallException
        try:
            return getattr(self._fmu, method)(*args, **kwargs)
        except FMICallException as err:
            self._raise(int(err.status), fmi_name)
        except Exception as err:
            raise FMICallError(f"{fmi_name} failed ({err}){self._log_tail()}",
                               function=fmi_name, status="exception",
                               component=self.name, time=self.time_s) from err

    def _check(self, status: int, fmi_name: str) -> None:
        if status == _WARNING:
            self.messages.append((EventLevel.WARNING, f"{fmi_name} returned warning"))
            return
        self._raise(status, fmi_name)

    def _raise(self, status: int, fmi_name: str):
        prefix = "fmi2" if self.fmi_version == FMIVersion.FMI2 else "fmi3"
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        raise FMICallError(f"{fmi_name} returned {label.lower()}{self._log_tail()}",
                           function=fmi_name, status=prefix + label,
                           component=self.name, time=self.time_s)

    def _log_tail(self) -> str:
        if not self._last_log:
            return ""
        text = " | ".join(m.strip().replace("\n", " ") for m in self._last_log[-3:])
        if len(text) > 400:
            text = text[-400:]
        return f": {text}"

    def _record(self, status: int, category: bytes | None, message: bytes | None) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        if status >= 2:
            self._last_log.append(text)
            del self._last_log[:-5]
        if status == 0:
            return  # debug chatter (logging is on so that errors come with their reason)
        level = EventLevel.WARNING if status == 1 else EventLevel.ERROR
        self.messages.append((level, text))
        del self.messages[:-1000]

    def _fmi2_callbacks(self):
        """This instance's FMI 2.0 callbacks: the process's shared functions, and an
        environment of its own by which their logger finds it (see :func:`_fmi2_logger`)."""
        env = next(_FMI2_ENVIRONMENTS)
        _FMI2_LOG_TARGETS[env] = weakref.ref(self)
        self._fmi2_env = env
        self._fmi2_cb = _fmi2_callbacks(env)  # the FMU may keep the pointer: kept alive
        return self._fmi2_cb

    def _make_fmi3_logger(self):
        def logger(env, status, category, message):
            self._record(int(status), category, message)
        return logger


#: FMI 2.0 log messages are routed by the instance's ``componentEnvironment``, a number of
#: its own: fmpy's printf-formatting proxy keeps one logger per process, so every instance
#: has the same logger function, and instance names need not be unique in a process (two
#: runs of one system in two threads).
_FMI2_LOG_TARGETS: dict[int, "weakref.ref[Slave]"] = {}
_FMI2_ENVIRONMENTS = itertools.count(1)
_FMI2_FUNCTIONS = None


def _fmi2_logger(component_environment, instance_name, status, category, message):
    ref = _FMI2_LOG_TARGETS.get(component_environment or 0)
    slave = ref() if ref is not None else None
    if slave is not None:
        slave._record(int(status), category, message)
    else:
        name = instance_name.decode("utf-8", "replace") if instance_name else ""
        _log.info("[%s] %s", name, message.decode("utf-8", "replace") if message else "")


def _fmi2_callbacks(environment: int):
    """A callbacks structure with the process's shared logger and memory functions and
    ``environment`` as its ``componentEnvironment``."""
    global _FMI2_FUNCTIONS
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    if _FMI2_FUNCTIONS is None:  # ctypes callbacks made once, alive as long as the process
        _FMI2_FUNCTIONS = (fmi2CallbackLoggerTYPE(_fmi2_logger),
                           fmi2CallbackAllocateMemoryTYPE(calloc),
                           fmi2CallbackFreeMemoryTYPE(free))
    cb = fmi2CallbackFunctions()
    cb.logger, cb.allocateMemory, cb.freeMemory = _FMI2_FUNCTIONS
    cb.componentEnvironment = environment
    try:
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(cb))
    except Exception:  # pragma: no cover - the proxy only formats printf arguments
        pass
    return cb


def _to_c(type_: str, value: Any):
    if type_ == "String":
        return str(value).encode("utf-8")
    if type_ == "Boolean":
        if isinstance(value, str):
            return value.strip().lower() in ("true", "1")
        return bool(value)
    if type_ in ("Integer", "Enumeration"):
        return int(value)
    return float(value)


def load_slave(name: str, path: str | os.PathLike | SlaveDescription, *,
               unpack_dir: str) -> Slave:
    """Describe, check and instantiate an FMU.

    Parameters
    ----------
    name : str
        Instance name.
    path : path-like or SlaveDescription
    unpack_dir : str
        Folder to unpack into (one per instance).

    Returns
    -------
    Slave
        Instantiated; the caller owns it (``with`` or :meth:`Slave.close`).
    """
    desc = path if isinstance(path, SlaveDescription) else describe_fmu(path, component=name)
    Path(unpack_dir).mkdir(parents=True, exist_ok=True)
    slave = Slave(name, desc, unpack_dir)
    try:
        slave.instantiate()
    except BaseException:
        slave.close()
        raise
    return slave
