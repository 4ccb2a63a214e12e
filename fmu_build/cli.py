"""``walkassist build``: build every FMU of ``fmu_build/slaves/`` into a folder."""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``walkassist build``."""
    parser.add_argument("--out", default="build/fmus",
                        help="output folder (default: build/fmus)")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help="build only these FMUs (default: every slave module)")


def main(args: argparse.Namespace) -> int:
    """Build the FMUs; print one line per FMU. Errors propagate as ModelBuildError."""
    from .build import build_all

    for fmu in build_all(args.out, args.names or None):
        print(f"{fmu.path}  {fmu.guid}  ({fmu.package})")
    from ..cosim.scenario import write_system_archives  # the paper's system as .ssp
    for archive in write_system_archives(args.out):
        print(f"{archive}  (SSP system)")
    return 0
