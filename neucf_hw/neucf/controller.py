"""NeuCF controller: beacon states + end-effector state in, planar velocity command out.

Loop idiom (call at the control rate, e.g. every 25 ms):

    ctrl = NeuCFController(NeuCFParams(), seed=1)
    out = ctrl.step(beacons, EndEffectorState(position_cm=(x, y), velocity_cm_s=(vx, vy)), t)

Each call syncs the internal plant's position to the measured one, runs as many field/plant steps
as the clock needs, and returns the internal plant's mean velocity over them after the arm-feasibility
governor (governor.py; real cm/s, capped at max_speed_cm_s with the direction kept). See MODEL.md for
the model and every choice made here.
"""
from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from ..beacons import BeaconKind, BeaconState
from .architecture import NeuCFFields, TargetCue
from .governor import braking_envelope, rate_limit, unload
from .guard import guard_command
from .horizon import PlanClocks, gains_at
from .params import NeuCFParams
from .phases import Evidence, MotorState, PhaseRules, next_motor_state, reached
from .plant import ACT, FORCE, GOAL, POS, VEL, plant_matrices
from .policy import (
    ControllerGains,
    blended_command,
    costs_to_go,
    neuron_directions,
    neuron_goals,
    reach_gains,
    relative_desirability,
    stop_gains,
)
from .recorder import TrialRecorder
from .states import ControlOutput, EndEffectorState, Phase
from .trial_state import SceneMemory, Selection, StepClock

log = logging.getLogger(__name__)
Array = NDArray[np.float64]


class NeuCFController:
    def __init__(self, params: NeuCFParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else NeuCFParams()
        self.params.validate()
        self.seed = seed
        p = self.params
        self.reach_gains = reach_gains(p.plant)
        self.stop_gains = stop_gains(p.plant, p.stop_horizon, p.stop_effort, p.stop_nominal_speed)
        A, B = plant_matrices(p.plant)
        frac = p.plant_fraction  # plant model time advanced per field step, in plant steps
        self._A, self._B = np.eye(A.shape[0]) + frac * (A - np.eye(A.shape[0])), frac * B
        self._size = p.reach.size
        self._phis = neuron_directions(self._size)
        self._deg_per_neuron = 180.0 / (self._size - 1)
        self._rules = PhaseRules(p.initiation_threshold, p.stopped_speed_cm_s, p.continuation_hold_s, p.step_s)
        self.history = TrialRecorder()
        self._outcomes: dict[int, float] = dict(p.expected_outcome)
        self.reset()

    # ----------------------------------------------------------------- public
    @property
    def phase(self) -> Phase:
        return self._motor.phase

    def reset(self) -> None:
        """Back to the initial state; the same seed replays the same noise."""
        p = self.params
        self.rng = np.random.default_rng(self.seed)
        self.fields = NeuCFFields(p, self.rng)
        self.x = np.zeros(10)
        self._motor = MotorState()
        self._clock = StepClock()
        self._sel = Selection()
        self._memory = SceneMemory()
        self._clocks = PlanClocks(p.plant.horizon, p.stop_horizon, p.plant_fraction, p.release_cm)
        self._nu = np.zeros(self._size)
        self._last_velocity = (0.0, 0.0)
        self._frozen = False  # a stop's pause holds the plan (stop_rule "freeze")
        self.history.clear()

    def set_expected_outcome(self, beacon_id: int, value: float) -> None:
        """Expected outcome (reward) of a target beacon; values are normalised to the best one."""
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"expected outcome must be finite and >= 0, got {value}")
        self._outcomes[beacon_id] = float(value)

    def step(self, beacons: Sequence[BeaconState], ee: EndEffectorState, t: float) -> ControlOutput:
        p = self.params
        if self._clock.t_last is not None and t < self._clock.t_last:
            raise ValueError(f"time went backwards: t={t} < previous {self._clock.t_last}")
        pos = np.asarray(ee.position_cm, dtype=float)
        vel = np.asarray(ee.velocity_cm_s, dtype=float) * p.plant_time_scale  # model units
        if self._clock.t_last is None:
            self.x[:] = 0.0
            self.x[VEL] = vel
            self._clock.t_next = t
            self.x[POS] = pos
        self._sync_position(pos)
        ref, self._clock.t_last = self.x[POS].copy(), t

        targets = [b for b in beacons if b.kind is BeaconKind.TARGET and b.present]
        stop_present = any(b.kind is BeaconKind.STOP and b.present for b in beacons)
        self._mark_events(targets, stop_present, t)
        self._note_unknown_targets(targets, t)
        pausing = stop_present or t < self._memory.switch_pause_until

        n = self._due_steps(t)
        if n:
            vsum = np.zeros(2)
            for _ in range(n):
                vsum += self._substep(targets, stop_present, pausing)
            v = self._command(vsum / n / p.plant_time_scale, pos, n)
        else:  # no field step due (an early call): the last command, guarded from where the hand is
            v = self._guard(np.asarray(self._last_velocity), pos, 0.0)  # now (it may have passed the target)
        self._last_velocity = (float(v[0]), float(v[1]))
        if p.tracking and self._holding():
            ref = pos.copy()  # reached or frozen: hold where the hand is (the tracker adds nothing)
        out = ControlOutput(
            velocity_cm_s=self._last_velocity,
            reference_cm=(float(ref[0]), float(ref[1])),
            reference_velocity_cm_s=self._last_velocity,
            phase=self.phase,
            activity=self.fields.reach.output.copy(),
            desirability=self._nu.copy(),
            target_id=self._sel.target_id,
            target_cm=self._sel.target_cm,
        )
        if p.record:
            if self._motor.moving and not self._memory.onset_marked:
                self.history.mark(t, "movement_onset")
                self._memory.onset_marked = True
            self.history.add(t, out, (float(pos[0]), float(pos[1])), self.fields.pause_level)
        return out

    # -------------------------------------------------------------- internals
    def _sync_position(self, measured: Array) -> None:
        """The plan meets the measured hand: on the twist path it is re-anchored there (by
        position_sync); on the position path the plan is the reference and only what it runs
        ahead of the hand beyond plan_tolerance_cm is taken back."""
        p = self.params
        if not p.tracking:
            self.x[POS] += p.position_sync * (measured - self.x[POS])
            return
        if self._holding():  # the reference is where the hand comes to rest, so the tracker adds
            self.x[POS] = measured  # nothing to the guarded hold or the stop (never pulls back)
            return
        gap = self.x[POS] - measured
        d = float(np.hypot(*gap))
        if d > p.plan_tolerance_cm:
            self.x[POS] = measured + gap * (p.plan_tolerance_cm / d)

    def _due_steps(self, t: float) -> int:
        """Field steps the clock owes at time t; a gap longer than max_substeps is skipped, not replayed."""
        p = self.params
        n = 0
        while self._clock.t_next <= t + 1e-9:
            n += 1
            self._clock.t_next += p.step_s
            if n >= p.max_substeps and self._clock.t_next <= t:
                log.warning("NeuCF step gap of %.3f s: skipping ahead", t - self._clock.t_next)
                self._clock.t_next = t + p.step_s
        return n

    def _command(self, v_plan: Array, pos: Array, n: int) -> Array:
        """The plan's mean velocity over n field steps made into what goes to the arm: governed,
        capped at max speed, guarded; the plant continues from what was sent."""
        p = self.params
        v = v_plan if p.tracking else self._govern(v_plan, pos, n * p.step_s)
        speed = float(np.hypot(*v))
        if speed > p.max_speed_cm_s:
            v = v * (p.max_speed_cm_s / speed)
        if self.phase is Phase.MOVING and np.any(v != v_plan):
            # the arm gets v, not the plan: the internal plant continues from what was sent, and
            # its force and activation lose what the governor cut (back-calculation anti-windup)
            cut = (v_plan - v) * p.plant_time_scale  # model units
            self.x[VEL] -= cut
            df = p.plant.mass * cut / (n * p.plant.dt * p.plant_fraction)
            self.x[FORCE] = unload(self.x[FORCE], df)
            self.x[ACT] = unload(self.x[ACT], df)
        return self._guard(v, pos, n * p.step_s)

    def _govern(self, v: Array, pos: Array, period_s: float) -> Array:
        """Arm-feasible command (governor.py): braking envelope toward the selected target and a
        rate limit while reaching; the braking controller's command goes out unlimited (the arm
        brakes at its own limit, which is the shortest stop it can make)."""
        g = self.params.governor
        if self.phase is not Phase.MOVING:
            return v
        toward = None
        if self._sel.target_cm is not None:
            goal = np.asarray(self._sel.target_cm, dtype=float)
            v = braking_envelope(v, pos, goal, g.brake_accel_cm_s2, g.lag_s)
            d = float(np.hypot(*(goal - pos)))
            if g.steer_first and d > 1e-6:
                toward = (goal - pos) / d
        return rate_limit(v, np.asarray(self._last_velocity), g.rate_accel_cm_s2, period_s, toward, g.steer_accel_cm_s2)

    def _guard(self, v: Array, pos: Array, period_s: float) -> Array:
        """The guarded command (guard.py); where it differs, the internal plant continues from it."""
        target = None if self._sel.target_cm is None else np.asarray(self._sel.target_cm, dtype=float)
        rate = self.params.hold_ramp_cm_s2
        ramp = rate * period_s if rate > 0 else math.inf
        g = guard_command(self.phase, v, np.asarray(self._last_velocity), pos, target,
                          self.params.capture_radius_cm, ramp)
        if np.any(g != v):
            self.x[VEL] += (g - v) * self.params.plant_time_scale
        return g

    def _come_to_rest(self) -> None:
        """The reach is over: the internal plant at rest where it is (no braking transient left
        in its force and activation to be replayed as commands)."""
        self.x[VEL] = 0.0
        self.x[FORCE] = 0.0
        self.x[ACT] = 0.0

    def _note_unknown_targets(self, targets: list[BeaconState], t: float) -> None:
        """The model's switching (params.switch_rule "model"): once the movement has begun, a target
        at a place not known at its onset engages the independent pause for switch_pause_s."""
        p = self.params
        if self._memory.known_at_onset is None:
            if self._motor.moving:
                self._memory.known_at_onset = [b.table_cm for b in targets]
            return
        for b in targets:
            if all(math.dist(b.table_cm, k) > p.release_cm for k in self._memory.known_at_onset):
                self._memory.known_at_onset.append(b.table_cm)
                if p.switch_rule == "model" and p.switch_pause_s > 0:
                    self._memory.switch_pause_until = t + p.switch_pause_s
                    log.info("new target %d at an unknown place after movement onset: pause %.2f s",
                             b.id, p.switch_pause_s)

    def _mark_events(self, targets: list[BeaconState], stop_present: bool, t: float) -> None:
        scene = {b.id: b.table_cm for b in targets}
        if scene and not self._memory.scene and not self.history.event_times("target_onset"):
            self.history.mark(t, "target_onset")
        elif self.history.event_times("target_onset") and self._scene_changed(self._memory.scene, scene):
            self.history.mark(t, "switch_cue")
        if stop_present and not self._memory.stop_seen:
            self.history.mark(t, "stop_cue")
        self._memory.stop_seen = stop_present
        self._memory.scene = scene

    def _scene_changed(self, old: dict[int, tuple[float, float]], new: dict[int, tuple[float, float]]) -> bool:
        if set(old) != set(new):
            return True
        r = self.params.release_cm
        return any(math.dist(old[i], new[i]) > r for i in old)

    def _cues(self, targets: list[BeaconState], pos: Array) -> tuple[list[TargetCue], list[BeaconState], Array]:
        """Targets as field cues (direction in neuron units, value) and their distances."""
        p = self.params
        if self._sel.excluded_id is not None:
            ex = [b for b in targets if b.id == self._sel.excluded_id]
            if not ex or math.dist(ex[0].table_cm, pos) > p.release_cm:
                self._sel.excluded_id = None
        used = [b for b in targets if b.id != self._sel.excluded_id]
        cues, dists = [], []
        for b in used:
            dx, dy = b.table_cm[0] - pos[0], b.table_cm[1] - pos[1]
            theta = math.degrees(math.atan2(dy, dx))
            if theta < 0:  # behind the hand: the half-plane field cannot encode it, use the edge
                theta = 0.0 if theta > -90.0 else 180.0
            value = self._outcomes.get(b.id, p.default_outcome)
            cues.append(TargetCue(neuron=theta / self._deg_per_neuron, value=value))
            dists.append(math.hypot(dx, dy))
        return cues, used, np.array(dists)

    def _substep(self, targets: list[BeaconState], stop_present: bool, pausing: bool) -> Array:
        """One field and plant step: cues -> fields -> phase machine -> target -> control law."""
        p = self.params
        pos = self.x[POS].copy()
        speed = float(np.hypot(*self.x[VEL])) / p.plant_time_scale
        cues, used, dists = self._cue_set(targets, pos)
        goals = self._goals(cues, used, pos)
        gains = self._reach_plan(self._motor.moving)
        costs = costs_to_go(gains, self.x, goals) if goals is not None else None
        self.fields.step(cues, pausing, costs)
        f = self.fields.reach.output
        pause_on = self.fields.pause_level > p.pause_threshold
        captured = self._sel.capture_id is not None and any(b.id == self._sel.capture_id for b in used)
        if not captured or pause_on:
            self._sel.capture_id = None
        zeros = np.zeros(self._size)
        nu_init = relative_desirability(f, p.active_threshold) if cues else zeros
        nu_cont = relative_desirability(f, p.continuation_threshold) if cues else zeros
        evidence = Evidence(bool(cues), pause_on, speed, float(f.max()), bool(nu_init.any()), bool(nu_cont.any()),
                            captured, stop_cue=stop_present)
        self._motor, reach = next_motor_state(self._motor, evidence, self._rules)
        # the blend is over the reference's active set; only a movement under way whose bump is in
        # transition (nothing above active_threshold) follows the neurons above continuation_threshold
        nu = nu_cont if self._motor.moving and not nu_init.any() else nu_init
        if reach:
            reach = self._select_target(used, dists, cues, nu, speed, targets, captured)
        elif self.phase is not Phase.REACHED:
            self._sel.target_id, self._sel.target_cm = None, None
        self._nu = nu if reach else zeros
        gains = self._reach_plan(self._motor.moving)  # onset, or the target selected now, may start a plan
        self._frozen = pause_on and self._freezes(stop_present)
        if self._frozen:
            self._come_to_rest()  # the reference code's gate: the plan does not advance while suppressed
            u = np.zeros(2)
        else:
            u = self._control_law(reach, goals, nu, gains)
        self._clocks.tick()
        v = self.x[VEL].copy()
        self.x = self._A @ self.x + self._B @ u
        return v

    def _holding(self) -> bool:
        """The hand is to come to rest where it is: reached, or a frozen plan (stop_rule)."""
        return self.phase is Phase.REACHED or self._frozen

    def _freezes(self, stop_cue: bool) -> bool:
        """Whether the pause's suppression freezes the plan (params.stop_rule): a stop signal's
        does under "freeze"; a switch's independent pause only with freeze_on_switch_pause."""
        p = self.params
        return p.stop_rule == "freeze" and (stop_cue or p.freeze_on_switch_pause)

    def _cue_set(self, targets: list[BeaconState], pos: Array) -> tuple[list[TargetCue], list[BeaconState], Array]:
        """The targets the fields are given: none while a reached target's scene stands still; on
        a change of that scene, the others (the target in hand is excluded until it moves away)."""
        if self.phase is Phase.REACHED:
            if not self._scene_changed(self._sel.reached_scene or {}, {b.id: b.table_cm for b in targets}):
                return [], [], np.zeros(0)
            self._sel.excluded_id = self._sel.target_id
            self._motor = replace(self._motor, phase=Phase.DECIDING)
        return self._cues(targets, pos)

    def _goals(self, cues: list[TargetCue], used: list[BeaconState], pos: Array) -> Array | None:
        if not cues:
            return None
        centres = np.array([c.neuron for c in cues])
        tpos = np.array([b.table_cm for b in used], dtype=float)
        return neuron_goals(pos, tpos, centres, self._size, math.radians(self._deg_per_neuron))

    def _select_target(self, used: list[BeaconState], dists: Array, cues: list[TargetCue], nu: Array,
                       speed: float, targets: list[BeaconState], captured: bool) -> bool:
        """The target the blend heads for (and the capture zone); False when it is now reached."""
        p = self.params
        ids = [b.id for b in used]
        if captured:
            k = ids.index(self._sel.capture_id)
        elif self._sel.target_id in ids and dists[ids.index(self._sel.target_id)] < p.capture_radius_cm:
            # the target being reached entered the capture zone: keep it, even if the field's
            # bump, lagging the fast-turning direction to a near target, points elsewhere
            k = ids.index(self._sel.target_id)
        else:
            phi_bar = math.atan2(float(nu @ np.sin(self._phis)), float(nu @ np.cos(self._phis)))
            centre = math.degrees(phi_bar) / self._deg_per_neuron
            k = int(np.argmin([abs(c.neuron - centre) for c in cues]))
        if not captured and dists[k] < p.capture_radius_cm:
            self._sel.capture_id = used[k].id
        self._sel.target_id, self._sel.target_cm = used[k].id, used[k].table_cm
        if not reached(float(dists[k]), speed, p.reach_tolerance_cm, p.reach_speed_cm_s):
            return True
        self._motor = MotorState(Phase.REACHED, False, self._motor.gap_steps)
        self._come_to_rest()
        self._sel.reached_scene = {b.id: b.table_cm for b in targets}
        self._sel.capture_id = None
        return False

    def _reach_plan(self, moving: bool) -> ControllerGains:
        """The reach gains this step: the paper's horizon (horizon.py) takes them at the plan's
        time to go; our receding horizon always at the start of a new plan."""
        if self.params.horizon_rule != "plan":
            return self.reach_gains
        return gains_at(self.reach_gains, self._clocks.reach_to_go(moving, self._sel.target_id, self._sel.target_cm))

    def _control_law(self, reach: bool, goals: Array | None, nu: Array, gains: ControllerGains) -> Array:
        """The plant's control: the target's own controller in the capture zone (the direction code
        is singular as r -> 0), the blend of the active neurons' policies while reaching, else the
        braking controller."""
        brake_to_go = self._clocks.brake_to_go(not reach)  # the braking plan begins when reaching ends
        if reach and self._sel.capture_id is not None:
            xs = self.x.copy()
            xs[GOAL] = self._sel.target_cm
            return -gains.L0 @ xs
        if reach:
            return blended_command(gains, self.x, goals, nu)
        xs = self.x.copy()
        xs[GOAL] = xs[POS]  # zero-displacement goal (the braking gains ignore position anyway)
        stop = gains_at(self.stop_gains, brake_to_go) if self.params.horizon_rule == "plan" else self.stop_gains
        return -stop.L0 @ xs
