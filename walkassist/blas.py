"""The numerics of every process that runs the models: one BLAS thread, and by default
the *portable profile*, under which a run gives the same numbers on every x86-64 CPU.

What makes a run differ between CPUs is what the libraries pick for the CPU when they
load: OpenBLAS its kernels (the planner's SLSQP and least squares sum in another order
with AVX2 than with SSE3), numpy its dispatched SIMD loops, and glibc's libm its FMA
variants of ``exp``, ``sin``, ``atan2``, ... (one rounding less per fused multiply-add).
A last-bit difference grows through the closed loop into a different re-plan: the first
plan of ``start-at-rest`` comes at 0.9, 1.0, 1.2 or 1.2 s under the OpenBLAS kernels
Prescott, Haswell, Nehalem or Sandybridge (one thread each; measured, docs/architecture.md
"Numerics profiles").

Profiles (:class:`Profile`, chosen by ``WALKASSIST_NUMERICS``, default ``portable``):

- ``portable``: OpenBLAS's ``Prescott`` kernels (SSE3, which every x86-64 CPU runs;
  ``OPENBLAS_CORETYPE``, set over a value already there), numpy's baseline loops only
  (``NPY_DISABLE_CPU_FEATURES`` = the features numpy dispatches above its baseline), and
  libm without its FMA variants (``GLIBC_TUNABLES=glibc.cpu.hwcaps=-FMA,-FMA4``, glibc
  2.33 and later). On aarch64 OpenBLAS runs its ``ARMV8`` kernels; numpy and libm are
  left as they are there (not measured), and aarch64 results differ from x86-64 ones in
  the last bits anyway (another libm, fused multiply-adds in compiled code).
- ``native``: what each library picks for the CPU, the fastest (and the variables as the
  environment has them).

The variables act when a library loads: OpenBLAS and numpy when numpy is first imported
(:func:`use_numerics` must come before that: ``import walkassist`` calls it, so every
program that imports walkassist before numpy is pinned, and so do an FMU when it is
imported, the ``walkassist`` command, the test suite and the bench scripts), libm when
the process starts. :func:`restart_command` tells the entry points that must re-execute
themselves once for the libm setting; child processes (isolated FMU workers, Dask
workers) inherit the environment. A process that imported numpy before it could pin
(an FMU loaded by another tool) cannot re-pin: :func:`numerics_problems` names what runs
instead, and the FMUs log it as a warning. :func:`numerics_record` is what a recording's
provenance says about the numerics that ran.

Same numbers are promised for the same package versions (``requirements.lock``) and the
same glibc: another libm version may round a transcendental function differently.
"""

from __future__ import annotations

import ctypes
import json
import os
import platform
import sys
from enum import Enum
from typing import Mapping, MutableMapping

from .errors import ConfigurationError

__all__ = ["BLAS_ENV", "PROFILE_VARIABLE", "Profile", "profile", "profile_env",
           "worker_env", "native_env", "use_numerics", "restart_command", "pin_process", "blas_kernels",
           "numpy_simd", "libm_pinned", "numerics_record", "numerics_problems",
           "numerics_summary", "add_arguments", "main"]

#: Environment that pins the numerical libraries to one thread (kept when already set).
BLAS_ENV: dict[str, str] = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}

#: The variable that chooses the profile.
PROFILE_VARIABLE = "WALKASSIST_NUMERICS"


class Profile(Enum):
    """How the numerical libraries choose their code paths."""

    #: the same kernels on every CPU of an architecture: the same numbers
    PORTABLE = "portable"
    #: each library's fastest paths for this CPU
    NATIVE = "native"


#: OpenBLAS kernel of the portable profile, by ``platform.machine()``.
_PORTABLE_CORETYPE = {"x86_64": "Prescott", "amd64": "Prescott", "aarch64": "ARMV8",
                      "arm64": "ARMV8"}
#: What OpenBLAS's core-name call answers for a kernel set, where it names the set after
#: another core: on x86-64 the 32-bit cores' sets are the Prescott set, and the first of
#: them answers ("Katmai"; scipy-openblas 0.3.30/0.3.31, measured).
_KERNEL_ALIASES = {"katmai": "Prescott"}
#: numpy's dispatched x86 features above its baseline, by the first numpy version that
#: has that list (numpy warns about a name it does not dispatch).
_NUMPY_X86_DISPATCH = (
    ((2, 4), "X86_V3,X86_V4,AVX512_ICL,AVX512_SPR"),
    ((2, 0), "SSSE3,SSE41,POPCNT,SSE42,AVX,F16C,FMA3,AVX2,AVX512F,AVX512CD,AVX512_KNL,"
             "AVX512_KNM,AVX512_SKX,AVX512_CLX,AVX512_CNL,AVX512_ICL"),
)
#: glibc's x86 CPU features whose libm variants (``__exp_fma``, ``__sin_fma4``, ...) the
#: portable profile turns off; the AVX variants round as the SSE2 ones (measured).
_HWCAPS_OFF = ("-FMA", "-FMA4")
_HWCAPS = "glibc.cpu.hwcaps="
#: Set by :func:`restart_command` in the restarted process (no second restart).
_RESTARTED = "_WALKASSIST_NUMERICS_RESTARTED"
#: JSON of the values the portable profile replaced (None: unset), for :func:`native_env`.
_BEFORE = "_WALKASSIST_NUMERICS_BEFORE"


def profile(environ: Mapping[str, str] | None = None) -> Profile:
    """The profile that ``WALKASSIST_NUMERICS`` chooses (unset or empty: portable).

    Raises
    ------
    ConfigurationError
        For another value, naming the allowed ones.
    """
    value = (os.environ if environ is None else environ).get(PROFILE_VARIABLE, "")
    try:
        return Profile(value.strip().lower() or Profile.PORTABLE.value)
    except ValueError:
        allowed = ", ".join(p.value for p in Profile)
        raise ConfigurationError(f"{PROFILE_VARIABLE}={value!r}: expected one of "
                                 f"{allowed}") from None


def _machine() -> str:
    return platform.machine().lower()


def _glibc_version() -> tuple[int, ...] | None:
    try:
        name, version = os.confstr("CS_GNU_LIBC_VERSION").split()
    except (AttributeError, ValueError, OSError):
        return None
    return tuple(int(p) for p in version.split(".") if p.isdigit()) if name == "glibc" else None


def _numpy_version() -> tuple[int, ...] | None:
    from importlib import metadata  # noqa: PLC0415 (stdlib; at call, not at import: fast CLI)

    try:
        return tuple(int(p) for p in metadata.version("numpy").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return None


def _libm_applies() -> bool:
    glibc = _glibc_version()
    return _machine() in ("x86_64", "amd64") and glibc is not None and glibc >= (2, 33)


def _with_hwcaps(tunables: str | None) -> str:
    """``GLIBC_TUNABLES`` with the libm FMA variants off, its other settings kept."""
    entries = [e for e in (tunables or "").split(":") if e]
    for i, entry in enumerate(entries):
        if entry.startswith(_HWCAPS):
            have = entry[len(_HWCAPS):].split(",")
            entries[i] = _HWCAPS + ",".join([h for h in have if h] +
                                            [m for m in _HWCAPS_OFF if m not in have])
            break
    else:
        entries.append(_HWCAPS + ",".join(_HWCAPS_OFF))
    return ":".join(entries)


def _hwcaps_off(tunables: str | None) -> bool:
    for entry in (tunables or "").split(":"):
        if entry.startswith(_HWCAPS):
            return all(m in entry[len(_HWCAPS):].split(",") for m in _HWCAPS_OFF)
    return False


def profile_env(chosen: Profile, environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The variables that ``chosen`` sets in ``environ`` (default ``os.environ``): the
    thread counts of :data:`BLAS_ENV` where unset and, for the portable profile, the
    kernel, numpy's features and libm's variants (over values already there)."""
    environ = os.environ if environ is None else environ
    env = {k: v for k, v in BLAS_ENV.items() if k not in environ}
    if chosen is not Profile.PORTABLE:
        return env
    machine = _machine()
    if machine in _PORTABLE_CORETYPE:
        env["OPENBLAS_CORETYPE"] = _PORTABLE_CORETYPE[machine]
    numpy_version = _numpy_version()
    if machine in ("x86_64", "amd64") and numpy_version is not None:
        env["NPY_DISABLE_CPU_FEATURES"] = next(
            (names for first, names in _NUMPY_X86_DISPATCH if numpy_version >= first), "")
    if _libm_applies():
        env["GLIBC_TUNABLES"] = _with_hwcaps(environ.get("GLIBC_TUNABLES"))
    return {k: v for k, v in env.items() if v}


def worker_env(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """Everything a process started elsewhere (a Dask worker, on this machine or
    another) needs to compute as this one: the thread counts, ``WALKASSIST_NUMERICS``
    and its profile's variables. ``walkassist numerics --env`` prints them as
    ``KEY=VALUE`` lines, for ``env $(walkassist numerics --env) dask worker ...``."""
    environ = os.environ if environ is None else environ
    try:
        chosen = profile(environ)
    except ConfigurationError:
        chosen = Profile.PORTABLE
    env = {k: environ.get(k, v) for k, v in BLAS_ENV.items()}
    env[PROFILE_VARIABLE] = chosen.value
    env.update(profile_env(chosen, environ))
    return env


def use_numerics(environ: MutableMapping[str, str] | None = None) -> bool:
    """Set the variables of the profile in force (:func:`profile`; an invalid value
    counts as portable here, the command reports it) in ``environ`` (``os.environ``).

    Returns
    -------
    bool
        False when numpy was already imported: OpenBLAS and numpy keep what they chose
        (:func:`numerics_problems` says what); child processes still get the setting.
    """
    environ = os.environ if environ is None else environ
    try:
        chosen = profile(environ)
    except ConfigurationError:
        chosen = Profile.PORTABLE
    env = profile_env(chosen, environ)
    replaced = {k: environ.get(k) for k, v in env.items() if k not in BLAS_ENV and environ.get(k) != v}
    if replaced and _BEFORE not in environ:
        environ[_BEFORE] = json.dumps(replaced)
    environ.update(env)
    return "numpy" not in sys.modules


def native_env(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """``environ`` (``os.environ``) for a child process of the native profile: the
    variables that :func:`use_numerics` replaced get their values back."""
    env = dict(os.environ if environ is None else environ)
    for key, value in json.loads(env.pop(_BEFORE, None) or "{}").items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    env.pop(_RESTARTED, None)
    env[PROFILE_VARIABLE] = Profile.NATIVE.value
    return env


def _start_environment() -> dict[str, str] | None:
    """The environment this process was started with (Linux), None where unknown."""
    try:
        with open("/proc/self/environ", "rb") as f:
            raw = f.read()
    except OSError:
        return None
    env = {}
    for item in raw.split(b"\0"):
        key, sep, value = item.partition(b"=")
        if sep:
            env[key.decode(errors="replace")] = value.decode(errors="replace")
    return env


def libm_pinned() -> bool | None:
    """Whether libm runs without its FMA variants: set when this process started (glibc
    reads ``GLIBC_TUNABLES`` then only). None where the profile does not pin libm."""
    if not _libm_applies():
        return None
    start = _start_environment()
    return None if start is None else _hwcaps_off(start.get("GLIBC_TUNABLES"))


def restart_command() -> list[str] | None:
    """The command line that restarts this process with libm pinned, when the portable
    profile is in force (call :func:`use_numerics` first) and libm is not pinned yet;
    else None. For the entry points (``walkassist``, pytest, the bench scripts):
    ``os.execv(sys.executable, cmd)`` before they compute anything."""
    if (os.environ.get(_RESTARTED) or libm_pinned() is not False
            or not _hwcaps_off(os.environ.get("GLIBC_TUNABLES"))
            or not getattr(sys, "orig_argv", None)):
        return None
    os.environ[_RESTARTED] = "1"
    return [sys.executable, *sys.orig_argv[1:]]


def pin_process() -> None:
    """For the first lines of an entry point (a bench script, ``walkassist``): apply
    :func:`use_numerics`, then, when :func:`restart_command` says so, restart the process
    once in its place (``os.execv``: same pid, arguments and open files)."""
    use_numerics()
    command = restart_command()
    if command is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        os.execv(sys.executable, command)


_CORENAME_SYMBOLS = ("openblas_get_corename", "openblas_get_corename64_",
                     "scipy_openblas_get_corename", "scipy_openblas_get_corename64_")
_CONFIG_SYMBOLS = ("openblas_get_config", "openblas_get_config64_",
                   "scipy_openblas_get_config", "scipy_openblas_get_config64_")


def _call_text(lib: ctypes.CDLL, names: tuple[str, ...]) -> str | None:
    for name in names:
        func = getattr(lib, name, None)
        if func is not None:
            func.restype = ctypes.c_char_p
            return func().decode(errors="replace")
    return None


def blas_kernels() -> list[dict[str, str]]:
    """The OpenBLAS libraries loaded in this process and the kernel each runs (as
    threadpoolctl finds them: the loaded objects, asked for their core name).

    Returns
    -------
    list of dict
        ``{"library": file name, "version": "0.3.31...", "kernel": "Prescott"}`` per
        library (numpy's, scipy's once ``scipy.linalg`` is loaded), with ``"reported"``,
        OpenBLAS's own name, where it names the set after another core; empty off Linux.
    """
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({line.split(None, 5)[5].strip() for line in f
                            if line.count(" ") >= 5 and "openblas" in line.lower()})
    except (OSError, IndexError):
        return []
    found = []
    for path in paths:
        if not os.path.isfile(path):
            continue
        try:
            lib = ctypes.CDLL(path, mode=getattr(os, "RTLD_NOLOAD", 0) | ctypes.RTLD_LOCAL)
        except OSError:
            continue
        kernel = _call_text(lib, _CORENAME_SYMBOLS)
        if kernel is None:
            continue
        config = _call_text(lib, _CONFIG_SYMBOLS) or ""
        version = config.split()[1] if config.startswith("OpenBLAS ") else ""
        kernel = kernel.strip()
        entry = {"library": os.path.basename(path), "version": version,
                 "kernel": _KERNEL_ALIASES.get(kernel.lower(), kernel)}
        if entry["kernel"] != kernel:
            entry["reported"] = kernel
        found.append(entry)
    return found


def numpy_simd() -> dict[str, list[str]] | None:
    """numpy's SIMD features: ``baseline`` and the dispatched ones ``enabled`` for this
    CPU (None while numpy is not imported: this function does not import it)."""
    if "numpy" not in sys.modules:
        return None
    umath = (sys.modules.get("numpy._core._multiarray_umath")
             or sys.modules.get("numpy.core._multiarray_umath"))
    if umath is None:
        return None
    features = getattr(umath, "__cpu_features__", {})
    return {"baseline": list(getattr(umath, "__cpu_baseline__", [])),
            "enabled": [f for f in getattr(umath, "__cpu_dispatch__", []) if features.get(f)]}


def _profile_or_portable() -> Profile:
    try:
        return profile()
    except ConfigurationError:
        return Profile.PORTABLE


def numerics_problems() -> list[str]:
    """What this process runs that its profile does not ask for (empty for ``native``,
    and when everything is pinned): an OpenBLAS kernel other than the portable one,
    numpy's dispatched loops, libm's FMA variants."""
    if _profile_or_portable() is not Profile.PORTABLE:
        return []
    problems = []
    wanted = _PORTABLE_CORETYPE.get(_machine())
    for lib in blas_kernels():
        if wanted and lib["kernel"].lower() != wanted.lower():
            problems.append(f"OpenBLAS ({lib['library']}) runs its {lib['kernel']} kernels, "
                            f"not {wanted}")
    simd = numpy_simd()
    if simd and simd["enabled"] and _machine() in ("x86_64", "amd64"):
        problems.append(f"numpy runs its {' '.join(simd['enabled'])} loops")
    if libm_pinned() is False:
        problems.append("libm runs its FMA variants")
    return problems


def numerics_record() -> dict[str, str]:
    """The provenance keys of the numerics that ran (strings, JSON where structured):
    ``numerics`` (the profile), ``numerics.blas`` (JSON list of :func:`blas_kernels`),
    ``numerics.numpy_simd`` (JSON of :func:`numpy_simd`), ``numerics.libm``
    (``"no FMA variants"``, ``"native"`` or ``"not pinned"``), ``numerics.problems``
    (JSON list of :func:`numerics_problems`)."""
    pinned = libm_pinned()
    return {"numerics": _profile_or_portable().value,
            "numerics.blas": json.dumps(blas_kernels()),
            "numerics.numpy_simd": json.dumps(numpy_simd()),
            "numerics.libm": {True: "no FMA variants", False: "native"}.get(pinned, "not pinned"),
            "numerics.problems": json.dumps(numerics_problems())}


def numerics_summary(record: Mapping[str, str]) -> str:
    """One line of :func:`numerics_record` (for ``walkassist info``), e.g. ``portable:
    OpenBLAS Prescott (2 libraries), numpy baseline X86_V2, libm no FMA variants``."""
    kernels = [k["kernel"] for k in json.loads(record.get("numerics.blas") or "[]")]
    simd = json.loads(record.get("numerics.numpy_simd") or "null") or {}
    parts = []
    if kernels:
        names = sorted(set(kernels))
        parts.append(f"OpenBLAS {'/'.join(names)}"
                     + (f" ({len(kernels)} libraries)" if len(kernels) > 1 else ""))
    if simd:
        enabled = simd.get("enabled") or []
        parts.append("numpy " + (" ".join(enabled) if enabled
                                 else "baseline " + " ".join(simd.get("baseline") or [])))
    if record.get("numerics.libm"):
        parts.append(f"libm {record['numerics.libm']}")
    problems = json.loads(record.get("numerics.problems") or "[]")
    text = f"{record.get('numerics', 'unknown')}: {', '.join(parts) or 'unknown'}"
    return text + (f" (not as asked: {'; '.join(problems)})" if problems else "")


def add_arguments(parser) -> None:
    """Options of ``walkassist numerics``."""
    parser.add_argument("--env", action="store_true",
                        help="print the variables a worker process needs (KEY=VALUE lines, "
                             "for `env $(walkassist numerics --env) dask worker ...`)")


def main(args) -> int:
    """``walkassist numerics``: the profile and what this process runs (OpenBLAS's
    kernels of numpy and scipy, numpy's loops, libm's variants); ``--env``: the
    variables of :func:`worker_env`."""
    if args.env:
        print("\n".join(f"{k}={v}" for k, v in worker_env().items()))
        return 0
    import numpy  # noqa: F401, PLC0415 (loads numpy's OpenBLAS, so that it can be asked)
    import scipy.linalg  # noqa: F401, PLC0415 (and scipy's)

    print(numerics_summary(numerics_record()))
    return 0
