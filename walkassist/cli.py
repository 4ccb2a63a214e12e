"""The ``walkassist`` command line.

Each subcommand lives in the module of its concern and exposes two functions:
``add_arguments(parser)`` and ``main(args) -> int``. This module only dispatches,
imports the subcommand lazily (so ``walkassist --help`` stays fast), and turns every
:class:`~walkassist.errors.WalkassistError` into one line on stderr and its exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import WalkassistError

__all__ = ["main", "SUBCOMMANDS"]

#: name -> (module, one-line help). Modules are imported only when their command runs.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "build": ("walkassist.app.cli_build", "build the FMUs into a folder"),
    "run": ("walkassist.app.cli_run", "run a system or a named scenario"),
    "scenarios": ("walkassist.app.cli_scenarios", "list the named scenarios"),
    "export-ssp": ("walkassist.app.cli_export", "write a scenario as a self-contained .ssp"),
    "serve": ("walkassist.cosim.cli_serve", "replay a recording to live Foxglove clients"),
    "recover": ("walkassist.recording.recover", "rewrite a truncated MCAP run with indexes"),
    "analyze": ("walkassist.analysis.cli", "analyse a run: metrics, figures, stability"),
    "sweep": ("walkassist.sweep.study", "run a parameter study on Dask"),
    "analyze-study": ("walkassist.sweep.summary", "summary figures of a study"),
}


def _build_parser(command: str | None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="walkassist",
        description="Co-simulation of a walk-assist robot (walker, human, controller FMUs).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:
            module = importlib.import_module(module_name)
            module.add_arguments(sp)
            sp.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 run failed, 2 bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    if command not in SUBCOMMANDS:
        command = None
    parser = _build_parser(command)
    args = parser.parse_args(argv)
    if getattr(args, "_main", None) is None:
        parser.print_help()
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    try:
        return int(args._main(args) or 0)
    except WalkassistError as err:
        print(f"walkassist {args.command}: error: {err}", file=sys.stderr)
        return err.exit_status
    except KeyboardInterrupt:
        print(f"walkassist {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
