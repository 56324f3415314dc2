import numpy as np
import pytest

from kortex_emulator.scene.render import Ball, CameraModel, Renderer, RenderOptions, Scene
from neucf_hw.beacons import BeaconKind, Visibility
from neucf_hw.camera.calibration import calibrate_from_corners
from neucf_hw.camera.detect import BeaconDetector, Detection
from neucf_hw.camera.tracking import BeaconTracker, TrackerConfig

FPS = 30.0


def det(kind: str, x: float, y: float) -> Detection:
    return Detection(BeaconKind(kind), (x * 10, y * 10), (x, y), 1000.0)


def run(tracker, script, t0=0.0, t1=1.0):
    """script(t) -> detections; returns [(t, states)] at FPS."""
    out = []
    for k in range(int(round((t1 - t0) * FPS))):
        t = t0 + k / FPS
        out.append((t, tracker.update(script(t), t)))
    return out


def test_appear_move_disappear_reappear():
    tr = BeaconTracker((52, 47))
    # appear at (10, 10), still for 1 s
    hist = run(tr, lambda t: [det("target", 10, 10)], 0.0, 1.0)
    assert all(len(s) == 1 and s[0].visibility is Visibility.STATIONARY for _, s in hist)
    bid = hist[0][1][0].id
    # moved by hand at 20 cm/s along x for 1 s: more than 5 % of 52 cm after ~0.13 s
    hist = run(tr, lambda t: [det("target", 10 + 20 * (t - 1.0), 10)], 1.0, 2.0)
    vis = [s[0].visibility for _, s in hist]
    first_moving = next(i for i, v in enumerate(vis) if v is Visibility.MOVING)
    assert 0.1 < first_moving / FPS < 0.2  # 2.6 cm / 20 cm/s = 0.13 s
    assert all(v is Visibility.MOVING for v in vis[first_moving:])
    assert all(s[0].id == bid for _, s in hist)
    # comes to rest at x = 30: stationary again after the settling time (0.5 s)
    hist = run(tr, lambda t: [det("target", 30, 10)], 2.0, 3.0)
    vis = [s[0].visibility for _, s in hist]
    assert vis[0] is Visibility.MOVING and vis[-1] is Visibility.STATIONARY
    assert 0.45 < vis.index(Visibility.STATIONARY) / FPS < 0.6
    # taken away at t = 3: still reported (last state) for 3 s, then disappeared
    hist = run(tr, lambda t: [], 3.0, 7.0)
    seen_last = hist[0][1][0].last_seen
    assert seen_last == pytest.approx(3.0 - 1 / FPS)
    for t, s in hist:
        assert s[0].table_cm == pytest.approx((30, 10))
        expect = Visibility.DISAPPEARED if t - seen_last >= 3.0 else Visibility.STATIONARY
        assert s[0].visibility is expect, t
    # reappears near where it was: same identity, stationary
    (_, s), *_ = run(tr, lambda t: [det("target", 31, 10.5)], 7.0, 7.1)
    assert len(s) == 1 and s[0].id == bid and s[0].visibility is Visibility.STATIONARY
    assert s[0].last_seen == pytest.approx(7.0)


def test_small_jitter_and_y_threshold():
    tr = BeaconTracker((52, 47))
    rng = np.random.default_rng(0)
    hist = run(tr, lambda t: [det("stop", 20 + rng.normal(0, 0.2), 20 + rng.normal(0, 0.2))], 0, 2)
    assert all(s[0].visibility is Visibility.STATIONARY for _, s in hist)
    # y threshold is 5 % of 47 = 2.35 cm: 2.2 cm does not count as moving, 2.5 cm does
    tr.update([det("stop", 20, 22.2)], 2.0)
    assert tr.states()[0].visibility is Visibility.STATIONARY
    tr.update([det("stop", 20, 22.5)], 2.05)
    assert tr.states()[0].visibility is Visibility.MOVING


def test_identities_with_two_beacons_per_colour_crossing_kinds():
    tr = BeaconTracker((52, 47))
    s = tr.update([det("target", 10, 10), det("target", 40, 10), det("stop", 25, 30)], 0.0)
    ids = {(x.kind, round(x.table_cm[0])): x.id for x in s}
    assert len(set(ids.values())) == 3
    # both targets slide 1 cm per frame toward each other for 10 frames; order of detections swapped
    for k in range(1, 11):
        s = tr.update([det("target", 40 - k, 10), det("stop", 25, 30), det("target", 10 + k, 10)], k / FPS)
    by_id = {x.id: x for x in s}
    assert by_id[ids[(BeaconKind.TARGET, 10)]].table_cm == pytest.approx((20, 10))
    assert by_id[ids[(BeaconKind.TARGET, 40)]].table_cm == pytest.approx((30, 10))
    assert by_id[ids[(BeaconKind.STOP, 25)]].kind is BeaconKind.STOP


def test_far_reappearance_gets_new_id_and_old_is_forgotten():
    tr = BeaconTracker((52, 47), TrackerConfig(forget_after_s=5.0))
    a = tr.update([det("target", 5, 5)], 0.0)[0].id
    tr.update([], 3.5)
    s = tr.update([det("target", 45, 40)], 4.0)
    assert {x.id for x in s} == {a, a + 1}
    assert next(x for x in s if x.id == a).visibility is Visibility.DISAPPEARED
    s = tr.update([det("target", 45, 40)], 9.0)
    assert [x.id for x in s] == [a + 1]


def test_time_must_not_go_back():
    tr = BeaconTracker()
    tr.update([], 1.0)
    with pytest.raises(ValueError, match="backwards"):
        tr.update([], 0.5)


def test_tracking_rendered_sequence():
    """End to end: rendered frames -> detector -> tracker, a ball placed, moved and removed."""
    cam = CameraModel(yaw_deg=5)
    r = Renderer(cam, options=RenderOptions(noise_sigma=4, shadows=True, seed=9))
    corners = cam.project(np.array([[0, 0, 0], [52, 0, 0], [52, 47, 0.0]]))
    detector = BeaconDetector(calibrate_from_corners(corners, focal_px=cam.fx))
    tr = BeaconTracker((52, 47))
    fps = 10.0
    timeline = []
    for k in range(70):
        t = k / fps
        balls = [Ball("stop", 40, 30)]
        if 0.5 <= t < 1.5:
            balls.append(Ball("target", 10, 10))
        elif 1.5 <= t < 2.5:
            balls.append(Ball("target", 10 + 20 * (t - 1.5), 10))
        elif 2.5 <= t < 3.0:
            balls.append(Ball("target", 30, 10))
        states = tr.update(detector.detect(r.render(Scene(beacons=balls)).image), t)
        timeline.append((t, {s.kind: s for s in states}))
    target_vis = [(t, s[BeaconKind.TARGET].visibility) for t, s in timeline if BeaconKind.TARGET in s]
    assert target_vis[0][0] == pytest.approx(0.5)
    assert any(v is Visibility.MOVING for t, v in target_vis if 1.5 < t < 2.5)
    assert all(v is Visibility.STATIONARY for t, v in target_vis if t < 1.5)
    # last seen at 2.9; disappeared from 5.9 on
    assert all(v is not Visibility.DISAPPEARED for t, v in target_vis if t < 5.85)
    assert all(v is Visibility.DISAPPEARED for t, v in target_vis if t > 5.95)
    assert all(s[BeaconKind.STOP].visibility is Visibility.STATIONARY for _, s in timeline)
    assert len({s[BeaconKind.STOP].id for _, s in timeline}) == 1
