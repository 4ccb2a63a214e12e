"""Parameter studies: a TOML study file expanded into runs, executed on Dask.

A *study* is plain data read from TOML (:func:`read_study`): a base system (a named
scenario or an SSP file), fixed parameter values, and *axes*. Each axis is a list of
values, a range (grid) or seeded random samples over one ``comp.var`` parameter, over
several linked parameters, over a setting of a named signal manipulator (``[[manipulator]]``
and ``[[event]]`` tables of the study, as in a scenario file: ``docs/scenarios.md``), or
over ``--replace`` FMUs of one component. The runs are the
Cartesian product of the axes, followed by any explicit ``[[cases]]``
(:func:`expand_runs`).

Every run is named by a hash of its inputs (:func:`RunSpec.name`): the system's and
every replacing FMU's content hashes, the parameter values, stop time, step and
algorithm. Its recording goes to ``DIR/runs/<name>.mcap`` and its row (parameters,
status, error, metrics) to ``DIR/runs/<name>.json``; a run whose row exists is done and is
skipped the next time (:func:`run_study`). ``DIR/results.csv`` (and ``results.parquet``
when pyarrow is installed) is rewritten from the rows of all the study's runs, in the
order of the expansion. A run that fails is a row with ``status = "failed"`` and its error.

Runs execute on a Dask cluster: by default a ``distributed.LocalCluster`` of worker
processes with one thread and one BLAS thread each; with ``scheduler=ADDRESS`` an existing
cluster, whose workers must have walkassist installed and see the same file system.

A study may *branch*: ``from = "RUN.mcap@T"`` in ``[study]`` starts every run from the
checkpoint at T s of that recording (``walkassist run --checkpoint-every``) instead of
from the start: the slaves' states are restored, each run's tunable parameters, events
and manipulators apply from T on, and its recording starts with the base run's messages
up to T (the master's ``branch``: ``docs/architecture.md``, Checkpoints).

The command ``walkassist sweep STUDY.toml [--out DIR] [--workers N] [--scheduler ADDR]``
is :func:`main`. The study file format is described in ``docs/studies.md``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import os
import sys
import time
import tomllib
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import dask
from distributed import Client, LocalCluster, as_completed

from ..analysis.metrics import compute_metrics, format_value, load_walk_assist_run
from ..analysis.safety import safety_metrics
from ..app.api import run_walkassist
from ..app.scenarios import (LOCAL_FMU_DIR, SYSTEMS_DIR, default_fmu_dir, get_scenario,
                             load_scenario, scenario_events)
from ..app.visualisation import walk_assist_logger
from ..blas import BLAS_ENV, numerics_record, numerics_summary, worker_env
from ..cosim.fmi.description import describe_fmu
from ..cosim.isolation.master import Isolation
from ..cosim.scenario import Scenario, parse_scenario, read_toml
from ..cosim.ssp.reader import read_system
from ..errors import ConfigurationError, WalkassistError
from ..recording.reader import load_checkpoint, parse_checkpoint_ref

__all__ = [
    "Axis",
    "Case",
    "Study",
    "RunSpec",
    "RunStatus",
    "StudyResult",
    "read_study",
    "expand_runs",
    "run_study",
    "execute_run",
    "check_runs",
    "file_sha256",
    "summary_table",
    "BLAS_ENV",
    "add_arguments",
    "main",
]

#: Version of the row format and of the run-hash recipe; part of every run's hash.
_RECIPE = 1

#: Prefix of the run parameters that set a manipulator's setting (``name.setting``).
MANIPULATOR_PREFIX = "manipulator:"

_ALGORITHMS = ("gauss-seidel", "jacobi")


class RunStatus:
    """Values of the ``status`` column."""

    OK = "ok"
    FAILED = "failed"


# --------------------------------------------------------------------------------------
# Study: plain data
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """One dimension of a study.

    Attributes
    ----------
    name : str
        Column label, e.g. ``"human.f_m"`` or ``"replace.human"``; the column holds the
        value of the first variable (linked axes) or the FMU's file name (replace axes).
    variables : tuple of str
        The ``comp.var`` parameters this axis sets (linked: all at once), or empty for a
        replace axis.
    replace : str or None
        The component whose FMU this axis swaps (``--replace comp=PATH``).
    scenario : bool
        A scenarios axis: each point is ``(name,)``, the named scenario the run starts
        from (``walkassist scenarios``) instead of the study's.
    joint : bool
        Linked variables drawn as joint random samples: each variable is a column.
    values : tuple of tuple
        One tuple per point of the axis: parameter values aligned with ``variables``;
        for a replace axis ``(fmu_path, parameters, rename)``: the absolute FMU path,
        the parameter values that go with that FMU (tuple of (``comp.var``, value)) and
        the renaming of other axes' variables for it (tuple of (old, new)), e.g.
        ``("human.f_m", "human.F_max")`` when that human model calls the user's
        strength ``F_max``.
    """

    name: str
    variables: tuple[str, ...]
    replace: str | None
    values: tuple[tuple[Any, ...], ...]
    joint: bool = False
    scenario: bool = False

    @property
    def columns(self) -> tuple[str, ...]:
        """The table columns of this axis: every variable of joint random samples (each
        is a dimension of its own), else the axis's name."""
        return self.variables if self.joint else (self.name,)

    def assignments(self) -> list[_Point]:
        """The points of the axis as (parameters, replacements, renames, label)."""
        out = []
        for point in self.values:
            if self.scenario:
                out.append(_Point({}, {}, {}, [(self.name, point[0])], scenario=point[0]))
            elif self.replace is not None:
                path, params, rename = point
                out.append(_Point(dict(params), {self.replace: path}, dict(rename),
                                  [(self.name, Path(path).name)]))
            else:
                params = dict(zip(self.variables, point))
                labels = (list(params.items()) if self.joint else [(self.name, point[0])])
                out.append(_Point(params, {}, {}, labels))
        return out


@dataclass(frozen=True)
class _Point:
    parameters: dict[str, Any]
    replace: dict[str, str]
    rename: dict[str, str]
    labels: list[tuple[str, Any]]
    scenario: str | None = None


@dataclass(frozen=True)
class Case:
    """An explicit extra run: parameter values and replacements on top of the base."""

    parameters: tuple[tuple[str, Any], ...] = ()
    replace: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Study:
    """A parameter study, as read from its TOML file.

    Attributes
    ----------
    name : str
    path : str
        The study file.
    scenario : str or None
        Named scenario the runs start from (``walkassist scenarios``), or
    system : str or None
        path of an SSP system (``.ssp`` archive, ``.ssd`` file or unpacked folder).
    stop_time : float or None
        Simulated time of each run [s]; None: the system's default.
    step_size : float or None
        Communication step [s]; None: the system's default.
    algorithm : str or None
        ``"gauss-seidel"`` or ``"jacobi"``; None: the master's default.
    fmu_dir : str
        Absolute folder where a scenario's FMUs and relatively named replacing FMUs are
        found: ``fmu_dir`` of the study file, else ``$WALKASSIST_FMU_DIR``, else
        ``./build/fmus``, else (a scenario study) the per-user FMU cache.
    parameters : tuple of (str, object)
        Values set in every run, by ``comp.var``.
    replace : tuple of (str, str)
        FMUs replaced in every run, by component.
    axes : tuple of Axis
    cases : tuple of Case
    events : str
        The study's ``[[manipulator]]`` and ``[[event]]`` tables as a scenario file's TOML
        (``""``: none); axes over ``manipulator = "name.setting"`` change their settings.
    isolation : Isolation or None
        ``isolate``, ``in_process``, ``step_timeout`` of ``[study]``: which components
        run in worker processes (see :func:`~walkassist.cosim.isolation.master.apply_isolation`).
    summary : tuple of str
        ``columns`` of ``[summary]``: the metrics of the study's summary table
        (``summary.md``, one row per run beside the axis columns); empty: none.
    branch_from : str
        ``from`` of ``[study]``: ``"/abs/RUN.mcap@T"``, the checkpoint every run starts
        from (``""``: none, from the start).
    """

    name: str
    path: str
    scenario: str | None = None
    system: str | None = None
    stop_time: float | None = None
    step_size: float | None = None
    algorithm: str | None = None
    fmu_dir: str = ""
    parameters: tuple[tuple[str, Any], ...] = ()
    replace: tuple[tuple[str, str], ...] = ()
    axes: tuple[Axis, ...] = ()
    cases: tuple[Case, ...] = ()
    events: str = ""
    isolation: Isolation | None = None
    summary: tuple[str, ...] = ()
    branch_from: str = ""


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, and nothing else: its hash is its name.

    Attributes
    ----------
    study : str
        Name of the study (not part of the hash).
    index : int
        Position in the expansion (not part of the hash).
    scenario, system : str or None
        The base (see :class:`Study`); ``system`` is an absolute path.
    system_sha256 : str
        Content hash of the base system (file or folder; for a scenario, the master's
        resolved system and FMUs).
    stop_time, step_size : float or None
        [s]
    algorithm : str or None
    parameters : tuple of (str, object)
        Every parameter value of the run (study-wide and axes), sorted by name; those
        named ``manipulator:<name>.<setting>`` set a manipulator's setting.
    replace : tuple of (str, str, str)
        (component, absolute FMU path, FMU SHA-256), sorted by component.
    labels : tuple of (str, object)
        The axis values of this run by column name (replace axes: the FMU's file name).
    fmu_dir : str
        Where a scenario's FMUs are found (their contents are in ``system_sha256``).
    events : str
        The study's manipulators and events (TOML, :attr:`Study.events`).
    isolation : Isolation or None
        The study's (not part of the hash: it does not change the results).
    branch_from : str
        The checkpoint the run starts from (:attr:`Study.branch_from`; ``""``: none).
    branch_sha256 : str
        Content hash of the recording it is in (part of the hash when set).
    """

    study: str
    index: int
    scenario: str | None
    system: str | None
    system_sha256: str
    stop_time: float | None
    step_size: float | None
    algorithm: str | None
    parameters: tuple[tuple[str, Any], ...]
    replace: tuple[tuple[str, str, str], ...]
    labels: tuple[tuple[str, Any], ...] = field(default=())
    fmu_dir: str = ""
    events: str = ""
    isolation: Isolation | None = None
    branch_from: str = ""
    branch_sha256: str = ""

    def hash_inputs(self) -> dict[str, Any]:
        """The inputs that identify the run (file contents by hash, not by path; the
        study's manipulators and events only when it has some, so that the names of the
        runs of studies without them stay as they were)."""
        extra = {"events": self.events} if self.events else {}
        if self.branch_from:  # the checkpoint by its file's contents and its time
            extra["branch"] = [self.branch_sha256, parse_checkpoint_ref(self.branch_from).time_s]
        return {**extra,
            "recipe": _RECIPE,
            "scenario": self.scenario,
            "system_sha256": self.system_sha256,
            "stop_time": self.stop_time,
            "step_size": self.step_size,
            "algorithm": self.algorithm,
            "parameters": [[k, _canonical(v)] for k, v in self.parameters],
            "replace": [[comp, sha] for comp, _path, sha in self.replace],
        }

    @property
    def name(self) -> str:
        """``run-`` and the first 16 hex digits of the SHA-256 of :meth:`hash_inputs`."""
        text = json.dumps(self.hash_inputs(), sort_keys=True, separators=(",", ":"))
        return "run-" + hashlib.sha256(text.encode()).hexdigest()[:16]


def _canonical(value: Any) -> Any:
    """A JSON-stable form: floats that are whole stay distinct from ints on purpose."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


# --------------------------------------------------------------------------------------
# Reading a study file
# --------------------------------------------------------------------------------------

_STUDY_KEYS = {"name", "scenario", "system", "stop_time", "step_size", "algorithm",
               "fmu_dir", "isolate", "in_process", "step_timeout", "from"}
_AXIS_KEYS = {"name", "variable", "variables", "replace", "values", "range", "random",
              "fmus", "manipulator", "scenarios"}


def read_study(path: str | os.PathLike) -> Study:
    """Read and validate a study file.

    Parameters
    ----------
    path : path-like
        The TOML file (format in ``docs/studies.md``). Relative paths inside it (system,
        ``fmu_dir``, FMUs) are taken relative to the file's folder.

    Returns
    -------
    Study

    Raises
    ------
    ConfigurationError
        The file is missing or not TOML, or has problems; all problems are listed.
    """
    path = Path(path)
    data = read_toml(path, what="study")

    problems: list[str] = []
    base = path.resolve().parent
    head = data.get("study", {})
    if not isinstance(head, dict):
        problems.append("[study] must be a table")
        head = {}
    for key in sorted(set(head) - _STUDY_KEYS):
        problems.append(f"[study]: unknown key {key!r}")
    for key in sorted(set(data) - {"study", "parameters", "replace", "axes", "cases",
                                   "manipulator", "event", "summary"}):
        problems.append(f"unknown table {key!r}")
    events = parse_scenario({k: data[k] for k in ("manipulator", "event") if k in data},
                            source=str(path))
    problems.extend(events.problems)

    scenario = head.get("scenario")
    system = head.get("system")
    raw_axes = data.get("axes", [])
    scenario_axes = [a.get("scenarios") for a in raw_axes
                     if isinstance(raw_axes, list) and isinstance(a, dict) and "scenarios" in a]
    if scenario is None and system is None and scenario_axes and \
            isinstance(scenario_axes[0], list) and scenario_axes[0]:
        scenario = scenario_axes[0][0]  # the base: the axis's first scenario
    if (scenario is None) == (system is None):
        problems.append("[study] needs exactly one of 'scenario' or 'system'")
    elif scenario_axes and system is not None:
        problems.append("[study]: a scenarios axis goes with a scenario, not a system")
    if system is not None:
        system_path = (base / str(system)).resolve()
        if not system_path.exists():
            problems.append(f"system {str(system)!r} not found ({system_path})")
        system = str(system_path)
    if scenario is not None and not isinstance(scenario, str):
        problems.append("'scenario' must be a string")

    if "fmu_dir" in head:
        fmu_dir = base / str(head["fmu_dir"])
    elif scenario is not None:
        fmu_dir = default_fmu_dir()
    else:
        fmu_dir = Path(os.environ.get("WALKASSIST_FMU_DIR") or LOCAL_FMU_DIR)
    fmu_dir = fmu_dir.resolve()
    if scenario is not None and not fmu_dir.is_dir():
        problems.append(f"FMU folder {str(fmu_dir)!r} not found (set fmu_dir in [study], "
                        "or $WALKASSIST_FMU_DIR, or run 'walkassist build')")

    def fmu_path(name: Any, where: str) -> str:
        if not isinstance(name, str):
            problems.append(f"{where}: FMU must be a path string, got {name!r}")
            return str(name)
        p = Path(name)
        if not p.is_absolute():
            candidates = [fmu_dir / p, base / p]
            p = next((c for c in candidates if c.exists()), candidates[0])
        if not p.exists():
            problems.append(f"{where}: FMU {name!r} not found ({p})")
        return str(p.resolve())

    stop_time = _number(head.get("stop_time"), "stop_time", problems, positive=True)
    step_size = _number(head.get("step_size"), "step_size", problems, positive=True)
    algorithm = head.get("algorithm")
    if algorithm is not None and algorithm not in _ALGORITHMS:
        problems.append(f"algorithm must be one of {', '.join(_ALGORITHMS)}, got {algorithm!r}")

    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        problems.append("[parameters] must be a table of \"comp.var\" = value")
        parameters = {}
    for key, value in parameters.items():
        _check_variable(key, "[parameters]", problems)
        _check_value(value, f"[parameters] {key}", problems)

    replace_tab = data.get("replace", {})
    if not isinstance(replace_tab, dict):
        problems.append("[replace] must be a table of component = \"path.fmu\"")
        replace_tab = {}
    replace = tuple(sorted((comp, fmu_path(p, f"[replace] {comp}"))
                           for comp, p in replace_tab.items()))

    axes = []
    if not isinstance(raw_axes, list):
        problems.append("axes must be an array of tables ([[axes]])")
        raw_axes = []
    for i, raw in enumerate(raw_axes):
        axis = _read_axis(raw, f"axes[{i}]", problems, fmu_path)
        if axis is not None:
            axes.append(axis)
    names = [a.name for a in axes]
    for dup in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"axis {dup!r} appears more than once")

    cases = []
    raw_cases = data.get("cases", [])
    if not isinstance(raw_cases, list):
        problems.append("cases must be an array of tables ([[cases]])")
        raw_cases = []
    for i, raw in enumerate(raw_cases):
        where = f"cases[{i}]"
        if not isinstance(raw, dict) or set(raw) - {"parameters", "replace"}:
            problems.append(f"{where}: a case has only 'parameters' and 'replace' tables")
            continue
        params = raw.get("parameters", {})
        for key, value in params.items():
            _check_variable(key, where, problems)
            _check_value(value, f"{where} {key}", problems)
        repl = {comp: fmu_path(p, f"{where} replace {comp}")
                for comp, p in raw.get("replace", {}).items()}
        cases.append(Case(tuple(sorted(params.items())), tuple(sorted(repl.items()))))

    summary = data.get("summary", {})
    columns = summary.get("columns", []) if isinstance(summary, dict) else None
    if not isinstance(summary, dict) or set(summary) - {"columns"} or \
            not isinstance(columns, list) or not all(isinstance(c, str) for c in columns):
        problems.append("[summary] has one key, columns: a list of metric names")
        columns = []
    isolation = _read_isolation(head, problems)
    branch_from = _read_branch(head.get("from"), base, problems)
    if problems:
        raise ConfigurationError("invalid study", path=str(path), problems=problems)
    return Study(
        name=str(head.get("name", path.stem)),
        path=str(path.resolve()),
        scenario=scenario,
        system=system,
        stop_time=stop_time,
        step_size=step_size,
        algorithm=algorithm,
        fmu_dir=str(fmu_dir),
        parameters=tuple(sorted(parameters.items())),
        replace=replace,
        axes=tuple(axes),
        cases=tuple(cases),
        events=events.to_toml() if events else "",
        isolation=isolation,
        summary=tuple(columns),
        branch_from=branch_from,
    )


def _read_branch(value: Any, base: Path, problems: list[str]) -> str:
    """``from = "RUN.mcap@T"`` (relative to the study file): ``"/abs/RUN.mcap@T"``, its
    checkpoint checked to exist; ``""`` without it."""
    if value is None:
        return ""
    if not isinstance(value, str) or not value:
        problems.append("[study] from must be \"RUN.mcap@T\" (a recording with checkpoints)")
        return ""
    try:
        ref = parse_checkpoint_ref(value)
        ref = type(ref)(str((base / ref.path).resolve()), ref.time_s)
        load_checkpoint(ref)
    except WalkassistError as err:
        problems.append(f"[study] from: {err}")
        return ""
    return str(ref)


def _read_isolation(head: dict, problems: list[str]) -> Isolation | None:
    """``isolate = ["human"]``, ``in_process = [...]`` (or ``"all"``) and
    ``step_timeout = S`` or ``{ human = S }`` of ``[study]``."""
    if not {"isolate", "in_process", "step_timeout"} & set(head):
        return None
    lists = {}
    for key in ("isolate", "in_process"):
        value = head.get(key, [])
        value = [value] if isinstance(value, str) else value
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            problems.append(f"[study] {key}: a list of component names (or \"all\")")
            value = []
        lists[key] = value
    timeout = head.get("step_timeout")
    items: list[str] = []
    if isinstance(timeout, dict):
        items = [f"{comp}={value}" for comp, value in timeout.items()]
    elif timeout is not None:
        items = [str(timeout)]
    try:
        return Isolation.from_options(isolate=lists["isolate"],
                                      in_process=lists["in_process"], step_timeout=items)
    except ConfigurationError as err:
        problems.append(f"[study] {err.message}")
        return None


def _number(value, name, problems, *, positive=False):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            positive and not value > 0):
        problems.append(f"{name} must be a {'positive ' if positive else ''}number, "
                        f"got {value!r}")
        return None
    return float(value)


def _check_variable(name, where, problems) -> None:
    if not isinstance(name, str) or name.count(".") < 1 or name.startswith(".") \
            or name.endswith("."):
        problems.append(f"{where}: {name!r} is not of the form comp.var")


def _check_value(value, where, problems) -> None:
    if isinstance(value, (dict, list)):
        problems.append(f"{where}: a parameter value is a number, boolean or string, "
                        f"got {value!r}")


def _read_axis(raw, where, problems, fmu_path) -> Axis | None:
    if not isinstance(raw, dict):
        problems.append(f"{where}: must be a table")
        return None
    for key in sorted(set(raw) - _AXIS_KEYS):
        problems.append(f"{where}: unknown key {key!r}")
    kinds = [k for k in ("variable", "variables", "replace", "manipulator", "scenarios")
             if k in raw]
    if len(kinds) != 1:
        problems.append(f"{where}: needs exactly one of 'variable', 'variables', 'replace', "
                        "'manipulator', 'scenarios'")
        return None
    if "scenarios" in raw:  # named scenarios: the column "scenario"
        names = raw["scenarios"]
        if not isinstance(names, list) or not names or \
                not all(isinstance(n, str) for n in names):
            problems.append(f"{where}: 'scenarios' must be a non-empty list of scenario names")
            return None
        for n in names:
            try:
                get_scenario(n)
            except ConfigurationError as err:
                problems.append(f"{where}: {err.message}")
        return Axis(str(raw.get("name", "scenario")), (), None, tuple((n,) for n in names),
                    scenario=True)
    if "manipulator" in raw:  # a setting of a named manipulator: "name.setting"
        setting = raw["manipulator"]
        if not isinstance(setting, str) or "." not in setting.strip("."):
            problems.append(f"{where}: manipulator must be \"name.setting\", got {setting!r}")
            return None
        raw = {k: v for k, v in raw.items() if k != "manipulator"}
        raw.setdefault("name", setting)
        raw["variable"] = MANIPULATOR_PREFIX + setting
    if "replace" in raw:
        comp = raw["replace"]
        fmus = raw.get("fmus")
        if not isinstance(fmus, list) or not fmus:
            problems.append(f"{where}: a replace axis needs a non-empty list 'fmus'")
            return None
        points = []
        for j, entry in enumerate(fmus):
            at = f"{where}.fmus[{j}]"
            if isinstance(entry, str):
                points.append((fmu_path(entry, at), (), ()))
                continue
            if not isinstance(entry, dict) or "fmu" not in entry or \
                    set(entry) - {"fmu", "parameters", "rename"}:
                problems.append(f"{at}: an FMU is a path or a table {{fmu, parameters, "
                                f"rename}}")
                continue
            params = entry.get("parameters", {})
            rename = entry.get("rename", {})
            for key, value in params.items():
                _check_variable(key, at, problems)
                _check_value(value, f"{at} {key}", problems)
            for old, new in rename.items():
                _check_variable(old, f"{at} rename", problems)
                if new != "":
                    _check_variable(new, f"{at} rename", problems)
            points.append((fmu_path(entry["fmu"], at), tuple(sorted(params.items())),
                           tuple(sorted(rename.items()))))
        return Axis(str(raw.get("name", f"replace.{comp}")), (), str(comp), tuple(points))

    variables = [raw["variable"]] if "variable" in raw else raw["variables"]
    if not isinstance(variables, list) or not variables:
        problems.append(f"{where}: 'variables' must be a non-empty list")
        return None
    for v in variables:
        _check_variable(v, where, problems)
    sources = [k for k in ("values", "range", "random") if k in raw]
    if len(sources) != 1:
        problems.append(f"{where}: needs exactly one of 'values', 'range', 'random'")
        return None
    linked = "variables" in raw
    name = str(raw.get("name", variables[0]))
    if "values" in raw:
        values = raw["values"]
        if not isinstance(values, list) or not values:
            problems.append(f"{where}: 'values' must be a non-empty list")
            return None
        points = []
        for value in values:
            point = tuple(value) if linked and isinstance(value, list) else (value,)
            if len(point) != len(variables):
                problems.append(f"{where}: value {value!r} does not give one value for "
                                f"each of {variables}")
                continue
            for v in point:
                _check_value(v, where, problems)
            points.append(point)
        return Axis(name, tuple(variables), None, tuple(points))
    if linked and "random" in raw:  # joint samples: every point draws every variable
        draws = _random_values(raw["random"], where, problems, width=len(variables))
        if draws is None:
            return None
        return Axis(name, tuple(variables), None, tuple(draws), joint=True)
    if linked:
        problems.append(f"{where}: linked 'variables' take explicit 'values' lists or "
                        "'random' samples")
        return None
    if "range" in raw:
        numbers = _range_values(raw["range"], where, problems)
    else:
        numbers = _random_values(raw["random"], where, problems, width=1)
        numbers = None if numbers is None else [point[0] for point in numbers]
    if numbers is None:
        return None
    return Axis(name, tuple(variables), None, tuple((v,) for v in numbers))


def _range_values(spec, where, problems) -> list[float] | None:
    """``{start, stop, num}`` (inclusive linspace) or ``{start, stop, step}``."""
    if not isinstance(spec, dict) or not {"start", "stop"} <= set(spec) \
            or len({"num", "step"} & set(spec)) != 1 or set(spec) - {"start", "stop", "num", "step"}:
        problems.append(f"{where}: range is {{start, stop, num}} or {{start, stop, step}}")
        return None
    start, stop = spec["start"], spec["stop"]
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (start, stop)):
        problems.append(f"{where}: range start and stop must be numbers")
        return None
    if "num" in spec:
        num = spec["num"]
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            problems.append(f"{where}: range num must be a positive integer")
            return None
        if num == 1:
            return [float(start)]
        return [float(start + (stop - start) * i / (num - 1)) for i in range(num)]
    step = spec["step"]
    if not isinstance(step, (int, float)) or isinstance(step, bool) or step == 0 or \
            (stop - start) / step < 0:
        problems.append(f"{where}: range step must be a non-zero number towards stop")
        return None
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    return [float(start + i * step) for i in range(count)]


def _random_values(spec, where, problems, *, width: int) -> list[tuple[float, ...]] | None:
    """``{samples, seed, low, high}`` (uniform) or ``{samples, seed, mean, std}`` (normal);
    for ``width`` > 1 linked variables the bounds are lists, one entry per variable.

    Returns ``samples`` points of ``width`` values each, drawn from
    ``numpy.random.default_rng(seed)``.
    """
    keys = set(spec) if isinstance(spec, dict) else set()
    uniform, normal = {"low", "high"} <= keys, {"mean", "std"} <= keys
    if not {"samples", "seed"} <= keys or uniform == normal or \
            keys - {"samples", "seed", "low", "high", "mean", "std"}:
        problems.append(f"{where}: random is {{samples, seed, low, high}} or "
                        f"{{samples, seed, mean, std}}")
        return None
    samples, seed = spec["samples"], spec["seed"]
    if not isinstance(samples, int) or samples < 1 or not isinstance(seed, int):
        problems.append(f"{where}: random samples must be a positive integer, seed an integer")
        return None
    names = ("low", "high") if uniform else ("mean", "std")
    bounds = []
    for key in names:
        value = spec[key]
        value = value if isinstance(value, list) else [value]
        if len(value) != width or not all(isinstance(v, (int, float)) and
                                          not isinstance(v, bool) for v in value):
            what = "a number" if width == 1 else f"a list of {width} numbers"
            problems.append(f"{where}: random {key} must be {what}")
            return None
        bounds.append([float(v) for v in value])
    import numpy as np

    first, second = (np.array(b) for b in bounds)
    rng = np.random.default_rng(seed)
    if uniform:
        if not np.all(second >= first):
            problems.append(f"{where}: random high must be >= low")
            return None
        draws = rng.uniform(first, second, (samples, width))
    else:
        if not np.all(second >= 0):
            problems.append(f"{where}: random std must be >= 0")
            return None
        draws = rng.normal(first, second, (samples, width))
    return [tuple(float(x) for x in row) for row in draws]


# --------------------------------------------------------------------------------------
# Expansion
# --------------------------------------------------------------------------------------


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file, or of a folder's files (relative names and contents)."""
    path = Path(path)
    digest = hashlib.sha256()
    if path.is_dir():
        for item in sorted(p for p in path.rglob("*") if p.is_file()):
            digest.update(item.relative_to(path).as_posix().encode() + b"\0")
            digest.update(bytes.fromhex(file_sha256(item)))
        return digest.hexdigest()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def expand_runs(study: Study, *, system_sha256: str | None = None) -> list[RunSpec]:
    """The runs of a study: the Cartesian product of its axes, then its cases.

    Parameters
    ----------
    study : Study
    system_sha256 : str, optional
        Content hash of the base system; default: computed from ``study.system`` or,
        for a scenario, from the master's resolution of it (:func:`_scenario_sha256`).

    Returns
    -------
    list of RunSpec
        In a fixed order: the first axis varies slowest. A study without axes or cases
        has one run, the base.
    """
    base_sha256 = system_sha256
    system_hashes: dict[str | None, str] = {}

    def system_sha(scenario: str | None) -> str:
        if base_sha256 is not None and scenario == study.scenario:
            return base_sha256
        if scenario not in system_hashes:
            system_hashes[scenario] = (file_sha256(study.system) if study.system is not None
                                       else _scenario_sha256(scenario, study.fmu_dir))
        return system_hashes[scenario]

    fmu_hashes: dict[str, str] = {}

    def sha(p: str) -> str:
        if p not in fmu_hashes:
            fmu_hashes[p] = file_sha256(p)
        return fmu_hashes[p]

    def spec(index, params, repl, labels, rename=None, scenario=None) -> RunSpec:
        merged = dict(study.parameters)
        merged.update(params)
        for old, new in (rename or {}).items():
            if old in merged:
                value = merged.pop(old)
                if new:  # renamed to "": that FMU has no such parameter, drop it
                    merged[new] = value
        replace = dict(study.replace)
        replace.update(repl)
        scenario = scenario or study.scenario
        return RunSpec(
            study=study.name, index=index, scenario=scenario, system=study.system,
            system_sha256=system_sha(scenario), stop_time=study.stop_time,
            step_size=study.step_size, algorithm=study.algorithm,
            parameters=tuple(sorted(merged.items())),
            replace=tuple((c, p, sha(p)) for c, p in sorted(replace.items())),
            labels=tuple(labels), fmu_dir=study.fmu_dir, events=study.events,
            isolation=study.isolation, branch_from=study.branch_from,
            branch_sha256=branch_sha)

    branch_sha = (file_sha256(parse_checkpoint_ref(study.branch_from).path)
                  if study.branch_from else "")
    runs: list[RunSpec] = []
    points = [axis.assignments() for axis in study.axes]
    for combo in itertools.product(*points):
        params: dict[str, Any] = {}
        repl: dict[str, str] = {}
        rename: dict[str, str] = {}
        labels: list[tuple[str, Any]] = []
        scenario = None
        for point in combo:
            params.update(point.parameters)
            repl.update(point.replace)
            rename.update(point.rename)
            labels.extend(point.labels)
            scenario = point.scenario or scenario
        runs.append(spec(len(runs), params, repl, labels, rename, scenario))
    if not study.axes and study.cases:
        runs.clear()
    for case in study.cases:
        labels = list(case.parameters) + [(f"replace.{c}", Path(p).name)
                                          for c, p in case.replace]
        runs.append(spec(len(runs), dict(case.parameters), dict(case.replace), labels))
    return runs


def check_runs(study: Study, runs: Sequence[RunSpec]) -> None:
    """Check, before anything runs, that every parameter a run sets names a component of
    its system and a variable of that component's FMU (the replacing one where a run
    swaps it).

    Raises
    ------
    ConfigurationError
        Listing every unknown component and variable once, with the study file. A
        missing or unreadable FMU is not reported here: the runs that need it fail, each
        with its error.
    """
    bases: dict[str | None, dict[str, str]] = {}

    def sources_of(scenario: str | None) -> dict[str, str]:
        if scenario not in bases:
            base = (load_scenario(scenario, fmu_dir=study.fmu_dir) if scenario is not None
                    else read_system(study.system))
            bases[scenario] = {c.name: c.source for c in base.components}
        return bases[scenario]

    names: dict[str, set[str] | None] = {}

    def variables_of(path: str) -> set[str] | None:
        if path not in names:
            try:
                names[path] = {v.name for v in describe_fmu(path).variables}
            except WalkassistError:
                names[path] = None
        return names[path]

    problems: dict[str, None] = {}
    for spec in runs:
        sources = sources_of(spec.scenario)
        fmus = dict(sources)
        fmus.update((comp, path) for comp, path, _sha in spec.replace)
        for comp, _path, _sha in spec.replace:
            if comp not in sources:
                problems[f"replace {comp}: no component {comp!r} in the system "
                         f"(components: {', '.join(sources)})"] = None
        try:
            _run_events(spec)
        except ConfigurationError as err:
            for p in err.problems or (err.message,):
                problems[p] = None
        for key, _value in spec.parameters:
            if key.startswith(MANIPULATOR_PREFIX):
                continue
            comp, _, var = key.partition(".")
            if comp not in fmus:
                problems[f"{key}: no component {comp!r} in the system "
                         f"(components: {', '.join(sources)})"] = None
                continue
            known = variables_of(fmus[comp])
            if known is not None and var not in known:
                problems[f"{key}: {Path(fmus[comp]).name} has no variable {var!r}"] = None
    if problems:
        raise ConfigurationError("the study sets variables its FMUs do not have",
                                 path=study.path, problems=list(problems))


# The three places where a study meets the master and the analysis.


def _scenario_sha256(scenario: str, fmu_dir: str) -> str:
    """Content hash of a named scenario as the master resolves it: its name and timed
    events, the shipped SSP sources of its system (``.ssd`` and every ``.ssv``), and
    each component's FMU in ``fmu_dir`` (``"missing"`` for an FMU not there: the runs
    then fail, and are new runs once the FMU is built)."""
    found = get_scenario(scenario)
    events = scenario_events(scenario)
    events = events.to_toml() if events else repr(found.events)
    digest = hashlib.sha256(f"scenario:{scenario}\0{events}\0".encode())
    digest.update(bytes.fromhex(file_sha256(SYSTEMS_DIR / found.system)))
    for component in load_scenario(scenario, fmu_dir=fmu_dir).components:
        source = Path(component.source)
        sha = file_sha256(source) if source.is_file() else "missing"
        digest.update(f"{component.name}\0{sha}\0".encode())
    return digest.hexdigest()


def _simulate(spec: RunSpec, mcap_path: str) -> None:
    """One run through the master (:func:`~walkassist.app.api.run_scenario` or
    :func:`~walkassist.app.api.run_walkassist`), recorded to ``mcap_path`` by the MCAP
    logger with the walker's Foxglove topics."""

    parameters = {k: v for k, v in spec.parameters if not k.startswith(MANIPULATOR_PREFIX)}
    replacements = {comp: path for comp, path, _sha in spec.replace}
    command = ["walkassist", "sweep", f"--study={spec.study}", f"--run={spec.name}"]
    events = _run_events(spec)
    with walk_assist_logger(mcap_path, command_line=command) as observer:
        system = (load_scenario(spec.scenario, fmu_dir=spec.fmu_dir)
                  if spec.scenario is not None else spec.system)
        run_walkassist(system, parameters=parameters, replacements=replacements,
                       stop_time=spec.stop_time, step_size=spec.step_size,
                       algorithm=spec.algorithm, observers=(observer,),
                       scenario=spec.scenario, isolation=spec.isolation, events=events,
                       resume=spec.branch_from or None, branch=bool(spec.branch_from))


def _run_events(spec: RunSpec) -> Scenario | None:
    """The manipulators and events of a run: the named scenario's, then the study's,
    with the run's manipulator settings (:data:`MANIPULATOR_PREFIX`) applied.

    Raises
    ------
    ConfigurationError
        For a setting of a manipulator that does not exist, or a bad value."""
    events = scenario_events(spec.scenario) if spec.scenario is not None else Scenario()
    if spec.events:
        events = events + parse_scenario(tomllib.loads(spec.events), source=spec.study)
    settings = {k[len(MANIPULATOR_PREFIX):]: v for k, v in spec.parameters
                if k.startswith(MANIPULATOR_PREFIX)}
    if settings:
        events = events.with_settings(settings)
    return events or None


def _metrics(mcap_path: str) -> dict[str, Any]:
    """The analysis metrics of a recorded run, its safety measures included (flat dict
    of scalars)."""
    run = load_walk_assist_run(mcap_path)
    return {**compute_metrics(run), **safety_metrics(run)}


# --------------------------------------------------------------------------------------
# One run (on a worker)
# --------------------------------------------------------------------------------------


def execute_run(spec: RunSpec, runs_dir: str) -> dict[str, Any]:
    """Run one simulation, record it to MCAP, compute its metrics; never raises.

    Meant to run on a Dask worker. The recording goes to ``runs_dir/<name>.mcap``.

    Parameters
    ----------
    spec : RunSpec
    runs_dir : str
        Folder of the recordings (absolute; shared with the client).

    Returns
    -------
    dict
        The run's row: ``run``, ``status`` (:class:`RunStatus`), ``error`` (one line, ""
        when ok), the labels of its axes, the metrics, ``wall_time_s`` and
        ``cpu_time_s`` [s] (the worker process's CPU time during the run) and ``mcap``;
        ``traceback`` only for errors that are not a :class:`WalkassistError` (bugs);
        ``inputs`` (everything the run was made of) and ``worker`` (process id, BLAS
        thread settings and ``numerics``, the profile and kernels it ran:
        :func:`walkassist.blas.numerics_summary`) are kept in the run's JSON file, not in
        the table.
    """
    name = spec.name
    mcap = Path(runs_dir) / f"{name}.mcap"
    row: dict[str, Any] = {"run": name, "status": RunStatus.OK, "error": ""}
    row.update(spec.labels)
    row["inputs"] = {
        "scenario": spec.scenario, "system": spec.system,
        "system_sha256": spec.system_sha256, "stop_time": spec.stop_time,
        "step_size": spec.step_size, "algorithm": spec.algorithm,
        "parameters": {k: _canonical(v) for k, v in spec.parameters},
        "replace": {c: {"path": p, "sha256": h} for c, p, h in spec.replace},
    }
    if spec.branch_from:
        row["inputs"]["from"] = {"checkpoint": spec.branch_from, "sha256": spec.branch_sha256}
    row["worker"] = {"pid": os.getpid(), **{k: os.environ.get(k) for k in BLAS_ENV},
                     "numerics": numerics_summary(numerics_record())}
    start, cpu_start = time.perf_counter(), time.process_time()
    try:
        mcap.parent.mkdir(parents=True, exist_ok=True)
        partial = mcap.with_suffix(".mcap.part")
        try:
            _simulate(spec, str(partial))
        finally:
            if partial.exists():
                os.replace(partial, mcap)
        row.update(_metrics(str(mcap)))
    except WalkassistError as err:
        row.update(status=RunStatus.FAILED, error=_one_line(err))
    except Exception as err:  # a bug in a model or the master: keep it in the row
        row.update(status=RunStatus.FAILED, error=_one_line(err),
                   traceback=traceback.format_exc())
    row["wall_time_s"] = time.perf_counter() - start
    row["cpu_time_s"] = time.process_time() - cpu_start
    row["mcap"] = str(mcap) if mcap.exists() else ""
    return row


def _one_line(err: BaseException) -> str:
    text = " | ".join(line.strip() for line in str(err).splitlines() if line.strip())
    return f"{type(err).__name__}: {text}"


# --------------------------------------------------------------------------------------
# The study on a cluster
# --------------------------------------------------------------------------------------


@dataclass
class StudyResult:
    """What a call of :func:`run_study` did.

    Attributes
    ----------
    study : Study
    out_dir : str
    rows : list of dict
        One row per run of the study, in expansion order (as in ``results.csv``).
    executed : list of str
        Names of the runs executed by this call.
    skipped : list of str
        Names of the runs found done and not executed again.
    results_csv : str
    results_parquet : str or None
        None when pyarrow is not installed.
    summary_md : str or None
        The summary table (``[summary] columns``); None when the study has none.
    wall_time : float
        Wall time of the call [s].
    cluster_time : float
        Of which starting the cluster and connecting to it [s] (0 when nothing ran).
    """

    study: Study
    out_dir: str
    rows: list[dict[str, Any]]
    executed: list[str]
    skipped: list[str]
    results_csv: str
    results_parquet: str | None
    wall_time: float = 0.0
    cluster_time: float = 0.0
    summary_md: str | None = None

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Rows of the runs that failed (now or before)."""
        return [r for r in self.rows if r.get("status") != RunStatus.OK]

    def to_pandas(self):
        """The rows as a ``pandas.DataFrame`` (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(self.rows)


def run_study(study: Study, out_dir: str | os.PathLike, *, workers: int = 2,
              scheduler: str | None = None, retry_failed: bool = False,
              progress: bool | None = None, runs: Sequence[RunSpec] | None = None
              ) -> StudyResult:
    """Execute the runs of a study that are not done yet, and write the results table.

    Parameters
    ----------
    study : Study
    out_dir : path-like
        Output folder: ``runs/<name>.mcap``, ``runs/<name>.json``, ``results.csv``,
        ``results.parquet`` (if pyarrow is present), ``study.toml`` (a copy) and
        ``study.json`` (the axis columns and the run names).
    workers : int, default 2
        Worker processes of the local cluster (ignored with ``scheduler``).
    scheduler : str, optional
        Address of an existing Dask scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
    retry_failed : bool, default False
        Execute again the runs whose row says they failed.
    progress : bool, optional
        Draw a progress bar on stderr; default: when stderr is a terminal, else one line
        per finished run.
    runs : sequence of RunSpec, optional
        The expansion, if already computed (default :func:`expand_runs`).

    Returns
    -------
    StudyResult

    Raises
    ------
    ConfigurationError
        A run sets a variable its FMUs do not have (:func:`check_runs`), or the cluster
        cannot be reached.
    """
    started = time.perf_counter()
    timing = {"cluster": 0.0}
    out = Path(out_dir).resolve()
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    if Path(study.path).is_file():
        (out / "study.toml").write_bytes(Path(study.path).read_bytes())
    specs = list(expand_runs(study) if runs is None else runs)
    check_runs(study, specs)
    label_order = list(dict.fromkeys(k for s in specs for k, _ in s.labels))
    _write_json(out / "study.json", {"name": study.name, "source": study.path,
                                     "axes": label_order,
                                     "runs": [s.name for s in _unique(specs)]})

    rows: dict[str, dict[str, Any]] = {}
    todo: list[RunSpec] = []
    skipped: list[str] = []
    for spec in specs:
        if spec.name in rows:
            continue  # two points of the study are the same run
        row = _read_row(runs_dir / f"{spec.name}.json")
        if row is not None and (row.get("status") == RunStatus.OK or not retry_failed):
            row.update(spec.labels)
            rows[spec.name] = row
            skipped.append(spec.name)
        else:
            rows[spec.name] = {}
            todo.append(spec)

    bar = _Progress(len(todo), len(skipped), enabled=progress)
    executed: list[str] = []
    try:
        if todo:
            finished = _dispatch(todo, str(runs_dir), workers, scheduler, timing)
            try:
                for spec, row, persist in finished:
                    rows[spec.name] = row
                    if persist:
                        _write_json(runs_dir / f"{spec.name}.json", row)
                    executed.append(spec.name)
                    bar.update(row)
            finally:
                finished.close()  # shuts the local cluster down, also on Ctrl-C
    finally:
        bar.close()
        ordered = [dict(rows[s.name], run=s.name) for s in _unique(specs) if rows[s.name]]
        csv_path, parquet_path = _write_table(out, ordered, label_order)
        summary_md = (_write_summary(out, ordered, label_order, study.summary)
                      if study.summary else None)
    return StudyResult(study, str(out), ordered, executed, skipped, csv_path, parquet_path,
                       wall_time=time.perf_counter() - started,
                       cluster_time=timing["cluster"], summary_md=summary_md)


def _unique(specs: Iterable[RunSpec]) -> list[RunSpec]:
    seen, out = set(), []
    for s in specs:
        if s.name not in seen:
            seen.add(s.name)
            out.append(s)
    return out


def _dispatch(todo: list[RunSpec], runs_dir: str, workers: int, scheduler: str | None,
              timing: dict[str, float]):
    """Yield (spec, row, persist) as runs finish on the cluster; time the cluster's
    start into ``timing["cluster"]`` [s]."""
    token = uuid.uuid4().hex[:8]
    started = time.perf_counter()
    # A run that kills its worker (a crashing FMU) is tried on one other worker, then
    # reported: KilledWorker after the second loss instead of dask's default fourth.
    environ = worker_env()  # the threads and the numerics profile of this process
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ,
                          "distributed.scheduler.allowed-failures": 1}):
        if scheduler is None:
            if workers < 1:
                raise ConfigurationError(f"--workers must be at least 1, got {workers}")
            saved = {k: os.environ.get(k) for k in environ}
            os.environ.update(environ)  # inherited by the spawned worker processes
            try:
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                       processes=True, host="127.0.0.1",
                                       # its HTTP server (always started) on a free port
                                       dashboard_address="127.0.0.1:0",
                                       env=dict(environ))
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
        else:
            cluster = None
        try:
            try:
                client = Client(cluster if cluster is not None else scheduler,
                                timeout="20s")
            except (OSError, TimeoutError) as err:
                raise ConfigurationError(
                    f"cannot reach the Dask scheduler at {scheduler}: {err}") from err
            with client:
                if cluster is not None:
                    client.wait_for_workers(workers)
                    client.run(_warm_up)
                timing["cluster"] = time.perf_counter() - started
                futures = {}
                for spec in todo:
                    fut = client.submit(execute_run, spec, runs_dir, pure=False,
                                        key=f"walkassist-{spec.name}-{token}")
                    futures[fut] = spec
                for fut in as_completed(futures):
                    spec = futures[fut]
                    try:
                        row = fut.result()
                        persist = True
                    except Exception as err:  # the worker died or the cluster failed
                        row = {"run": spec.name, "status": RunStatus.FAILED,
                               "error": _one_line(err), **dict(spec.labels)}
                        persist = False  # not the run's fault: try it again next time
                    yield spec, row, persist
        finally:
            if cluster is not None:
                cluster.close()


def _warm_up() -> None:
    """Run once per local worker before the runs are timed: unpickling this function
    imports this module, and with it everything a run needs."""


def _read_row(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _write_json(path: Path, row: Mapping[str, Any]) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(row, indent=1, default=str), encoding="utf-8")
    os.replace(tmp, path)


#: Keys of a row that stay in its JSON file and out of the table.
_JSON_ONLY = ("traceback", "inputs", "worker")


def _columns(rows: Sequence[Mapping[str, Any]], labels: Sequence[str]) -> list[str]:
    """run, status, error, the axis columns in axis order, metrics, wall time, mcap."""
    first = ["run", "status", "error", *labels]
    last = ["wall_time_s", "cpu_time_s", "mcap"]
    seen: list[str] = []
    for row in rows:
        for key in row:
            if key not in seen and key not in first and key not in last \
                    and key not in _JSON_ONLY:
                seen.append(key)
    return first + seen + last


def _write_table(out: Path, rows: list[dict[str, Any]],
                 labels: Sequence[str]) -> tuple[str, str | None]:
    columns = _columns(rows, labels)
    csv_path = out / "results.csv"
    tmp = csv_path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k)) for k in columns})
    os.replace(tmp, csv_path)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return str(csv_path), None
    table = pa.Table.from_pylist([{k: _parquet_cell(row.get(k)) for k in columns}
                                  for row in rows])
    parquet_path = out / "results.parquet"
    pq.write_table(table, parquet_path)
    return str(csv_path), str(parquet_path)


def summary_table(rows: Sequence[Mapping[str, Any]], labels: Sequence[str],
                  columns: Sequence[str]) -> list[str]:
    """The summary table as Markdown lines: one row per run, its axis values, then the
    ``columns`` (4 significant digits; ``-``: no value, e.g. a failed run), then, when a
    run failed, an ``error`` column."""
    errors = any(row.get("error") for row in rows)
    head = [*labels, *columns, *(["error"] if errors else [])]
    lines = ["| " + " | ".join(f"`{c}`" if c in columns else c for c in head) + " |",
             "|" + "---|" * len(head)]
    for row in rows:
        cells = [format_value(row.get(c, math.nan)) for c in (*labels, *columns)]
        if errors:
            cells.append(str(row.get("error") or ""))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _write_summary(out: Path, rows: list[dict[str, Any]], labels: Sequence[str],
                   columns: Sequence[str]) -> str:
    path = out / "summary.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(summary_table(rows, labels, columns)) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return str(path)


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return value


def _parquet_cell(value: Any) -> Any:
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return value


class _Progress:
    """Runs done and failed on stderr: a redrawn bar on a terminal, else a line per run."""

    def __init__(self, total: int, skipped: int, *, enabled: bool | None) -> None:
        self.total, self.done, self.failed = total, 0, 0
        self.tty = sys.stderr.isatty() if enabled is None else bool(enabled)
        self.start = time.perf_counter()
        print(f"walkassist sweep: {total} runs to do, {skipped} already done",
              file=sys.stderr, flush=True)

    def update(self, row: Mapping[str, Any]) -> None:
        self.done += 1
        self.failed += row.get("status") != RunStatus.OK
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        text = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} done, "
                f"{self.failed} failed, {time.perf_counter() - self.start:.0f} s")
        if self.tty:
            print("\r" + text, end="", file=sys.stderr, flush=True)
        else:
            status = row.get("status")
            print(f"{text}  {row.get('run')} {status}"
                  + (f": {row.get('error')}" if status != RunStatus.OK else ""),
                  file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.tty and self.total:
            print(file=sys.stderr, flush=True)
            self.total = 0


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walkassist sweep``."""
    parser.add_argument("study", help="study file (TOML, see docs/studies.md)")
    parser.add_argument("-o", "--out", metavar="DIR",
                        help="output folder (default: runs/<study name>)")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="worker processes of the local Dask cluster (default 2)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="use the existing Dask cluster at ADDRESS instead")
    parser.add_argument("--retry-failed", action="store_true",
                        help="execute again the runs that failed before")
    parser.add_argument("--list", action="store_true",
                        help="check the study, print its runs and exit")


def main(args: argparse.Namespace) -> int:
    """``walkassist sweep``: 0 when every run of the study has a row (failed runs too)."""
    study = read_study(args.study)
    specs = expand_runs(study)
    check_runs(study, specs)
    if args.list:
        for spec in specs:
            labels = ", ".join(f"{k}={v}" for k, v in spec.labels)
            print(f"{spec.name}  {labels}")
        return 0
    out = args.out or os.path.join("runs", study.name)
    result = run_study(study, out, workers=args.workers, scheduler=args.scheduler,
                       retry_failed=args.retry_failed, runs=specs)
    n_failed = len(result.failed)
    if result.summary_md:
        print(Path(result.summary_md).read_text(encoding="utf-8"), end="")
    print(f"{len(result.rows)} runs ({len(result.executed)} executed, "
          f"{len(result.skipped)} already done), {len(result.rows) - n_failed} ok, "
          f"{n_failed} failed: {result.results_csv}")
    return 0
