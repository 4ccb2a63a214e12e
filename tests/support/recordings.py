"""Synthetic recordings in the documented MCAP layout (docs/architecture.md).

``write_recording`` writes what the project's MCAP logger writes: one JSON channel per
component with a JSON Schema carrying ``x-unit`` and ``x-causality``, one message per
step with every variable plus ``t``, ``log_time`` in nanoseconds, a Foxglove channel
that the loader must ignore, and the metadata records.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

UNITS = {
    "x": "m", "y": "m", "z": "m", "theta": "rad", "v": "m/s", "omega": "rad/s",
    "alpha": "rad", "F": "N", "F_g": "N", "K_r": "N m s/rad", "K_l": "N m s/rad",
    "tau_r": "N m", "tau_l": "N m", "P_brake": "W", "E_dissipated": "J",
    "E_injected": "J", "tau_max": "N m", "goal_x": "m", "goal_y": "m",
    "goal_theta": "rad", "goal_v": "m/s", "solve_time": "s", "m": "kg", "r": "m",
    "b": "m",
}

WALKER = dict(m=25.0, I11=2.0, I22=1.5, I33=3.0, I13=0.2, r=0.075, b=0.4, g=9.81,
              tau_max=5.0)


def _schema(component: str, row: dict) -> bytes:
    props = {}
    for name, value in row.items():
        kind = ("boolean" if isinstance(value, bool) else
                "integer" if isinstance(value, int) else
                "string" if isinstance(value, str) else "number")
        props[name] = {"type": kind, "description": f"{component}.{name}",
                       "x-unit": UNITS.get(name, "1"),
                       "x-causality": "independent" if name == "t" else "output"}
    return json.dumps({"type": "object", "title": f"walkassist.{component}",
                       "properties": props}).encode()


def write_recording(path, components: dict, *, metadata=None, chunk_size=4096,
                    finish=True, foxglove=True, in_time_order=True):
    """Write ``components`` (name -> list of row dicts with ``t``) as a walkassist MCAP
    (the messages in time order, else component by component in the rows' order)."""
    from mcap.writer import Writer

    f = open(path, "wb")
    writer = Writer(f, chunk_size=chunk_size)
    writer.start(profile="", library="walkassist-test")
    ids = {}
    for name, rows in components.items():
        sid = writer.register_schema(name=f"walkassist.{name}", encoding="jsonschema",
                                     data=_schema(name, rows[0]))
        ids[name] = writer.register_channel(topic=f"/{name}", message_encoding="json",
                                            schema_id=sid)
    if foxglove:
        sid = writer.register_schema(name="foxglove.Log", encoding="jsonschema", data=b"{}")
        log = writer.register_channel(topic="/log", message_encoding="json", schema_id=sid)
        writer.add_message(log, log_time=0, publish_time=0, data=b'{"message": "hi"}')
    events = [(row["t"], name, row) for name, rows in components.items() for row in rows]
    if in_time_order:
        events.sort(key=lambda event: event[:2])
    for t, name, row in events:
        ns = int(round(t * 1e9))
        writer.add_message(ids[name], log_time=ns, publish_time=ns,
                           data=json.dumps(row).encode())
    for name, record in (metadata or {}).items():
        writer.add_metadata(name, record)
    if finish:
        writer.finish()
    f.close()
    return path


def rewrite_recording(src, dst, edit):
    """Copy the MCAP ``src`` to ``dst`` (channels, metadata, messages in file order),
    each message's data replaced by ``edit(topic, log_time, data)``: bytes, or None to
    leave the message out (a recording of an earlier version, a component whose
    messages stopped)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader, writer = make_reader(fin), Writer(fout)
        writer.start(profile="", library="walkassist-test")
        channels = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                schema_id = writer.register_schema(schema.name, schema.encoding,
                                                   schema.data) if schema else 0
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_id, channel.metadata)
            data = edit(channel.topic, message.log_time, message.data)
            if data is not None:
                writer.add_message(channels[channel.id], message.log_time, data,
                                   message.publish_time)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        writer.finish()
    return dst


def logged_inputs(walker: list) -> list:
    """Shift the walker's inputs to the logger's convention: a step message holds the
    inputs the component was stepped with to reach its time, so the inputs of the
    interval [t_k, t_k+1) appear at t_k+1; the first message holds the start values 0."""
    held = [{n: row[n] for n in ("F", "K_r", "K_l")} for row in walker]
    for k, row in enumerate(walker):
        row.update(held[k - 1] if k else {"F": 0.0, "K_r": 0.0, "K_l": 0.0})
    return walker


def straight_run(*, t_end=6.0, dt=0.1, v=1.0, F=10.0, done_at_end=True):
    """A walk straight along +y at constant speed v, passive all the way.

    The gains hold the speed: K_r + K_l = F r^2 / v (equal halves), so the braking
    power is -F v and the dissipated energy grows as F v t.
    """
    p = WALKER
    n = int(round(t_end / dt)) + 1
    K = 0.5 * F * p["r"] ** 2 / v
    w = v / p["r"]
    walker, human, controller = [], [], []
    for k in range(n):
        t = k * dt
        tau = -K * w
        walker.append(dict(t=t, x=0.0, y=v * t, z=0.0, theta=math.pi / 2, v=v, omega=0.0,
                           alpha=0.0, F=F, K_r=K, K_l=K, wheel_speed_r=w, wheel_speed_l=w,
                           tau_r=tau, tau_l=tau, F_g=0.0, P_brake=2 * tau * w,
                           E_dissipated=-2 * tau * w * t, E_injected=0.0,
                           slope_type=0, slope_h=0.0, slope_k=2.0, slope_y0=3.0,
                           slope_table="", x_start=0.0, y_start=0.0,
                           theta_start=math.pi / 2, v_start=v, omega_start=0.0, **p))
        human.append(dict(t=t, F=F, f_m=F, ripple=0.0, frequency=0.25))
        done = done_at_end and k == n - 1
        controller.append(dict(t=t, K_r=K, K_l=K, mode=4 if done else 0, done=done,
                               goal_x=0.0, goal_y=v * t_end, goal_theta=math.pi / 2,
                               goal_v=v, goal_z=0.0, goal_alpha=0.0, period=0.5,
                               replan_count=k // 5 + 1, fallback_count=0,
                               solve_time=0.01, feasibility_margin=0.1, plan_tf=t_end - t,
                               plan_cost=0.0, solve_iterations=3))
    return {"walker": logged_inputs(walker), "human": human, "controller": controller}


def active_segment_run():
    """A walk along +y with a known active segment.

    Values per interval [t_k, t_k+1) are written at t_k, except the walker's inputs,
    which follow the logger's convention (:func:`logged_inputs`).
    dt = 0.1 s, 51 samples (t = 0 .. 5 s). Controller mode: 0 on [0, 2), 2 on [2, 3)
    (speed 1.2 m/s, driving torque 4 N m on the right wheel, 1 N m on the left), 0 on
    [3, 5), 4 (done) at t = 5. Speed 1 m/s elsewhere, goal_v = 1 m/s. Positions are the
    left-rectangle integral of v, so y(5) = 5.2 m. Goal (0.3, 5.6, pi/2 + 0.1): the
    final position is 0.5 m from it (3-4-5), the heading 0.1 rad short. Re-plans
    every 5 steps with solve times 0.01 * (j + 1) s, j = 0..10; re-plans j = 4 and 5
    report a negative feasibility margin, j = 4 falls back.
    """
    dt, n = 0.1, 51
    p = WALKER
    walker, human, controller = [], [], []
    y = 0.0
    e_diss = e_inj = 0.0
    for k in range(n):
        t = round(k * dt, 10)
        active = 20 <= k < 30
        v = 1.2 if active else 1.0
        w = v / p["r"]
        if active:
            K_r, K_l = -4.0 / w, -1.0 / w
        else:
            K_r = K_l = 0.5 * 10.0 * p["r"] ** 2 / v
        tau_r, tau_l = -K_r * w, -K_l * w
        power = tau_r * w + tau_l * w
        walker.append(dict(t=t, x=0.0, y=y, z=0.0, theta=math.pi / 2, v=v, omega=0.0,
                           alpha=0.0, F=10.0 + (5.0 if active else 0.0), K_r=K_r, K_l=K_l,
                           wheel_speed_r=w, wheel_speed_l=w, tau_r=tau_r, tau_l=tau_l,
                           F_g=0.0, P_brake=power, E_dissipated=e_diss, E_injected=e_inj,
                           v_start=1.0, **p))
        human.append(dict(t=t, F=10.0 + (5.0 if active else 0.0)))
        j = k // 5
        controller.append(dict(t=t, K_r=K_r, K_l=K_l, mode=4 if k == n - 1 else (2 if active else 0),
                               done=k == n - 1, goal_x=0.3, goal_y=5.6,
                               goal_theta=math.pi / 2 + 0.1, goal_v=1.0,
                               replan_count=j + 1, fallback_count=1 if j >= 4 else 0,
                               solve_time=0.01 * (j + 1),
                               feasibility_margin=-0.5 if j in (4, 5) else 0.2))
        # state update over [t_k, t_k+1) with the values at t_k
        y += v * dt
        e_diss += max(-power, 0.0) * dt
        e_inj += max(power, 0.0) * dt
    return {"walker": logged_inputs(walker), "human": human, "controller": controller}


#: The speed-keeping user's parameters (walkassist.models.human.speed) in
#: :func:`speed_user_run`.
SPEED_USER = dict(v_ref=1.0, K_p=60.0, K_i=30.0, T_m=0.2, F_max=40.0, F_start=10.0)


def speed_user_run(*, dt=0.1, order=("walker", "human", "controller")):
    """The straight walk (F = 10 N, v = 1 m/s, the gains holding the speed) pushed by
    the speed-keeping user at its steady state (v = v_ref, q = F / K_i), as a
    Gauss-Seidel run stepped in ``order``; returns (components, metadata)."""
    rows = straight_run(dt=dt)
    rows["human"] = [dict(t=r["t"], F=10.0, q=10.0 / SPEED_USER["K_i"], v=1.0, **SPEED_USER)
                     for r in rows["human"]]
    declared = {"human": json.dumps({"fmu_path": "human_speed.fmu", "variables": [
        {"name": "v", "causality": "input", "start": 0.0}]})}
    provenance = {"algorithm": "gauss-seidel", "coupling_order": json.dumps(list(order)),
                  "step_size_ns": str(int(round(dt * 1e9)))}
    return rows, {"walkassist.components": declared, "walkassist.provenance": provenance}

@pytest.fixture
def straight_mcap(tmp_path):
    return write_recording(tmp_path / "straight.mcap", straight_run(),
                           metadata={"walkassist.provenance": {"scenario": "synthetic-straight"}})


PARAMETERS = {"walker": tuple(WALKER) + ("v_start",),
              "controller": ("goal_x", "goal_y", "goal_theta", "goal_v")}


def as_written(components: dict) -> tuple[dict, dict]:
    """Move the parameters out of the step messages into the metadata records, as the
    project's MCAP logger does: applied values in ``walkassist.parameters``, the FMU's
    declared start values in ``walkassist.components`` (here: tau_max, not applied)."""
    applied, declared = {}, {}
    for name, names in PARAMETERS.items():
        first = components[name][0]
        variables = []
        for key in names:
            if key not in first:
                continue
            if key == "tau_max":
                variables.append({"name": key, "causality": "parameter", "start": first[key]})
            else:
                applied[f"{name}.{key}"] = json.dumps(first[key])
        variables.append({"name": "F" if name == "walker" else "x", "causality": "input",
                          "start": 0.0})
        declared[name] = json.dumps({"fmu_path": f"{name}.fmu", "variables": variables})
        for row in components[name]:
            for key in names:
                row.pop(key, None)
    return components, {"walkassist.parameters": applied, "walkassist.components": declared}


@pytest.fixture
def active_mcap(tmp_path):
    components, metadata = as_written(active_segment_run())
    metadata["walkassist.provenance"] = {"step_size_ns": "100000000", "scenario": "active"}
    return write_recording(tmp_path / "active.mcap", components, metadata=metadata)
