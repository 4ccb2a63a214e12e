"""``walkassist export-ssp --scenario NAME OUT.ssp``: a self-contained SSP archive.

The archive holds SystemStructure.ssd, the FMUs under ``resources/`` and the scenario's
effective parameter values as ``resources/<NAME>.ssv``; any SSP 1.0 tool, and
``walkassist run OUT.ssp``, can load it. The scenario's manipulators and timed events (and
those of ``--events FILE.toml``) travel as TOML in the annotation ``<wa:Scenario>`` of
``ssd:DefaultExperiment`` (docs/scenarios.md); ``walkassist run OUT.ssp`` applies them.
``--isolate COMP`` and ``--step-timeout``
write the components' isolation annotation (``<wa:Isolation/>``), which ``walkassist
run`` then follows.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from ..cosim.fmi.description import describe_fmu
from ..cosim.isolation.master import Isolation, apply_isolation
from ..cosim.observer import s_to_ns
from ..cosim.scenario import check_scenario, read_scenario
from ..cosim.ssp.checks import check_system
from ..cosim.ssp.units import system_units
from ..cosim.ssp.writer import write_ssp
from .scenarios import load_scenario, scenario_events

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``walkassist export-ssp``."""
    parser.add_argument("--scenario", required=True, metavar="NAME")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="where the FMUs are (default $WALKASSIST_FMU_DIR, else "
                             "./build/fmus, else the user cache, built on first use)")
    parser.add_argument("--events", action="append", default=[], metavar="FILE.toml",
                        help="manipulators and timed events to keep in the archive "
                             "(after the scenario's own; repeatable)")
    parser.add_argument("--isolate", action="append", default=[], metavar="COMP|all",
                        help="annotate a component to run in a worker process (repeatable)")
    parser.add_argument("--step-timeout", action="append", default=[], metavar="S|COMP=S",
                        help="annotate a step timeout [s] (see `walkassist run --help`)")
    parser.add_argument("out", metavar="OUT.ssp")


def main(args: argparse.Namespace) -> int:
    """Write the archive; print its path."""
    system = load_scenario(args.scenario, fmu_dir=args.fmu_dir)
    descriptions = {c.name: describe_fmu(c.source, component=c.name)
                    for c in system.components}
    check_system(system, descriptions)
    script = scenario_events(args.scenario)
    for path in args.events:
        script = script + read_scenario(path)
    if script:
        check_scenario(script, connections=system.connections,
                       step_size_ns=s_to_ns(system.step_size),
                       start_time_ns=s_to_ns(system.start_time),
                       stop_time_ns=(2**62 if system.stop_time is None
                                     else s_to_ns(system.stop_time)),
                       step_multiples={c.name: c.step_multiple for c in system.components},
                       variables={n: {v.name: v for v in d.variables}
                                  for n, d in descriptions.items()})
        system = replace(system, scenario_text=script.to_toml())
    system = apply_isolation(system, Isolation.from_options(
        isolate=args.isolate, step_timeout=args.step_timeout))
    out = write_ssp(system, args.out, name=args.scenario,
                    units=system_units(system, descriptions))
    print(out)
    return 0
