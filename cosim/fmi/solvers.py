"""Integrators of a Model Exchange slave's continuous states between its events.

:class:`SolverSpec` names a method and its settings, as the SSD annotation
``<wa:Solver method="cvode" rtol="1e-6"/>`` and ``--solver COMP=cvode:rtol=1e-6`` give them;
:func:`make_solver` builds the integrator for one :class:`Problem`:

- ``cvode``: CVODE (BDF, dense Newton, root finding on the event indicators) through
  fmpy's SUNDIALS binding, set up as fmpy's own Model Exchange simulation sets it up
  (relative tolerance 1e-5 and absolute tolerances ``rtol * nominal`` by default, at
  most 500 internal steps per call); it integrates across communication points and is
  re-initialised only where the states or the right-hand side jump (events, inputs);
- ``euler``: explicit Euler with a fixed step (default: the communication step), event
  indicators checked after every step and a sign change located by bisection.

A solver never calls FMI itself: it calls the problem's :meth:`Problem.rhs` and
:meth:`Problem.indicators`, which the slave's FMI binding implements.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, fields, replace
from enum import StrEnum
from typing import Protocol

from ...errors import ConfigurationError

__all__ = ["Method", "SolverSpec", "Problem", "make_solver", "SolverError"]


class Method(StrEnum):
    """The integration methods of Model Exchange components."""

    CVODE = "cvode"
    EULER = "euler"


#: the settings a spec's text may give, with the field each one sets
_KEYS = {"rtol": "rtol", "atol": "atol", "max_step": "max_step", "maxStep": "max_step",
         "step": "step", "h": "step"}


@dataclass(frozen=True)
class SolverSpec:
    """How a Model Exchange component is integrated.

    Attributes
    ----------
    method : Method
    rtol : float
        Relative tolerance (``cvode``).
    atol : float or None
        Absolute tolerance of every state (``cvode``); default ``rtol`` times the
        state's nominal value, as fmpy does.
    max_step : float or None
        Largest internal step [s] (``cvode``); default the run's length / 50 (fmpy's),
        unbounded when the run has no stop time.
    step : float or None
        The fixed step [s] (``euler``); default the communication step.
    """

    method: Method = Method.CVODE
    rtol: float = 1e-5
    atol: float | None = None
    max_step: float | None = None
    step: float | None = None

    @classmethod
    def parse(cls, text: str, *, where: str = "") -> "SolverSpec":
        """``"cvode"``, ``"cvode:rtol=1e-6:max_step=0.01"``, ``"euler:step=1e-3"`` (``,``
        separates settings as ``:`` does).

        Raises
        ------
        ConfigurationError
            Naming ``where`` and what is wrong.
        """
        name, *settings = [p.strip() for p in text.replace(",", ":").split(":")]
        try:
            method = Method(name.lower())
        except ValueError:
            raise ConfigurationError(f"{where}solver {name!r} is not one of "
                                     f"{', '.join(m.value for m in Method)}") from None
        values = {}
        for item in settings:
            key, sep, value = item.partition("=")
            if not sep or key not in _KEYS:
                raise ConfigurationError(f"{where}solver setting {item!r} is not one of "
                                         "rtol=, atol=, max_step=, step=")
            values[_KEYS[key]] = value
        return cls.from_settings(method, values, where=where)

    @classmethod
    def from_settings(cls, method: Method, values: dict, *, where: str = "") -> "SolverSpec":
        """A spec of ``method`` with ``values`` (field name -> text or number)."""
        spec = cls(method)
        for key, value in values.items():
            try:
                number = float(value)
                if not number > 0 or not math.isfinite(number):
                    raise ValueError
            except (TypeError, ValueError):
                raise ConfigurationError(f"{where}solver setting {key}={value!r} is not a "
                                         "positive number") from None
            spec = replace(spec, **{key: number})
        return spec

    def settings(self) -> dict[str, float]:
        """The settings that differ from the defaults (field name -> value)."""
        default = SolverSpec(self.method)
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name != "method" and getattr(self, f.name) != getattr(default, f.name)}

    def __str__(self) -> str:
        return ":".join([self.method.value] + [f"{k}={v!r}" for k, v in self.settings().items()])


class SolverError(Exception):
    """The integrator failed (the slave raises it as an error of its component)."""


class Problem(Protocol):
    """What a solver integrates: ``x' = f(t, x)`` with event indicators ``z(t, x)``.

    ``rhs`` and ``indicators`` return 0, or a negative number when the model failed
    (the problem keeps the reason), 1 when the point was refused (the solver may try a
    smaller step). They leave the model at ``t``, ``x``.
    """

    nx: int
    nz: int

    def rhs(self, t: float, x, dx) -> int: ...

    def indicators(self, t: float, x, z) -> int: ...


def make_solver(spec: SolverSpec, problem: Problem, t0: float, x0, nominals, *,
                comm_step: float, length: float | None):
    """The integrator of ``spec`` for ``problem`` from ``t0`` and the states ``x0``
    (a ctypes ``c_double`` array of ``problem.nx``, also where the solver leaves the
    states), with the states' ``nominals``."""
    if spec.method is Method.EULER:
        return Euler(problem, spec.step or comm_step, x0)
    max_step = spec.max_step or (length / 50 if length else math.inf)
    return CVode(problem, t0, x0, nominals, rtol=spec.rtol, atol=spec.atol, max_step=max_step)


class CVode:
    """CVODE through fmpy's SUNDIALS binding (BDF, dense linear solver, root finding)."""

    def __init__(self, problem: Problem, t0: float, x0, nominals, *, rtol: float,
                 atol: float | None, max_step: float) -> None:
        sd = _sundials()
        self._sd = sd
        self.problem = problem
        self.x0 = x0
        self.nx = max(problem.nx, 1)  # a model without states gets a dummy one (fmpy's)
        self.dummy = problem.nx == 0
        self.nz = problem.nz
        self.t = t0
        self.error: str | None = None
        self._ctx = sd.SUNContext()
        _ok(sd.SUNContext_Create(sd.SUN_COMM_NULL, ctypes.byref(self._ctx)), "SUNContext_Create")
        self._y = sd.N_VNew_Serial(self.nx, self._ctx)
        self._abstol = sd.N_VNew_Serial(self.nx, self._ctx)
        self._py = sd.NV_DATA_S(self._y)
        self._rtol, self._atol = rtol, atol
        self._tolerances(nominals)
        self._load()
        self._mem = sd.CVodeCreate(sd.CV_BDF, self._ctx)
        self._f = sd.CVRhsFn(self._rhs)
        self._g = sd.CVRootFn(self._roots)
        self._eh = sd.SUNErrHandlerFn(self._error_handler)
        _ok(sd.CVodeInit(self._mem, self._f, t0, self._y), "CVodeInit")
        _ok(sd.CVodeSVtolerances(self._mem, rtol, self._abstol), "CVodeSVtolerances")
        _ok(sd.CVodeRootInit(self._mem, self.nz, self._g), "CVodeRootInit")
        self._A = sd.SUNDenseMatrix(self.nx, self.nx, self._ctx)
        self._LS = sd.SUNLinSol_Dense(self._y, self._A, self._ctx)
        _ok(sd.CVodeSetLinearSolver(self._mem, self._LS, self._A), "CVodeSetLinearSolver")
        if math.isfinite(max_step):
            _ok(sd.CVodeSetMaxStep(self._mem, max_step), "CVodeSetMaxStep")
        _ok(sd.CVodeSetMaxNumSteps(self._mem, 500), "CVodeSetMaxNumSteps")
        _ok(sd.CVodeSetNoInactiveRootWarn(self._mem), "CVodeSetNoInactiveRootWarn")
        _ok(sd.SUNContext_PushErrHandler(self._ctx, self._eh, None), "SUNContext_PushErrHandler")
        self._tret = sd.realtype(0.0)
        self._tret_ref = ctypes.byref(self._tret)
        self._stop = math.inf
        self._cvode, self._memmove = sd.CVode, ctypes.memmove
        self._copy, self._nbytes = not self.dummy, 8 * self.nx

    def _tolerances(self, nominals) -> None:
        """The absolute tolerances: ``atol``, else ``rtol`` times each nominal."""
        tol = self._sd.NV_DATA_S(self._abstol)
        for i in range(self.nx):
            nominal = 1.0 if self.dummy else abs(nominals[i]) or 1.0
            tol[i] = self._atol if self._atol is not None else self._rtol * nominal

    def set_nominals(self, nominals) -> None:
        """The states' nominal values changed (an event said so): new tolerances."""
        self._tolerances(nominals)
        _ok(self._sd.CVodeSVtolerances(self._mem, self._rtol, self._abstol),
            "CVodeSVtolerances")

    def _load(self) -> None:
        """The solver's vector from the states buffer."""
        if self.dummy:
            self._py[0] = 1.0
        else:
            ctypes.memmove(self._py, self.x0, 8 * self.nx)

    def _rhs(self, t, y, ydot, _user) -> int:
        sd = self._sd
        if self.dummy:
            sd.NV_DATA_S(ydot)[0] = 0.0
            return 0
        return self.problem.rhs(t, sd.NV_DATA_S(y), sd.NV_DATA_S(ydot))

    def _roots(self, t, y, gout, _user) -> int:
        return self.problem.indicators(t, None if self.dummy else self._sd.NV_DATA_S(y), gout)

    def _error_handler(self, line, func, file, msg, code, user_data, ctx) -> None:
        self.error = f"{func.decode()}: {msg.decode()}" if func and msg else f"error {code}"

    def reset(self, t: float) -> None:
        """Start again at ``t`` from the states buffer (after an event or an input jump)."""
        self._load()
        _ok(self._sd.CVodeReInit(self._mem, t, self._y), "CVodeReInit")
        self.t = t

    def stop_at(self, t: float) -> None:
        """Never integrate past ``t`` (the next time event; ``inf``: no such bound)."""
        if t != self._stop:
            self._stop = t
            if math.isfinite(t):
                _ok(self._sd.CVodeSetStopTime(self._mem, t), "CVodeSetStopTime")
            else:
                _ok(self._sd.CVodeClearStopTime(self._mem), "CVodeClearStopTime")

    def step(self, t_out: float) -> tuple[float, bool]:
        """Integrate to ``t_out`` or to the first root of an event indicator before it;
        the states buffer then holds the states there. Returns (time reached, root)."""
        flag = self._cvode(self._mem, t_out, self._y, self._tret_ref, _CV_NORMAL)
        if flag < 0:
            raise SolverError(f"CVODE failed at t = {self._tret.value:.9g} s (flag {flag}"
                              + (f", {self.error}" if self.error else "") + ")")
        if self._copy:
            self._memmove(self.x0, self._py, self._nbytes)
        t = self.t = self._tret.value
        return t, flag == _CV_ROOT_RETURN

    def close(self) -> None:
        """Free CVODE's memory, the vectors, the matrix, the linear solver, the context."""
        sd = self._sd
        if self._mem:
            sd.CVodeFree(ctypes.byref(ctypes.c_void_p(self._mem)))
            self._mem = None
            sd.SUNLinSolFree(self._LS)
            sd.SUNMatDestroy(self._A)
            sd.N_VDestroy_Serial(self._y)
            sd.N_VDestroy_Serial(self._abstol)
            sd.SUNContext_Free(ctypes.byref(self._ctx))

    def __del__(self) -> None:
        self.close()


class Euler:
    """Explicit Euler with a fixed step ``h``; a sign change of an event indicator over
    a step is located by bisection on the step's straight line, to 1e-12 s."""

    def __init__(self, problem: Problem, h: float, x0) -> None:
        self.problem = problem
        self.h = h
        self.x = x0
        n = max(problem.nx, 1)
        self._dx = (ctypes.c_double * n)()
        self._start = (ctypes.c_double * n)()
        self._z0 = (ctypes.c_double * max(problem.nz, 1))()
        self._z = (ctypes.c_double * max(problem.nz, 1))()
        self.t = 0.0
        self._stop = math.inf

    def reset(self, t: float) -> None:
        self.t = t

    def stop_at(self, t: float) -> None:
        self._stop = t

    def set_nominals(self, nominals) -> None:
        pass

    def _call(self, status: int) -> None:
        if status:
            raise SolverError("the model refused a point of the fixed step")

    def step(self, t_out: float) -> tuple[float, bool]:
        p, nx, nz = self.problem, self.problem.nx, self.problem.nz
        x, dx = (self.x, self._dx) if nx else (None, None)
        t_out = min(t_out, self._stop)
        if nz:
            self._call(p.indicators(self.t, x, self._z0))
        while t_out - self.t > 1e-12 * max(1.0, abs(t_out)):
            h = min(self.h, t_out - self.t)
            if t_out - (self.t + h) <= 1e-12 * max(1.0, abs(t_out)):
                h = t_out - self.t
            self._call(p.rhs(self.t, x, dx))
            if nx:
                ctypes.memmove(self._start, x, 8 * nx)
                for i in range(nx):
                    x[i] += h * dx[i]
            t0, self.t = self.t, self.t + h
            if nz:
                self._call(p.indicators(self.t, x, self._z))
                if any((a > 0) != (b > 0) for a, b in zip(self._z0[:nz], self._z[:nz])):
                    self.t = self._locate(t0, h)
                    return self.t, True
                ctypes.memmove(self._z0, self._z, 8 * nz)
        return self.t, False

    def _locate(self, t0: float, h: float) -> float:
        """The first sign change of an indicator on the step from ``t0`` (states
        ``_start`` + s ``dx``): bisection; leaves the states at the end found."""
        p, nx, nz = self.problem, self.problem.nx, self.problem.nz
        lo, hi = 0.0, h
        signs = [z > 0 for z in self._z0[:nz]]
        while hi - lo > 1e-12:
            mid = 0.5 * (lo + hi)
            self._at(t0, mid)
            self._call(p.indicators(t0 + mid, self.x if nx else None, self._z))
            if any((z > 0) != s for z, s in zip(self._z[:nz], signs)):
                hi = mid
            else:
                lo = mid
        self._at(t0, hi)
        return t0 + hi

    def _at(self, t0: float, s: float) -> None:
        for i in range(self.problem.nx):
            self.x[i] = self._start[i] + s * self._dx[i]

    def close(self) -> None:
        pass


_SUNDIALS = None


def _sundials():
    """fmpy's SUNDIALS binding, with the few functions it does not bind (loaded on the
    first CVODE component: it loads the SUNDIALS libraries)."""
    global _SUNDIALS
    if _SUNDIALS is None:
        from fmpy import sundials
        from fmpy.sundials import libraries as lib
        for library, name, argtypes, restype in (
                (lib.sundials_cvode, "CVodeSetStopTime", [ctypes.c_void_p, ctypes.c_double],
                 ctypes.c_int),
                (lib.sundials_cvode, "CVodeClearStopTime", [ctypes.c_void_p], ctypes.c_int),
                (lib.sundials_core, "SUNContext_Free", [ctypes.c_void_p], ctypes.c_int),
                (lib.sundials_core, "SUNMatDestroy", [ctypes.c_void_p], None),
                (lib.sundials_core, "SUNLinSolFree", [ctypes.c_void_p], ctypes.c_int)):
            if not hasattr(sundials, name):
                f = getattr(library, name)
                f.argtypes, f.restype = argtypes, restype
                setattr(sundials, name, f)
        _SUNDIALS = sundials
    return _SUNDIALS


#: CVODE's constants (cvode.h)
_CV_NORMAL, _CV_ROOT_RETURN = 1, 2


def _ok(status: int, name: str) -> None:
    if status != 0:
        raise SolverError(f"{name} failed (status {status})")
