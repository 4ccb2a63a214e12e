"""The FMU build: every slave module of :mod:`walkassist.fmu_build.slaves` becomes an FMU.

``walkassist build --out build/fmus`` writes ``<name>.fmu`` for every module
``fmu_build/slaves/<name>.py`` (all modules except ``base`` and ``_*``). Each such module
defines exactly one subclass of :class:`~walkassist.fmu_build.slaves.base.SlaveBase`.

What the build does, per FMU:

1. **Checks the declarations** of the slave class (:func:`check_slave_class`): names,
   causality/variability/start combinations that FMI 2.0 allows, known units, real
   dependencies (an output may depend only on inputs). All problems are gathered into one
   :class:`~walkassist.errors.ModelBuildError` naming the FMU and the variables.
2. **Vendors the sources**: ``walkassist/errors.py``, ``walkassist/blas.py`` (the
   numerics profile, applied when the FMU is imported), ``models/`` and
   ``fmu_build/slaves/`` are copied into ``resources/<package>/`` with the same layout as
   the installed ``walkassist`` package (so their relative imports work unchanged), where
   ``<package>`` = ``walkassist_<name>_<hash>`` and ``<hash>`` is the SHA-256 of the
   vendored sources (first 12 hex digits). The entry module ``resources/<name>_<hash>.py``
   (named in ``resources/slavemodule.txt``, which pythonfmu's loader reads) imports the
   slave class from there. Two FMUs in one process therefore never share a module, and an
   FMU never imports the checkout's ``walkassist``. pythonfmu's own Python files are
   embedded too (as pythonfmu's builder does), its binaries go to ``binaries/``.
3. **Writes the modelDescription** itself (pythonfmu writes neither units nor
   dependencies): UnitDefinitions, units, descriptions, start values, ModelStructure with
   Outputs (``dependencies`` = the declared direct feedthrough; ``""`` for none) and
   InitialUnknowns, and a GUID derived from the content.
4. **Zips reproducibly**: entries sorted, fixed timestamps (1980-01-01) and permissions,
   no generation date: the same sources give the same bytes.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import keyword
import pkgutil
import re
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from .. import __version__, blas, errors, models
from ..errors import ModelBuildError

__all__ = [
    "UNITS",
    "BuiltFMU",
    "discover_slaves",
    "load_slave_class",
    "check_slave_class",
    "vendored_sources",
    "model_description",
    "build_fmu",
    "build_all",
    "is_up_to_date",
    "ensure_built",
    "sources_digest",
]

#: Units the FMUs may use: name -> (exponents of kg, m, s, rad, factor). FMI 2.0 notation.
UNITS: dict[str, dict[str, float]] = {
    "m": {"m": 1},
    "kg": {"kg": 1},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "1/m": {"m": -1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s": {"rad": 1, "s": -1},
    "Hz": {"s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "J": {"kg": 1, "m": 2, "s": -2},
}

#: Modules of ``fmu_build/slaves/`` that are helpers, not FMUs.
HELPER_MODULES = frozenset({"base"})

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_LOG_CATEGORIES = (
    ("logStatusWarning", "Log messages with fmi2Warning status."),
    ("logStatusDiscard", "Log messages with fmi2Discard status."),
    ("logStatusError", "Log messages with fmi2Error status."),
    ("logStatusFatal", "Log messages with fmi2Fatal status."),
    ("logAll", "Log all messages."),
)


@dataclass(frozen=True)
class BuiltFMU:
    """One built FMU.

    Attributes
    ----------
    name : str
        FMU name (= slave module name = modelIdentifier).
    path : Path
        The ``.fmu`` file.
    guid : str
        The GUID written into the modelDescription (derived from the content).
    package : str
        Name of the vendored package inside ``resources/``.
    """

    name: str
    path: Path
    guid: str
    package: str


def _slaves_package():
    from . import slaves

    return slaves


def discover_slaves() -> list[str]:
    """Names of the slave modules in ``fmu_build/slaves/`` (sorted), one FMU each."""
    pkg = _slaves_package()
    return sorted(m.name for m in pkgutil.iter_modules(pkg.__path__)
                  if not m.name.startswith("_") and m.name not in HELPER_MODULES)


def load_slave_class(name: str) -> type:
    """Import ``walkassist.fmu_build.slaves.<name>`` and return its one slave class.

    Raises
    ------
    ModelBuildError
        If the module cannot be imported or does not define exactly one subclass of
        ``SlaveBase``; the message names the module.
    """
    from .slaves.base import SlaveBase

    module_name = f"{_slaves_package().__name__}.{name}"
    try:
        module = importlib.import_module(module_name)
    except Exception as err:  # any import failure of a slave is a build error
        raise ModelBuildError(f"slave module {module_name} cannot be imported: "
                              f"{type(err).__name__}: {err}", component=name) from err
    classes = [obj for _, obj in inspect.getmembers(module, inspect.isclass)
               if issubclass(obj, SlaveBase) and obj is not SlaveBase
               and obj.__module__ == module.__name__]
    if len(classes) != 1:
        found = ", ".join(c.__name__ for c in classes) or "none"
        raise ModelBuildError(f"slave module {module_name} must define exactly one "
                              f"SlaveBase subclass (found: {found})", component=name)
    return classes[0]


def check_slave_class(cls: type, name: str) -> None:
    """Check a slave class's declarations against FMI 2.0 and this project's rules.

    Raises
    ------
    ModelBuildError
        Listing every problem, each naming the variable.
    """
    from .slaves.base import Causality, VarType, Variability

    problems = []
    variables = tuple(getattr(cls, "variables", ()))
    if not variables:
        problems.append("declares no variables")
    seen = set()
    inputs = {v.name for v in variables if v.causality is Causality.INPUT}
    for v in variables:
        where = f"variable {v.name!r}"
        if not isinstance(v.name, str) or not _NAME_RE.match(v.name) or keyword.iskeyword(v.name):
            problems.append(f"{where}: name is not a Python identifier")
        if v.name in seen:
            problems.append(f"{where}: declared twice")
        seen.add(v.name)
        if not v.description:
            problems.append(f"{where}: has no description")
        if v.unit is not None and v.unit not in UNITS:
            problems.append(f"{where}: unknown unit {v.unit!r} (add it to fmu_build.build.UNITS)")
        if v.unit is not None and v.type is not VarType.REAL:
            problems.append(f"{where}: only Real variables have units")
        if v.causality is Causality.PARAMETER:
            if v.variability not in (Variability.FIXED, Variability.TUNABLE):
                problems.append(f"{where}: a parameter must be fixed or tunable")
        elif v.variability not in (Variability.DISCRETE, Variability.CONTINUOUS):
            problems.append(f"{where}: an {v.causality.value} must be discrete or continuous")
        if v.type is not VarType.REAL and v.variability is Variability.CONTINUOUS:
            problems.append(f"{where}: a {v.type.value} cannot be continuous")
        if v.causality in (Causality.PARAMETER, Causality.INPUT):
            if v.start is None:
                problems.append(f"{where}: a {v.causality.value} needs a start value")
            elif not _start_fits(v):
                problems.append(f"{where}: start {v.start!r} does not fit type {v.type.value}"
                                + (f" and check {v.check.value}" if v.check else ""))
            if v.depends_on:
                problems.append(f"{where}: only outputs have dependencies")
        else:
            if v.start is not None:
                problems.append(f"{where}: an output (initial=calculated) must not have a start")
            for dep in v.depends_on:
                if dep not in inputs:
                    problems.append(f"{where}: depends on {dep!r}, which is not an input")
        if v.check is not None and v.type is not VarType.REAL:
            problems.append(f"{where}: only Real variables have range checks")
    if not any(v.causality is Causality.OUTPUT for v in variables):
        problems.append("declares no output")
    if problems:
        raise ModelBuildError(f"inconsistent variables in slave {cls.__name__}",
                              component=name, problems=problems)


def _start_fits(v) -> bool:
    import math

    from .slaves.base import Check, VarType

    s = v.start
    lo, hi = v.bounds()
    if v.type in (VarType.REAL, VarType.INTEGER) and not isinstance(s, bool) and \
            isinstance(s, (int, float)) and ((lo is not None and s < lo)
                                             or (hi is not None and s > hi)):
        return False
    if v.type is VarType.REAL:
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s):
            return False
        if v.check is Check.POSITIVE:
            return s > 0
        if v.check is Check.NONNEGATIVE:
            return s >= 0
        return True
    if v.type is VarType.INTEGER:
        return isinstance(s, int) and not isinstance(s, bool)
    if v.type is VarType.BOOLEAN:
        return isinstance(s, bool)
    return isinstance(s, str)


def vendored_sources() -> dict[str, bytes]:
    """The sources copied into every FMU: relative path in the package -> bytes.

    ``errors.py``, ``blas.py``, ``models/**.py`` and ``fmu_build/slaves/*.py`` of the running
    ``walkassist``, plus empty ``__init__.py`` files for the package root and
    ``fmu_build`` (the real ones may import build-time code).
    """
    files: dict[str, bytes] = {
        "__init__.py": b'"""Vendored walkassist sources of one FMU (generated)."""\n',
        "errors.py": Path(errors.__file__).read_bytes(),
        "blas.py": Path(blas.__file__).read_bytes(),
        "fmu_build/__init__.py": b"",
    }
    for base, prefix in ((Path(models.__path__[0]), "models"),
                         (Path(_slaves_package().__path__[0]), "fmu_build/slaves")):
        for path in sorted(base.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            files[f"{prefix}/{path.relative_to(base).as_posix()}"] = path.read_bytes()
    return files


def _content_hash(name: str, files: dict[str, bytes]) -> str:
    """Hash of what goes into an FMU: its name, the vendored sources, this build module
    (it writes the modelDescription) and the pythonfmu version (its runtime files)."""
    from pythonfmu import __version__ as pythonfmu_version

    h = hashlib.sha256(name.encode() + b"\0" + pythonfmu_version.encode() + b"\0")
    h.update(hashlib.sha256(Path(__file__).read_bytes()).digest())
    for rel in sorted(files):
        h.update(rel.encode() + b"\0" + hashlib.sha256(files[rel]).digest())
    return h.hexdigest()[:12]


def _fmt(v) -> str:
    from .slaves.base import VarType

    if v.type is VarType.REAL:
        return repr(float(v.start))
    if v.type is VarType.BOOLEAN:
        return "true" if v.start else "false"
    return str(v.start)


def model_description(cls: type, name: str, guid: str) -> bytes:
    """The modelDescription.xml of slave class ``cls`` (FMI 2.0 co-simulation).

    Parameters
    ----------
    cls : type
        A checked slave class (see :func:`check_slave_class`).
    name : str
        FMU name, used as ``modelIdentifier``.
    guid : str
        The GUID to write.
    """
    from pythonfmu import __version__ as pythonfmu_version

    from .slaves.base import Causality

    variables = cls.variables
    index = {v.name: i + 1 for i, v in enumerate(variables)}
    units = sorted({v.unit for v in variables if v.unit is not None})
    can_state = "true" if cls.can_get_and_set_fmu_state else "false"
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(cls.model_name or name)}'
           f' guid="{guid}" description={quoteattr(cls.model_description)}'
           f' version="{__version__}"'
           f' generationTool="walkassist build {__version__} (pythonfmu {pythonfmu_version})"'
           ' variableNamingConvention="flat" numberOfEventIndicators="0">',
           f'  <CoSimulation modelIdentifier="{name}" needsExecutionTool="true"'
           ' canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"'
           ' canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true"'
           f' canGetAndSetFMUstate="{can_state}" canSerializeFMUstate="{can_state}"/>']
    if units:
        out.append("  <UnitDefinitions>")
        for u in units:
            base = " ".join(f'{k}="{e}"' for k, e in sorted(UNITS[u].items()))
            out.append(f'    <Unit name="{u}"><BaseUnit {base}/></Unit>')
        out.append("  </UnitDefinitions>")
    out.append("  <LogCategories>")
    for cat, desc in _LOG_CATEGORIES:
        out.append(f'    <Category name="{cat}" description="{desc}"/>')
    out.append("  </LogCategories>")
    out.append('  <DefaultExperiment startTime="0.0" stepSize="0.01"/>')
    out.append("  <ModelVariables>")
    for i, v in enumerate(variables):
        attrs = (f'name="{v.name}" valueReference="{i}" description={quoteattr(v.description)}'
                 f' causality="{v.causality.value}" variability="{v.variability.value}"')
        if v.causality is Causality.PARAMETER:
            attrs += ' initial="exact"'
        type_attrs = ""
        if v.start is not None:
            type_attrs += f" start={quoteattr(_fmt(v))}"
        if v.unit is not None:
            type_attrs += f' unit="{v.unit}"'
        lo, hi = v.bounds()
        if lo is not None:
            type_attrs += f' min="{lo!r}"'
        if hi is not None:
            type_attrs += f' max="{hi!r}"'
        out.append(f"    <!-- index {i + 1} -->")
        out.append(f"    <ScalarVariable {attrs}><{v.type.value}{type_attrs}/></ScalarVariable>")
    out.append("  </ModelVariables>")
    out.append("  <ModelStructure>")
    outputs = [v for v in variables if v.causality is Causality.OUTPUT]
    out.append("    <Outputs>")
    for v in outputs:
        deps = " ".join(str(d) for d in sorted(index[d] for d in v.depends_on))
        kinds = " ".join("dependent" for _ in v.depends_on)
        out.append(f'      <Unknown index="{index[v.name]}" dependencies="{deps}"'
                   f' dependenciesKind="{kinds}"/>')
    out.append("    </Outputs>")
    out.append("    <InitialUnknowns>")
    for v in outputs:
        # In initialization mode an output may depend on the inputs it feeds through and
        # on the parameters; listed conservatively (parameters are 'exact' knowns).
        known = sorted({index[d] for d in v.depends_on}
                       | {index[p.name] for p in variables if p.causality is Causality.PARAMETER})
        deps = " ".join(str(d) for d in known)
        kinds = " ".join("dependent" for _ in known)
        out.append(f'      <Unknown index="{index[v.name]}" dependencies="{deps}"'
                   f' dependenciesKind="{kinds}"/>')
    out.append("    </InitialUnknowns>")
    out.append("  </ModelStructure>")
    out.append("</fmiModelDescription>")
    return ("\n".join(out) + "\n").encode("utf-8")


def _entry_module(name: str, package: str, cls: type) -> bytes:
    # pythonfmu's loader imports the module named in slavemodule.txt, executes its source
    # once more per instance, and instantiates the class of the longest MRO it defines.
    # retain_namespace(): see walkassist.fmu_build.slaves.base (a pythonfmu 0.7 bug).
    return (f'"""Entry module of {name}.fmu (generated by walkassist build; do not edit)."""\n'
            f"from {package}.fmu_build.slaves.base import retain_namespace\n"
            f"from {package}.fmu_build.slaves.{name} import {cls.__name__} as Fmi2Slave\n\n"
            "retain_namespace(globals())\n\n\n"
            f"class {cls.__name__}FMU(Fmi2Slave):\n"
            f'    """{cls.__name__} from the vendored package {package}."""\n').encode()


def _pythonfmu_files() -> tuple[dict[str, bytes], Path]:
    import pythonfmu

    here = Path(pythonfmu.__file__).parent
    files = {f"resources/pythonfmu/{p.name}": p.read_bytes() for p in sorted(here.glob("*.py"))}
    binaries = here / "resources" / "binaries"
    return files, binaries


def build_fmu(name: str, out_dir: str | Path) -> BuiltFMU:
    """Build ``<out_dir>/<name>.fmu`` from slave module ``name``.

    Raises
    ------
    ModelBuildError
        If the slave cannot be loaded or its declarations are inconsistent.
    """
    cls = load_slave_class(name)
    check_slave_class(cls, name)
    sources = vendored_sources()
    digest = _content_hash(name, sources)
    package = f"walkassist_{name}_{digest}"
    entry = f"{name}_{digest}"
    files: dict[str, bytes] = {f"resources/{package}/{rel}": data
                               for rel, data in sources.items()}
    files[f"resources/{entry}.py"] = _entry_module(name, package, cls)
    files["resources/slavemodule.txt"] = entry.encode()
    pyfmu_files, binaries = _pythonfmu_files()
    files.update(pyfmu_files)
    for lib in sorted(binaries.rglob("*")):
        if lib.is_file() and lib.suffix in (".so", ".dll", ".dylib"):
            platform = lib.parent.relative_to(binaries).as_posix()
            files[f"binaries/{platform}/{name}{lib.suffix}"] = lib.read_bytes()
    # GUID from everything else in the FMU, and from the description without it.
    h = hashlib.sha256()
    for arc in sorted(files):
        h.update(arc.encode() + b"\0" + hashlib.sha256(files[arc]).digest())
    h.update(model_description(cls, name, "{00000000-0000-0000-0000-000000000000}"))
    guid = "{" + str(uuid.UUID(bytes=h.digest()[:16], version=5)) + "}"
    files["modelDescription.xml"] = model_description(cls, name, guid)

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.fmu"
    tmp = path.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w") as zf:
        for arc in sorted(files):
            info = zipfile.ZipInfo(arc, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            info.external_attr = (0o755 if arc.startswith("binaries/") else 0o644) << 16
            zf.writestr(info, files[arc], compresslevel=9)
    tmp.replace(path)
    return BuiltFMU(name=name, path=path, guid=guid, package=package)


def build_all(out_dir: str | Path, names: list[str] | None = None) -> list[BuiltFMU]:
    """Build every slave module (or the given ``names``) into ``out_dir``.

    Every slave is tried; the failures are reported together in one
    :class:`~walkassist.errors.ModelBuildError` naming each broken slave.
    """
    names = discover_slaves() if names is None else list(names)
    built, problems = [], []
    for name in names:
        try:
            built.append(build_fmu(name, out_dir))
        except ModelBuildError as err:
            problems.append(str(err))
    if problems:
        raise ModelBuildError(f"{len(problems)} of {len(names)} FMUs failed to build",
                              path=str(out_dir), problems=problems)
    return built


def is_up_to_date(path: str | Path, name: str) -> bool:
    """True if ``path`` is an FMU built by this build from the current sources of ``name``."""
    path = Path(path)
    if not path.is_file():
        return False
    expected = f"{name}_{_content_hash(name, vendored_sources())}"
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.read("resources/slavemodule.txt").decode().strip() == expected
    except (OSError, KeyError, zipfile.BadZipFile):
        return False


def ensure_built(out_dir: str | Path, names: list[str] | None = None) -> dict[str, Path]:
    """Paths of the FMUs in ``out_dir``, (re)building those missing or out of date.

    For tests and tools that need the FMUs: ``make fmus`` builds them into
    ``build/fmus``; this reuses them when they match the current sources.

    Returns
    -------
    dict of str to Path
        FMU name -> ``.fmu`` file.
    """
    out_dir = Path(out_dir)
    names = discover_slaves() if names is None else list(names)
    stale = [n for n in names if not is_up_to_date(out_dir / f"{n}.fmu", n)]
    if stale:
        build_all(out_dir, stale)
    return {n: out_dir / f"{n}.fmu" for n in names}


def sources_digest(names: list[str] | None = None) -> str:
    """One hash of what the FMUs of ``names`` (default: every slave) are built from.

    Two checkouts or installations with the same digest build the same bytes: it covers
    each FMU's content hash (the vendored sources, this build module, pythonfmu's
    version). 16 hex digits; the FMU cache (:mod:`.cache`) is keyed by it.
    """
    names = discover_slaves() if names is None else sorted(names)
    sources = vendored_sources()
    h = hashlib.sha256()
    for name in names:
        h.update(f"{name}\0{_content_hash(name, sources)}\0".encode())
    return h.hexdigest()[:16]
