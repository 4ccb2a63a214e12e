"""Checks shared by the MCAP tests: a recording against the shipped Foxglove layout,
against its channels' schemas, and against Foxglove's published schemas."""

from __future__ import annotations

import hashlib
import json
from collections import Counter, defaultdict
from pathlib import Path

import jsonschema
from mcap.reader import make_reader

import mcap_npm

LAYOUT = mcap_npm.ROOT / "docs" / "foxglove" / "walkassist-layout.json"


def read_recording(path: Path):
    """``(summary, metadata, messages)`` of ``path`` through the ``mcap`` package's
    indexed reader: metadata records by name, and the messages in file order as
    ``(topic, log_time, publish_time, data, schema)``."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        msgs = [(c.topic, m.log_time, m.publish_time, m.data, s)
                for s, c, m in reader.iter_messages(log_time_order=False)]
    return summary, meta, msgs


def validate_recording(path: Path) -> Counter:
    """Validate every message of ``path``: component channels against their own schema,
    Foxglove topics against Foxglove's published schema (``mcap_npm.install()`` first).
    Returns the message count per topic."""
    validators = {}
    counts = Counter()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.id not in validators:
                if schema.name.startswith("foxglove."):
                    published = mcap_npm.foxglove_schema(schema.name.split(".", 1)[1])
                    assert json.loads(schema.data) == published
                    validators[schema.id] = jsonschema.Draft7Validator(published)
                else:
                    assert schema.name == f"walkassist{channel.topic.replace('/', '.')}"
                    validators[schema.id] = jsonschema.Draft202012Validator(
                        json.loads(schema.data))
            validators[schema.id].validate(json.loads(message.data))
            counts[channel.topic] += 1
    return counts


def _layout_paths(layout):
    """(panel id, topic path) for every message path and topic the layout uses."""
    out = []
    for pid, cfg in layout["configById"].items():
        for p in cfg.get("paths", []):
            out.append((pid, p["value"]))
        for topic in cfg.get("topics", {}):
            out.append((pid, topic))
        if cfg.get("topicToRender"):
            out.append((pid, cfg["topicToRender"]))
    return out


def _panel_ids(node):
    if isinstance(node, str):
        return {node}
    return _panel_ids(node["first"]) | _panel_ids(node["second"])


def check_layout_resolves(path: Path):
    """Assert every path of the shipped layout resolves in the recording at ``path``."""
    layout = json.loads(LAYOUT.read_text())
    assert _panel_ids(layout["layout"]) == set(layout["configById"])
    first = {}
    frames = set()
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            data = json.loads(message.data)
            first.setdefault(channel.topic, data)
            if channel.topic == "/tf":
                frames.add(data["child_frame_id"])
    topics = sorted(first, key=len, reverse=True)
    checked = 0
    for pid, value in _layout_paths(layout):
        topic = next((t for t in topics if value == t or value.startswith(t + ".")), None)
        assert topic is not None, f"{pid}: no topic for {value}"
        node = first[topic]
        for field in value[len(topic):].split(".")[1:]:
            assert isinstance(node, dict) and field in node, f"{pid}: {value} does not resolve"
            node = node[field]
        if value != topic:
            assert isinstance(node, (int, float)), f"{pid}: {value} is not a number"
        checked += 1
    for cfg in layout["configById"].values():
        if "followTf" in cfg:
            assert cfg["followTf"] in frames
    kinds = {pid.split("!")[0] for pid in layout["configById"]}
    assert {"3D", "Plot", "StateTransitions"} <= kinds
    return checked


def python_view(path):
    """Per topic: count, first and last log time, SHA-256 of the data in file order."""
    out = defaultdict(lambda: {"count": 0, "first": None, "last": None,
                               "sha256": hashlib.sha256()})
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            t = out[channel.topic]
            t["count"] += 1
            if t["first"] is None:
                t["first"] = str(message.log_time)
            t["last"] = str(message.log_time)
            t["sha256"].update(message.data)
    return {k: {**v, "sha256": v["sha256"].hexdigest()} for k, v in out.items()}
