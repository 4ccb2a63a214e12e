"""The CLI dispatcher: help, unknown commands, one-line errors."""

import subprocess
import sys

from walkassist import cli
from walkassist.errors import ConfigurationError, WalkassistError


def test_help_lists_every_subcommand(capsys):
    out = subprocess.run([sys.executable, "-m", "walkassist.cli", "--help"],
                         capture_output=True, text=True)
    assert out.returncode == 0
    for name in cli.SUBCOMMANDS:
        assert name in out.stdout


def test_error_message_names_context():
    err = ConfigurationError("unknown variable", path="sys.ssd", component="walker",
                             variable="K_x", time=1.5)
    assert str(err) == "sys.ssd: walker.K_x: t=1.5 s: unknown variable"
    assert isinstance(err, ValueError) and isinstance(err, WalkassistError)
    assert err.exit_status == 2


def test_errors_survive_pickling():
    import pickle

    err = pickle.loads(pickle.dumps(ConfigurationError("bad", component="human")))
    assert type(err) is ConfigurationError and err.component == "human"
    assert str(err) == "human: bad"


def test_version_and_python_m():
    from walkassist import __version__

    for argv in (["-m", "walkassist", "--version"], ["-m", "walkassist.cli", "--version"]):
        out = subprocess.run([sys.executable, *argv], capture_output=True, text=True)
        assert out.returncode == 0 and out.stdout.strip() == f"walkassist {__version__}"
    out = subprocess.run([sys.executable, "-m", "walkassist", "no-such-command"],
                         capture_output=True, text=True)
    assert out.returncode == 2


def test_verbosity_sets_the_log_level(capsys):
    import logging

    logger = logging.getLogger("walkassist")
    for argv, level in ((["scenarios"], logging.INFO), (["-v", "scenarios"], logging.DEBUG),
                        (["scenarios", "-q"], logging.WARNING),
                        (["-qq", "scenarios"], logging.ERROR),
                        (["-v", "scenarios", "-qq"], logging.WARNING)):
        assert cli.main(argv) == 0
        assert logger.level == level, argv
    logging.getLogger("walkassist.fmu_build.cache").info("a note")
    logging.getLogger("walkassist.cosim").error("a fault")
    err = capsys.readouterr().err
    assert "a note" not in err and err.splitlines() == ["walkassist: error: a fault"]
    cli.main(["scenarios"])
    logging.getLogger("walkassist.fmu_build.cache").info("a note")
    assert capsys.readouterr().err == "walkassist: a note\n"


def test_short_and_fmpy_spellings_of_options():
    from walkassist.app import cli_run

    parser = __import__("argparse").ArgumentParser()
    cli_run.add_arguments(parser)
    args = parser.parse_args(["--scenario", "x", "-o", "a.mcap", "--step-size", "0.02"])
    assert args.out == "a.mcap" and args.step == 0.02
    assert parser.parse_args(["--scenario", "x", "--step", "0.05"]).step == 0.05
