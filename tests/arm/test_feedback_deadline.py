"""``feedback(deadline_s)``: a cyclic loop's sample comes within its deadline or raises
ArmTimeoutError at once; it is never fetched again over TCP after the deadline."""
from __future__ import annotations

import time

import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.arm import ArmTimeoutError, open_arm
from neucf_hw.kortex.ids import uid

REFRESH_FEEDBACK = uid("BaseCyclic.RefreshFeedback")


@pytest.fixture
def emu():
    with Emulator(loopback_config(scene_port=None)) as emulator:
        yield emulator


def test_a_sample_within_the_deadline(emu):
    with open_arm(emu.url) as arm:
        sample = arm.feedback(deadline_s=1.0)
        assert sample.position_cm == pytest.approx(arm.position_cm(), abs=1e-3)


def test_a_late_reply_raises_at_the_deadline_without_a_tcp_retry(emu):
    served = emu.table.handlers[REFRESH_FEEDBACK]
    calls = []

    def slow(conn, msg):
        calls.append(conn.kind)
        time.sleep(0.3)
        return served(conn, msg)

    emu.table.handlers[REFRESH_FEEDBACK] = slow
    with open_arm(emu.url) as arm:
        t0 = time.monotonic()
        with pytest.raises(ArmTimeoutError) as err:
            arm.feedback(deadline_s=0.02)
        assert time.monotonic() - t0 < 0.25
        assert "RefreshFeedback" in str(err.value)
        time.sleep(0.4)
        assert calls == ["udp"]  # no TCP fallback after the deadline
        assert arm.feedback(deadline_s=1.0).frame_id > 0  # the UDP path still works


def test_without_udp_the_deadline_applies_over_tcp(emu):
    with open_arm(emu.url.split("?")[0] + "?udp_port=0") as arm:
        assert arm.feedback(deadline_s=1.0).frame_id > 0
        with pytest.raises(ValueError, match="deadline"):
            arm.feedback(deadline_s=0.0)
