"""A walker / human / controller system of small C FMUs (``cfmu.py``) for the MCAP tests
that need the real master but not the project's Python FMUs: fast to build and to run.

The walker is a unicycle on the paper's hill pushed along its heading, braked by
tau = -K * wheel speed; the controller switches its mode and replans on a fixed clock.
Run as a script, it runs the system with an MCAP observer until it is killed and prints
the simulation time [ns] each time a chunk has been flushed:
``python mcap_cfmus.py FMU_DIR OUT.mcap``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from cfmu import CModel, CVar, build_fmu  # noqa: E402

from walkassist.cosim.observer import Observer  # noqa: E402
from walkassist.cosim.ssp.system import (Component, Connection, ParameterValue,  # noqa: E402
                                         System, VariableId)

N_PLAN = 3
WALKER_OUT = ("x", "y", "z", "theta", "v", "omega", "alpha", "wheel_speed_r",
              "wheel_speed_l", "tau_r", "tau_l", "F_g", "P_brake")
UNITS = {"x": "m", "y": "m", "z": "m", "theta": "rad", "v": "m/s", "omega": "rad/s",
         "alpha": "rad", "wheel_speed_r": "rad/s", "wheel_speed_l": "rad/s",
         "tau_r": "N.m", "tau_l": "N.m", "F_g": "N", "P_brake": "W"}


def walker_model() -> CModel:
    vs = [CVar("m", causality="parameter", start=25.0, unit="kg"),
          CVar("r", causality="parameter", start=0.075, unit="m"),
          CVar("b", causality="parameter", start=0.4, unit="m"),
          CVar("slope_type", type="Integer", causality="parameter", start=1),
          CVar("F", causality="input", start=0.0, unit="N"),
          CVar("K_r", causality="input", start=0.0),
          CVar("K_l", causality="input", start=0.0)]
    vs += [CVar(n, causality="output", start=1.5707963267948966 if n == "theta" else 0.0,
                unit=UNITS[n]) for n in WALKER_OUT]
    vs += [CVar("E_dissipated", causality="local", start=0.0, unit="J")]
    step = """
    double n = 20.0, dt = h / n;
    for (int i = 0; i < 20; ++i) {
      double wr = (V(v) + V(b) * V(omega)) / V(r), wl = (V(v) - V(b) * V(omega)) / V(r);
      double tr = -V(K_r) * wr, tl = -V(K_l) * wl;
      double dz = 0.1 * (1.0 - tanh(V(y) - 3.0) * tanh(V(y) - 3.0));
      double al = atan(dz);
      double fg = -V(m) * 9.81 * sin(V(theta)) * sin(al);
      double acc = (V(F) + (tr + tl) / V(r) + fg) / V(m);
      double wdot = V(b) * (tr - tl) / V(r) / 3.0;
      V(x) += dt * V(v) * cos(V(theta));
      V(y) += dt * V(v) * sin(V(theta)) * cos(al);
      V(theta) += dt * V(omega);
      V(v) += dt * acc;
      V(omega) += dt * wdot;
      V(E_dissipated) -= dt * (tr * wr + tl * wl);
    }
    V(z) = 0.1 * (1.0 + tanh(V(y) - 3.0));
    V(alpha) = atan(0.1 * (1.0 - tanh(V(y) - 3.0) * tanh(V(y) - 3.0)));
    V(wheel_speed_r) = (V(v) + V(b) * V(omega)) / V(r);
    V(wheel_speed_l) = (V(v) - V(b) * V(omega)) / V(r);
    V(tau_r) = -V(K_r) * V(wheel_speed_r);
    V(tau_l) = -V(K_l) * V(wheel_speed_l);
    V(F_g) = -V(m) * 9.81 * sin(V(theta)) * sin(V(alpha));
    V(P_brake) = V(tau_r) * V(wheel_speed_r) + V(tau_l) * V(wheel_speed_l);
    """
    return CModel("walker", tuple(vs), step=step,
                  dependencies={n: [] for n in WALKER_OUT})


def controller_model() -> CModel:
    vs = [CVar("goal_x", causality="parameter", start=1.0, unit="m"),
          CVar("goal_y", causality="parameter", start=6.0, unit="m"),
          CVar("goal_theta", causality="parameter", start=1.5707963267948966, unit="rad")]
    vs += [CVar(n, causality="input", start=0.0, unit=UNITS[n])
           for n in ("x", "y", "theta", "v")]
    outs = [CVar("K_r", causality="output", start=0.02),
            CVar("K_l", causality="output", start=0.02),
            CVar("mode", type="Integer", causality="output", start=0),
            CVar("done", type="Boolean", causality="output", start=False),
            CVar("fallback_count", type="Integer", causality="output", start=0),
            CVar("replan_count", type="Integer", causality="output", start=0)]
    outs += [CVar(f"plan_{q}_{i}", causality="output", start=0.0, unit=u)
             for q, u in (("x", "m"), ("y", "m"), ("theta", "rad")) for i in range(N_PLAN)]
    step = """
    double tt = t + h;
    V(mode) = tt < 1.0 - 1e-9 ? 0 : (tt < 2.0 - 1e-9 ? 2 : (tt < 2.5 - 1e-9 ? 3 : 0));
    if (tt >= 2.0 - 1e-9) V(fallback_count) = 1;
    V(K_r) = V(mode) == 2 ? 0.03 : 0.02;
    V(K_l) = 0.02 + 0.01 * (V(theta) - V(goal_theta));
    int k = (int)floor(tt / 0.5 + 1e-9);
    if (k != V(replan_count)) {
      V(replan_count) = k;
      V(plan_x_0) = V(x); V(plan_x_1) = 0.5 * (V(x) + V(goal_x)); V(plan_x_2) = V(goal_x);
      V(plan_y_0) = V(y); V(plan_y_1) = 0.5 * (V(y) + V(goal_y)); V(plan_y_2) = V(goal_y);
      V(plan_theta_0) = V(theta); V(plan_theta_1) = V(goal_theta);
      V(plan_theta_2) = V(goal_theta);
    }
    V(done) = V(y) >= V(goal_y);
    """
    return CModel("controller", tuple(vs + outs), step=step,
                  dependencies={v.name: [] for v in outs})


def human_model() -> CModel:
    vs = (CVar("f_m", causality="parameter", start=10.0, unit="N"),
          CVar("v", causality="input", start=0.0, unit="m/s"),
          CVar("F", causality="output", start=10.0, unit="N"))
    step = ("double tt = t + h; V(F) = V(f_m) * (1.0 + 0.2 * sin(M_PI * tt / 2.0));"
            " if (V(v) > 1.2) V(F) *= 0.5;")
    return CModel("human", vs, step=step, init="V(F) = V(f_m);", dependencies={"F": []})


def build(out_dir: Path) -> dict[str, Path]:
    """Build the three FMUs into ``out_dir``; return their paths by component."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return {m.name: build_fmu(m, out_dir)
            for m in (walker_model(), human_model(), controller_model())}


def system(fmus: dict[str, Path], *, stop_time: float | None = 4.0,
           step_size: float = 0.01) -> System:
    v = VariableId
    conns = [Connection(v("human", "F"), v("walker", "F")),
             Connection(v("controller", "K_r"), v("walker", "K_r")),
             Connection(v("controller", "K_l"), v("walker", "K_l")),
             Connection(v("walker", "v"), v("human", "v"))]
    conns += [Connection(v("walker", n), v("controller", n)) for n in ("x", "y", "theta", "v")]
    params = (ParameterValue(v("walker", "slope_type"), "Integer", 1),
              ParameterValue(v("human", "f_m"), "Real", 12.0),
              ParameterValue(v("controller", "goal_y"), "Real", 8.0))
    return System("cwalk", str(fmus["walker"].parent),
                  tuple(Component(n, str(p)) for n, p in fmus.items()), tuple(conns), params,
                  stop_time=stop_time, step_size=step_size)


def oscillator_system(out_dir: Path, *, stop_time: float = 2.0,
                      step_size: float = 0.01) -> System:
    """A system with no walker, human or controller: a mass on a spring (``plant``)
    held at ``r`` by a proportional-derivative law (``law``); C FMUs built into
    ``out_dir``."""
    plant = CModel("plant", (
        CVar("m", causality="parameter", start=2.0, unit="kg"),
        CVar("k", causality="parameter", start=8.0, unit="N/m"),
        CVar("u", causality="input", start=0.0, unit="N"),
        CVar("x", causality="output", start=1.0, unit="m"),
        CVar("v", causality="output", start=0.0, unit="m/s"),
        CVar("E", causality="local", start=8.0, unit="J")),
        step="V(v) += h * (V(u) - V(k) * V(x)) / V(m); V(x) += h * V(v);"
             " V(E) = 0.5 * V(m) * V(v) * V(v) + 0.5 * V(k) * V(x) * V(x);",
        dependencies={"x": [], "v": []})
    law = CModel("law", (
        CVar("kp", causality="parameter", start=4.0),
        CVar("kd", causality="parameter", start=1.5),
        CVar("r", causality="parameter", start=-0.25, unit="m"),
        CVar("x", causality="input", start=0.0, unit="m"),
        CVar("v", causality="input", start=0.0, unit="m/s"),
        CVar("u", causality="output", start=0.0, unit="N"),
        CVar("saturated", type="Boolean", causality="output", start=False)),
        step="V(u) = -V(kp) * (V(x) - V(r)) - V(kd) * V(v);"
             " V(saturated) = fabs(V(u)) > 3.0; if (V(saturated)) V(u) = V(u) > 0 ? 3.0 : -3.0;",
        dependencies={"u": [], "saturated": []})
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {m.name: build_fmu(m, out_dir) for m in (plant, law)}
    v = VariableId
    conns = (Connection(v("plant", "x"), v("law", "x")),
             Connection(v("plant", "v"), v("law", "v")),
             Connection(v("law", "u"), v("plant", "u")))
    return System("oscillator", str(out_dir),
                  tuple(Component(n, str(p)) for n, p in paths.items()), conns,
                  (ParameterValue(v("plant", "k"), "Real", 10.0),),
                  stop_time=stop_time, step_size=step_size)


class FlushReporter(Observer):
    """Prints ``mcap.flushed_until_ns`` whenever it grows (put it after ``mcap``)."""

    def __init__(self, mcap) -> None:
        self.mcap = mcap
        self.last = None

    def step_complete(self, view, step_size_ns, time_ns):
        if self.mcap.flushed_until_ns != self.last:
            self.last = self.mcap.flushed_until_ns
            print(self.last, flush=True)


if __name__ == "__main__":
    import time

    from walkassist.cosim import run_system
    from walkassist.app.visualisation import walk_assist_logger
    from walkassist.cosim.observer.mcap_log import WallClock

    class _Slow(Observer):  # keeps the run going long enough to be killed mid-way
        def step_complete(self, view, step_size_ns, time_ns):
            time.sleep(0.002)

    fmu_dir, out = Path(sys.argv[1]), sys.argv[2]
    fmus = {n: fmu_dir / f"{n}.fmu" for n in ("walker", "human", "controller")}
    mcap = walk_assist_logger(out, command_line=sys.argv, wall_clock=WallClock.OMIT)
    run_system(system(fmus, stop_time=600.0), observers=(mcap, FlushReporter(mcap), _Slow()))
