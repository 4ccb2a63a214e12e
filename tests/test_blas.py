"""walkassist/blas.py: one BLAS thread, and the numerics profiles. Under the portable
profile (the default) a run gives the same messages whatever OpenBLAS kernel the
environment asks for; under the native one it does not (which shows the comparison can
fail); the profile and the kernels that ran are what the child processes report."""

import json
import os
import subprocess
import sys

import pytest
from mcap.reader import make_reader

from live_support import paper_fmu_dir  # noqa: F401 (fixture)
from walkassist.blas import (BLAS_ENV, PROFILE_VARIABLE, Profile, numerics_summary,
                             profile, profile_env)
from walkassist.errors import ConfigurationError

#: the variables a profile sets or reads; the children start without them
_NUMERICS_VARS = (*BLAS_ENV, PROFILE_VARIABLE, "OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES",
                  "GLIBC_TUNABLES", "_WALKASSIST_NUMERICS_RESTARTED")
_X86 = os.uname().machine == "x86_64"


def _env(**env) -> dict:
    base = {k: v for k, v in os.environ.items() if k not in _NUMERICS_VARS}
    return {**base, **env}


def _child(code: str, **env) -> str:
    return subprocess.run([sys.executable, "-c", code], env=_env(**env), capture_output=True,
                          text=True, check=True).stdout.strip()


def test_the_command_sets_one_thread_when_unset():
    out = _child("import os, walkassist.cli; from walkassist.blas import BLAS_ENV; "
                 "print(*(os.environ[k] for k in sorted(BLAS_ENV)))")
    assert out.split() == ["1", "1", "1"]


def test_a_thread_count_already_set_is_kept():
    out = _child("import os, walkassist.cli; print(os.environ['OPENBLAS_NUM_THREADS'])",
                 OPENBLAS_NUM_THREADS="2")
    assert out == "2"


def test_the_profile_is_portable_unless_told_and_a_wrong_name_is_refused():
    assert profile({}) is Profile.PORTABLE
    assert profile({PROFILE_VARIABLE: "Native"}) is Profile.NATIVE
    with pytest.raises(ConfigurationError, match="WALKASSIST_NUMERICS='fast': expected one "
                                                 "of portable, native"):
        profile({PROFILE_VARIABLE: "fast"})
    done = subprocess.run([sys.executable, "-m", "walkassist", "scenarios"],
                          env=_env(WALKASSIST_NUMERICS="fast"), capture_output=True, text=True)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [
        "walkassist: error: WALKASSIST_NUMERICS='fast': expected one of portable, native"]


@pytest.mark.skipif(not _X86, reason="the x86-64 profile")
def test_portable_pins_the_kernel_over_a_set_one_and_keeps_other_glibc_tunables():
    env = profile_env(Profile.PORTABLE, {"OPENBLAS_CORETYPE": "Haswell",
                                         "GLIBC_TUNABLES": "glibc.malloc.check=3"})
    assert env["OPENBLAS_CORETYPE"] == "Prescott"
    assert env["GLIBC_TUNABLES"] == "glibc.malloc.check=3:glibc.cpu.hwcaps=-FMA,-FMA4"
    assert "X86_V3" in env["NPY_DISABLE_CPU_FEATURES"].split(",")
    merged = profile_env(Profile.PORTABLE, {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX512F,-FMA"})
    assert merged["GLIBC_TUNABLES"] == "glibc.cpu.hwcaps=-AVX512F,-FMA,-FMA4"
    native = profile_env(Profile.NATIVE, {"OPENBLAS_CORETYPE": "Haswell"})
    assert set(native) == set(BLAS_ENV)  # the kernel and the rest as the environment has them


_REPORT = ("from walkassist import blas; blas.pin_process(); import json, numpy, scipy.linalg; "
           "print(json.dumps(blas.numerics_record()))")


@pytest.mark.skipif(not _X86, reason="the x86-64 profile")
def test_every_library_runs_the_portable_paths_whatever_kernel_was_set():
    record = json.loads(_child(_REPORT, OPENBLAS_CORETYPE="Nehalem"))
    kernels = json.loads(record["numerics.blas"])
    assert record["numerics"] == "portable"
    assert len(kernels) == 2 and {k["kernel"] for k in kernels} == {"Prescott"}  # numpy's, scipy's
    assert json.loads(record["numerics.numpy_simd"])["enabled"] == []
    assert record["numerics.libm"] == "no FMA variants"  # the process restarted itself once
    assert json.loads(record["numerics.problems"]) == []
    assert numerics_summary(record).startswith(
        "portable: OpenBLAS Prescott (2 libraries), numpy baseline ")


@pytest.mark.skipif(not _X86, reason="the x86-64 profile")
def test_walkassist_numerics_says_what_runs_and_gives_a_workers_environment():
    done = subprocess.run([sys.executable, "-m", "walkassist", "numerics"], env=_env(),
                          capture_output=True, text=True, check=True)
    assert done.stdout.startswith("portable: OpenBLAS Prescott (2 libraries), numpy baseline ")
    lines = subprocess.run([sys.executable, "-m", "walkassist", "numerics", "--env"],
                           env=_env(OPENBLAS_CORETYPE="Haswell"), capture_output=True,
                           text=True, check=True).stdout.splitlines()
    env = dict(line.split("=", 1) for line in lines)
    assert env["WALKASSIST_NUMERICS"] == "portable" and env["OPENBLAS_CORETYPE"] == "Prescott"
    assert env["OPENBLAS_NUM_THREADS"] == "1" and " " not in env["NPY_DISABLE_CPU_FEATURES"]
    assert "-FMA" in env["GLIBC_TUNABLES"]  # one word each: for env $(...)


def test_native_keeps_what_the_environment_asks_for():
    record = json.loads(_child(_REPORT, WALKASSIST_NUMERICS="native", OPENBLAS_CORETYPE="Nehalem"))
    assert {k["kernel"] for k in json.loads(record["numerics.blas"])} == {"Nehalem"}
    assert record["numerics"] == "native" and json.loads(record["numerics.problems"]) == []


def test_too_late_once_numpy_is_imported_and_it_says_what_runs():
    out = _child("import numpy, scipy.linalg; from walkassist import blas; "
                 "print(blas.use_numerics()); print(blas.numerics_problems())",
                 OPENBLAS_CORETYPE="Nehalem").splitlines()
    assert out[0] == "False"
    assert "runs its Nehalem kernels, not Prescott" in out[1]
    assert _child("from walkassist import blas; print(blas.use_numerics())") == "True"


def _messages(path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]


def _run(tmp_path, fmu_dir, scenario, kernel, numerics="portable", *, info=None):
    out = tmp_path / f"{scenario}-{kernel}-{numerics}.mcap"
    subprocess.run([sys.executable, "-m", "walkassist", "-q", "run", "--scenario", scenario,
                    "--fmu-dir", str(fmu_dir), "--no-progress", "--log-wall-clock", "omit",
                    "--log-digits", "exact", "--out", str(out)],
                   env=_env(OPENBLAS_CORETYPE=kernel, WALKASSIST_NUMERICS=numerics),
                   check=True, capture_output=True, timeout=300)
    if info is not None:
        info.extend(subprocess.run([sys.executable, "-m", "walkassist", "info", str(out)],
                                   capture_output=True, text=True, check=True,
                                   env=_env()).stdout.splitlines())
    return _messages(out)


@pytest.mark.skipif(not _X86, reason="the x86-64 profile")
@pytest.mark.parametrize("scenario", ["paper-flat-16", "start-at-rest"])
def test_two_kernels_give_identical_messages_under_the_portable_profile(
        tmp_path, paper_fmu_dir, scenario):  # noqa: F811 (fixture)
    """Every double of every message (``--log-digits exact``), the wall-clock ones zeroed."""
    info = []
    prescott = _run(tmp_path, paper_fmu_dir, scenario, "Prescott")
    haswell = _run(tmp_path, paper_fmu_dir, scenario, "Haswell", info=info)
    assert len(prescott) > 900 and prescott == haswell
    # the provenance says which profile and kernels ran (walkassist info)
    numerics = [line for line in info if line.startswith("numerics:")]
    assert len(numerics) == 1 and numerics[0].startswith(
        "numerics:   portable: OpenBLAS Prescott (2 libraries), numpy baseline ")
    assert numerics[0].endswith(", libm no FMA variants")
    assert any(line.startswith("  human        human_paper, FMI 2.0, 1 variable, ")
               for line in info)


def test_the_kernels_differ_in_the_last_bits_under_the_native_profile(
        tmp_path, paper_fmu_dir):  # noqa: F811 (fixture)
    """What the portable profile removes: Prescott's and Nehalem's kernels (both run on
    every CPU numpy 2 runs on) sum in another order, and the run drifts from step 1 on."""
    prescott = _run(tmp_path, paper_fmu_dir, "paper-flat-16", "Prescott", "native")
    nehalem = _run(tmp_path, paper_fmu_dir, "paper-flat-16", "Nehalem", "native")
    assert sum(a != b for a, b in zip(prescott, nehalem)) > len(prescott) // 2
