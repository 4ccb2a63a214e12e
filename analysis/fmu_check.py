"""Cross-check of the linearisation against the FMU itself (state save and restore).

The stability checks linearise the plain models of :mod:`walkassist.models`. This module
asks the recorded run's own FMU instead, where the FMU allows it
(``canGetAndSetFMUstate``): the FMU is replayed with the logged inputs up to an
operating point (which also checks that the log and the FMU agree), its state is saved,
and each input is perturbed by central differences over one communication step,
restoring the state before every trial. That gives the one-step sensitivity
``d y(t + H) / d u(t)`` of the FMU, which the plain model predicts as ``C Gamma(H) + D``
(zero-order hold). FMI 2.0 offers no way to set an FMU's state to a perturbed value, so
the state columns of the map cannot be taken from the FMU; the input columns can.

Every FMI call goes through the master's slave bindings (:mod:`walkassist.cosim.fmi.importer`).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from ..cosim.fmi.description import describe_fmu
from ..cosim.fmi.importer import load_slave
from ..errors import FMUError
from ..recording.reader import Run
from .stability import (_STATE, LinearComponent, _central_difference, _is_speed_user,
                        _walker_outputs, _zoh, speed_user_component, walker_component,
                        walker_jacobian, walker_parameters, walker_slope)

__all__ = ["FmuCheck", "fmu_cross_check", "fmu_path"]


@dataclass(frozen=True)
class FmuCheck:
    """The FMU's one-step input sensitivity beside the plain model's.

    Attributes
    ----------
    component : str
    fmu_path : str
    time : float
        The operating point [s].
    step : float
        The step H [s].
    inputs, outputs : tuple of str
    fmu_sensitivity, model_sensitivity : ndarray, shape (len(outputs), len(inputs))
        d y(t + H) / d u(t) from the FMU (central differences) and from the plain
        model's linearisation (C Gamma + D).
    max_rel_difference : float
        Largest difference relative to the largest entry of its input's column.
    replay_error : float
        Largest |replayed - logged| output at the operating point, relative to
        max(1, |logged|): 0 when the FMU reproduces the log.
    """

    component: str
    fmu_path: str
    time: float
    step: float
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    fmu_sensitivity: np.ndarray
    model_sensitivity: np.ndarray
    max_rel_difference: float
    replay_error: float

    @property
    def ok(self) -> bool:
        """The FMU reproduces the log (1e-6) and its sensitivity the model's (1e-2)."""
        return self.replay_error <= 1e-6 and self.max_rel_difference <= 1e-2


def fmu_path(run: Run, component: str, fmu_dir: str | os.PathLike | None = None) -> str | None:
    """The component's FMU: from the provenance record, or by file name in ``fmu_dir``;
    None if the file is not there."""
    recorded = run.metadata.get("walkassist.provenance", {}).get(f"fmu.{component}", "")
    candidates = []
    if fmu_dir is not None and recorded:
        candidates.append(os.path.join(os.fspath(fmu_dir), os.path.basename(recorded)))
    if recorded:
        candidates.append(recorded)
    for path in candidates:
        if os.path.isfile(path):
            return path
    return None


def _plain_component(run: Run, component: str, index: int) -> LinearComponent | None:
    if component == "walker":
        return walker_component(run, index)
    if component == "human" and _is_speed_user(run):
        return speed_user_component(run, index)
    return None


def _decoded(text: str):
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return text


def fmu_cross_check(run: Run, component: str, *, index: int | None = None,
                    fmu_dir: str | os.PathLike | None = None,
                    rel_step: float = 1e-6) -> FmuCheck | None:
    """Linearise ``component``'s FMU at a logged sample and compare with the plain model.

    Parameters
    ----------
    run : Run
    component : str
        ``"walker"`` or ``"human"`` (a closed-loop user).
    index : int, optional
        The walker sample of the operating point; default the middle of the run.
    fmu_dir : path-like, optional
        Where to look for the FMU by file name before the recorded path.
    rel_step : float, default 1e-6
        Central-difference step relative to max(1, |u|).

    Returns
    -------
    FmuCheck or None
        None when there is no plain model for the component, the FMU file is not
        found, or it cannot save and restore its state.
    """
    plain_probe = _plain_component(run, component, 0)
    path = fmu_path(run, component, fmu_dir)
    if plain_probe is None or path is None or component not in run.components:
        return None
    desc = describe_fmu(path, component=component)
    if not desc.can_get_and_set_state:
        return None
    series = run.components[component]
    t = series.time
    if t.size < 3:
        return None
    t_walker = run.time("walker")
    if index is None:
        index = t_walker.size // 2
    k_op = int(np.argmin(np.abs(t - t_walker[index])))
    k_op = min(max(k_op, 1), t.size - 2)
    index = int(np.argmin(np.abs(t_walker - t[k_op])))
    inputs = [v.name for v in desc.by_causality("input") if v.name in series.signals]
    outputs = [n for n in plain_probe.outputs
               if desc.variable(n) is not None and n in series.signals]
    settable = {v.name for v in desc.by_causality("parameter", "input")}
    values = {}
    for key, text in run.metadata.get("walkassist.parameters", {}).items():
        name, _, variable = key.partition(".")
        if name == component and variable in settable:
            values[variable] = _decoded(text)
    with tempfile.TemporaryDirectory(prefix="walkassist-fmu-check-") as tmp:
        try:
            slave = load_slave(component, desc, unpack_dir=tmp)
        except FMUError:
            return None
        with slave:
            if values:
                slave.set_values(values)
            slave.enter_initialization(float(t[0]))
            slave.exit_initialization()
            # replay: the inputs logged at t_k+1 are those of the step [t_k, t_k+1)
            for k in range(k_op):
                slave.set_values({n: float(series.signals[n][k + 1]) for n in inputs})
                slave.do_step(float(t[k]), float(t[k + 1] - t[k]))
            got = slave.get_values(outputs)
            replay = max((abs(got[n] - series.signals[n][k_op])
                          / max(1.0, abs(series.signals[n][k_op])) for n in outputs),
                         default=0.0)
            step = float(t[k_op + 1] - t[k_op])
            u0 = {n: float(series.signals[n][k_op + 1]) for n in inputs}
            state = slave.get_state()
            sens = np.zeros((len(outputs), len(inputs)))
            try:
                for j, name in enumerate(inputs):
                    h = rel_step * max(1.0, abs(u0[name]))
                    ys = []
                    for sign in (1.0, -1.0):
                        slave.set_state(state)
                        slave.set_values({**u0, name: u0[name] + sign * h})
                        slave.do_step(float(t[k_op]), step)
                        got = slave.get_values(outputs)
                        ys.append(np.array([got[n] for n in outputs]))
                    sens[:, j] = (ys[0] - ys[1]) / (2.0 * h)
            finally:
                slave.free_state(state)
    # the plain model at the same point and inputs
    plain = _plain_component(run, component, index)
    plain = _with_inputs(run, component, plain, index, u0)
    phi, gam = _zoh(plain, step)
    full = plain.C @ gam + plain.D
    model = np.array([[full[plain.outputs.index(o), plain.inputs.index(i)] for i in inputs]
                      for o in outputs])
    scale = np.maximum(np.max(np.abs(sens), axis=0), 1e-300)
    diff = float(np.max(np.abs(sens - model) / scale)) if sens.size else 0.0
    return FmuCheck(component=component, fmu_path=path, time=float(t[k_op]), step=step,
                    inputs=tuple(inputs), outputs=tuple(outputs), fmu_sensitivity=sens,
                    model_sensitivity=model, max_rel_difference=diff,
                    replay_error=float(replay))


def _with_inputs(run: Run, component: str, plain: LinearComponent, index: int,
                 u0: dict) -> LinearComponent:
    """The plain linearisation at the FMU's nominal inputs (not the logged ones at t_k)."""
    if component != "walker":
        return plain
    params, slope = walker_parameters(run), walker_slope(run)
    state = np.array([run[f"walker.{n}"][index] for n in _STATE])
    F = u0.get("F", float(run["walker.F"][index]))
    K_r = u0.get("K_r", float(run["walker.K_r"][index]))
    K_l = u0.get("K_l", float(run["walker.K_l"][index]))
    A, B = walker_jacobian(state, F, K_r, K_l, params, slope)
    C = _central_difference(lambda z: _walker_outputs(z, params, slope), state, 1e-6)
    return LinearComponent(plain.name, plain.inputs, plain.outputs, A, B, C, plain.D)
