"""C models equivalent to the Reference FMUs' Dahlquist, VanDerPol, BouncingBall, Stair and
StateSpace (FMI 2.0 and 3.0; StateSpace with FMI 3.0 arrays), with both interfaces: Model
Exchange, and co-simulation by one explicit Euler step per ``doStep`` (as the Reference
FMUs' own co-simulation wrapper steps them)."""

from __future__ import annotations

from cfmu import CModel, CVar

__all__ = ["dahlquist", "van_der_pol", "bouncing_ball", "stair", "state_space", "MODELS"]


def dahlquist(fmi_version: int = 2, **kw) -> CModel:
    """x' = -k x, x(0) = 1, k = 1: x(t) = exp(-k t)."""
    return CModel(f"dahlquist{fmi_version}", (
        CVar("x", causality="output", start=1.0), CVar("der_x"),
        CVar("k", causality="parameter", start=1.0)),
        fmi_version=fmi_version, model_exchange=True, states=(("x", "der_x"),),
        deriv="V(der_x) = -V(k) * V(x);", dependencies={"x": []}, **kw)


def van_der_pol(fmi_version: int = 2, **kw) -> CModel:
    """x0' = x1, x1' = mu (1 - x0^2) x1 - x0; x0(0) = 2, x1(0) = 0, mu = 1."""
    return CModel(f"van_der_pol{fmi_version}", (
        CVar("x0", causality="output", start=2.0), CVar("der_x0"),
        CVar("x1", causality="output", start=0.0), CVar("der_x1"),
        CVar("mu", causality="parameter", start=1.0)),
        fmi_version=fmi_version, model_exchange=True,
        states=(("x0", "der_x0"), ("x1", "der_x1")),
        deriv="V(der_x0) = V(x1); V(der_x1) = V(mu) * ((1.0 - V(x0) * V(x0)) * V(x1)) - V(x0);",
        dependencies={"x0": [], "x1": []}, **kw)


def bouncing_ball(fmi_version: int = 2, **kw) -> CModel:
    """h' = v, v' = g; at h = 0 falling: v = -e v (the ball stops below v_min); a state
    event on the indicator h. h(0) = 1, g = -9.81, e = 0.7."""
    return CModel(f"bouncing_ball{fmi_version}", (
        CVar("h", causality="output", start=1.0), CVar("der_h"),
        CVar("v", causality="output", start=0.0), CVar("der_v"),
        CVar("g", causality="parameter", start=-9.81),
        CVar("e", causality="parameter", start=0.7),
        CVar("v_min", causality="parameter", start=0.1),
        CVar("z")),
        fmi_version=fmi_version, model_exchange=True,
        states=(("h", "der_h"), ("v", "der_v")), indicators=("z",),
        calc="V(z) = (V(h) == 0.0 && V(v) == 0.0) ? 1.0 : V(h);",
        deriv="V(der_h) = V(v); V(der_v) = V(g);",
        event="if (V(h) <= 0.0 && V(v) < 0.0) { V(h) = 2.2250738585072014e-308; "
              "V(v) = -V(e) * V(v); if (V(v) < V(v_min)) { V(h) = 0.0; V(v) = 0.0; V(g) = 0.0; }"
              " c->states_changed = 1; }",
        dependencies={"h": [], "v": []}, **kw)


def stair(fmi_version: int = 2, **kw) -> CModel:
    """A counter, 1 at t = 0, one more at every whole second (time events) up to 10."""
    return CModel(f"stair{fmi_version}", (
        CVar("counter", "Integer", causality="output", start=1),),
        fmi_version=fmi_version, model_exchange=True,
        event="if (t >= c->next_time - 1e-9) V(counter) += 1; "
              "c->next_time = V(counter) < 10 ? floor(t + 1e-9) + 1.0 : HUGE_VAL;",
        dependencies={"counter": []}, **kw)


def state_space(**kw) -> CModel:
    """FMI 3.0 arrays: x' = A x + B u, y = C x + D u with n = 2 states, m = 1 input, r = 1
    output; A = [[0, 1], [-2, -3]], B = [[0], [1]], C = [[1, 0]], D = [[0]], x(0) = 0: for
    u = 1, y(t) = 1/2 - exp(-t) + exp(-2 t) / 2."""
    return CModel("state_space3", (
        CVar("m", "UInt64", causality="structuralParameter", start=1, variability="fixed"),
        CVar("n", "UInt64", causality="structuralParameter", start=2, variability="fixed"),
        CVar("r", "UInt64", causality="structuralParameter", start=1, variability="fixed"),
        CVar("A", "Float64", causality="parameter", start=(0.0, 1.0, -2.0, -3.0),
             shape=("n", "n"), variability="fixed"),
        CVar("B", "Float64", causality="parameter", start=(0.0, 1.0), shape=("n", "m"),
             variability="fixed"),
        CVar("C", "Float64", causality="parameter", start=(1.0, 0.0), shape=("r", "n"),
             variability="fixed"),
        CVar("D", "Float64", causality="parameter", start=(0.0,), shape=("r", "m"),
             variability="fixed"),
        CVar("u", "Float64", causality="input", start=(1.0,), shape=("m",)),
        CVar("y", "Float64", causality="output", shape=("r",)),
        CVar("x", "Float64", start=(0.0, 0.0), shape=("n",)),
        CVar("der_x", "Float64", shape=("n",))),
        fmi_version=3, model_exchange=True, states=(("x", "der_x"),),
        calc="int n = (int)V(n), m = (int)V(m), r = (int)V(r);"
             " for (int i = 0; i < r; i++) { double s = 0.0;"
             " for (int j = 0; j < n; j++) s += V(C)[i * n + j] * V(x)[j];"
             " for (int j = 0; j < m; j++) s += V(D)[i * m + j] * V(u)[j]; V(y)[i] = s; }",
        deriv="int n = (int)V(n), m = (int)V(m);"
              " for (int i = 0; i < n; i++) { double s = 0.0;"
              " for (int j = 0; j < n; j++) s += V(A)[i * n + j] * V(x)[j];"
              " for (int j = 0; j < m; j++) s += V(B)[i * m + j] * V(u)[j]; V(der_x)[i] = s; }",
        dependencies={"y": ["u"]}, **kw)


#: name -> (model maker, FMI versions)
MODELS = {"dahlquist": (dahlquist, (2, 3)), "van_der_pol": (van_der_pol, (2, 3)),
          "bouncing_ball": (bouncing_ball, (2, 3)), "stair": (stair, (2, 3)),
          "state_space": (lambda fmi_version=3, **kw: state_space(**kw), (3,))}
