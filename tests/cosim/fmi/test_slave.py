"""cosim/fmi/slave.py and its bindings cosim/fmi/fmi2.py, cosim/fmi/fmi3.py: FMI 2.0 and 3.0 slaves
through fmpy, behind one interface."""

from __future__ import annotations

import pytest
from numpy.testing import assert_allclose

from cfmu import build_fmu
from cosim_fixtures import coupled_linear_system, linear_model, fmu_dir, linear_fmus  # noqa: F401 (fixtures)
from walkassist.cosim import run_system
from walkassist.cosim.fmi.description import describe_fmu
from walkassist.cosim.fmi.fmi2 import FMI2Slave
from walkassist.cosim.fmi.fmi3 import FMI3Slave
from walkassist.cosim.fmi.importer import load_slave
from walkassist.cosim.fmi.slave import Slave, ValueBlock
from walkassist.errors import FMICallError


@pytest.fixture(scope="module")
def fmi3_linear(fmu_dir):
    return build_fmu(linear_model("lin3", fmi_version=3), fmu_dir)


def test_fmi3_description_folds_types(fmi3_linear):
    d = describe_fmu(fmi3_linear)
    assert d.fmi_version == "3.0"
    y = d.variable("y")
    assert (y.type, y.fmi_type, y.causality, y.dependencies) == ("Real", "Float64", "output", ())
    assert d.variable("time").causality == "independent"


@pytest.mark.parametrize("version", [2, 3])
def test_slave_lifecycle_values_and_state(version, fmu_dir, tmp_path, linear_fmus, fmi3_linear):
    path = linear_fmus[0] if version == 2 else fmi3_linear
    with load_slave("A", path, unpack_dir=str(tmp_path / "A")) as s:
        assert isinstance(s, Slave) and type(s) is (FMI2Slave if version == 2 else FMI3Slave)
        s.set_values({"a": -2.0, "x0": 1.0, "u": 0.5})
        s.enter_initialization(0.0, 1.0)
        s.exit_initialization()
        blk = s.block(["y", "u"], s.description.variable("y").fmi_type)
        assert isinstance(blk, ValueBlock)
        assert list(blk.read()) == [1.0, 0.5]
        state = s.get_state()
        s.do_step(0.0, 0.1)
        after = s.get_values(["y"])["y"]
        s.set_state(state)
        assert s.get_values(["y"])["y"] == 1.0
        s.do_step(0.0, 0.1)
        assert s.get_values(["y"])["y"] == after
        s.free_state(state)
        s.terminate()
        s.close()
        s.close()  # twice is safe


def test_unknown_value_reference_is_a_typed_error(tmp_path, linear_fmus):
    with load_slave("A", linear_fmus[0], unpack_dir=str(tmp_path / "A")) as s:
        s.enter_initialization(0.0)
        blk = s.block(["y"], "Real")
        blk._args[1][0] = 999  # a reference the FMU does not know
        with pytest.raises(FMICallError) as info:
            blk.read()
        assert info.value.function == "fmi2GetReal" and info.value.status == "fmi2Error"
        assert info.value.component == "A"


def test_fmi3_fmu_swapped_in_runs_like_the_fmi2_one(linear_fmus, fmi3_linear):
    system = coupled_linear_system(*linear_fmus)
    ref = run_system(system, record=True)
    swapped = run_system(system, replacements={"B": fmi3_linear}, record=True)
    assert_allclose(swapped.recording.signal("A.y"), ref.recording.signal("A.y"), rtol=1e-14)
    assert_allclose(swapped.recording.signal("B.y"), ref.recording.signal("B.y"), rtol=1e-14)


def test_fmi2_log_messages_reach_their_own_instance(fmu_dir, tmp_path):
    """Two FMI 2.0 instances of one name (two runs in one process, e.g. in the threads of
    one Dask worker) each get their own messages, formatted printf-style."""
    from cfmu import CModel, CVar

    talker = build_fmu(CModel("talker", (
        CVar("k", causality="parameter", start=0.0),
        CVar("y", causality="output", start=0.0)),
        step='c->cb.logger(c->cb.componentEnvironment, c->name, fmi2Warning, "warning",'
             ' "k is %g", V(k)); V(y) = V(k);',
        dependencies={"y": []}), fmu_dir)
    first = load_slave("X", talker, unpack_dir=str(tmp_path / "first"))
    second = load_slave("X", talker, unpack_dir=str(tmp_path / "second"))
    with first, second:
        for slave, k in ((first, 1.0), (second, 2.0)):
            slave.set_values({"k": k})
            slave.enter_initialization(0.0)
            slave.exit_initialization()
        first.do_step(0.0, 0.1)
        second.do_step(0.0, 0.1)
        first.do_step(0.1, 0.1)
        assert [text for _, text in first.messages] == ["k is 1", "k is 1"]
        assert [text for _, text in second.messages] == ["k is 2"]


def test_only_the_bindings_call_fmi():
    """FMI is called in cosim/fmi/slave.py, model_exchange.py (the calls the bindings name),
    fmi2.py and fmi3.py and nowhere else."""
    import re
    from pathlib import Path

    import walkassist
    root = Path(walkassist.__file__).resolve().parent.parent
    calling = set()
    for path in root.rglob("*.py"):
        rel = path.relative_to(root).as_posix()
        if rel.startswith((".venv/", "tests/", "bench/", "build/")):
            continue
        text = path.read_text()
        if re.search(r"from fmpy\.fmi[123] import|FMU[23]Slave|_functions\[", text):
            calling.add(rel)
    assert calling == {"cosim/fmi/slave.py", "cosim/fmi/model_exchange.py", "cosim/fmi/fmi2.py",
                       "cosim/fmi/fmi3.py"}


def test_the_bindings_implement_the_whole_interface():
    for binding in (FMI2Slave, FMI3Slave):
        assert not binding.__abstractmethods__
    with pytest.raises(TypeError):
        Slave("x", None)  # the interface alone cannot be instantiated
