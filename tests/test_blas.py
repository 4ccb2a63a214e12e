"""walkassist/blas.py: the walkassist command runs with one BLAS thread unless told
otherwise, and says when the setting came too late."""

import os
import subprocess
import sys

from walkassist.blas import BLAS_ENV


def _child(code: str, **env) -> str:
    base = {k: v for k, v in os.environ.items() if k not in BLAS_ENV}
    return subprocess.run([sys.executable, "-c", code], env={**base, **env},
                          capture_output=True, text=True, check=True).stdout.strip()


def test_the_command_sets_one_thread_when_unset():
    out = _child("import os, walkassist.cli; from walkassist.blas import BLAS_ENV; "
                 "print(*(os.environ[k] for k in sorted(BLAS_ENV)))")
    assert out.split() == ["1", "1", "1"]


def test_a_value_already_set_is_kept():
    out = _child("import os, walkassist.cli; print(os.environ['OPENBLAS_NUM_THREADS'])",
                 OPENBLAS_NUM_THREADS="2")
    assert out == "2"


def test_too_late_once_numpy_is_imported():
    out = _child("import numpy; from walkassist.blas import use_one_blas_thread; "
                 "print(use_one_blas_thread())")
    assert out == "False"
    assert _child("from walkassist.blas import use_one_blas_thread; "
                  "print(use_one_blas_thread())") == "True"
