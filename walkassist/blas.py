"""One BLAS thread per process: the numerics here are small matrices (the planner's
SLSQP, the walker's RK4), which multi-threaded BLAS only slows down, and whose results
then differ in the last bits from run to run of the thread pool.

The variables are read by the BLAS library when numpy is first imported, so
:func:`use_one_blas_thread` acts only when called before that (the ``walkassist``
command and the test suite call it first thing); values already set are kept.
"""

from __future__ import annotations

import os
import sys

__all__ = ["BLAS_ENV", "use_one_blas_thread"]

#: Environment that pins the numerical libraries to one thread.
BLAS_ENV: dict[str, str] = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


def use_one_blas_thread() -> bool:
    """Set each variable of :data:`BLAS_ENV` that is not set already.

    Returns
    -------
    bool
        False when numpy was already imported (the setting comes too late for this
        process; it still reaches child processes).
    """
    for key, value in BLAS_ENV.items():
        os.environ.setdefault(key, value)
    return "numpy" not in sys.modules
