"""Benchmark of the co-simulation master.

For ``paper-flat-16`` at a 0.01 s step (or any ``--system``) it prints the wall time and
real-time factor of a run with MCAP logging on and off, and the master's own overhead
per step (the time outside the FMUs' calls) next to a bare loop making the same fmpy
calls. Goals: real-time factor >= 20 with logging on (issue 4), master loop <= 1.05x
the bare loop.

    .venv/bin/python bench/cosim.py [--scenario paper-flat-16 | --system S.ssp]
                                    [--fmu-dir build/fmus] [--step 0.01] [--repeat 3]

Timings on a shared machine are noisy: the best of ``--repeat`` runs is reported.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from walkassist.blas import pin_process  # noqa: E402

pin_process()  # the numerics profile, before numpy loads (walkassist/blas.py)

from walkassist.cosim.algorithm import Algorithm  # noqa: E402
from walkassist.cosim.api import run_system  # noqa: E402
from walkassist.cosim.execution import Execution  # noqa: E402
from walkassist.cosim.observer import s_to_ns  # noqa: E402
from walkassist.app.scenarios import load_scenario  # noqa: E402
from walkassist.app.visualisation import walk_assist_logger  # noqa: E402
from walkassist.cosim.ssp.reader import read_system  # noqa: E402


def _system(args):
    if args.system:
        return read_system(args.system)
    return load_scenario(args.scenario, fmu_dir=args.fmu_dir)


def _fresh(system, args, **kw):
    return Execution(system, step_size_ns=s_to_ns(args.step),
                     stop_time_ns=None if args.stop_time is None else s_to_ns(args.stop_time),
                     algorithm=Algorithm.GAUSS_SEIDEL, **kw)


class _Clock:
    """Accumulates the time spent inside the FMI calls it wraps."""

    def __init__(self) -> None:
        self.inside = 0.0

    def wrap(self, fn):
        pc = time.perf_counter

        def timed(*a):
            t0 = pc()
            try:
                return fn(*a)
            finally:
                self.inside += pc() - t0
        return timed


def _instrument(ex, clock):
    """Time every per-step FMI call of ``ex`` (reads, writes, doStep)."""
    for port in ex.algorithm._order:
        for blk in port.observed + port.inputs:
            blk._get = clock.wrap(blk._get)
            blk._set = clock.wrap(blk._set)
        port.slave._do_step = clock.wrap(port.slave._do_step)


def master_loop(system, args, *, timed=False):
    """The master's own loop (no observers). Returns (wall [s], steps, inside FMI [s])."""
    clock = _Clock()
    with _fresh(system, args) as ex:
        ex.initialize()
        if timed:
            _instrument(ex, clock)
        t0 = time.perf_counter()
        while not ex.finished:
            ex.step()
        wall = time.perf_counter() - t0
        return wall, ex.n_steps, clock.inside


def bare_loop(system, args, n_steps, *, timed=False):
    """The same fmpy calls with as little Python as possible around them.

    Returns (wall [s], time inside the FMI calls [s] if ``timed``)."""
    clock = _Clock()
    with _fresh(system, args) as ex:
        ex.initialize()
        if timed:
            _instrument(ex, clock)
        alg = ex.algorithm
        plan = []
        for port in alg._order:
            comp = port.slave._fmu.component
            copies = [(blk.values, i, src, j) for blk, links in port.links
                      for i, src, j in links]
            sets = [(blk._set, blk._args) for blk in port.inputs]
            gets = [(blk._get, blk._args) for blk in port.observed]
            plan.append((copies, sets, port.slave._do_step, comp, gets,
                         port.slave.fmi_version == "3.0", port.slave))
        h = ex.step_size_ns * 1e-9
        t_ns = ex.time_ns
        step_ns = ex.step_size_ns
        pc = time.perf_counter
        t0 = pc()
        for _ in range(n_steps):
            t = t_ns * 1e-9
            for copies, sets, do_step, comp, gets, fmi3, slave in plan:
                for dst, i, src, j in copies:
                    dst[i] = src[j]
                for fn, fargs in sets:
                    fn(*fargs)
                if fmi3:
                    do_step(comp, t, h, True, *slave._step_refs)
                else:
                    do_step(comp, t, h, 1)
                for fn, fargs in gets:
                    fn(*fargs)
            t_ns += step_ns
        return pc() - t0, clock.inside


def logged_run(system, args):
    with tempfile.TemporaryDirectory() as tmp:
        obs = walk_assist_logger(Path(tmp) / "bench.mcap")
        r = run_system(system, step_size=args.step, stop_time=args.stop_time,
                       observers=[obs])
        size = (Path(tmp) / "bench.mcap").stat().st_size
    return r, size


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper-flat-16")
    p.add_argument("--system")
    p.add_argument("--fmu-dir")
    p.add_argument("--step", type=float, default=0.01)
    p.add_argument("--stop-time", type=float)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    system = _system(args)
    name = args.system or args.scenario
    print(f"bench/cosim.py: {name}, step {args.step} s, best of {args.repeat} "
          f"(2 shared cores: timings are noisy)")

    best_log = None
    for _ in range(args.repeat):
        r, size = logged_run(system, args)
        if best_log is None or r.wall_time < best_log[0].wall_time:
            best_log = (r, size)
    r, size = best_log
    print(f"  with MCAP logging : {r.n_steps} steps to t = {r.end_time:.2f} s "
          f"({r.stop_reason}), wall {r.wall_time:.3f} s, real-time factor "
          f"{r.real_time_factor:.1f} (goal >= 20), recording {size / 1e6:.2f} MB")
    walls = [run_system(system, step_size=args.step, stop_time=args.stop_time)
             for _ in range(args.repeat)]
    nolog = min(walls, key=lambda x: x.wall_time)
    print(f"  without logging   : wall {nolog.wall_time:.3f} s, real-time factor "
          f"{nolog.real_time_factor:.1f}")

    n = nolog.n_steps
    master = min(master_loop(system, args)[0] for _ in range(args.repeat))
    bare = min(bare_loop(system, args, n)[0] for _ in range(args.repeat))
    # time outside the FMI calls, measured inside one instrumented run each
    m_runs = [master_loop(system, args, timed=True) for _ in range(args.repeat)]
    b_runs = [bare_loop(system, args, n, timed=True) for _ in range(args.repeat)]
    m_out = min(w - inside for w, _, inside in m_runs) / n
    b_out = min(w - inside for w, inside in b_runs) / n
    m_in = min(inside for _, _, inside in m_runs) / n
    print(f"  master loop       : {master / n * 1e6:8.1f} us/step")
    print(f"  bare fmpy loop    : {bare / n * 1e6:8.1f} us/step "
          f"(master / bare = {master / bare:.3f}, goal <= 1.05)")
    print(f"  inside FMU calls  : {m_in * 1e6:8.1f} us/step")
    print(f"  outside FMU calls : master {m_out * 1e6:.1f} us/step, bare loop "
          f"{b_out * 1e6:.1f} us/step (ratio {m_out / b_out:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
