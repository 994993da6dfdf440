"""What differs between FMI 2.0 and FMI 3.0, and the constants the adapter's modules share.

pythonfmu's or pythonfmu3's classes and the names of the calls (``_CALL``, ``_GET_SET``);
the states of the FMI state machine and where each kind of variable may be set; the
kinds of variables; the tolerance of the communication point; the format tag of the FMU
state. :data:`FMI_VERSION` is 2 in the source tree; ``odin-cosim build --fmi 3`` writes 3
into the vendored copy (odin_model/_target.py).
"""

from __future__ import annotations

from .._target import FMI_VERSION

__all__ = ["FMI_VERSION", "DefaultExperiment", "Fmi3StepResult", "_PySlave", "_Causality", "_Initial",
           "_Status", "_Variability", "_Boolean", "_Integer", "_Real", "_String", "_CALL", "_GET_SET"]

if FMI_VERSION == 3:
    from pythonfmu3 import Fmi3Slave as _PySlave
    from pythonfmu3.default_experiment import DefaultExperiment
    from pythonfmu3.enums import Fmi3Causality as _Causality
    from pythonfmu3.enums import Fmi3Initial as _Initial
    from pythonfmu3.enums import Fmi3Status as _Status
    from pythonfmu3.enums import Fmi3Variability as _Variability
    from pythonfmu3.fmi3slave import Fmi3StepResult
    from pythonfmu3.variables import Boolean as _Boolean
    from pythonfmu3.variables import Float64 as _Real
    from pythonfmu3.variables import Int32 as _Integer
    from pythonfmu3.variables import String as _String

    _CALL = {"real_get": "fmi3GetFloat64", "real_set": "fmi3SetFloat64",
             "integer_get": "fmi3GetInt32", "integer_set": "fmi3SetInt32",
             "boolean_get": "fmi3GetBoolean", "boolean_set": "fmi3SetBoolean",
             "string_get": "fmi3GetString", "string_set": "fmi3SetString",
             "do_step": "fmi3DoStep", "enter": "fmi3EnterInitializationMode",
             "exit": "fmi3ExitInitializationMode", "setup": "fmi3EnterInitializationMode",
             "terminate": "fmi3Terminate", "get_state": "fmi3GetFMUState",
             "set_state": "fmi3SetFMUState"}
    _GET_SET = {"real": ("get_float64", "set_float64"), "integer": ("get_int32", "set_int32"),
                "boolean": ("get_boolean", "set_boolean"), "string": ("get_string", "set_string")}
else:
    from pythonfmu import Fmi2Slave as _PySlave
    from pythonfmu.default_experiment import DefaultExperiment
    from pythonfmu.enums import Fmi2Causality as _Causality
    from pythonfmu.enums import Fmi2Initial as _Initial
    from pythonfmu.enums import Fmi2Status as _Status
    from pythonfmu.enums import Fmi2Variability as _Variability
    from pythonfmu.variables import Boolean as _Boolean
    from pythonfmu.variables import Integer as _Integer
    from pythonfmu.variables import Real as _Real
    from pythonfmu.variables import String as _String

    _CALL = {"real_get": "fmi2GetReal", "real_set": "fmi2SetReal",
             "integer_get": "fmi2GetInteger", "integer_set": "fmi2SetInteger",
             "boolean_get": "fmi2GetBoolean", "boolean_set": "fmi2SetBoolean",
             "string_get": "fmi2GetString", "string_set": "fmi2SetString",
             "do_step": "fmi2DoStep", "enter": "fmi2EnterInitializationMode",
             "exit": "fmi2ExitInitializationMode", "setup": "fmi2SetupExperiment",
             "terminate": "fmi2Terminate", "get_state": "fmi2GetFMUstate",
             "set_state": "fmi2SetFMUstate"}
    _GET_SET = {"real": ("get_real", "set_real"), "integer": ("get_integer", "set_integer"),
                "boolean": ("get_boolean", "set_boolean"), "string": ("get_string", "set_string")}

INSTANTIATED, INITIALIZATION, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR = 1, 2, 4, 8, 16, 32
STATE_NAMES = {INSTANTIATED: "Instantiated", INITIALIZATION: "InitializationMode",
               STEP_COMPLETE: "StepComplete", STEP_FAILED: "StepFailed",
               TERMINATED: "Terminated", ERROR: "Error"}
_READABLE = INITIALIZATION | STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR
_SETTABLE = INSTANTIATED | INITIALIZATION | STEP_COMPLETE
#: In which states a variable may be set, by causality (parameters are fixed).
_SETTABLE_BY_CAUSALITY = {"parameter": INSTANTIATED | INITIALIZATION, "input": _SETTABLE,
                          "output": 0, "independent": 0}

#: Kinds of variables and the Python type of their values.
_KINDS = {"real": float, "integer": int, "boolean": bool, "string": str}
_KIND_LABEL = {"real": "Real" if FMI_VERSION == 2 else "Float64",
               "integer": "Integer" if FMI_VERSION == 2 else "Int32",
               "boolean": "Boolean", "string": "String", "int64": "Int64", "uint64": "UInt64"}
_PY_VARIABLE = {"real": _Real, "integer": _Integer, "boolean": _Boolean, "string": _String}
_PY_CAUSALITY = {"parameter": _Causality.parameter, "input": _Causality.input,
                 "output": _Causality.output,
                 **({"independent": _Causality.independent} if FMI_VERSION == 3 else {})}
#: FMI_INT range: a value that does not fit is refused, never wrapped.
INT32_MIN, INT32_MAX = -(2 ** 31), 2 ** 31 - 1
#: A communication point may differ from the expected one by rounding only:
#: |t - expected| <= COMM_POINT_RTOL * max(1, |t|) + COMM_POINT_HTOL * h.
COMM_POINT_RTOL, COMM_POINT_HTOL = 1e-12, 1e-9

#: Format tag of serialized FMU states.
STATE_FORMAT = "odin-cosim FMU state"
STATE_FORMAT_VERSION = 1


def _finite(x: float) -> bool:
    return x - x == 0.0  # False for nan and +-inf, faster than math.isfinite on floats


#: The methods pythonfmu(3) calls; OdinSlave guards each of them (none may raise).
_ENTRY_POINTS = (
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes",
    "_fmu_state_from_bytes", *(name for pair in _GET_SET.values() for name in pair),
    *(("get_int64", "set_int64", "get_uint64", "set_uint64") if FMI_VERSION == 3 else ()),
)
