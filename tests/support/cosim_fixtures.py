"""Fixtures and helpers of the master's tests: small FMUs compiled from C (``cfmu.py``).

Not a ``conftest.py``: every test folder's conftest is imported as the module
``conftest``, so helpers imported from one would shadow another folder's. Test modules
import the fixtures they use from here."""

from __future__ import annotations

from pathlib import Path

import pytest

from cfmu import CModel, CVar, build_fmu  # noqa: E402

from walkassist.cosim.ssp.system import (Component, Connection, ParameterValue,  # noqa: E402
                                         System, VariableId)



def linear_model(name: str, *, fmi_version: int = 2, dependencies=(("y", ()),), **kw) -> CModel:
    """x' = a x + b u, y = x, integrated exactly over a step with u held constant."""
    return CModel(name, (
        CVar("a", causality="parameter", start=-1.0),
        CVar("b", causality="parameter", start=1.0),
        CVar("x0", causality="parameter", start=0.0),
        CVar("u", causality="input", start=0.0),
        CVar("y", causality="output"),
    ), init="V(y) = V(x0);",
        step="double e = exp(V(a) * h); V(y) = e * V(y) + (e - 1.0) / V(a) * V(b) * V(u);",
        dependencies=None if dependencies is None else dict(dependencies),
        fmi_version=fmi_version, **kw)


def human_model(name: str, *, fmi_version: int = 2, inputs=("v",)) -> CModel:
    """A user pushing F = f_m (1 + ripple sin(2 pi frequency t)), easing off above
    1.2 m/s when it sees the speed ``v``: the C model of docs/human-model-interface.md."""
    vs = [CVar("f_m", causality="parameter", start=10.0, unit="N"),
          CVar("ripple", causality="parameter", start=0.2),
          CVar("frequency", causality="parameter", start=0.25, unit="Hz")]
    vs += [CVar(i, causality="input", start=0.0) for i in inputs]
    vs += [CVar("F", causality="output", start=0.0, unit="N")]
    ease = "if (V(v) > 1.2) f *= 0.5;" if "v" in inputs else ""
    step = ("double tt = t + h; double f = V(f_m) * (1.0 + V(ripple) * "
            f"sin(2.0 * M_PI * V(frequency) * tt)); {ease} V(F) = f;")
    init = "V(F) = V(f_m);"
    return CModel(name, tuple(vs), step=step, init=init, fmi_version=fmi_version,
                  dependencies={"F": []})


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cfmus")


@pytest.fixture(scope="session")
def linear_fmus(fmu_dir):
    return build_fmu(linear_model("lin_a"), fmu_dir), build_fmu(linear_model("lin_b"), fmu_dir)


def coupled_linear_system(fa: Path, fb: Path, *, stop_time=1.0, step_size=0.01,
                          algorithm="gauss-seidel", path="coupled") -> System:
    """A: x' = -x + 2 u, B: x' = -3 x + u, u_A = y_B, u_B = y_A; x_A(0) = 1, x_B(0) = 0."""
    v = VariableId
    return System(
        "coupled", path, (Component("A", str(fa)), Component("B", str(fb))),
        (Connection(v("A", "y"), v("B", "u")), Connection(v("B", "y"), v("A", "u"))),
        (ParameterValue(v("A", "a"), "Real", -1.0), ParameterValue(v("A", "b"), "Real", 2.0),
         ParameterValue(v("A", "x0"), "Real", 1.0),
         ParameterValue(v("B", "a"), "Real", -3.0), ParameterValue(v("B", "b"), "Real", 1.0)),
        stop_time=stop_time, step_size=step_size, algorithm=algorithm)
