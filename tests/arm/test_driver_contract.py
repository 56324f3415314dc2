"""The ArmDriver contract: one suite, run against the lockstep emulator always and against a real
Gen3-lite when NEUCF_ARM_URL is set (TestRealArm; small, slow motions inside the table only).

Tracking (issue "must show"): a 20 cm straight move and a circle of 10 cm DIAMETER (radius 5 cm),
each followed through the driver (move_to / follow_path with 36 points, and set_velocity streamed at
40 Hz from a feed-forward + proportional tracking law); each ends within 2 mm of its target and the
tool speed sampled from feedback never exceeds 25 cm/s. On a real arm the same tests run scaled
down (``rig.scale``) and slower.
"""
from __future__ import annotations

import math
import os
import time

import pytest

from arm_rig import HOME_DEG, LockstepEmulatorRig, RealArmRig, Rig, angle_diff_deg
from free_ports import free_port
from neucf_hw.arm import (ArmCommandError, ArmConnectionError, ArmFaultError, ArmSessionError, FeedbackSample,
                          open_arm, parse_arm_url)
from neucf_hw.arm.kortex_arm import KortexArm

CENTRE = (26.0, 23.5)
TOL_CM = 0.2  # 2 mm
SPEED_LIMIT = 25.0
SPEED_TOL = 0.01  # cm/s: feedback is float32 (about 3e-8 m per sample at 0.3 m)
RATE_HZ = 40.0


def dist(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def min_jerk(tau: float) -> tuple[float, float]:
    """s(tau) and ds/dtau of the minimum-jerk profile on [0, 1]."""
    tau = min(max(tau, 0.0), 1.0)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5, 30 * tau**2 - 60 * tau**3 + 30 * tau**4


def report(name: str, log: "SpeedLog", end_error_cm: float, **extra: float) -> None:
    """Measured numbers, shown with ``pytest -s``."""
    more = "".join(f", {k} {v:.2f}" for k, v in extra.items())
    print(f"\n{name}: end error {end_error_cm * 10:.3f} mm, peak speed {log.max_twist_speed:.3f} cm/s (twist), "
          f"{log.max_diff_speed:.3f} cm/s (positions){more}")


class SpeedLog:
    """Tool speed from feedback: the measured twist, and finite differences of positions."""

    def __init__(self) -> None:
        self.samples: list[FeedbackSample] = []
        self.times: list[float] = []

    def add(self, fb: FeedbackSample, t: float) -> None:
        self.samples.append(fb)
        self.times.append(t)

    @property
    def max_twist_speed(self) -> float:
        return max(s.speed_cm_s for s in self.samples)

    @property
    def max_diff_speed(self) -> float:
        out = 0.0
        for (a, ta), (b, tb) in zip(zip(self.samples, self.times), zip(self.samples[1:], self.times[1:])):
            if tb > ta:
                out = max(out, dist(a.position_cm, b.position_cm) / (tb - ta))
        return out


class DriverContract:
    """Subclasses provide the ``rig`` fixture (class scope) and ``streamed_twist``."""

    scale = 1.0  # motion size factor (real arm: smaller)
    speed = 20.0  # cm/s for positioning moves

    @pytest.fixture
    def arm(self, rig: Rig):
        driver = rig.open()
        rig.reset(driver)
        yield driver
        rig.reset(driver)
        driver.close()

    # ----------------------------------------------------------- lifecycle
    def test_context_manager_closes_session(self, rig: Rig) -> None:
        with rig.open() as arm:
            assert arm.arm_state().startswith("ARMSTATE_")
        with pytest.raises(ArmConnectionError, match="closed"):
            arm.pose()
        arm.close()  # idempotent

    def test_info_is_gen3_lite(self, arm) -> None:
        info = arm.info()
        assert info.is_gen3_lite, info
        assert info.model == "MODEL_ID_L31" and info.degrees_of_freedom == 6 and info.actuator_count == 6

    def test_limits_read_back(self, arm) -> None:
        lim = arm.limits()
        assert 0 < lim.twist_linear_m_s <= 0.25 + 1e-6
        assert lim.twist_angular_deg_s > 0
        assert len(lim.joint_speeds_deg_s) == 6 and all(v > 0 for v in lim.joint_speeds_deg_s)
        assert len(lim.joint_accelerations_deg_s2) == 6 and all(v > 0 for v in lim.joint_accelerations_deg_s2)

    def test_arm_state_and_servoing_mode(self, arm) -> None:
        assert arm.arm_state() == "ARMSTATE_SERVOING_READY"
        assert arm.servoing_mode() == "SINGLE_LEVEL_SERVOING"

    def test_readings_consistent(self, rig: Rig, arm) -> None:
        pose = arm.pose()
        assert len(pose) == 6
        x, y = arm.position_cm()
        assert (x, y) == pytest.approx(arm.table.to_table(pose[0], pose[1]), abs=0.05)
        joints = arm.joint_angles()
        assert len(joints) == 6 and all(0 <= a < 360 for a in joints)
        fb = arm.feedback()
        assert dist(fb.position_cm, (x, y)) < 0.05
        assert fb.tool_pose[:3] == pytest.approx(pose[:3], abs=5e-4)
        assert all(angle_diff_deg(a, b) < 0.05 for a, b in zip(fb.joints_deg, joints))

    # -------------------------------------------------------------- motion
    def test_home(self, rig: Rig, arm) -> None:
        result = rig.run_blocking(arm.home, max_s=30.0)
        assert result.ok, result
        if rig.is_emulator:
            joints = arm.joint_angles()
            errors = [angle_diff_deg(a, b) for a, b in zip(joints, HOME_DEG)]
            assert max(errors) < 0.1, (joints, errors)

    def test_move_to_table_point(self, rig: Rig, arm) -> None:
        for target in ((CENTRE[0] + 4 * self.scale, CENTRE[1] - 3 * self.scale),
                       (CENTRE[0] - 3 * self.scale, CENTRE[1] + 2 * self.scale)):
            assert rig.go_to(arm, *target, speed_cm_s=self.speed).ok
            fb = rig.settle(arm)
            assert dist(fb.position_cm, target) < TOL_CM, (fb.position_cm, target)

    def test_follow_path(self, rig: Rig, arm) -> None:
        assert rig.go_to(arm, *CENTRE, speed_cm_s=self.speed).ok
        h = 3.0 * self.scale
        points = [(CENTRE[0] + h, CENTRE[1]), (CENTRE[0] + h, CENTRE[1] + h), (CENTRE[0], CENTRE[1] + h), CENTRE]
        arm.follow_path(points, speed_cm_s=self.speed / 2, wait=False)
        seen: list[tuple[float, float]] = []
        result = rig.run_motion(arm, max_s=30.0, dt=0.01, on_step=lambda fb: seen.append(fb.position_cm))
        assert result.ok, result
        for p in points:  # every waypoint was passed (zero blending: reached)
            assert min(dist(p, q) for q in seen) < TOL_CM, p
        assert dist(rig.settle(arm).position_cm, points[-1]) < TOL_CM

    def test_track_follows_a_moving_reference(self, rig: Rig, arm) -> None:
        """Position streaming at 40 Hz: a 10 cm circle at 3 cm/s, then the reference holds still."""
        r, speed = 5.0 * self.scale, 3.0 * self.scale
        cx, cy = CENTRE
        assert rig.go_to(arm, cx + r, cy, speed_cm_s=self.speed).ok
        w = speed / r
        errors = []
        steps = int(2 * math.pi / w * RATE_HZ)
        for k in range(steps + int(RATE_HZ)):
            a = w * min(k, steps) / RATE_HZ
            ref = (cx + r * math.cos(a), cy + r * math.sin(a))
            ff = (-speed * math.sin(a), speed * math.cos(a)) if k < steps else (0.0, 0.0)
            fb = arm.feedback()
            if k > RATE_HZ / 2:
                errors.append(dist(fb.position_cm, ref))
            sent = arm.track(*ref, *ff)
            assert math.hypot(*sent) <= SPEED_LIMIT
            rig.advance(1 / RATE_HZ)
        arm.stop()
        end = rig.settle(arm).position_cm
        print(f"track: circle r={r:.1f} cm at {speed:.1f} cm/s: max error {max(errors) * 10:.2f} mm, "
              f"end error {dist(end, ref) * 10:.2f} mm")
        assert max(errors) < 0.5  # 5 mm while moving
        assert dist(end, ref) < TOL_CM

    def test_track_keeps_the_reference_on_the_table(self, rig: Rig, arm) -> None:
        assert rig.go_to(arm, 3.0, 3.0, speed_cm_s=self.speed).ok
        sent = arm.track(-20.0, -20.0)  # a reference off the table: clipped to the margin
        assert sent[0] <= 0.0 and sent[1] <= 0.0 and math.hypot(*sent) <= 4.0 * math.hypot(2.0, 2.0) + 1e-6
        arm.stop()

    def test_track_closes_its_loop_on_the_sample_the_reference_was_made_from(self, rig: Rig, arm) -> None:
        """A controller's "hold where the hand is" adds nothing, whatever the arm did since."""
        assert rig.go_to(arm, *CENTRE, speed_cm_s=self.speed).ok
        here = arm.feedback().position_cm
        arm.set_velocity(1.0, 0.0)
        rig.advance(0.2)  # the tool moves on, newer samples arrive
        assert arm.feedback().position_cm != here
        assert arm.track(*here, 0.0, 0.0, measured_cm=here) == (0.0, 0.0)
        sent = arm.track(here[0] + 0.1, here[1], measured_cm=here)
        assert sent == pytest.approx((arm.track_gain_per_s * 0.1, 0.0), abs=1e-9)
        arm.stop()

    def test_set_velocity_stream_and_stop(self, rig: Rig, arm) -> None:
        assert rig.go_to(arm, *CENTRE, speed_cm_s=self.speed).ok
        v = 5.0 * self.scale
        start = arm.feedback().position_cm
        for k in range(int(RATE_HZ)):  # 1 s at 40 Hz; the command monitor ramps the step at 50 cm/s^2
            sent = arm.set_velocity(v, 0.0)
            assert sent[0] == pytest.approx(min(v, 1.25 * (k + 1)), rel=0.02) and sent[1] == 0.0
            rig.advance(1 / RATE_HZ)
        fb = arm.feedback()
        assert fb.velocity_cm_s[0] == pytest.approx(v, rel=0.1) and abs(fb.velocity_cm_s[1]) < 0.1 * v
        arm.stop()
        t0 = rig.now()
        fb = rig.settle(arm, max_s=2.0)
        assert fb.speed_cm_s < 0.05 and rig.now() - t0 < 1.0
        moved = fb.position_cm[0] - start[0]
        assert 0.8 * v < moved < 1.3 * v, moved  # about 1 s at v, plus ramps

    def test_watchdog_stops_the_arm(self, rig: Rig) -> None:
        with rig.open(watchdog_ms=100) as arm:
            rig.reset(arm)
            assert rig.go_to(arm, *CENTRE, speed_cm_s=self.speed).ok
            v = 5.0 * self.scale
            for _ in range(20):
                arm.set_velocity(0.0, v)
                rig.advance(1 / RATE_HZ)
            at_silence = arm.feedback().position_cm
            time.sleep(0.4)  # no commands: the watchdog (100 ms) must stop the arm
            rig.advance(1.5)
            fb = rig.settle(arm, max_s=1.0)
            assert fb.speed_cm_s < 0.05
            # Without the stop the tool would have gone on 1.5 s at v (and 0.4 s more on a real arm).
            assert fb.position_cm[1] - at_silence[1] < 0.4 * 1.5 * v, (fb.position_cm, at_silence)
            rig.reset(arm)

    def test_estop_refuses_until_clear_faults(self, rig: Rig, arm) -> None:
        assert rig.go_to(arm, *CENTRE, speed_cm_s=self.speed).ok
        arm.move_to(CENTRE[0], CENTRE[1] + 5 * self.scale, speed_cm_s=self.speed / 2, wait=False)
        rig.advance(0.3)
        arm.estop()
        result = arm.wait_motion(timeout_s=2.0)
        assert not result.ok and result.event == "abort"
        assert arm.arm_state() == "ARMSTATE_IN_FAULT"
        rig.advance(0.2)
        assert arm.feedback().speed_cm_s < 0.05
        for command in (lambda: arm.move_to(*CENTRE), lambda: arm.set_velocity(1.0, 0.0)):
            with pytest.raises(ArmFaultError) as info:
                command()
            assert info.value.sub_code_name in ("ROBOT_IN_FAULT", "ROBOT_IN_EMERGENCY_STOP")
            assert "clear_faults" in str(info.value)
        arm.clear_faults()
        assert arm.arm_state() == "ARMSTATE_SERVOING_READY"
        assert rig.go_to(arm, *CENTRE, speed_cm_s=self.speed).ok
        assert dist(rig.settle(arm).position_cm, CENTRE) < TOL_CM

    # ------------------------------------------------------- refusals
    def test_refused_outside_table(self, rig: Rig, arm) -> None:
        before = arm.feedback().position_cm
        for x, y in ((-5.0, 10.0), (26.0, 46.5), (60.0, 20.0), (math.nan, 3.0)):
            with pytest.raises(ArmCommandError) as info:
                arm.move_to(x, y)
            assert info.value.sub_code_name in ("CONTROL_OUTSIDE_WORKSPACE", "INVALID_PARAM")
        with pytest.raises(ArmCommandError) as info:
            arm.follow_path([CENTRE, (26.0, 50.0)])
        assert info.value.sub_code_name == "CONTROL_OUTSIDE_WORKSPACE" and "path point 1" in str(info.value)
        rig.advance(0.5)
        assert dist(arm.feedback().position_cm, before) < 0.05

    def test_refused_large_speed(self, rig: Rig, arm) -> None:
        before = arm.feedback().position_cm
        for command in (lambda: arm.move_to(*CENTRE, speed_cm_s=25.5),
                        lambda: arm.follow_path([CENTRE], speed_cm_s=30.0)):
            with pytest.raises(ArmCommandError) as info:
                command()
            assert info.value.sub_code_name == "CONTROL_LARGE_SPEED"
            assert "25" in str(info.value)
        rig.advance(0.5)
        assert dist(arm.feedback().position_cm, before) < 0.05

    def test_set_velocity_above_limit_is_scaled(self, rig: Rig, arm) -> None:
        assert rig.go_to(arm, CENTRE[0] - 12 * self.scale, CENTRE[1] - 12 * self.scale, speed_cm_s=self.speed).ok
        with rig.open(accel_limit_cm_s2=0) as raw:  # the command monitor off: the cap alone
            sent = raw.set_velocity(30.0, 40.0)  # 50 cm/s asked
            raw.stop()
        assert sent == pytest.approx((15.0, 20.0))  # 25 cm/s, direction kept
        if not rig.is_emulator:
            arm.stop()
            return  # a real arm is not driven at the limit
        log = SpeedLog()
        for _ in range(40):  # 1 s: 15 cm along +x, 20 cm along +y
            arm.set_velocity(30.0, 40.0)
            rig.advance(1 / RATE_HZ)
            log.add(arm.feedback(), rig.now())
        arm.stop()
        assert 24.0 < log.max_twist_speed <= SPEED_LIMIT + SPEED_TOL
        assert log.max_diff_speed <= SPEED_LIMIT + SPEED_TOL
        vx, vy = log.samples[-1].velocity_cm_s
        assert math.atan2(vy, vx) == pytest.approx(math.atan2(4, 3), abs=0.02)

    # ------------------------------------------------------- feedback
    def test_feedback_samples_are_timestamped(self, rig: Rig, arm) -> None:
        t0 = time.monotonic()
        fb = arm.feedback()
        assert t0 <= fb.t <= time.monotonic()
        assert len(fb.tool_pose) == 6 and len(fb.tool_twist) == 6 and len(fb.joints_deg) == 6
        assert fb.arm_state != 0
        samples = list(arm.iter_feedback(rate_hz=200, duration_s=0.25))
        assert 10 <= len(samples) <= 60, len(samples)
        assert all(b.t > a.t for a, b in zip(samples, samples[1:]))
        with pytest.raises(ValueError):
            next(arm.iter_feedback(rate_hz=2000))
        got: list[FeedbackSample] = []
        cancel = arm.on_feedback(got.append, rate_hz=100)
        time.sleep(0.3)
        cancel()
        n = len(got)
        assert 5 <= n <= 40, n
        time.sleep(0.1)
        assert len(got) == n  # nothing after cancel
        assert all(b.t > a.t for a, b in zip(got, got[1:]))

    # ------------------------------------------------------ connection
    def test_wrong_credentials(self, rig: Rig) -> None:
        url = parse_arm_url(rig.url)
        bad = rig.url.replace(f"{url.username}:{url.password}@", f"{url.username}:not-{url.password}@", 1)
        assert bad != rig.url
        with pytest.raises(ArmSessionError) as info:
            open_arm(bad)
        assert info.value.sub_code_name == "INVALID_PASSWORD"
        assert "password" in str(info.value)

    # ------------------------------------------------------- tracking
    def _stream_track(self, rig: Rig, arm, ref, duration: float, target) -> SpeedLog:
        """Stream set_velocity at 40 Hz: v = v_ref(t) + K (p_ref(t) - p); then hold the target."""
        gain = 4.0
        log = SpeedLog()
        t0 = rig.now()
        while True:
            t = rig.now() - t0
            fb = arm.feedback()
            log.add(fb, rig.now())
            (px, py), (vx, vy) = ref(t)
            ex, ey = px - fb.position_cm[0], py - fb.position_cm[1]
            if t > duration and math.hypot(ex, ey) < 0.03:
                break
            assert t < duration + 3.0, f"did not converge: error {math.hypot(ex, ey):.3f} cm"
            sent = arm.set_velocity(vx + gain * ex, vy + gain * ey)
            assert math.hypot(*sent) <= SPEED_LIMIT + 1e-9
            rig.advance(1 / RATE_HZ)
        arm.stop()
        fb = rig.settle(arm)
        log.add(fb, rig.now())
        assert dist(fb.position_cm, target) < TOL_CM, (fb.position_cm, target)
        return log

    def test_tracking_straight_20cm_move_to(self, rig: Rig, arm) -> None:
        length, speed = 20.0 * self.scale, (25.0 if rig.is_emulator else 5.0)
        start, target = (CENTRE[0], CENTRE[1] - length / 2), (CENTRE[0], CENTRE[1] + length / 2)
        assert rig.go_to(arm, *start, speed_cm_s=self.speed).ok
        log = SpeedLog()
        arm.move_to(*target, speed_cm_s=speed, wait=False)
        assert rig.run_motion(arm, max_s=30.0, dt=0.005, on_step=lambda fb: log.add(fb, rig.now())).ok
        fb = rig.settle(arm)
        off_line = max(abs(s.position_cm[0] - start[0]) for s in log.samples)
        report("straight 20 cm, move_to", log, dist(fb.position_cm, target), off_line_mm=off_line * 10)
        assert dist(fb.position_cm, target) < TOL_CM
        assert log.max_twist_speed <= SPEED_LIMIT + SPEED_TOL and log.max_diff_speed <= SPEED_LIMIT + SPEED_TOL
        assert off_line < TOL_CM  # straight

    def test_tracking_straight_20cm_streamed(self, rig: Rig, arm, streamed_twist) -> None:
        length = 20.0 * self.scale
        duration = 1.7 if rig.is_emulator else 6.0  # peak reference speed 1.875 L / T: 22 cm/s here
        start, target = (CENTRE[0] + length / 2, CENTRE[1] - 5), (CENTRE[0] - length / 2, CENTRE[1] - 5)
        assert rig.go_to(arm, *start, speed_cm_s=self.speed).ok

        def ref(t: float):
            s, ds = min_jerk(t / duration)
            return ((start[0] + s * (target[0] - start[0]), start[1]),
                    (ds / duration * (target[0] - start[0]) if t < duration else 0.0, 0.0))

        log = self._stream_track(rig, arm, ref, duration, target)
        report("straight 20 cm, streamed 40 Hz", log, dist(log.samples[-1].position_cm, target),
               off_line_mm=10 * max(abs(s.position_cm[1] - start[1]) for s in log.samples))
        assert log.max_twist_speed <= SPEED_LIMIT + SPEED_TOL and log.max_diff_speed <= SPEED_LIMIT + SPEED_TOL
        assert log.max_twist_speed > 0.8 * 1.875 * length / duration  # it did move at speed
        assert max(abs(s.position_cm[1] - start[1]) for s in log.samples) < TOL_CM

    def _circle(self) -> tuple[float, tuple[float, float]]:
        radius = 5.0 * self.scale  # 10 cm diameter
        return radius, (CENTRE[0] + radius, CENTRE[1])

    def test_tracking_circle_10cm_diameter_streamed(self, rig: Rig, arm, streamed_twist) -> None:
        radius, start = self._circle()
        # peak speed 1.875 * 2 pi r / T = 11.8 cm/s; centripetal 28 cm/s^2, inside the 50 cm/s^2 twist limit
        duration = 5.0 if rig.is_emulator else 12.0
        assert rig.go_to(arm, *start, speed_cm_s=self.speed).ok

        def ref(t: float):
            s, ds = min_jerk(t / duration)
            a, w = 2 * math.pi * s, (2 * math.pi * ds / duration if t < duration else 0.0)
            return ((CENTRE[0] + radius * math.cos(a), CENTRE[1] + radius * math.sin(a)),
                    (-radius * w * math.sin(a), radius * w * math.cos(a)))

        log = self._stream_track(rig, arm, ref, duration, start)
        radial = max(abs(dist(s.position_cm, CENTRE) - radius) for s in log.samples)
        report("circle 10 cm diameter, streamed 40 Hz", log, dist(log.samples[-1].position_cm, start),
               radial_mm=radial * 10)
        assert log.max_twist_speed <= SPEED_LIMIT + SPEED_TOL and log.max_diff_speed <= SPEED_LIMIT + SPEED_TOL
        assert radial < 0.7, radial  # stays within 7 mm of the circle (measured: 5.7 mm, gain 4 /s)
        angles = [math.atan2(s.position_cm[1] - CENTRE[1], s.position_cm[0] - CENTRE[0]) for s in log.samples]
        swept = sum((b - a + math.pi) % (2 * math.pi) - math.pi for a, b in zip(angles, angles[1:]))
        assert swept == pytest.approx(2 * math.pi, abs=0.1)  # one full turn

    def test_tracking_circle_10cm_diameter_follow_path(self, rig: Rig, arm) -> None:
        radius, start = self._circle()
        assert rig.go_to(arm, *start, speed_cm_s=self.speed).ok
        # 12 points: the emulator plans waypoint lists slowly (36 points take > 5 s of wall time)
        points = [(CENTRE[0] + radius * math.cos(a), CENTRE[1] + radius * math.sin(a))
                  for a in (2 * math.pi * k / 12 for k in range(1, 13))]
        log = SpeedLog()
        arm.follow_path(points, speed_cm_s=self.speed, blending_radius_cm=0.5 * self.scale, wait=False)
        assert rig.run_motion(arm, max_s=60.0, dt=0.01, on_step=lambda fb: log.add(fb, rig.now())).ok
        fb = rig.settle(arm)
        radial = max(abs(dist(s.position_cm, CENTRE) - radius) for s in log.samples)
        report("circle 10 cm diameter, follow_path 12 points", log, dist(fb.position_cm, points[-1]),
               radial_mm=radial * 10)
        assert dist(fb.position_cm, points[-1]) < TOL_CM
        assert log.max_twist_speed <= SPEED_LIMIT + SPEED_TOL and log.max_diff_speed <= SPEED_LIMIT + SPEED_TOL
        assert radial < 0.3, radial


class TestEmulator(DriverContract):
    @pytest.fixture(scope="class")
    @classmethod
    def rig(cls):
        r = LockstepEmulatorRig()
        yield r
        r.close()

    @pytest.fixture
    def streamed_twist(self) -> None:
        return None

    def test_spin_option_reaches_both_routers(self, rig: Rig) -> None:
        with rig.open(spin_us=300) as arm:
            routers = [r for r in (arm._router, arm._udp_router) if r is not None]
            assert routers and all(r.spin_s == pytest.approx(300e-6) for r in routers)
            assert len(arm.pose()) == 6 and arm.feedback().frame_id >= 0

    def test_streamed_twist_accelerates_near_the_limit(self, rig: Rig, arm) -> None:
        """A ramp of twists at 40 Hz (50 cm/s^2 asked) must reach 10 cm/s in 0.4 s: a new twist keeps
        the acceleration the arm already has."""
        assert rig.go_to(arm, CENTRE[0] + 10, CENTRE[1], speed_cm_s=self.speed).ok
        for k in range(1, 17):
            arm.set_velocity(-min(1.25 * k, 12.0), 0.0)
            rig.advance(1 / RATE_HZ)
        assert arm.feedback().speed_cm_s > 10.0


@pytest.mark.real_arm
@pytest.mark.skipif(not os.environ.get("NEUCF_ARM_URL"), reason="NEUCF_ARM_URL is not set (no real arm)")
class TestRealArm(DriverContract):
    scale = 0.3
    speed = 5.0

    @pytest.fixture
    def streamed_twist(self) -> None:
        return None

    @pytest.fixture(scope="class")
    @classmethod
    def rig(cls):
        r = RealArmRig(os.environ["NEUCF_ARM_URL"])
        yield r
        r.close()


# ------------------------------------------------------------------- without an arm
def test_wrong_port_fails_fast() -> None:
    t0 = time.monotonic()
    with pytest.raises(ArmConnectionError) as info:
        open_arm(f"kortex://admin:admin@127.0.0.1:{free_port()}?udp_port=0&rpc_timeout_s=2")
    assert time.monotonic() - t0 < 2.5
    assert "127.0.0.1" in str(info.value) and info.value.sub_code_name == "DEVICE_DISCONNECTED"


def test_safety_checks_happen_before_sending() -> None:
    """With no connection at all, unsafe commands are refused by the driver itself; a safe one would
    have to reach the network (and fails with a connection error)."""
    url = parse_arm_url(f"kortex://admin:admin@127.0.0.1:{free_port()}?udp_port=0&retries=0")
    arm = KortexArm(url, connect=False)
    try:
        with pytest.raises(ArmCommandError) as info:
            arm.move_to(-1.0, 10.0)
        assert info.value.sub_code_name == "CONTROL_OUTSIDE_WORKSPACE"
        with pytest.raises(ArmCommandError) as info:
            arm.move_to(*CENTRE, speed_cm_s=26.0)
        assert info.value.sub_code_name == "CONTROL_LARGE_SPEED"
        with pytest.raises(ArmCommandError) as info:
            arm.follow_path([CENTRE, (0.5, 3.0)])
        assert info.value.sub_code_name == "CONTROL_OUTSIDE_WORKSPACE"
        with pytest.raises(ArmConnectionError):
            arm.move_to(*CENTRE)
    finally:
        arm.close()


@pytest.mark.parametrize("query, message", [("bogus=1", "unknown option 'bogus'"),
                                            ("watchdog_ms=fast", "not a valid int"),
                                            ("watchdog_ms=5", "outside"),
                                            ("udp_port=1&udp_port=2", "twice")])
def test_open_arm_validates_url_options(query: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        open_arm(f"kortex://admin:admin@127.0.0.1:{free_port()}?{query}")
