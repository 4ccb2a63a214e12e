"""Build small FMI 2.0 / 3.0 co-simulation FMUs from C in tests (gcc + fmpy's headers).

These FMUs were not made by this project's build: they stand for models "from another
tool". A model is a list of scalar variables and a few lines of C for the step
(``t`` start of the step [s], ``h`` step [s], variables as ``V(name)``) and, for direct
feedthrough, for the outputs (``calc``, run before every get).

FMI 3.0 models may use every variable type (``Float32`` ... ``Binary``; ``V(name)`` is a
``char[256]`` for a String, a byte array for a Binary with its length ``N(name)``, a
pointer to the first value for an array) and arrays (``CVar.shape``).

FMI 2.0 termination: a step may set ``c->terminated = 1`` and ``c->time`` (the last
successful time) and ``return fmi2Discard;``; ``fmi2GetBooleanStatus(fmi2Terminated)``
and ``fmi2GetRealStatus(fmi2LastSuccessfulTime)`` report them.

Model Exchange (both versions; ``CModel.model_exchange``): ``states`` pairs each
continuous state with its derivative variable (FMI 3.0: arrays too), ``deriv`` computes
the derivatives from the states and ``t``; ``indicators`` names the event indicators
(Real variables that ``calc`` computes); ``event`` is the C run at every event (in
``fmi2NewDiscreteStates``/``fmi3UpdateDiscreteStates``, also at the end of
initialisation): it may change states (then set ``c->states_changed = 1``), schedule the
next time event (``c->next_time``, ``HUGE_VAL`` for none) and end the run
(``c->terminated = 1``). A model with both interfaces steps its co-simulation interface
with one explicit Euler step per ``doStep`` followed by ``event`` (as the Reference FMUs
do), unless it has a ``step`` of its own.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sysconfig
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import fmpy

from needs import require_tool

__all__ = ["CVar", "CModel", "FAULTS", "with_fault", "build_fmu"]

HEADERS = Path(fmpy.__file__).parent / "c-code"


@dataclass(frozen=True)
class CVar:
    name: str
    #: Real | Integer | Boolean; FMI 3.0 also Float32, Float64, Int8 ... UInt64, String,
    #: Binary (start: hex), Enumeration (``declared_type``), Clock (declared only)
    type: str = "Real"
    causality: str = "local"      # parameter | input | output | local | structuralParameter
    start: float | int | bool | str | tuple | None = None
    unit: str | None = None
    variability: str | None = None
    min: float | int | None = None
    max: float | int | None = None
    #: FMI 3.0 arrays: one entry per dimension, a size or a structural parameter's name
    shape: tuple = ()
    declared_type: str | None = None


@dataclass(frozen=True)
class CModel:
    name: str
    variables: tuple[CVar, ...]
    step: str = ""
    calc: str = ""
    init: str = ""
    fmi_version: int = 2
    #: output name -> input names it depends on directly; ``None``: undeclared
    dependencies: dict | None = field(default_factory=dict)
    can_get_set_state: bool = True
    co_simulation: bool = True
    binary: bool = True
    #: FMI 2.0: C run at the end of fmi2SetReal (may log with ``logerr`` and return an error)
    set_check: str = ""
    #: FMI 3.0 enumeration types: name -> ((item, value), ...)
    enumerations: dict = field(default_factory=dict)
    #: Model Exchange (see the module docstring): the interface, (state, derivative) pairs,
    #: the derivatives' C, event indicator names, the C run at events
    model_exchange: bool = False
    states: tuple = ()
    deriv: str = ""
    indicators: tuple = ()
    event: str = ""
    needs_completed_integrator_step: bool = False


#: C statements that end a process the ways foreign code does, by name.
FAULTS = {
    "segfault": "*(volatile int *)0 = 1;",
    "abort": "abort();",
    "exit": "exit(3);",
    "hang": "{ extern int pause(void); for (;;) pause(); }",  # asleep, not spinning
}


def with_fault(model: CModel, kind: str, at: float, *, name: str | None = None) -> CModel:
    """``model`` whose ``doStep`` from ``t >= at`` [s] does the fault ``kind`` of
    :data:`FAULTS` (segfault, abort, exit(3), hang) before its own step."""
    step = f"if (t >= {float(at)!r} - 1e-9) {FAULTS[kind]}\n" + model.step
    return dataclasses.replace(model, name=name or f"{model.name}_{kind}", step=step)


def _index(model: CModel):
    idx = {"Real": 0, "Integer": 0, "Boolean": 0}
    slots = {}
    for v in model.variables:
        slots[v.name] = (v.type, idx[v.type])
        idx[v.type] += 1
    return slots, idx


def _vr(model: CModel, name: str) -> int:
    # value references: 1.. in declaration order (0 is FMI 3.0's time)
    return [v.name for v in model.variables].index(name) + 1


def _defines(model: CModel) -> str:
    slots, _ = _index(model)
    arr = {"Real": "r", "Integer": "i", "Boolean": "b"}
    out = []
    for name, (t, k) in slots.items():
        out.append(f"#define V_{name} (c->{arr[t]}[{k}])")
    out.append("#define V(n) V_##n")
    return "\n".join(out)


def _switch(model: CModel, type_: str, op: str) -> str:
    slots, _ = _index(model)
    arr = {"Real": "r", "Integer": "i", "Boolean": "b"}[type_]
    cases = []
    for v in model.variables:
        if v.type != type_:
            continue
        k = slots[v.name][1]
        cases.append(f"case {_vr(model, v.name)}: {op.format(arr=arr, k=k)} break;")
    return "\n            ".join(cases)


def _start_values(model: CModel) -> str:
    slots, _ = _index(model)
    arr = {"Real": "r", "Integer": "i", "Boolean": "b"}
    lines = []
    for v in model.variables:
        if v.start is not None:
            t, k = slots[v.name]
            val = int(v.start) if v.type != "Real" else repr(float(v.start))
            lines.append(f"c->{arr[t]}[{k}] = {val};")
    return "\n    ".join(lines)


_FMI2_C = r"""
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include "fmi2Functions.h"

DEFINES

typedef struct {
    double r[NR + 1]; int i[NI + 1]; int b[NB + 1];
    double time; int terminated; double next_time; int states_changed; int cs;
    fmi2CallbackFunctions cb;
    char name[128];
} Comp;

static void logerr(Comp *c, const char *msg) {
    if (c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, fmi2Error, "error", msg);
}
static void calc(Comp *c) { double t = c->time; (void)t; CALC }
static void deriv(Comp *c) { double t = c->time; (void)t; calc(c); DERIV }
static void event(Comp *c) { double t = c->time; (void)t; calc(c); EVENT }

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean l, size_t n, const fmi2String x[]) { return fmi2OK; }
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions* f, fmi2Boolean vis, fmi2Boolean log) {
    if (type == fmi2CoSimulation ? !CS_OK : !ME_OK) return NULL;
    if (strcmp(guid, "GUID") != 0) return NULL;
    Comp *c = (Comp*)calloc(1, sizeof(Comp));
    c->cb = *f;
    strncpy(c->name, name, 127);
    c->next_time = HUGE_VAL; c->cs = type == fmi2CoSimulation;
    START
    return c;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component x, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real t1) { ((Comp*)x)->time = t0; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component x) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component x) {
    Comp *c = (Comp*)x; INIT if (c->cs) event(c); return fmi2OK; }
fmi2Status fmi2EnterEventMode(fmi2Component x) { return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component x, fmi2EventInfo *e) {
    Comp *c = (Comp*)x;
    c->states_changed = 0;
    event(c);
    e->newDiscreteStatesNeeded = fmi2False;
    e->terminateSimulation = c->terminated ? fmi2True : fmi2False;
    e->nominalsOfContinuousStatesChanged = fmi2False;
    e->valuesOfContinuousStatesChanged = c->states_changed ? fmi2True : fmi2False;
    e->nextEventTimeDefined = isfinite(c->next_time) ? fmi2True : fmi2False;
    e->nextEventTime = isfinite(c->next_time) ? c->next_time : 0.0;
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component x) { return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component x, fmi2Boolean nosp, fmi2Boolean *ev,
                                       fmi2Boolean *term) {
    *ev = fmi2False; *term = ((Comp*)x)->terminated ? fmi2True : fmi2False; return fmi2OK; }
ME_STATES
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component x, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Comp *c = (Comp*)x; calc(c);
    for (size_t j = 0; j < n; j++) switch (vr[j]) {
            GET_REAL
            default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component x, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Comp *c = (Comp*)x; calc(c);
    for (size_t j = 0; j < n; j++) switch (vr[j]) {
            GET_INT
            default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component x, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Comp *c = (Comp*)x; calc(c);
    for (size_t j = 0; j < n; j++) switch (vr[j]) {
            GET_BOOL
            default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetReal(fmi2Component x, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Comp *c = (Comp*)x;
    for (size_t j = 0; j < n; j++) switch (vr[j]) {
            SET_REAL
            default: return fmi2Error; }
    SET_CHECK
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component x, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Comp *c = (Comp*)x;
    for (size_t j = 0; j < n; j++) switch (vr[j]) {
            SET_INT
            default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component x, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    Comp *c = (Comp*)x;
    for (size_t j = 0; j < n; j++) switch (vr[j]) {
            SET_BOOL
            default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetFMUstate(fmi2Component x, fmi2FMUstate* s) {
    Comp *copy = (Comp*)malloc(sizeof(Comp)); memcpy(copy, x, sizeof(Comp)); *s = copy; return fmi2OK; }
fmi2Status fmi2SetFMUstate(fmi2Component x, fmi2FMUstate s) { memcpy(x, s, sizeof(Comp)); return fmi2OK; }
fmi2Status fmi2FreeFMUstate(fmi2Component x, fmi2FMUstate* s) { free(*s); *s = NULL; return fmi2OK; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s) { return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
    const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) { return fmi2Error; }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
    const fmi2Integer o[], const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
    const fmi2Integer o[], fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component x, fmi2Real t, fmi2Real h, fmi2Boolean nosp) {
    Comp *c = (Comp*)x;
    STEP
    c->time = t + h;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* v) { return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component x, const fmi2StatusKind s, fmi2Real* v) {
    if (s != fmi2LastSuccessfulTime) return fmi2Error; *v = ((Comp*)x)->time; return fmi2OK; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* v) { return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component x, const fmi2StatusKind s, fmi2Boolean* v) {
    if (s != fmi2Terminated) return fmi2Error; *v = ((Comp*)x)->terminated; return fmi2OK; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* v) { return fmi2Error; }
"""

#: The Model Exchange functions on the continuous states, both versions (``@``: the
#: version's prefix, ``INSTANCE``/``REAL``: its types, ``DERIVATIVES``: its name).
_ME_STATES_C = r"""
@Status @SetTime(INSTANCE x, REAL t) { ((Comp*)x)->time = t; return @OK; }
@Status @SetContinuousStates(INSTANCE x, const REAL v[], size_t n) {
    Comp *c = (Comp*)x; size_t k = 0; if (n != NX) return @Error; SET_X return @OK; }
@Status @GetContinuousStates(INSTANCE x, REAL v[], size_t n) {
    Comp *c = (Comp*)x; size_t k = 0; if (n != NX) return @Error; GET_X return @OK; }
@Status @DERIVATIVES(INSTANCE x, REAL v[], size_t n) {
    Comp *c = (Comp*)x; size_t k = 0; if (n != NX) return @Error; deriv(c); GET_DX return @OK; }
@Status @GetEventIndicators(INSTANCE x, REAL v[], size_t n) {
    Comp *c = (Comp*)x; size_t k = 0; if (n != NZ) return @Error; calc(c); GET_Z return @OK; }
@Status @GetNominalsOfContinuousStates(INSTANCE x, REAL v[], size_t n) {
    for (size_t j = 0; j < n; j++) v[j] = 1.0; return n == NX ? @OK : @Error; }
"""


def _me_states_c(fmi_version: int) -> str:
    if fmi_version == 3:
        return (_ME_STATES_C.replace("INSTANCE", "fmi3Instance").replace("REAL", "fmi3Float64")
                .replace("DERIVATIVES", "GetContinuousStateDerivatives").replace("@", "fmi3"))
    return (_ME_STATES_C.replace("INSTANCE", "fmi2Component").replace("REAL", "fmi2Real")
            .replace("DERIVATIVES", "GetDerivatives").replace("@", "fmi2"))


#: FMI 3.0 variable types: the C type and the get/set function family each one uses
#: (Enumeration goes through the Int64 calls). "Real"/"Integer" are FMI 2.0 names, mapped.
FMI3_TYPES = {
    "Float32": "Float32", "Float64": "Float64", "Int8": "Int8", "UInt8": "UInt8",
    "Int16": "Int16", "UInt16": "UInt16", "Int32": "Int32", "UInt32": "UInt32",
    "Int64": "Int64", "UInt64": "UInt64", "Boolean": "Boolean", "String": "String",
    "Binary": "Binary", "Enumeration": "Int64",
}
_FMI3_NAME = {"Real": "Float64", "Integer": "Int32"}


def fmi3_type(v: CVar) -> str:
    """The FMI 3.0 type of ``v`` ("Real" -> "Float64", "Integer" -> "Int32")."""
    return _FMI3_NAME.get(v.type, v.type)


def _shape3(model: CModel, v: CVar) -> tuple[int, ...]:
    out = []
    for d in v.shape:
        if isinstance(d, str):  # a structural parameter: its start value
            out.append(int(next(x for x in model.variables if x.name == d).start))
        else:
            out.append(int(d))
    return tuple(out)


def _layout3(model: CModel):
    """name -> (call family, offset, size, is_array); and the count per family."""
    count: dict[str, int] = {}
    lay = {}
    for v in model.variables:
        if v.type == "Clock":
            continue
        fam = FMI3_TYPES[fmi3_type(v)]
        size = 1
        for d in _shape3(model, v):
            size *= d
        lay[v.name] = (fam, count.get(fam, 0), size, bool(v.shape))
        count[fam] = count.get(fam, 0) + size
    return lay, count


def _c_literal3(fam: str, value) -> str:
    if fam == "Boolean":
        return "1" if value in (True, "true", "1", 1) else "0"
    if fam in ("Float32", "Float64"):
        return repr(float(value))
    if fam == "UInt64":
        return f"{int(value)}ULL"
    if fam == "Int64":
        return f"{int(value)}LL" if int(value) != -2**63 else "(-9223372036854775807LL - 1)"
    return str(int(value))


def _start_values3(model: CModel) -> str:
    lay, _ = _layout3(model)
    lines = []
    for v in model.variables:
        if v.type == "Clock" or v.start is None:
            continue
        fam, off, size, _arr = lay[v.name]
        if fam == "String":
            lines.append(f'strncpy(c->s_String[{off}], "{v.start}", 255);')
            continue
        if fam == "Binary":
            data = bytes.fromhex(v.start)
            lit = "".join(f"\\x{b:02x}" for b in data)
            lines.append(f'memcpy(c->s_Binary[{off}], "{lit}", {len(data)}); '
                         f'c->n_Binary[{off}] = {len(data)};')
            continue
        values = v.start if isinstance(v.start, (list, tuple)) else [v.start] * size
        for e, x in enumerate(values):
            lines.append(f"c->s_{fam}[{off + e}] = {_c_literal3(fam, x)};")
    return "\n    ".join(lines)


def _accessors3(model: CModel) -> str:
    lay, count = _layout3(model)
    vrs = {v.name: _vr(model, v.name) for v in model.variables}
    out = []
    for fam in dict.fromkeys(FMI3_TYPES.values()):
        get_cases, set_cases = [], []
        if fam == "Float64":
            get_cases.append("case 0: v[k++] = c->time; break;")
        for name, (f, off, size, _arr) in lay.items():
            if f != fam:
                continue
            loop = f"for (size_t e = {off}; e < {off + size}; e++) "
            if fam == "String":
                get_cases.append(f"case {vrs[name]}: {loop}v[k++] = c->s_String[e]; break;")
                set_cases.append(f"case {vrs[name]}: {loop}strncpy(c->s_String[e], v[k++], 255); break;")
            elif fam == "Binary":
                get_cases.append(f"case {vrs[name]}: {loop}{{ sz[k] = c->n_Binary[e]; "
                                 f"v[k++] = c->s_Binary[e]; }} break;")
                set_cases.append(f"case {vrs[name]}: {loop}{{ c->n_Binary[e] = sz[k] < 256 ? sz[k] : 256; "
                                 f"memcpy(c->s_Binary[e], v[k], c->n_Binary[e]); k++; }} break;")
            else:
                conv = "(v[k++] != 0)" if fam == "Boolean" else "v[k++]"
                get_cases.append(f"case {vrs[name]}: {loop}v[k++] = c->s_{fam}[e]; break;")
                set_cases.append(f"case {vrs[name]}: {loop}c->s_{fam}[e] = {conv}; break;")
        ctype = "fmi3Binary" if fam == "Binary" else f"fmi3{fam}"
        cctype = "fmi3Binary" if fam == "Binary" else f"fmi3{fam}"
        sizes_get = "size_t sz[], " if fam == "Binary" else ""
        sizes_set = "const size_t sz[], " if fam == "Binary" else ""
        get_decl = (f"fmi3Status fmi3Get{fam}(fmi3Instance x, const fmi3ValueReference vr[], "
                    f"size_t nvr, {sizes_get}{ctype} v[], size_t nv)")
        set_decl = (f"fmi3Status fmi3Set{fam}(fmi3Instance x, const fmi3ValueReference vr[], "
                    f"size_t nvr, {sizes_set}const {cctype} v[], size_t nv)")
        for decl, cases, calc in ((get_decl, get_cases, "calc(c); "), (set_decl, set_cases, "")):
            body = "\n            ".join(cases)
            out.append(f"{decl} {{\n    Comp *c = (Comp*)x; {calc}size_t k = 0;\n"
                       f"    for (size_t j = 0; j < nvr; j++) switch (vr[j]) {{\n"
                       f"            {body}\n            default: return fmi3Error; }}\n"
                       f"    return k == nv ? fmi3OK : fmi3Error;\n}}")
    return "\n".join(out)


def _defines3(model: CModel) -> str:
    lay, count = _layout3(model)
    out = []
    for name, (fam, off, size, arr) in lay.items():
        out.append(f"#define V_{name} (c->s_{fam}" + (f" + {off})" if arr else f"[{off}])"))
        if fam == "Binary":  # N(name): the length of a Binary value [bytes]
            out.append(f"#define N_{name} (c->n_Binary[{off}])")
    out.append("#define V(n) V_##n")
    out.append("#define N(n) N_##n")
    return "\n".join(out)


def _storage3(model: CModel) -> str:
    _, count = _layout3(model)
    out = []
    for fam in dict.fromkeys(FMI3_TYPES.values()):
        n = count.get(fam, 0) + 1
        if fam == "String":
            out.append(f"char s_String[{n}][256];")
        elif fam == "Binary":
            out.append(f"fmi3Byte s_Binary[{n}][256]; size_t n_Binary[{n}];")
        else:
            out.append(f"fmi3{fam} s_{fam}[{n}];")
    return "\n    ".join(out)


_FMI3_C = r"""
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include <stdint.h>
#include "fmi3Functions.h"

DEFINES

typedef struct {
    STORAGE
    double time; int terminated; double next_time; int states_changed; int cs;
    fmi3LogMessageCallback log; fmi3InstanceEnvironment env;
} Comp;

static void logerr(Comp *c, const char *msg) { if (c->log) c->log(c->env, fmi3Error, "error", msg); }
static void calc(Comp *c) { double t = c->time; (void)t; CALC }
static void deriv(Comp *c) { double t = c->time; (void)t; calc(c); DERIV }
static void event(Comp *c) { double t = c->time; (void)t; calc(c); EVENT }

const char* fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean l, size_t n, const fmi3String x[]) { return fmi3OK; }
fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res,
    fmi3Boolean vis, fmi3Boolean log, fmi3Boolean evm, fmi3Boolean early,
    const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback iu) {
    if (!CS_OK || strcmp(token, "GUID") != 0) return NULL;
    Comp *c = (Comp*)calloc(1, sizeof(Comp));
    c->log = logMessage; c->env = env; c->next_time = HUGE_VAL; c->cs = 1;
    START
    return c;
}
fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String res,
    fmi3Boolean vis, fmi3Boolean log, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback logMessage) {
    if (!ME_OK || strcmp(token, "GUID") != 0) return NULL;
    Comp *c = (Comp*)calloc(1, sizeof(Comp));
    c->log = logMessage; c->env = env; c->next_time = HUGE_VAL;
    START
    return c;
}
fmi3Status fmi3EnterEventMode(fmi3Instance x) { return fmi3OK; }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance x, fmi3Boolean *more, fmi3Boolean *term,
    fmi3Boolean *nominals, fmi3Boolean *values, fmi3Boolean *defined, fmi3Float64 *next) {
    Comp *c = (Comp*)x;
    c->states_changed = 0;
    event(c);
    *more = fmi3False; *term = c->terminated ? fmi3True : fmi3False; *nominals = fmi3False;
    *values = c->states_changed ? fmi3True : fmi3False;
    *defined = isfinite(c->next_time) ? fmi3True : fmi3False;
    *next = isfinite(c->next_time) ? c->next_time : 0.0;
    return fmi3OK;
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance x) { return fmi3OK; }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance x, fmi3Boolean nosp, fmi3Boolean *ev,
                                       fmi3Boolean *term) {
    *ev = fmi3False; *term = ((Comp*)x)->terminated ? fmi3True : fmi3False; return fmi3OK; }
ME_STATES
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance x, size_t *n) { *n = NX; return fmi3OK; }
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance x, size_t *n) { *n = NZ; return fmi3OK; }
void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance x, fmi3Boolean tolDef, fmi3Float64 tol,
    fmi3Float64 t0, fmi3Boolean stopDef, fmi3Float64 t1) { ((Comp*)x)->time = t0; return fmi3OK; }
fmi3Status fmi3ExitInitializationMode(fmi3Instance x) {
    Comp *c = (Comp*)x; INIT if (c->cs) event(c); return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { return fmi3OK; }
ACCESSORS
fmi3Status fmi3GetFMUState(fmi3Instance x, fmi3FMUState* s) {
    Comp *copy = (Comp*)malloc(sizeof(Comp)); memcpy(copy, x, sizeof(Comp)); *s = copy; return fmi3OK; }
fmi3Status fmi3SetFMUState(fmi3Instance x, fmi3FMUState s) { memcpy(x, s, sizeof(Comp)); return fmi3OK; }
fmi3Status fmi3FreeFMUState(fmi3Instance x, fmi3FMUState* s) { free(*s); *s = NULL; return fmi3OK; }
fmi3Status fmi3EnterStepMode(fmi3Instance x) { return fmi3OK; }
fmi3Status fmi3DoStep(fmi3Instance x, fmi3Float64 t, fmi3Float64 h, fmi3Boolean nosp,
    fmi3Boolean* ev, fmi3Boolean* term, fmi3Boolean* early, fmi3Float64* last) {
    Comp *c = (Comp*)x;
    *ev = fmi3False; *term = fmi3False; *early = fmi3False;
    STEP
    c->time = t + h; *last = c->time;
    return fmi3OK;
}
"""


def _me_slots(model: CModel):
    """(state slots, derivative slots, indicator slots): C lvalues of each scalar in
    order, a state array's elements one by one."""
    if model.fmi_version == 3:
        lay, _ = _layout3(model)

        def slots(name):
            fam, off, size, _arr = lay[name]
            return [f"c->s_{fam}[{off + e}]" for e in range(size)]
    else:
        index, _ = _index(model)

        def slots(name):
            return [f"c->r[{index[name][1]}]"]
    xs = [s for x, _ in model.states for s in slots(x)]
    dxs = [s for _, dx in model.states for s in slots(dx)]
    zs = [s for z in model.indicators for s in slots(z)]
    return xs, dxs, zs


def _me_parts(model: CModel) -> dict[str, str]:
    """The Model Exchange placeholders of the C templates."""
    xs, dxs, zs = _me_slots(model)
    step = model.step
    if not step and model.states:  # co-simulation of a state model: one Euler step
        step = ("deriv(c);\n    " + " ".join(f"{x} += h * {dx};" for x, dx in zip(xs, dxs))
                + "\n    c->time = t + h; event(c);")
    return {
        "NX": str(len(xs)), "NZ": str(len(zs)),
        "SET_X": " ".join(f"{x} = v[k++];" for x in xs),
        "GET_X": " ".join(f"v[k++] = {x};" for x in xs),
        "GET_DX": " ".join(f"v[k++] = {dx};" for dx in dxs),
        "GET_Z": " ".join(f"v[k++] = {z};" for z in zs),
        "DERIV": model.deriv, "EVENT": model.event, "STEP": step,
        "CS_OK": "1" if model.co_simulation else "0",
        "ME_OK": "1" if (model.model_exchange or not model.co_simulation) else "0",
    }


_ME_KEYS = ("SET_X", "GET_X", "GET_DX", "GET_Z", "DERIV", "EVENT", "CS_OK", "ME_OK", "NX", "NZ")


def _c_source3(model: CModel) -> str:
    me = _me_parts(model)
    rep = {"DEFINES": _defines3(model), "STORAGE": _storage3(model),
           "ACCESSORS": _accessors3(model), "START": _start_values3(model),
           "CALC": model.calc, "INIT": model.init, "STEP": me["STEP"], **me}
    src = _FMI3_C.replace("ME_STATES", _me_states_c(3).strip())
    for k in ("DEFINES", "STORAGE", "ACCESSORS", "START", "CALC", "INIT", "STEP") + _ME_KEYS:
        src = src.replace(k, rep[k])
    return src


def _c_source(model: CModel) -> str:
    if model.fmi_version == 3:
        return _c_source3(model)
    src = _FMI2_C.replace("ME_STATES", _me_states_c(2).strip())
    _, n = _index(model)
    b = "(v[j] != 0)"
    me = _me_parts(model)
    rep = {
        **me,
        "DEFINES": _defines(model) + f"\n#define NR {n['Real']}\n#define NI {n['Integer']}"
                                     f"\n#define NB {n['Boolean']}",
        "START": _start_values(model),
        "CALC": model.calc,
        "INIT": model.init,
        "STEP": me["STEP"],
        "SET_CHECK": model.set_check,
        "GET_REAL": _switch(model, "Real", "v[j] = c->{arr}[{k}];"),
        "GET_INT": _switch(model, "Integer", "v[j] = c->{arr}[{k}];"),
        "GET_BOOL": _switch(model, "Boolean", "v[j] = c->{arr}[{k}];"),
        "SET_REAL": _switch(model, "Real", "c->{arr}[{k}] = v[j];"),
        "SET_INT": _switch(model, "Integer", "c->{arr}[{k}] = v[j];"),
        "SET_BOOL": _switch(model, "Boolean", "c->{arr}[{k}] = " + b + ";"),
    }
    for k in ("DEFINES", "GET_REAL", "GET_INT", "GET_BOOL", "SET_REAL", "SET_INT", "SET_BOOL",
              "START", "CALC", "INIT", "SET_CHECK", "STEP") + _ME_KEYS:
        src = src.replace(k, rep[k])
    return src


def _stubs3(model: CModel) -> str:
    from fmpy.fmi3 import FMU3Model, FMU3Slave
    implemented = set(re.findall(r"^\S[^(]*?\b(fmi3\w+)\(", _c_source3(model), re.M))
    names = sorted(n for n in set(dir(FMU3Slave)) | set(dir(FMU3Model))
                   if n.startswith("fmi3") and n not in implemented)
    return "\n".join(f"int {n}(void) {{ return 3; }}" for n in names)


def _derivative_of(model: CModel) -> dict[str, str]:
    """derivative variable name -> its state's name."""
    return {dx: x for x, dx in model.states}


def _xml2(model: CModel) -> str:
    vars_xml, outputs = [], []
    derivative_of = _derivative_of(model)
    for k, v in enumerate(model.variables, start=1):
        variability = v.variability or ("fixed" if v.causality == "parameter" else
                                        ("discrete" if v.type != "Real" else "continuous"))
        attrs = f'name="{v.name}" valueReference="{k}" causality="{v.causality}" ' \
                f'variability="{variability}"'
        if v.causality in ("parameter",) or (v.causality == "output" and v.start is not None):
            attrs += ' initial="exact"'
        elif v.causality == "local" and v.start is not None and model.model_exchange:
            attrs += ' initial="exact"'
        if v.causality == "output" and v.start is None:
            attrs += ' initial="calculated"'
        t_attrs = ""
        if v.name in derivative_of:
            t_attrs += f' derivative="{_vr(model, derivative_of[v.name])}"'
        if v.start is not None and not (v.causality == "output" and False):
            val = ("true" if v.start else "false") if v.type == "Boolean" else v.start
            t_attrs += f' start="{val}"'
        t_attrs += _unit_and_bounds(v)
        vars_xml.append(f'    <ScalarVariable {attrs}><{v.type}{t_attrs}/></ScalarVariable>')
        if v.causality == "output":
            if model.dependencies is None:
                outputs.append(f'      <Unknown index="{k}"/>')
            else:
                deps = " ".join(str(_vr(model, d)) for d in model.dependencies.get(v.name, ()))
                outputs.append(f'      <Unknown index="{k}" dependencies="{deps}"/>')
    state = str(model.can_get_set_state).lower()
    me = (f'  <ModelExchange modelIdentifier="{model.name}" canGetAndSetFMUstate="{state}" '
          f'completedIntegratorStepNotNeeded='
          f'"{str(not model.needs_completed_integrator_step).lower()}"/>\n'
          if model.model_exchange or not model.co_simulation else "")
    cs = me + (f'  <CoSimulation modelIdentifier="{model.name}" '
               f'canHandleVariableCommunicationStepSize="true" '
               f'canGetAndSetFMUstate="{state}"/>\n' if model.co_simulation else "")
    outs = ("    <Outputs>\n" + "\n".join(outputs) + "\n    </Outputs>\n") if outputs else ""
    if model.states:
        outs += ("    <Derivatives>\n" + "\n".join(
            f'      <Unknown index="{_vr(model, dx)}"/>' for _, dx in model.states)
            + "\n    </Derivatives>\n")
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<fmiModelDescription fmiVersion="2.0" modelName="{model.name}" guid="GUID" '
            f'generationTool="walkassist tests (C)" variableNamingConvention="flat" '
            f'numberOfEventIndicators="{len(model.indicators)}">\n{cs}  <ModelVariables>\n'
            + "\n".join(vars_xml) +
            f"\n  </ModelVariables>\n  <ModelStructure>\n{outs}  </ModelStructure>\n"
            f"</fmiModelDescription>\n")


def _unit_and_bounds(v: CVar) -> str:
    """The ``unit``, ``min`` and ``max`` attributes of ``v`` that it has (both versions)."""
    return "".join(f' {key}="{value}"' for key, value in
                   (("unit", v.unit or None), ("min", v.min), ("max", v.max))
                   if value is not None)


def _xml_start3(v: CVar) -> str:
    if isinstance(v.start, (list, tuple)):
        return " ".join(("true" if x else "false") if v.type == "Boolean" else str(x)
                        for x in v.start)
    if v.type == "Boolean":
        return "true" if v.start else "false"
    return str(v.start)


def _xml3(model: CModel) -> str:
    vars_xml = ['    <Float64 name="time" valueReference="0" causality="independent" '
                'variability="continuous"/>']
    outputs = []
    derivative_of = _derivative_of(model)
    for k, v in enumerate(model.variables, start=1):
        t = fmi3_type(v)
        discrete = t not in ("Float32", "Float64")
        variability = v.variability or ("fixed" if v.causality in ("parameter",
                                                                   "structuralParameter")
                                        else ("discrete" if discrete else "continuous"))
        attrs = f'name="{v.name}" valueReference="{k}" causality="{v.causality}" ' \
                f'variability="{variability}"'
        inner = []
        if t == "Clock":
            attrs += ' intervalVariability="constant" intervalDecimal="0.1"'
        elif v.start is not None and t in ("String", "Binary"):
            inner.append(f'<Start value="{v.start}"/>')
        elif v.start is not None:
            attrs += f' start="{_xml_start3(v)}"'
        if v.declared_type:
            attrs += f' declaredType="{v.declared_type}"'
        if model.model_exchange and v.start is not None and v.causality in ("output", "local"):
            attrs += ' initial="exact"'
        if v.name in derivative_of:
            attrs += f' derivative="{_vr(model, derivative_of[v.name])}"'
        attrs += _unit_and_bounds(v)
        for d in v.shape:
            inner.append(f'<Dimension valueReference="{_vr(model, d)}"/>' if isinstance(d, str)
                         else f'<Dimension start="{d}"/>')
        vars_xml.append(f"    <{t} {attrs}>{''.join(inner)}</{t}>" if inner
                        else f"    <{t} {attrs}/>")
        if v.causality == "output":
            if model.dependencies is None:
                outputs.append(f'    <Output valueReference="{k}"/>')
            else:
                deps = " ".join(str(_vr(model, d)) for d in model.dependencies.get(v.name, ()))
                outputs.append(f'    <Output valueReference="{k}" dependencies="{deps}"/>')
    state = str(model.can_get_set_state).lower()
    structure = outputs + [f'    <ContinuousStateDerivative valueReference="{_vr(model, dx)}"/>'
                           for _, dx in model.states] \
        + [f'    <EventIndicator valueReference="{_vr(model, z)}"/>' for z in model.indicators]
    types = ""
    if model.enumerations:
        items = []
        for name, members in model.enumerations.items():
            its = "".join(f'<Item name="{n}" value="{val}"/>' for n, val in members)
            items.append(f'    <EnumerationType name="{name}">{its}</EnumerationType>')
        types = "  <TypeDefinitions>\n" + "\n".join(items) + "\n  </TypeDefinitions>\n"
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<fmiModelDescription fmiVersion="3.0" modelName="{model.name}" '
            f'instantiationToken="GUID" generationTool="walkassist tests (C, FMI 3)">\n'
            + (f'  <ModelExchange modelIdentifier="{model.name}" '
               f'needsCompletedIntegratorStep='
               f'"{str(model.needs_completed_integrator_step).lower()}" '
               f'canGetAndSetFMUState="{state}"/>\n'
               if model.model_exchange or not model.co_simulation else "")
            + (f'  <CoSimulation modelIdentifier="{model.name}" '
               f'canHandleVariableCommunicationStepSize="true" '
               f'canGetAndSetFMUState="{state}"/>\n' if model.co_simulation else "")
            + f"{types}"
            f"  <ModelVariables>\n" + "\n".join(vars_xml) + "\n  </ModelVariables>\n"
            f"  <ModelStructure>\n" + "\n".join(structure) + "\n  </ModelStructure>\n"
            f"</fmiModelDescription>\n")


def build_fmu(model: CModel, out_dir: Path) -> Path:
    """Compile ``model`` and pack it as ``out_dir/<name>.fmu`` (gcc: see ``needs.py``)."""
    gcc = require_tool("gcc", "to compile the C test FMUs")
    out_dir = Path(out_dir)
    work = out_dir / f"{model.name}-{uuid.uuid4().hex[:6]}"
    work.mkdir(parents=True)
    (work / "model.c").write_text(_c_source(model))
    sources = [str(work / "model.c")]
    if model.fmi_version == 3:
        (work / "stubs.c").write_text(_stubs3(model))
        sources.append(str(work / "stubs.c"))
    lib = work / f"{model.name}.so"
    subprocess.run([gcc, "-shared", "-fPIC", "-O1", "-w", f"-I{HEADERS}", "-o", str(lib),
                    *sources, "-lm"], check=True, capture_output=True, text=True)
    plat = "linux64" if model.fmi_version == 2 else "x86_64-linux"
    fmu = out_dir / f"{model.name}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", _xml2(model) if model.fmi_version == 2
                    else _xml3(model))
        if model.binary:
            zf.write(lib, f"binaries/{plat}/{model.name}.so")
    return fmu
