"""Sequences: Create / Read / Update / Delete / ReadAll, Play / PlayAdvanced (in a loop) / Pause /
Resume / Stop, the SequenceInfo topic, and Delay actions.

- A sequence's tasks run one after the other, in their order in ``tasks``: each is an Action run
  as ExecuteAction would run it, and the next starts when it ends. ``group_identifier`` is kept and
  reported in the notifications; the API documents it as deprecated and unused, so tasks of one
  group do not run together.
- Task actions may be reach_pose, reach_joint_angles, execute_waypoint_list, send_gripper_command,
  delay (emulator seconds), execute_action (a stored action: Retract, Home, Zero), stop_action
  and clear_faults. Other kinds (twists and joint speeds never end by themselves, a nested
  sequence, e-stop, ...) answer UNSUPPORTED_ACTION; a task without an action CONTROL_NO_ACTION; a
  task naming a stored action that does not exist ENTITY_NOT_FOUND; bad parameters the error
  ExecuteAction would give. Nothing is stored then.
- Notifications (SequenceInfo topic): SEQUENCE_STARTED, SEQUENCE_TASK_STARTED and
  SEQUENCE_TASK_COMPLETED for each task (task_index, group_identifier), SEQUENCE_COMPLETED, or
  SEQUENCE_ABORTED with abort_details (a task aborted, e.g. by Stop or a zone, or could not start).
  While a sequence plays the arm state is ARMSTATE_SERVOING_PLAYING_SEQUENCE.
- PauseSequence stops the running task (the arm brakes; a delay keeps its remaining time) and
  reports SEQUENCE_PAUSED; ResumeSequence runs that task again from where the arm is
  (SEQUENCE_TASK_STARTED). Pause or Resume with nothing to pause or resume answers ROBOT_NOT_MOVING.
  StopSequence aborts (CONTROL_MANUAL_STOP) and is harmless with nothing playing. A new
  PlaySequence replaces the playing one (aborted, SUB_ERROR_NONE); an advanced play ``in_loop``
  starts over after its last task until stopped. A sequence stops (aborted) when the session that
  played it closes.
- A playing sequence cannot be updated or deleted (ROBOT_MOVEMENT_IN_PROGRESS). The task-editing
  RPCs (AddSequenceTasks, SwapSequenceTasks, ...) are not emulated (UNIMPLEMENTED).
- Sequences live as long as the emulator; ``EmulatorConfig.sequences`` preloads them.
"""
from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass
from typing import Optional

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.server import ServiceTable
from neucf_hw.pb import Base_pb2, Errors_pb2

from ..core import EmulatorCore
from ..sessions import Session
from .configuration import CREATED, DELETED, FULL_PERMISSION, UPDATED, fill_origin, not_found, preload, \
    publish_change, subscribe_handler
from .gripper import check_range

SEQUENCE_TOPIC = uid("Base.OnNotificationSequenceInfoTopic")
TASK_KINDS = {"reach_pose", "reach_joint_angles", "execute_waypoint_list", "send_gripper_command", "delay",
              "execute_action", "stop_action", "clear_faults"}


def _error(message: str, sub: int) -> KortexError:
    return KortexError(message, Errors_pb2.ERROR_DEVICE, sub)


def check_task(core: EmulatorCore, index: int, task: Base_pb2.SequenceTask) -> None:
    kind = task.action.WhichOneof("action_parameters")
    if kind is None:
        raise _error(f"task {index} has no action", Errors_pb2.CONTROL_NO_ACTION)
    if kind not in TASK_KINDS:
        raise _error(f"task {index}: {kind} cannot be a sequence task in the emulator", Errors_pb2.UNSUPPORTED_ACTION)
    try:
        if kind == "send_gripper_command":
            for finger in task.action.send_gripper_command.gripper.finger:
                check_range(finger.value, -1.0, 1.0, "gripper value")
        else:
            core.check_action(task.action)
    except KortexError as exc:
        raise KortexError(f"task {index}: {exc.message}", exc.error_code, exc.sub_code) from None


@dataclass
class _Playing:
    sequence: Base_pb2.Sequence
    session: Session
    loop: bool
    index: int = 0
    run_id: Optional[int] = None
    paused: bool = False
    delay_left: Optional[float] = None  # remaining seconds of a paused delay task


class Sequences:
    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self._store: dict[int, Base_pb2.Sequence] = {}
        self._ids = itertools.count(1)
        self._lock = threading.RLock()
        self.playing: Optional[_Playing] = None
        self._delay_ends: dict[int, float] = {}  # run id -> emulator time a delay ends
        core.motion_watchers.append(self._on_event)

    # ------------------------------------------------------------------ store
    def _checked_copy(self, sequence: Base_pb2.Sequence) -> Base_pb2.Sequence:
        for i, task in enumerate(sequence.tasks):
            check_task(self.core, i, task)
        out = Base_pb2.Sequence()
        out.CopyFrom(sequence)
        return out

    def add(self, sequence: Base_pb2.Sequence, session: Optional[Session] = None) -> Base_pb2.SequenceHandle:
        stored = self._checked_copy(sequence)
        with self._lock:
            stored.handle.identifier, stored.handle.permission = next(self._ids), FULL_PERMISSION
            self._store[stored.handle.identifier] = stored
        publish_change(self.core, session, CREATED, sequence_handle=stored.handle)
        return Base_pb2.SequenceHandle(identifier=stored.handle.identifier, permission=FULL_PERMISSION)

    def _require(self, identifier: int) -> Base_pb2.Sequence:
        sequence = self._store.get(identifier)
        if sequence is None:
            raise not_found("sequence", identifier)
        return sequence

    def _require_idle(self, identifier: int) -> None:
        if self.playing is not None and self.playing.sequence.handle.identifier == identifier:
            raise _error(f"sequence {identifier} is playing: stop it first", Errors_pb2.ROBOT_MOVEMENT_IN_PROGRESS)

    def create(self, conn, msg):
        return self.add(msg.parse(Base_pb2.Sequence), self.core.sessions.require(conn))

    def update(self, conn, msg):
        session = self.core.sessions.require(conn)
        sequence = msg.parse(Base_pb2.Sequence)
        with self._lock:
            old = self._require(sequence.handle.identifier)
            self._require_idle(old.handle.identifier)
            stored = self._checked_copy(sequence)
            stored.handle.CopyFrom(old.handle)
            self._store[old.handle.identifier] = stored
        publish_change(self.core, session, UPDATED, sequence_handle=stored.handle)

    def read(self, conn, msg):
        with self._lock:
            out = Base_pb2.Sequence()
            out.CopyFrom(self._require(msg.parse(Base_pb2.SequenceHandle).identifier))
        return out

    def delete(self, conn, msg):
        session = self.core.sessions.require(conn)
        identifier = msg.parse(Base_pb2.SequenceHandle).identifier
        with self._lock:
            sequence = self._require(identifier)
            self._require_idle(identifier)
            del self._store[identifier]
        publish_change(self.core, session, DELETED, sequence_handle=sequence.handle)

    def read_all(self, conn, msg):
        with self._lock:
            return Base_pb2.SequenceList(sequence_list=list(self._store.values()))

    # ------------------------------------------------------------ play control
    def play(self, conn, msg):
        self._play(self.core.sessions.require(conn), msg.parse(Base_pb2.SequenceHandle).identifier, loop=False)

    def play_advanced(self, conn, msg):
        req = msg.parse(Base_pb2.AdvancedSequenceHandle)
        self._play(self.core.sessions.require(conn), req.handle.identifier, loop=req.in_loop)

    def _play(self, session: Session, identifier: int, loop: bool) -> None:
        self.core.check_can_move(session)
        with self._lock:
            sequence = Base_pb2.Sequence()
            sequence.CopyFrom(self._require(identifier))
            if self.playing is not None:
                self._abort("SUB_ERROR_NONE")
            self.playing = _Playing(sequence, session, loop)
            self._set_playing(True)
            self._notify(Base_pb2.SEQUENCE_STARTED)
            self._start_task()

    def pause(self, conn, msg):
        self.core.sessions.require(conn)
        with self._lock:
            p = self.playing
            if p is None or p.paused:
                raise _error("no sequence is playing", Errors_pb2.ROBOT_NOT_MOVING)
            p.paused = True
            self._halt_task(p)
            self._notify(Base_pb2.SEQUENCE_PAUSED)

    def resume(self, conn, msg):
        session = self.core.sessions.require(conn)
        with self._lock:
            p = self.playing
            if p is None or not p.paused:
                raise _error("no sequence is paused", Errors_pb2.ROBOT_NOT_MOVING)
            self.core.check_can_move(session)
            p.paused = False
            self._start_task()

    def stop(self, conn, msg):
        self.core.sessions.require(conn)
        with self._lock:
            if self.playing is not None:
                self._abort("CONTROL_MANUAL_STOP")

    # ------------------------------------------------------------- the runner
    def _start_task(self) -> None:
        """Start the current task (or finish the sequence); instant tasks move straight on."""
        p = self.playing
        while p is not None and not p.paused:
            if p.index >= len(p.sequence.tasks):
                if p.loop and p.sequence.tasks:
                    p.index = 0
                    continue
                self._notify(Base_pb2.SEQUENCE_COMPLETED)
                self._finish()
                return
            task = p.sequence.tasks[p.index]
            self._notify(Base_pb2.SEQUENCE_TASK_STARTED)
            try:
                p.run_id = self._run(p, task.action)
            except KortexError as exc:
                self._abort(exc.sub_code_name)
                return
            if p.run_id is not None:
                return  # _on_event moves on when it ends
            self._task_done()

    def _run(self, p: _Playing, action: Base_pb2.Action) -> Optional[int]:
        if action.WhichOneof("action_parameters") == "delay" and p.delay_left is not None:
            left, p.delay_left = p.delay_left, None
            return self.start_delay(p.session, left, action.handle)
        return self.core.execute_action(p.session, action)

    def _task_done(self) -> None:
        p = self.playing
        self._notify(Base_pb2.SEQUENCE_TASK_COMPLETED)
        p.index, p.run_id = p.index + 1, None

    def _on_event(self, event) -> None:
        """Motion / run events (core.motion_watchers): the current task ended or aborted."""
        with self._lock:
            if event.kind != "start":
                self._delay_ends.pop(event.motion_id, None)
            p = self.playing
            if p is None or p.run_id != event.motion_id or event.kind == "start":
                return
            if p.paused:  # the pause stopped it
                p.run_id = None
                return
            if event.kind == "end":
                self._task_done()
                self._start_task()
            else:
                self._abort(event.abort_sub_code or "CONTROL_MANUAL_STOP")

    def _halt_task(self, p: _Playing) -> None:
        """Stop the running task (pause, stop, replace), keeping a delay's remaining time."""
        run_id, p.run_id = p.run_id, None
        if run_id is None:
            return
        end = self._delay_ends.pop(run_id, None)
        if end is not None:
            p.delay_left = max(end - self.core.arm.time, 0.0)
        if self.core.device_runs.abort(run_id=run_id, sub_code="CONTROL_MANUAL_STOP") == 0:
            with self.core.lock:
                if self.core.arm.active_motion_id == run_id:
                    self.core.arm.stop()
        self.core.publish_pending()

    def _abort(self, sub_code: str) -> None:
        p = self.playing
        self._halt_task(p)
        try:
            details = Errors_pb2.SubErrorCodes.Value(sub_code)
        except ValueError:
            details = Errors_pb2.METHOD_FAILED
        self._notify(Base_pb2.SEQUENCE_ABORTED, details)
        self._finish()

    def _finish(self) -> None:
        self.playing = None
        self._set_playing(False)

    def _set_playing(self, on: bool) -> None:
        self.core.sequence_playing = on
        self.core.publish_pending()  # publishes the arm-state change

    def _notify(self, event: int, abort_details: int = 0) -> None:
        p = self.playing
        note = Base_pb2.SequenceInfoNotification(event_identifier=event, abort_details=abort_details)
        note.sequence_handle.CopyFrom(p.sequence.handle)
        if event not in (Base_pb2.SEQUENCE_STARTED, Base_pb2.SEQUENCE_COMPLETED) and p.index < len(p.sequence.tasks):
            note.task_index = p.index
            note.group_identifier = p.sequence.tasks[p.index].group_identifier
        fill_origin(note, self.core, p.session)
        self.core.notifier.publish(SEQUENCE_TOPIC, note)

    def on_session(self, event: str, session: Session) -> None:
        """A sequence stops with the session that played it: when it closes, or goes silent past its
        connection timeout (core.session_hooks)."""
        with self._lock:
            if event in ("logout", "silent") and self.playing is not None and self.playing.session is session:
                self._abort("CONTROL_MANUAL_STOP")

    # ------------------------------------------------------------------ delays
    def start_delay(self, session: Session, seconds: float, handle: Optional[Base_pb2.ActionHandle]) -> int:
        """A delay run: ends ``seconds`` of emulator time from now (ExecuteAction or a sequence task)."""
        end = self.core.arm.time + seconds
        with self._lock:
            run_id = self.core.start_run(session, "delay", lambda: "end" if self.core.arm.time >= end - 1e-9 else None,
                                         handle)
            self._delay_ends[run_id] = end
        return run_id

    def execute_delay(self, session: Session, action: Base_pb2.Action, handle: Base_pb2.ActionHandle) -> int:
        return self.start_delay(session, float(action.delay.duration), handle)


def register(table: ServiceTable, core: EmulatorCore) -> Sequences:
    s = Sequences(core)
    core.action_executors["delay"] = s.execute_delay
    core.session_hooks.append(s.on_session)
    routes = {"CreateSequence": s.create, "UpdateSequence": s.update, "ReadSequence": s.read,
              "DeleteSequence": s.delete, "ReadAllSequences": s.read_all, "PlaySequence": s.play,
              "PlayAdvancedSequence": s.play_advanced, "PauseSequence": s.pause, "ResumeSequence": s.resume,
              "StopSequence": s.stop, "OnNotificationSequenceInfoTopic": subscribe_handler(core, SEQUENCE_TOPIC)}
    for name, handler in routes.items():
        table.register(uid(f"Base.{name}"), handler)
    preload(core.config.sequences, "sequences", Base_pb2.Sequence, s.add)
    return s
