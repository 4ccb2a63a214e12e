"""Slope profiles z(y) of the ground the walker rolls on.

Every profile gives the height and its first three derivatives with respect to y,
which the plant (eq. 12, through alpha and alpha-dot) and the flatness map (eq. 17-18)
both need. All functions accept floats or numpy arrays of any shape.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = [
    "Slope",
    "FlatSlope",
    "LogisticSlope",
    "CubicSlope",
    "PiecewiseCubicSlope",
    "fit_cubic_slope",
    "slope_angle",
]


class Slope:
    """Base of the slope profiles: ``derivatives(y) -> (z, z', z'', z''')``."""

    def derivatives(self, y):
        """Height and its derivatives at ``y``.

        Parameters
        ----------
        y : float or ndarray
            Position along the world y axis [m].

        Returns
        -------
        z, dz, d2z, d3z : float or ndarray, same shape as ``y``
            Height [m], slope [-], curvature [1/m], and its derivative [1/m^2].
        """
        raise NotImplementedError

    def height(self, y):
        """Height z(y) [m]."""
        return self.derivatives(y)[0]

    def fourth_derivative(self, y):
        """z''''(y) [1/m^3], an ndarray of the shape of ``y`` (the planner's exact
        derivatives of the flat map need it). This default differentiates z''' by
        central differences (step 1e-4 m); the profiles here override it exactly."""
        y = np.asarray(y, dtype=float)
        step = 1e-4
        return (self.derivatives(y + step)[3] - self.derivatives(y - step)[3]) / (2.0 * step)


@dataclass(frozen=True)
class FlatSlope(Slope):
    """Flat ground, z = 0."""

    def derivatives(self, y):
        if type(y) is float:  # the plant's scalar fast path
            return 0.0, 0.0, 0.0, 0.0
        zero = np.zeros_like(np.asarray(y, dtype=float))
        if zero.ndim == 0:
            return 0.0, 0.0, 0.0, 0.0
        return zero, zero, zero, zero

    def fourth_derivative(self, y):
        return np.zeros_like(np.asarray(y, dtype=float))


@dataclass(frozen=True)
class LogisticSlope(Slope):
    """The paper's hill, z = h / (1 + exp(-k (y - y0))).

    Evaluated in the equivalent form z = h/2 (1 + tanh(k (y - y0) / 2)), which cannot
    overflow for far-away iterates.

    Parameters
    ----------
    h : float
        Height of the step [m] (paper: 0.2).
    k : float
        Steepness [1/m] (paper: 2).
    y0 : float
        Position of the steepest point [m] (paper: 3).
    """

    h: float = 0.2
    k: float = 2.0
    y0: float = 3.0

    def derivatives(self, y):
        c = 0.5 * self.k
        if type(y) is float:  # the plant's scalar fast path: math, not numpy
            t = math.tanh(c * (y - self.y0))
            s = 1.0 - t * t
            half_h = 0.5 * self.h
            return (half_h * (1.0 + t), half_h * c * s, half_h * c * c * (-2.0 * t * s),
                    half_h * c ** 3 * (-2.0 * s * (1.0 - 3.0 * t * t)))
        t = np.tanh(c * (np.asarray(y, dtype=float) - self.y0))
        s = 1.0 - t * t  # sech^2
        half_h = 0.5 * self.h
        z = half_h * (1.0 + t)
        dz = half_h * c * s
        d2z = half_h * c * c * (-2.0 * t * s)
        d3z = half_h * c ** 3 * (-2.0 * s * (1.0 - 3.0 * t * t))
        if z.ndim == 0:
            return float(z), float(dz), float(d2z), float(d3z)
        return z, dz, d2z, d3z

    def fourth_derivative(self, y):
        c = 0.5 * self.k
        t = np.tanh(c * (np.asarray(y, dtype=float) - self.y0))
        return 0.5 * self.h * c ** 4 * 8.0 * t * (1.0 - t * t) * (2.0 - 3.0 * t * t)


@dataclass(frozen=True)
class CubicSlope(Slope):
    """The MPC's predictive slope, eq. 28: z = d0 + d1 u + d2 u^2 + d3 u^3, u = y - y_ref."""

    y_ref: float
    d0: float
    d1: float
    d2: float
    d3: float

    def derivatives(self, y):
        if type(y) is float:  # scalar fast path
            u = y - self.y_ref
            return (self.d0 + u * (self.d1 + u * (self.d2 + u * self.d3)),
                    self.d1 + u * (2.0 * self.d2 + 3.0 * self.d3 * u),
                    2.0 * self.d2 + 6.0 * self.d3 * u, 6.0 * self.d3)
        u = np.asarray(y, dtype=float) - self.y_ref
        z = self.d0 + u * (self.d1 + u * (self.d2 + u * self.d3))
        dz = self.d1 + u * (2.0 * self.d2 + 3.0 * self.d3 * u)
        d2z = 2.0 * self.d2 + 6.0 * self.d3 * u
        d3z = np.full_like(u, 6.0 * self.d3)
        if u.ndim == 0:
            return float(z), float(dz), float(d2z), float(d3z)
        return z, dz, d2z, d3z

    def fourth_derivative(self, y):
        return np.zeros_like(np.asarray(y, dtype=float))  # a cubic


class PiecewiseCubicSlope(Slope):
    """A slope from a table of (y, z) points, joined by a C2 cubic spline.

    Outside the table the height is continued linearly with the end slopes
    (curvature zero), so the walker may leave the table without surprises.

    Parameters
    ----------
    y_points, z_points : sequence of float, shape (n,)
        Strictly increasing positions [m] and heights [m], n >= 2.
    """

    def __init__(self, y_points, z_points) -> None:
        from scipy.interpolate import CubicSpline

        y_points = np.asarray(y_points, dtype=float)
        z_points = np.asarray(z_points, dtype=float)
        if y_points.ndim != 1 or y_points.shape != z_points.shape or y_points.size < 2:
            raise ParameterError("needs two or more (y, z) points of equal count",
                                 variable="slope_table")
        if not np.all(np.isfinite(y_points)) or not np.all(np.isfinite(z_points)):
            raise ParameterError("contains a non-finite value", variable="slope_table")
        if np.any(np.diff(y_points) <= 0.0):
            raise ParameterError("y values must be strictly increasing", variable="slope_table")
        self.y_points = y_points
        self.z_points = z_points
        self._spline = CubicSpline(y_points, z_points, bc_type="natural", extrapolate=True)
        self._d = [self._spline.derivative(n) for n in (1, 2, 3)]
        # Plain-float copies of the knots and coefficients for the scalar fast path.
        self._knots = [float(v) for v in y_points]
        self._coef = [tuple(float(c) for c in self._spline.c[:, i])
                      for i in range(y_points.size - 1)]

    def _scalar(self, y: float) -> tuple:
        knots = self._knots
        lo, hi = knots[0], knots[-1]
        yc = lo if y < lo else (hi if y > hi else y)
        i = min(max(bisect.bisect_right(knots, yc) - 1, 0), len(self._coef) - 1)
        c3, c2, c1, c0 = self._coef[i]
        u = yc - knots[i]
        z = c0 + u * (c1 + u * (c2 + u * c3))
        dz = c1 + u * (2.0 * c2 + 3.0 * c3 * u)
        if y != yc:
            return z + dz * (y - yc), dz, 0.0, 0.0
        return z, dz, 2.0 * c2 + 6.0 * c3 * u, 6.0 * c3

    def derivatives(self, y):
        if type(y) is float:
            return self._scalar(y)
        y_arr = np.asarray(y, dtype=float)
        lo, hi = self.y_points[0], self.y_points[-1]
        yc = np.clip(y_arr, lo, hi)
        z = self._spline(yc)
        dz = self._d[0](yc)
        d2z = np.where((y_arr < lo) | (y_arr > hi), 0.0, self._d[1](yc))
        d3z = np.where((y_arr < lo) | (y_arr > hi), 0.0, self._d[2](yc))
        z = z + dz * (y_arr - yc)
        if y_arr.ndim == 0:
            return float(z), float(dz), float(d2z), float(d3z)
        return z, dz, d2z, d3z

    def fourth_derivative(self, y):
        return np.zeros_like(np.asarray(y, dtype=float))  # z''' is piecewise constant

    @classmethod
    def from_text(cls, text: str) -> "PiecewiseCubicSlope":
        """Parse ``"y0 z0; y1 z1; ..."`` (pairs separated by ``;``) [m]."""
        try:
            pairs = [tuple(float(v) for v in item.replace(",", " ").split())
                     for item in text.split(";") if item.strip()]
            if any(len(p) != 2 for p in pairs):
                raise ValueError
        except ValueError:
            raise ParameterError(f"cannot parse {text!r}: expected 'y z; y z; ...'",
                                 variable="slope_table") from None
        y_points, z_points = zip(*pairs) if pairs else ((), ())
        return cls(y_points, z_points)


def fit_cubic_slope(y1: float, z1: float, alpha1: float,
                    y2: float, z2: float, alpha2: float) -> CubicSlope:
    """Fit the predictive cubic slope of eq. 28-29 between here and the goal.

    Parameters
    ----------
    y1, z1, alpha1 : float
        Current position [m], height [m] and slope angle [rad].
    y2, z2, alpha2 : float
        Target position [m], height [m] and slope angle [rad].

    Returns
    -------
    CubicSlope
        The fit; with ``y2`` too close to ``y1`` (|dy| < 1 mm) a straight line of
        slope tan(alpha1) through (y1, z1).
    """
    t1, t2 = np.tan(alpha1), np.tan(alpha2)
    dy = y2 - y1
    if abs(dy) < 1e-3:
        return CubicSlope(y1, z1, t1, 0.0, 0.0)
    dz = z2 - z1
    d2 = 3.0 * dz / dy ** 2 - (2.0 * t1 + t2) / dy
    d3 = -2.0 * dz / dy ** 3 + (t1 + t2) / dy ** 2
    return CubicSlope(float(y1), float(z1), float(t1), float(d2), float(d3))


def slope_angle(dz):
    """Slope angle alpha = arctan(z') [rad] (eq. 17)."""
    return np.arctan(dz)
