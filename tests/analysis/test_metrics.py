"""Metrics on synthetic runs whose answers are known by construction."""

import math

import pytest
from numpy.testing import assert_allclose

from walkassist.analysis.metrics import compute_metrics
from walkassist.recording.reader import load_run

from recordings import straight_run, write_recording


def test_straight_run_at_constant_speed(straight_mcap):
    m = compute_metrics(load_run(straight_mcap))
    exact = {
        "duration": 6.0, "n_steps": 60, "final_position_error": 0.0,
        "final_heading_error": 0.0, "time_to_goal": 6.0, "time_in_passive": 6.0,
        "distance_in_passive": 6.0, "time_in_active": 0.0, "distance_in_active": 0.0,
        "path_length": 6.0, "passive_time_fraction": 1.0,
        # braking power F v = 10 W for 6 s
        "energy_dissipated": 60.0, "energy_injected": 0.0,
        "speed_error_rms": 0.0, "speed_error_max": 0.0,
        "F_mean": 10.0, "F_std": 0.0, "F_min": 10.0, "F_max": 10.0,
        # |tau| = K w = F r / 2 = 0.375 N m against 5 N m
        "tau_peak_r": 0.375, "tau_peak_l": 0.375, "tau_peak_ratio": 0.075,
        "time_at_torque_limit": 0.0, "replan_latency_median": 0.01,
        "n_infeasible_replans": 0, "n_fallback_replans": 0,
    }
    for key, value in exact.items():
        assert_allclose(m[key], value, atol=1e-9, err_msg=key)
    assert m["reached_goal"] is True
    assert m["n_replans"] == 13  # at t = 0, 0.5, ..., 6.0


def test_run_with_a_known_active_segment(active_mcap):
    m = compute_metrics(load_run(active_mcap))
    exact = {
        "final_position_error": 0.5, "final_heading_error": -0.1, "time_to_goal": 5.0,
        "time_in_passive": 4.0, "time_in_active": 1.0, "time_in_fallback": 0.0,
        "distance_in_passive": 4.0, "distance_in_active": 1.2, "path_length": 5.2,
        "passive_time_fraction": 0.8,
        # active: (4 + 1) N m * 16 rad/s = 80 W for 1 s; passive: 10 W for 4 s
        "energy_injected": 80.0, "energy_dissipated": 40.0,
        "tau_peak_r": 4.0, "tau_peak_l": 1.0, "tau_peak_ratio": 0.8,
        "speed_error_rms": 0.2 / math.sqrt(5.0), "speed_error_max": 0.2,
        "F_mean": 11.0, "F_std": 2.0, "F_min": 10.0, "F_max": 15.0,
        "F_rms": math.sqrt(125.0),
        "replan_latency_median": 0.06, "replan_latency_p95": 0.105,
        "replan_latency_max": 0.11,
    }
    for key, value in exact.items():
        assert_allclose(m[key], value, atol=1e-9, err_msg=key)
    assert m["n_replans"] == 11
    assert m["n_infeasible_replans"] == 2
    assert m["n_fallback_replans"] == 1


def test_run_whose_controller_never_reports_done(tmp_path):
    # it ends on the goal (reached: the tolerance test), but no goal time is known
    path = write_recording(tmp_path / "r.mcap", straight_run(done_at_end=False))
    m = compute_metrics(load_run(path))
    assert m["reached_goal"] is True
    assert math.isnan(m["time_to_goal"])
    assert_allclose(m["time_in_passive"], 6.0, atol=1e-9)


@pytest.mark.parametrize("offset, reached", [(0.049, True), (0.051, False)])
def test_reached_goal_is_the_position_tolerance(tmp_path, offset, reached):
    run = straight_run(done_at_end=False)
    for row in run["controller"]:
        row["goal_y"] += offset
    m = compute_metrics(load_run(write_recording(tmp_path / "r.mcap", run)))
    assert_allclose(m["final_position_error"], offset, atol=1e-9)
    assert m["reached_goal"] is reached


def test_metrics_are_flat_scalars(active_mcap):
    m = compute_metrics(load_run(active_mcap))
    assert all(isinstance(v, (bool, int, float, str)) for v in m.values())
    assert len(m) > 40


def test_user_force_from_the_walker_input_without_a_human_channel(tmp_path):
    from recordings import active_segment_run

    rows = active_segment_run()
    del rows["human"]
    m = compute_metrics(load_run(write_recording(tmp_path / "r.mcap", rows)))
    assert_allclose([m["F_mean"], m["F_std"], m["F_max"]], [11.0, 2.0, 15.0], atol=1e-9)


def test_free_heading_counts_as_passive_and_saturated_torque_as_at_limit(tmp_path):
    # the straight walk (t = 0 .. 6 s, dt = 0.1 s, done at 6 s), with mode 1 (passive
    # free heading) on [1, 2), mode 2 (active) on [3, 4), and torques at the 5 N m limit:
    # right on [4.0, 4.5), left on [4.2, 4.7), both at the last sample (no interval),
    # and 4.99 N m on [5.0, 5.1) (below the limit)
    rows = straight_run()
    for k in range(10, 20):
        rows["controller"][k]["mode"] = 1
    for k in range(30, 40):
        rows["controller"][k]["mode"] = 2
    walker = rows["walker"]
    for k in range(40, 45):
        walker[k]["tau_r"] = -5.0
    for k in range(42, 47):
        walker[k]["tau_l"] = 5.0
    walker[60]["tau_r"] = walker[60]["tau_l"] = -5.0
    walker[50]["tau_r"] = -4.99
    m = compute_metrics(load_run(write_recording(tmp_path / "r.mcap", rows)))
    exact = {"time_in_passive": 4.0, "time_in_passive_free_heading": 1.0,
             "time_in_active": 1.0, "distance_in_passive_free_heading": 1.0,
             "passive_time_fraction": 5.0 / 6.0,
             "time_at_torque_limit": 0.7, "tau_peak_r": 5.0, "tau_peak_l": 5.0,
             "tau_peak_ratio": 1.0}
    for key, value in exact.items():
        assert_allclose(m[key], value, atol=1e-9, err_msg=key)


def test_statistics_stop_at_the_goal_reported_by_the_mode_alone(tmp_path):
    # the straight walk with the goal reached at 5 s (mode 4, no `done` variable), a
    # fallback (mode 3) on [2, 2.5), half the speed after the goal, and an energy
    # meter that starts at 100 J
    rows = straight_run(done_at_end=False)
    for k, row in enumerate(rows["controller"]):
        del row["done"]
        row["mode"] = 4 if k >= 50 else (3 if 20 <= k < 25 else 0)
    for k, row in enumerate(rows["walker"]):
        row["E_dissipated"] += 100.0
        if k > 50:
            row["v"] = 0.5
    m = compute_metrics(load_run(write_recording(tmp_path / "r.mcap", rows)))
    exact = {"time_to_goal": 5.0, "time_in_fallback": 0.5, "time_in_done": 1.0,
             "passive_time_fraction": 4.5 / 5.0, "speed_error_max": 0.0,
             "speed_error_rms": 0.0, "energy_dissipated": 60.0}
    for key, value in exact.items():
        assert_allclose(m[key], value, atol=1e-9, err_msg=key)
    assert m["reached_goal"] is True
