"""The driver's call path: every failure translated (a second one after reconnecting too), and the
reconnect back-off never holds the driver's lock."""
from __future__ import annotations

import threading

import pytest

from neucf_hw.arm import ArmConnectionError, ArmError, parse_arm_url
from neucf_hw.arm import kortex_arm
from neucf_hw.arm.kortex_arm import KortexArm
from neucf_hw.kortex.errors import KortexConnectionError


class DeadRouter:
    connected = True

    def call(self, *a, **kw):
        raise KortexConnectionError("connection reset by peer")

    def close(self) -> None:
        pass


def offline_arm() -> KortexArm:
    arm = KortexArm(parse_arm_url("kortex://admin:admin@127.0.0.1:1?retries=1&udp_port=0"), connect=False)
    arm._router = DeadRouter()
    return arm


def test_a_second_failure_after_reconnecting_is_translated(monkeypatch) -> None:
    arm = offline_arm()
    monkeypatch.setattr(arm, "_reconnect", lambda: setattr(arm, "_router", DeadRouter()))
    with pytest.raises(ArmConnectionError) as info:
        arm._call("Base.GetArmState")
    assert isinstance(info.value, ArmError) and "connection reset" in str(info.value)
    arm.close()


def test_reconnect_waits_outside_the_lock(monkeypatch) -> None:
    arm = offline_arm()
    arm._router = None
    free_while_waiting = []

    def sleep(_s: float) -> None:
        got = []

        def other_thread() -> None:
            ok = arm._lock.acquire(timeout=0.5)
            got.append(ok)
            if ok:
                arm._lock.release()

        t = threading.Thread(target=other_thread)
        t.start()
        t.join()
        free_while_waiting.append(bool(got and got[0]))

    monkeypatch.setattr(kortex_arm.time, "sleep", sleep)
    with pytest.raises(ArmConnectionError, match="could not reconnect after 1 attempts"):
        arm._call("Base.GetArmState")
    assert free_while_waiting == [True]
    arm.close()
