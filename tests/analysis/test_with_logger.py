"""The loader and the metrics on files written by the project's own MCAP logger.

A small execution view replays the synthetic runs of ``conftest`` through the real
:func:`~walkassist.app.visualisation.walk_assist_logger`, exactly as the master drives it.
"""

import math

import pytest
from numpy.testing import assert_allclose

from walkassist.analysis.metrics import compute_metrics
from walkassist.recording.reader import load_run
from walkassist.app.visualisation import walk_assist_logger
from walkassist.cosim.observer import ComponentInfo, VariableInfo

from recordings import PARAMETERS, UNITS, active_segment_run, straight_run

INPUTS = {"walker": ("F", "K_r", "K_l"), "human": (), "controller": ("x", "y")}


class ReplayView:
    """An ExecutionView that shows one row of each component per step."""

    def __init__(self, rows, tmp_path):
        self.rows = rows
        self.components = {}
        self.parameters = {}
        for name, series in rows.items():
            first = series[0]
            variables = []
            for key, value in first.items():
                if key == "t" or isinstance(value, str):
                    continue
                if key in PARAMETERS.get(name, ()):
                    causality = "parameter"
                    self.parameters[f"{name}.{key}"] = value
                else:
                    causality = "input" if key in INPUTS[name] else "output"
                typ = ("Boolean" if isinstance(value, bool) else
                       "Integer" if isinstance(value, int) else "Real")
                variables.append(VariableInfo(key, typ, causality, unit=UNITS.get(key),
                                              start=value))
            fmu = tmp_path / f"{name}.fmu"
            fmu.write_bytes(name.encode())
            self.components[name] = ComponentInfo(name, str(fmu), name, "2.0",
                                                  variables=tuple(variables))
        self.system_path = str(tmp_path)
        self.scenario = "replay"
        self.step_size_ns = 100_000_000
        self.start_time_ns = 0
        self.stop_time_ns = None
        self.k = 0

    def values(self, component):
        row = self.rows[component][self.k]
        return [row[v.name] for v in self.components[component].variables]


def _record(rows, path, tmp_path):
    view = ReplayView(rows, tmp_path)
    with walk_assist_logger(path) as obs:
        obs.simulation_initialized(view, 0)
        for k in range(1, len(rows["walker"])):
            view.k = k
            obs.step_complete(view, view.step_size_ns, k * view.step_size_ns)
        obs.simulation_ended(view, view.k * view.step_size_ns, None)
    return path


def test_logger_files_give_the_exact_metrics(tmp_path):
    path = _record(active_segment_run(), tmp_path / "active.mcap", tmp_path)
    run = load_run(path)
    assert run.scenario == "replay"
    assert "walker.m" not in run and run.first("walker.m") == 25.0
    assert_allclose(run.step_size, 0.1, atol=1e-15)
    assert "/tf" in run.ignored_topics
    m = compute_metrics(run)
    exact = {"final_position_error": 0.5, "final_heading_error": -0.1, "time_to_goal": 5.0,
             "time_in_active": 1.0, "distance_in_active": 1.2, "energy_injected": 80.0,
             "energy_dissipated": 40.0, "tau_peak_ratio": 0.8, "F_mean": 11.0,
             "replan_latency_p95": 0.105}
    for key, value in exact.items():
        assert_allclose(m[key], value, atol=1e-9, err_msg=key)


def test_logger_file_cut_short_still_loads(tmp_path):
    rows = straight_run(t_end=30.0)  # 30 s: one chunk per simulated second
    path = _record(rows, tmp_path / "long.mcap", tmp_path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    run = load_run(cut)
    assert run.truncated
    t = run.time("walker")
    assert 5.0 < t[-1] < 30.0
    m = compute_metrics(run)
    assert m["reached_goal"] is False and m["truncated"] is True
    assert_allclose(m["path_length"], t[-1] - t[0], atol=1e-9)


def test_recovered_file_gives_the_metrics_of_the_part_kept(tmp_path):
    from walkassist.recording.recover import recover

    path = _record(straight_run(t_end=30.0), tmp_path / "long.mcap", tmp_path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    fixed = tmp_path / "fixed.mcap"
    recover(cut, fixed)
    run, raw = load_run(fixed), load_run(cut)
    assert not run.truncated  # rewritten complete, with indexes
    assert_allclose(run.time("walker"), raw.time("walker"))
    m, m_raw = compute_metrics(run), compute_metrics(raw)
    for key in ("path_length", "energy_dissipated", "time_in_passive", "F_mean"):
        assert_allclose(m[key], m_raw[key], atol=1e-12, err_msg=key)
    assert_allclose(m["path_length"], run.time("walker")[-1], atol=1e-9)  # 1 m/s
