"""The CPU wake-up latency request (cosim/isolation/cpu_latency.py): held while isolated components
run, where the machine allows it, and dropped with the last of them."""

import os
import struct

import pytest

from walkassist.cosim.isolation import cpu_latency
from walkassist.cosim.isolation.master import load_isolated_slave

from cfmu import CModel, CVar, build_fmu


def _device_writable() -> bool:
    try:
        os.close(os.open(cpu_latency.DEVICE, os.O_WRONLY))
    except OSError:
        return False
    return True


def _current_target_us() -> int:
    fd = os.open(cpu_latency.DEVICE, os.O_RDONLY)
    try:
        return struct.unpack("=i", os.read(fd, 4))[0]
    finally:
        os.close(fd)


@pytest.fixture
def device_file(tmp_path, monkeypatch):
    """A regular file in place of the device: what is written to it can be read back."""
    path = tmp_path / "cpu_dma_latency"
    path.write_bytes(b"")
    monkeypatch.setattr(cpu_latency, "DEVICE", str(path))
    monkeypatch.delenv(cpu_latency.OPT_OUT, raising=False)
    return path


def test_the_first_hold_writes_zero_and_the_last_release_ends_the_request(device_file):
    assert not cpu_latency.held()
    assert cpu_latency.hold() and cpu_latency.hold()
    assert cpu_latency.held()
    assert device_file.read_bytes() == struct.pack("=i", 0)  # written once, by the first
    cpu_latency.release()
    assert cpu_latency.held()
    cpu_latency.release()
    assert not cpu_latency.held()
    cpu_latency.release()  # one too many: harmless
    assert cpu_latency.hold()  # and a new request can be made
    cpu_latency.release()
    assert not cpu_latency.held()


@pytest.mark.parametrize("value", ["off", "0", "OFF "])
def test_the_environment_turns_the_request_off(device_file, monkeypatch, value):
    monkeypatch.setenv(cpu_latency.OPT_OUT, value)
    assert cpu_latency.hold() is False
    assert not cpu_latency.held() and device_file.read_bytes() == b""
    cpu_latency.release()


def test_without_the_device_nothing_is_requested(tmp_path, monkeypatch):
    monkeypatch.setattr(cpu_latency, "DEVICE", str(tmp_path / "missing"))
    monkeypatch.delenv(cpu_latency.OPT_OUT, raising=False)
    assert cpu_latency.hold() is False
    assert not cpu_latency.held()
    cpu_latency.release()


def test_an_isolated_component_holds_the_request_while_it_runs(tmp_path, monkeypatch):
    """On the real device: held (0 us) from the worker's start to its close where the
    process may open it (root), never requested where it may not."""
    monkeypatch.delenv(cpu_latency.OPT_OUT, raising=False)
    fmu = build_fmu(CModel("gain", (CVar("u", causality="input", start=0.0),
                                    CVar("y", causality="output", start=0.0)),
                           step="V(y) = 2.0 * V(u);", dependencies={"y": []}), tmp_path)
    allowed = _device_writable()
    with load_isolated_slave("gain", fmu, unpack_dir=str(tmp_path / "u")) as slave:
        slave.sync()
        assert slave.low_latency is allowed
        assert cpu_latency.held() is allowed
        if allowed:
            assert _current_target_us() == 0
    assert not cpu_latency.held()
