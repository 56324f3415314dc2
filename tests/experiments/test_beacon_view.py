"""What the controllers see of the camera's beacons on the lab path: the camera's clock moved to the
world's (``CameraClock``) and the arm's occlusion (``BeaconView``)."""
from __future__ import annotations

import pytest

from neucf_hw.beacons import BeaconKind, BeaconState, Visibility
from neucf_hw.experiments.beacon_view import STALE_S, BeaconView
from neucf_hw.experiments.world import CameraClock

BASE_CM = (26.0, -8.5)
BALL_CM = (27.0, 35.0)
FRAME_S = 1.0 / 15


def ball(last_seen: float, visibility: Visibility = Visibility.STATIONARY) -> BeaconState:
    return BeaconState(id=1, kind=BeaconKind.TARGET, visibility=visibility, pixel=(0.0, 0.0), table_cm=BALL_CM,
                       last_seen=last_seen)


def test_a_detection_keeps_the_world_time_of_the_frame_it_was_made_in() -> None:
    clock = CameraClock()
    first = clock([ball(100.0)], frame_t=100.0, now=5.010)
    world_t = first[0].last_seen
    assert world_t == pytest.approx(5.010)
    # the next frames do not see it again; they arrive with other delays (under load, by ms)
    for k, delay in enumerate((0.013, 0.009, 0.021), start=1):
        later = clock([ball(100.0)], frame_t=100.0 + k * FRAME_S, now=5.0 + k * FRAME_S + delay)
        assert later[0].last_seen == world_t  # not moved by the later frames' delays
    seen_again = clock([ball(100.0 + 4 * FRAME_S)], frame_t=100.0 + 4 * FRAME_S, now=5.0 + 4 * FRAME_S + 0.012)
    assert seen_again[0].last_seen == pytest.approx(5.0 + 4 * FRAME_S + 0.012)


def test_a_removed_ball_stays_removed_when_the_arm_comes_over_its_place() -> None:
    """The lab path's switch_1 under load: the target is taken away while the tool is 10 cm short of
    it; the camera's frames keep coming (with jittering delays) and no longer see it. It is dropped
    as removed while still clear of the arm; the tool then comes within the occlusion band of its
    old place, and it must not come back as "hidden under the arm" (the arm reached for it)."""
    clock, view = CameraClock(), BeaconView()
    removed_at = 3.6  # camera clock = world clock here, apart from each frame's arrival delay
    dropped_at = None
    for k in range(60):  # 4 s of frames, the tool closing in at 7.5 cm/s
        frame_t = removed_at + k * FRAME_S
        now = frame_t + 0.010 + (0.001 if k % 2 else -0.001) * (k % 5)
        tool = (27.0, 24.5 + min(7.5 * k * FRAME_S, 5.5))
        states = clock([ball(removed_at, Visibility.STATIONARY if k * FRAME_S < 3.0 else Visibility.DISAPPEARED)],
                       frame_t, now)
        seen = [b.id for b in view(states, now, (BASE_CM, tool))]
        if k == 0:
            assert seen == [1]
        if dropped_at is None and not seen:
            dropped_at = now
        if dropped_at is not None:
            assert seen == [], f"back at {now:.3f} s, tool at {tool}"
    assert dropped_at is not None and dropped_at - removed_at <= STALE_S + 2 * FRAME_S


def test_a_ball_the_arm_covers_is_held_while_hidden() -> None:
    """The occlusion hold itself: a ball the tool reaches is hidden by it, and stays (where it was
    last seen clear of the arm) although the camera no longer sees it."""
    clock, view = CameraClock(), BeaconView()
    last = 0.0
    for k in range(90):  # 6 s: seen until the tool covers it, then not
        t = k * FRAME_S
        tool = (27.0, min(20.0 + 5.0 * t, 35.0))
        if tool[1] < 30.0:
            last = t
        states = clock([ball(last, Visibility.STATIONARY if t - last < 3.0 else Visibility.DISAPPEARED)], t, t + 0.01)
        out = view(states, t + 0.01, (BASE_CM, tool))
        assert [b.id for b in out] == [1] and out[0].table_cm == BALL_CM and out[0].present
