"""The ``walkassist`` command line.

Each subcommand lives in the module of its concern and exposes two functions:
``add_arguments(parser)`` and ``main(args) -> int``. This module only dispatches,
imports the subcommand lazily (so ``walkassist --help`` stays fast), and turns every
:class:`~walkassist.errors.WalkassistError` into one line on stderr and its exit status.

Options of every command: ``--version``; ``-v``/``--verbose`` and ``-q``/``--quiet``
(repeatable, before or after the command name) set the level of the ``walkassist`` logger,
whose records go to stderr as ``walkassist: message``: INFO by default (notes such as
the first build of the FMUs into the cache), ``-v`` DEBUG, ``-q`` WARNING, ``-qq`` ERROR.
``python -m walkassist`` is the same command.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from . import __version__
from . import blas
from .errors import EXIT_BAD_INPUT, WalkassistError

blas.use_numerics()  # before any subcommand imports numpy (walkassist/blas.py)

__all__ = ["main", "SUBCOMMANDS", "configure_logging"]

#: name -> (module, one-line help). Modules are imported only when their command runs.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "build": ("walkassist.app.cli_build", "build the FMUs into a folder"),
    "run": ("walkassist.app.cli_run", "run a system or a named scenario"),
    "scenarios": ("walkassist.app.cli_scenarios", "list the named scenarios"),
    "export-ssp": ("walkassist.app.cli_export", "write a scenario as a self-contained .ssp"),
    "serve": ("walkassist.cosim.live.cli_serve", "replay a recording to live Foxglove clients"),
    "recover": ("walkassist.recording.recover", "rewrite a truncated MCAP run with indexes"),
    "export": ("walkassist.recording.export", "write a run's signals as CSV or Parquet"),
    "info": ("walkassist.recording.info",
             "what a run is: provenance, components, duration, how it ended"),
    "analyze": ("walkassist.analysis.cli", "analyse a run: metrics, figures, stability"),
    "sweep": ("walkassist.sweep.study", "run a parameter study on Dask"),
    "analyze-study": ("walkassist.sweep.summary", "summary figures of a study"),
    "numerics": ("walkassist.blas", "the numerics profile and the kernels this machine runs"),
}


#: Log level by verbosity (count of -v minus count of -q).
_LEVELS = {-2: logging.ERROR, -1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}
_handler: logging.Handler | None = None


def _verbosity_options(*, top: bool) -> argparse.ArgumentParser:
    """``-v``/``-q``; on the subcommands without defaults, so that the top-level ones
    count when the command has none of its own (given after the command, they win)."""
    parent = argparse.ArgumentParser(add_help=False)
    default = 0 if top else argparse.SUPPRESS
    parent.add_argument("-v", "--verbose", action="count", default=default,
                        help="more log messages (DEBUG)")
    parent.add_argument("-q", "--quiet", action="count", default=default,
                        help="fewer log messages (-q warnings and errors, -qq errors)")
    return parent


class _StderrHandler(logging.StreamHandler):
    """A handler writing to the ``sys.stderr`` of the moment (replaced by tests and tools
    that capture it), not to the one it was made with."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        level = "" if record.levelno == logging.INFO else f"{record.levelname.lower()}: "
        return f"walkassist: {level}{record.getMessage()}"


def configure_logging(verbosity: int) -> None:
    """Send the ``walkassist`` logger's records to stderr at the level of ``verbosity``
    (``-v`` count minus ``-q`` count); calling it again replaces the previous setting."""
    global _handler
    logger = logging.getLogger("walkassist")
    if _handler is not None:
        logger.removeHandler(_handler)
    _handler = _StderrHandler()
    _handler.setFormatter(_Formatter())
    logger.addHandler(_handler)
    logger.setLevel(_LEVELS[max(-2, min(1, verbosity))])


def _build_parser(command: str | None) -> tuple[argparse.ArgumentParser,
                                                argparse.ArgumentParser | None]:
    """The top-level parser, and the parser of ``command`` (None when not a command)."""
    parser = argparse.ArgumentParser(
        prog="walkassist",
        description="Co-simulation of a walk-assist robot (walker, human, controller FMUs).",
        parents=[_verbosity_options(top=True)],
    )
    parser.add_argument("--version", action="version", version=f"walkassist {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    verbosity = _verbosity_options(top=False)
    chosen = None
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text, parents=[verbosity])
        if name == command:
            module = importlib.import_module(module_name)
            module.add_arguments(sp)
            sp.set_defaults(_main=module.main)
            chosen = sp
    return parser, chosen


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 run failed, 2 bad input:
    also no command, an unknown option, and a path that cannot be read or written).

    As the ``walkassist`` command (``argv`` None) it first restarts itself once when the
    numerics profile asks for it (:func:`walkassist.blas.pin_process`: libm's variants
    are chosen when a process starts)."""
    if argv is None:
        blas.pin_process()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        blas.profile()
    except WalkassistError as err:
        print(f"walkassist: error: {err}", file=sys.stderr)
        return err.exit_status
    command = next((a for a in argv if not a.startswith("-")), None)
    if command not in SUBCOMMANDS:
        command = None
    parser, command_parser = _build_parser(command)
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # with the usage of the command it was meant for (argparse: exit 2)
        (command_parser or parser).error(f"unrecognized arguments: {' '.join(unknown)}")
    if getattr(args, "_main", None) is None:
        asked = bool(argv) and argv[0] in ("-h", "--help")
        parser.print_help(sys.stdout if asked else sys.stderr)
        return 0 if asked else 2
    configure_logging(args.verbose - args.quiet)
    args.argv = argv  # the command line as given (a run's provenance records it)
    try:
        return int(args._main(args) or 0)
    except WalkassistError as err:
        print(f"walkassist {args.command}: error: {err}", file=sys.stderr)
        return err.exit_status
    except OSError as err:
        if err.filename is None:  # not about a file the command was given: a bug
            raise
        # a path that cannot be read or written (a folder where a file goes, no such
        # folder, no permission): bad input, one line naming it
        path = err.filename if err.filename2 is None else err.filename2
        print(f"walkassist {args.command}: error: {path}: {err.strerror or err}",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"walkassist {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
