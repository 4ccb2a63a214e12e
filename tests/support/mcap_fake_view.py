"""A small ExecutionView for the MCAP tests that need no FMUs (edge cases, crash driver).

The values come from a unicycle walking up the y axis under a rippled push, with a
controller whose mode and plan change at set times: enough to exercise every channel.
The end-to-end tests use the real master and FMUs instead.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from walkassist.cosim.observer import ComponentInfo, VariableInfo

N_PLAN = 4


def _vars(*specs):
    return tuple(VariableInfo(name, typ, caus, unit=unit, description=f"{name} [{unit}]",
                              start=start)
                 for name, typ, caus, unit, start in specs)


WALKER = _vars(
    ("m", "Real", "parameter", "kg", 25.0),
    ("r", "Real", "parameter", "m", 0.075),
    ("F", "Real", "input", "N", 0.0),
    ("K_r", "Real", "input", "N.m.s/rad", 0.0),
    ("K_l", "Real", "input", "N.m.s/rad", 0.0),
    ("x", "Real", "output", "m", 0.0),
    ("y", "Real", "output", "m", 0.0),
    ("z", "Real", "output", "m", 0.0),
    ("theta", "Real", "output", "rad", math.pi / 2),
    ("v", "Real", "output", "m/s", 0.0),
    ("omega", "Real", "output", "rad/s", 0.0),
    ("alpha", "Real", "output", "rad", 0.0),
    ("wheel_speed_r", "Real", "output", "rad/s", 0.0),
    ("wheel_speed_l", "Real", "output", "rad/s", 0.0),
    ("tau_r", "Real", "output", "N.m", 0.0),
    ("tau_l", "Real", "output", "N.m", 0.0),
    ("F_g", "Real", "output", "N", 0.0),
    ("E_dissipated", "Real", "local", "J", 0.0),
)
HUMAN = _vars(
    ("f_m", "Real", "parameter", "N", 10.0),
    ("F", "Real", "output", "N", 0.0),
)
CONTROLLER = _vars(
    ("goal_x", "Real", "parameter", "m", 1.0),
    ("goal_y", "Real", "parameter", "m", 6.0),
    ("x", "Real", "input", "m", 0.0),
    ("y", "Real", "input", "m", 0.0),
    ("K_r", "Real", "output", "N.m.s/rad", 0.0),
    ("K_l", "Real", "output", "N.m.s/rad", 0.0),
    ("mode", "Integer", "output", "1", 0),
    ("done", "Boolean", "output", "1", False),
    ("fallback_count", "Integer", "output", "1", 0),
    ("solve_time", "Real", "output", "s", 0.0),
    *[(f"plan_{q}_{i}", "Real", "output", u, 0.0)
      for q, u in (("x", "m"), ("y", "m"), ("theta", "rad")) for i in range(N_PLAN)],
)


class FakeView:
    """Plain object with the attributes of :class:`walkassist.cosim.observer.ExecutionView`.

    Parameters
    ----------
    fmu_dir : Path
        Folder where three small stand-in ``.fmu`` files are written (for the hashes).
    step_size_ns : int
    slope : bool
        Use the paper's logistic hill (slope_type 1) instead of flat ground.
    """

    def __init__(self, fmu_dir: Path, *, step_size_ns: int = 10_000_000,
                 slope: bool = True) -> None:
        fmu_dir.mkdir(parents=True, exist_ok=True)
        self.components = {}
        for name, variables in (("walker", WALKER), ("human", HUMAN),
                                ("controller", CONTROLLER)):
            path = fmu_dir / f"{name}.fmu"
            path.write_bytes(f"stand-in FMU of {name}".encode())
            self.components[name] = ComponentInfo(name, str(path), name, "2.0",
                                                  guid=f"{{{name}}}", variables=variables)
        self.system_path = str(fmu_dir / "system.ssd")
        Path(self.system_path).write_text("<ssd/>")
        self.scenario = "fake"
        self.parameters = {"walker.m": 25.0, "walker.r": 0.075, "walker.b": 0.4,
                           "walker.slope_type": 1 if slope else 0, "walker.slope_h": 0.2,
                           "walker.slope_k": 2.0, "walker.slope_y0": 3.0,
                           "human.f_m": 10.0, "controller.goal_x": 1.0,
                           "controller.goal_y": 6.0, "controller.goal_theta": math.pi / 2}
        self.step_size_ns = step_size_ns
        self.start_time_ns = 0
        self.stop_time_ns = None
        self._values = {}
        self.set_time(0)

    def set_time(self, time_ns: int) -> None:
        """Compute every component's values at ``time_ns``."""
        t = time_ns * 1e-9
        force = 10.0 * (1.0 + 0.2 * math.sin(math.pi * t / 2))
        v = 0.8 * (1.0 - math.exp(-t))
        y = 0.8 * (t - 1.0 + math.exp(-t))
        x = 0.05 * math.sin(0.3 * t)
        theta = math.pi / 2 + 0.05 * math.cos(0.3 * t)
        z = 0.1 * (1.0 + math.tanh(y - 3.0))
        alpha = math.atan(0.1 * (1.0 - math.tanh(y - 3.0) ** 2))
        mode = 0 if t < 2.0 else (2 if t < 3.5 else 3 if t < 3.8 else 0)
        fallbacks = 0 if t < 3.5 else 1
        k = (0.03, 0.026)
        replan = int(t / 0.5)  # the plan changes every 0.5 s
        plan = ([0.01 * replan] * N_PLAN, [0.2 * replan + 0.5 * i for i in range(N_PLAN)],
                [math.pi / 2] * N_PLAN)
        self._values["walker"] = [25.0, 0.075, force, *k, x, y, z, theta, v, 0.0, alpha,
                                  v / 0.075, v / 0.075, -0.02, -0.018, -24.5 * math.sin(alpha), 0.1 * t]
        self._values["human"] = [10.0, force]
        self._values["controller"] = [1.0, 6.0, x, y, *k, mode, t > 5.0, fallbacks,
                                      time.perf_counter() % 1e-3,  # a wall-clock figure
                                      *plan[0], *plan[1], *plan[2]]

    def values(self, component):
        return self._values[component]


def fake_run(observer, folder: Path, n_steps: int) -> FakeView:
    """Drive ``observer`` through ``n_steps`` of a :class:`FakeView` made in ``folder``,
    with one master event (a warning at step 250); return the view."""
    view = FakeView(folder / "fmus")
    drive(observer, view, n_steps, events=[(250, 3, "master", "algebraic loop: 3 iterations")])
    return view


def drive(observer, view: FakeView, n_steps: int, *, sleep_s: float = 0.0,
          events=()) -> None:
    """Run ``n_steps`` steps through ``observer`` as the master would.

    ``events`` are ``(step, level, source, message)``: logged after that step.
    """
    observer.simulation_initialized(view, 0)
    for k in range(1, n_steps + 1):
        time_ns = k * view.step_size_ns
        view.set_time(time_ns)
        observer.step_complete(view, view.step_size_ns, time_ns)
        for step, level, source, message in events:
            if step == k:
                observer.event_logged(time_ns, level, source, message)
        if sleep_s:
            time.sleep(sleep_s)
    observer.simulation_ended(view, n_steps * view.step_size_ns, None)
    observer.close()


if __name__ == "__main__":
    # crash driver: python mcap_fake_view.py OUT.mcap FMU_DIR [STEP_NS [WAIT_AT_NS]]
    # steps until killed, printing the simulated time [ns] once a simulated second (its
    # chunk flushed); at WAIT_AT_NS it prints and waits for the kill
    from walkassist.app.visualisation import walk_assist_logger
    from walkassist.cosim.observer.mcap_log import WallClock

    out, fmu_dir = sys.argv[1], Path(sys.argv[2])
    view = FakeView(fmu_dir, step_size_ns=int(sys.argv[3]) if len(sys.argv) > 3 else 10_000_000)
    wait_at_ns = int(sys.argv[4]) if len(sys.argv) > 4 else -1
    obs = walk_assist_logger(out, command_line=sys.argv, wall_clock=WallClock.OMIT)
    obs.simulation_initialized(view, 0)
    k = 0
    while True:  # until killed
        k += 1
        view.set_time(k * view.step_size_ns)
        obs.step_complete(view, view.step_size_ns, k * view.step_size_ns)
        if k * view.step_size_ns % 1_000_000_000 == 0:
            print(k * view.step_size_ns, flush=True)  # simulated ns, once a second
            time.sleep(600 if k * view.step_size_ns == wait_at_ns else 0.05)
