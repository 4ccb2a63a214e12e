"""The CLI dispatcher: help, unknown commands, one-line errors."""

import subprocess
import sys

from live_support import paper_fmu_dir  # noqa: F401 (fixture)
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


# -- a first run that never stumbles (issue 24): each through the command line ----------

def _walkassist(*argv, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "walkassist", *argv], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def test_bare_walkassist_prints_its_usage_and_exits_2():
    done = _walkassist()
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.startswith("usage: walkassist ") and "run" in done.stderr
    assert _walkassist("--help").returncode == 0


def test_a_misspelled_option_of_run_prints_runs_usage():
    done = _walkassist("run", "--scenario", "paper-flat-16", "--no-progess")
    assert done.returncode == 2
    assert done.stderr.startswith("usage: walkassist run ")
    assert done.stderr.splitlines()[-1] == ("walkassist run: error: unrecognized arguments: "
                                            "--no-progess")


def test_verbose_run_prints_debug_lines(tmp_path, paper_fmu_dir):  # noqa: F811 (fixture)
    done = _walkassist("-v", "run", "--scenario", "paper-flat-16", "--fmu-dir",
                       str(paper_fmu_dir), "--stop-time", "0.05", "--no-progress",
                       "-o", str(tmp_path / "v.mcap"))
    assert done.returncode == 0, done.stderr
    debug = [line for line in done.stderr.splitlines() if line.startswith("walkassist: debug: ")]
    assert "walkassist: debug: run: scenario paper-flat-16, stop time 0.05 s, step the " \
           "system's, algorithm the system's, 0 parameter(s), 0 manipulator/event " \
           "option(s)" in debug
    assert any(line.startswith("walkassist: debug: numerics: portable: ") for line in debug)
    quiet = _walkassist("run", "--scenario", "paper-flat-16", "--fmu-dir",
                        str(paper_fmu_dir), "--stop-time", "0.05", "--no-progress",
                        "-o", str(tmp_path / "q.mcap"))
    assert "debug" not in quiet.stderr


def test_an_output_folder_that_cannot_be_made_is_one_line_and_nothing_is_left(tmp_path):
    done = _walkassist("build", "--out", "/proc/nope")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == ["walkassist build: error: /proc/nope: No such file "
                                        "or directory"]
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    done = _walkassist("build", "--out", str(blocked / "fmus"))
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_export_ssp_to_a_path_it_cannot_write_is_one_line(tmp_path,
                                                        paper_fmu_dir):  # noqa: F811
    fmus = str(paper_fmu_dir)
    done = _walkassist("export-ssp", "--scenario", "paper-flat-16", "--fmu-dir", fmus,
                       "/proc/nope/x.ssp")
    assert done.returncode == 2 and done.stdout == ""
    assert len(done.stderr.splitlines()) == 1 and "/proc/nope" in done.stderr


def test_a_step_of_zero_or_below_a_nanosecond_is_one_line(paper_fmu_dir):  # noqa: F811
    for step, message in (("0", "step size 0.0 s: it must be positive"),
                          ("1e-10", "step size 1e-10 s: below the master's time resolution, "
                                    "1 ns"),
                          ("-0.01", "step size -0.01 s: it must be positive")):
        done = _walkassist("run", "--scenario", "paper-flat-16", "--fmu-dir",
                           str(paper_fmu_dir), "--step", step, "--no-log", "--no-progress")
        assert done.returncode == 2 and done.stdout == ""
        assert done.stderr.splitlines() == [f"walkassist run: error: {message}"]


def test_export_ssp_onto_a_folder_is_one_line_and_leaves_nothing(tmp_path,
                                                                paper_fmu_dir):  # noqa: F811
    (tmp_path / "runs").mkdir()
    done = _walkassist("export-ssp", "--scenario", "paper-flat-16", "--fmu-dir",
                       str(paper_fmu_dir), "runs", cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [
        "walkassist export-ssp: error: runs: is a folder: give the archive's file name, "
        "e.g. runs/paper-flat-16.ssp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    assert list((tmp_path / "runs").iterdir()) == []


def test_a_manipulator_error_names_the_option_as_written(paper_fmu_dir):  # noqa: F811
    done = _walkassist("run", "--scenario", "paper-flat-16", "--fmu-dir", str(paper_fmu_dir),
                       "--delay", "controller.F=0.015", "--no-log", "--no-progress")
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        "walkassist run: error: command line: 1 problem in the scenario",
        "  - command line: --delay controller.F=0.015 (delay): 0.015 s is not a multiple of "
        "the step 0.01 s of controller (controller.F); delays are exact on the communication "
        "grid"]
