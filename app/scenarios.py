"""The walk-assist scenarios: plain data naming a shipped system, a parameter set,
timed events (:class:`~walkassist.cosim.scenario.ValueEvent`) and a scenario file of
signal manipulators and events (``<system>/scenarios/<file>.toml``, format in
``docs/scenarios.md``).

The paper's system ships as SSP sources in ``app/systems/paper/``; each scenario
adds one ``.ssv`` parameter set to it: the paper's four cases (section VI), and a
library beyond them (long corridors, a U-turn, a weak user on a steep hill, a downhill
walk, a sharp final heading, a start at rest), whose in-process twins are
:data:`walkassist.models.controller.closed_loop.LIBRARY_CASES`. The FMUs are looked up
by file name in the FMU folder: ``fmu_dir``, else ``$WALKASSIST_FMU_DIR``, else
``./build/fmus`` if it exists (a checkout after ``make fmus``), else the per-user cache
of :mod:`walkassist.fmu_build.cache` (built on first use).
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

from ..cosim.api import apply_replacements
from ..cosim.scenario import Scenario as EventScenario
from ..cosim.scenario import ValueEvent, read_scenario
from ..cosim.ssp.reader import read_parameter_set, read_system
from ..cosim.ssp.system import System
from ..errors import ConfigurationError
from ..fmu_build.cache import cached_fmu_dir

__all__ = ["Scenario", "SCENARIOS", "SYSTEMS_DIR", "LOCAL_FMU_DIR", "default_fmu_dir",
           "load_scenario", "get_scenario", "scenario_events", "write_system_archives"]

#: Folder of the shipped SSP sources.
SYSTEMS_DIR = Path(__file__).resolve().parent / "systems"


@dataclass(frozen=True)
class Scenario:
    """A named scenario.

    Attributes
    ----------
    name : str
    description : str
        One line, for ``walkassist scenarios``.
    system : str
        Folder under :data:`SYSTEMS_DIR`.
    parameter_set : str
        ``.ssv`` file under the system's ``resources/``.
    events : tuple of ValueEvent
    stop_time : float or None
        Stop time [s] replacing the system's default experiment (a long corridor needs
        more than its 40 s); None keeps it.
    events_file : str or None
        A scenario file (manipulators and events) under the system's ``scenarios/``.
    replacements : tuple of (str, str)
        Components whose FMU the scenario swaps, by component: (component, FMU file name
        in the FMU folder), applied as ``--replace`` is
        (:func:`~walkassist.cosim.api.apply_replacements`: parameters of the parameter set
        that the new FMU lacks are dropped).
    """

    name: str
    description: str
    system: str
    parameter_set: str
    events: tuple[ValueEvent, ...] = ()
    stop_time: float | None = None
    events_file: str | None = None
    replacements: tuple[tuple[str, str], ...] = ()


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("paper-flat-6", "flat ground, user force f_m = 6 N (paper Fig. 7)",
             "paper", "paper-flat-6.ssv"),
    Scenario("paper-flat-10", "flat ground, user force f_m = 10 N (paper Figs. 4-7)",
             "paper", "paper-flat-10.ssv"),
    Scenario("paper-flat-16", "flat ground, user force f_m = 16 N (paper Fig. 7)",
             "paper", "paper-flat-16.ssv"),
    Scenario("paper-slope-16", "logistic slope h = 0.2 m at y = 3 m, f_m = 16 N "
             "(paper Figs. 8-10)", "paper", "paper-slope-16.ssv"),
    Scenario("corridor-100", "library: goal (6, 100) m on flat ground, f_m = 16 N: 1 m/s "
             "all the way", "paper", "corridor-100.ssv", stop_time=130.0),
    Scenario("corridor-300", "library: goal (6, 300) m on flat ground, f_m = 16 N",
             "paper", "corridor-300.ssv", stop_time=340.0),
    Scenario("corridor-2000", "library: goal (6, 2000) m on flat ground, f_m = 16 N",
             "paper", "corridor-2000.ssv", stop_time=2100.0),
    Scenario("u-turn", "library: goal (3, -3) m behind the start, heading back, f_m = 10 N",
             "paper", "u-turn.ssv"),
    Scenario("weak-user-hill", "library: f_m = 4 N on a 0.5 m hill: the active mode drives",
             "paper", "weak-user-hill.ssv"),
    Scenario("downhill", "library: 0.5 m down with f_m = 60 N and v_max = 1.05 m/s: the "
             "speed guard holds the limit", "paper", "downhill.ssv"),
    Scenario("sharp-heading", "library: goal heading 2.2 rad with f_m = 2 N: active "
             "steering at the end", "paper", "sharp-heading.ssv"),
    Scenario("start-at-rest", "library: v = 0 at the start, f_m = 10 N: pushed up to the "
             "safe speed, then planned", "paper", "start-at-rest.ssv"),
    Scenario("paper-flat-10-sensor-lag", "paper-flat-10 with the controller's force sensor "
             "80 ms late", "paper", "paper-flat-10.ssv", events_file="sensor-lag.toml"),
    Scenario("paper-flat-10-noisy-sensor", "paper-flat-10 with a noisy (1.5 N) force sensor "
             "quantised to 0.5 N", "paper", "paper-flat-10.ssv", events_file="noisy-sensor.toml"),
    Scenario("user-stops", "paper-flat-10, the user lets go at t = 3 s (push overridden to 0)",
             "paper", "paper-flat-10.ssv", events_file="user-stops.toml"),
    # The hazards of the safety case (docs/safety.md, studies/safety.toml).
    Scenario("let-go-flat", "hazard: paper-flat-16, the user lets go at t = 3 s",
             "paper", "paper-flat-16.ssv", events_file="let-go.toml"),
    Scenario("let-go-slope", "hazard: paper-slope-16, the user lets go at t = 3 s",
             "paper", "paper-slope-16.ssv", events_file="let-go.toml"),
    Scenario("let-go-downhill", "hazard: downhill, the user lets go at t = 3 s",
             "paper", "downhill.ssv", events_file="let-go.toml"),
    Scenario("pull-back", "hazard: paper-flat-16, the user pulls back with 10 N from t = 3 s",
             "paper", "paper-flat-16.ssv", events_file="pull-back.toml"),
    Scenario("stop-restart", "hazard: paper-flat-16, no push from t = 3 s to 8 s, then the "
             "push again", "paper", "paper-flat-16.ssv", events_file="stop-restart.toml"),
    Scenario("sensor-dead", "hazard: paper-flat-16, the force sensor reads 0 N from t = 3 s "
             "while the user pushes", "paper", "paper-flat-16.ssv",
             events_file="sensor-dead.toml"),
    Scenario("sensor-stuck", "hazard: paper-flat-16, the force sensor stuck from t = 3 s, "
             "the user lets go at 5 s", "paper", "paper-flat-16.ssv",
             events_file="sensor-stuck.toml"),
    Scenario("sensor-x3", "hazard: downhill, the force sensor reads three times the push",
             "paper", "downhill.ssv", events_file="sensor-x3.toml"),
    Scenario("weak-brakes-downhill", "hazard: downhill, the closed-loop user (human_speed), "
             "brakes of 0.15 N m per wheel: too weak to hold v_max", "paper", "downhill.ssv", events_file="weak-brakes.toml",
             replacements=(("human", "human_speed.fmu"),)),
    Scenario("forced-fallback", "hazard: paper-flat-16, every re-plan falls back "
             "(evaluation_budget = 1), the user lets go at t = 3 s", "paper",
             "paper-flat-16.ssv", events_file="forced-fallback.toml"),
)}


#: The FMU folder of a checkout (``walkassist build``'s default, ``make fmus``).
LOCAL_FMU_DIR = Path("build", "fmus")


def default_fmu_dir() -> Path:
    """``$WALKASSIST_FMU_DIR`` if set, else ``./build/fmus`` if it is a folder, else the
    per-user cache (:func:`~walkassist.fmu_build.cache.cached_fmu_dir`), whose FMUs are
    built on the first call that needs them."""
    env = os.environ.get("WALKASSIST_FMU_DIR")
    if env:
        return Path(env)
    if LOCAL_FMU_DIR.is_dir():
        return LOCAL_FMU_DIR
    return cached_fmu_dir()


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; :class:`ConfigurationError` listing the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigurationError(f"unknown scenario {name!r}; known: "
                                 f"{', '.join(SCENARIOS)}") from None


def scenario_events(name: str) -> EventScenario:
    """The manipulators and timed events of the scenario called ``name``: its value
    events, then its scenario file."""
    sc = get_scenario(name)
    out = EventScenario(events=tuple(e.as_event() for e in sc.events))
    if sc.events_file:
        out = out + read_scenario(SYSTEMS_DIR / sc.system / "scenarios" / sc.events_file)
    return out


def load_scenario(name: str, *, fmu_dir: str | os.PathLike | None = None) -> System:
    """The scenario's :class:`System`: the shipped SSD, its parameter set, and the
    components' FMUs taken from ``fmu_dir`` by file name (the scenario's
    :attr:`~Scenario.replacements` swapped in)."""
    sc = get_scenario(name)
    folder = SYSTEMS_DIR / sc.system
    system = read_system(folder)
    values = read_parameter_set(folder / "resources" / sc.parameter_set)
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()
    comps = tuple(replace(c, source=str((fmu_dir / Path(c.source).name).resolve()))
                  for c in system.components)
    system = replace(system, name=sc.name, components=comps,
                     parameters=system.parameters + values,
                     stop_time=system.stop_time if sc.stop_time is None else sc.stop_time)
    if sc.replacements:
        # the drops and by-name connections are the scenario's design, not news
        system, _warnings = apply_replacements(
            system, {comp: fmu_dir / fmu for comp, fmu in sc.replacements})
    return system


def write_system_archives(fmu_dir: str | os.PathLike) -> list[Path]:
    """Pack each shipped system whose FMUs are all in ``fmu_dir`` as
    ``fmu_dir/<system>.ssp``: its SSD, every ``.ssv`` and the FMUs (``walkassist build``
    calls this). Systems with an FMU missing are skipped.

    Returns
    -------
    list of Path
        The archives written.
    """
    fmu_dir = Path(fmu_dir)
    written = []
    for folder in sorted(p for p in SYSTEMS_DIR.iterdir() if (p / "SystemStructure.ssd").is_file()):
        system = read_system(folder)
        fmus = [fmu_dir / Path(c.source).name for c in system.components]
        if not all(f.is_file() for f in fmus):
            continue
        out = fmu_dir / f"{folder.name}.ssp"
        part = out.with_suffix(".ssp.part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(folder / "SystemStructure.ssd", "SystemStructure.ssd")
            for ssv in sorted((folder / "resources").glob("*.ssv")):
                zf.write(ssv, f"resources/{ssv.name}")
            for f in sorted(set(fmus)):
                zf.write(f, f"resources/{f.name}")
        os.replace(part, out)
        written.append(out)
    return written
