"""``walkassist export-ssp --scenario NAME OUT.ssp``: a self-contained SSP archive.

The archive holds SystemStructure.ssd, the FMUs under ``resources/`` and the scenario's
effective parameter values as ``resources/<NAME>.ssv``; any SSP 1.0 tool, and
``walkassist run OUT.ssp``, can load it. ``--isolate COMP`` and ``--step-timeout``
write the components' isolation annotation (``<wa:Isolation/>``), which ``walkassist
run`` then follows.
"""

from __future__ import annotations

import argparse

from ..cosim.description import describe_fmu
from ..cosim.isolation import Isolation, apply_isolation
from ..cosim.system import check_system, system_units, write_ssp
from .scenarios import load_scenario

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``walkassist export-ssp``."""
    parser.add_argument("--scenario", required=True, metavar="NAME")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="where the FMUs are (default $WALKASSIST_FMU_DIR, else "
                             "./build/fmus, else the user cache, built on first use)")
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
    system = apply_isolation(system, Isolation.from_options(
        isolate=args.isolate, step_timeout=args.step_timeout))
    out = write_ssp(system, args.out, name=args.scenario,
                    units=system_units(system, descriptions))
    print(out)
    return 0
