"""``walkassist build``: build every FMU of ``fmu_build/slaves/`` into a folder, and pack
each shipped system whose FMUs are there as ``<system>.ssp``."""

from __future__ import annotations

import argparse

from ..fmu_build.build import build_all
from .scenarios import write_system_archives

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``walkassist build``."""
    parser.add_argument("-o", "--out", default="build/fmus",
                        help="output folder (default: build/fmus)")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help="build only these FMUs (default: every slave module)")


def main(args: argparse.Namespace) -> int:
    """Build the FMUs; print one line per FMU. Errors propagate as ModelBuildError."""
    for fmu in build_all(args.out, args.names or None):
        print(f"{fmu.path}  {fmu.guid}  ({fmu.package})")
    for archive in write_system_archives(args.out):
        print(f"{archive}  (SSP system)")
    return 0
