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
