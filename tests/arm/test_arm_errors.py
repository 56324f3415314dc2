"""Driver errors: wire-layer errors translated into the driver's vocabulary, codes kept, hints given."""
from __future__ import annotations

import pytest

from neucf_hw.arm import (ArmCommandError, ArmConnectionError, ArmError, ArmFaultError, ArmSessionError,
                          ArmTimeoutError)
from neucf_hw.arm.errors import translate
from neucf_hw.kortex.errors import (KortexConnectionError, KortexError, KortexServerError, KortexSessionError,
                                    KortexTimeoutError)
from neucf_hw.pb import Errors_pb2


@pytest.mark.parametrize("exc, cls, hint", [
    (KortexSessionError("refused", sub_code="INVALID_PASSWORD"), ArmSessionError, "password"),
    (KortexTimeoutError("no answer"), ArmTimeoutError, "powered"),
    (KortexConnectionError("refused"), ArmConnectionError, "running and reachable"),
    (KortexServerError("x", Errors_pb2.ERROR_DEVICE, "ROBOT_IN_FAULT"), ArmFaultError, "clear_faults"),
    (KortexServerError("x", Errors_pb2.ERROR_DEVICE, "ROBOT_IN_EMERGENCY_STOP"), ArmFaultError, "clear_faults"),
    (KortexServerError("x", Errors_pb2.ERROR_DEVICE, "CONTROL_LARGE_SPEED"), ArmCommandError, "25 cm/s"),
    (KortexServerError("x", Errors_pb2.ERROR_DEVICE, "WRONG_SERVOING_MODE"), ArmCommandError, "servoing mode"),
])
def test_translate(exc: KortexError, cls: type, hint: str) -> None:
    out = translate(exc, "Base.Thing")
    assert type(out) is cls
    assert (out.error_code, out.sub_code) == (exc.error_code, exc.sub_code)
    assert "Base.Thing" in str(out) and hint in str(out)
    assert isinstance(out, ArmError) and isinstance(out, KortexError)


def test_translate_keeps_driver_errors_and_wraps_others() -> None:
    own = ArmCommandError("mine", sub_code="INVALID_PARAM")
    assert translate(own, "x") is own
    other = translate(KortexError("odd"), "Base.Odd")
    assert type(other) is ArmError and "Base.Odd" in str(other)


def test_hierarchy_lets_callers_catch_network_faults_apart() -> None:
    assert issubclass(ArmFaultError, ArmCommandError)
    assert issubclass(ArmConnectionError, KortexConnectionError)
    assert issubclass(ArmSessionError, KortexSessionError)
    assert issubclass(ArmTimeoutError, KortexTimeoutError)
    assert not issubclass(ArmCommandError, KortexConnectionError)
    err = ArmCommandError("too far", sub_code="CONTROL_OUTSIDE_WORKSPACE", hint="stay on the table")
    assert err.sub_code_name == "CONTROL_OUTSIDE_WORKSPACE" and str(err).endswith("stay on the table")
