"""Protection zones: Create / Read / Update / Delete / ReadAll, enforced on the arm's motions, with
the ProtectionZone and ConfigurationChange notifications.

- Zones get identifiers 1, 2, ... and full permission. Only enabled zones are enforced; the rules
  (what is guarded, where a motion stops, the abort details) are in ``robot/zones.py``.
- A zone with a dimension that is zero, negative or missing, an unknown shape or an orientation
  that is not a rotation answers INVALID_PARAM and nothing is stored; an unknown handle answers
  ENTITY_NOT_FOUND. Envelopes (``envelope_thickness``, ``envelope_limitations``) and
  ``limitations`` are stored and read back but not enforced.
- ``OnNotificationProtectionZoneTopic`` reports REACHED when a motion has stopped at a zone, and ENTERED
  / EXITED when the tool goes into or out of one (it can only be inside one it started in, or
  after a zone was created around it, or in low-level servoing).
- Zones live as long as the emulator; ``EmulatorConfig.protection_zones`` preloads them.
"""
from __future__ import annotations

import collections
import itertools
import logging
import threading

import numpy as np

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.server import ServiceTable
from neucf_hw.pb import Base_pb2, Errors_pb2

from ..core import EmulatorCore
from ..robot.zones import Zone, ZoneError
from .configuration import CREATED, DELETED, FULL_PERMISSION, UPDATED, fill_origin, not_found, preload, \
    publish_change, subscribe_handler

log = logging.getLogger(__name__)

ZONE_TOPIC = uid("Base.OnNotificationProtectionZoneTopic")


def zone_geometry(zone: Base_pb2.ProtectionZone) -> Zone:
    """The geometry of a ProtectionZone message, validated (KortexError INVALID_PARAM otherwise)."""
    s = zone.shape
    rows = [s.orientation.row1, s.orientation.row2, s.orientation.row3]
    rotation = np.array([[r.column1, r.column2, r.column3] for r in rows], dtype=float)
    if not s.HasField("orientation") or not rotation.any():
        rotation = np.eye(3)  # an unset orientation: the base frame's axes
    try:
        return Zone.make(Base_pb2.ShapeType.Name(s.shape_type) if s.shape_type in Base_pb2.ShapeType.values()
                         else str(s.shape_type), (s.origin.x, s.origin.y, s.origin.z), rotation, s.dimensions)
    except ZoneError as exc:
        raise KortexError(f"protection zone {zone.name!r}: {exc.message}", Errors_pb2.ERROR_DEVICE,
                          Errors_pb2.INVALID_PARAM) from None


class ProtectionZones:
    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self.guard = core.arm.zone_guard
        self._zones: dict[int, Base_pb2.ProtectionZone] = {}
        self._geometry: dict[int, Zone] = {}
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._inside: set[int] = set()  # zones the tool is in (ENTERED / EXITED)
        self._braking: list[int] = []  # zones a motion is braking for: REACHED once the arm is at rest
        #: The last zone events, (zone id, event name, tool position), for logs and tests.
        self.history: collections.deque = collections.deque(maxlen=100)

    # ------------------------------------------------------------------ store
    def _apply(self) -> None:
        enabled = {i: self._geometry[i] for i, z in self._zones.items() if z.is_enabled}
        with self.core.lock:
            self.guard.set_zones(enabled)

    def add(self, zone: Base_pb2.ProtectionZone, session=None) -> Base_pb2.ProtectionZoneHandle:
        geometry = zone_geometry(zone)
        with self._lock:
            stored = Base_pb2.ProtectionZone()
            stored.CopyFrom(zone)
            stored.handle.identifier = next(self._ids)
            stored.handle.permission = FULL_PERMISSION
            self._zones[stored.handle.identifier], self._geometry[stored.handle.identifier] = stored, geometry
            self._apply()
        publish_change(self.core, session, CREATED, protection_zone_handle=stored.handle)
        return Base_pb2.ProtectionZoneHandle(identifier=stored.handle.identifier, permission=FULL_PERMISSION)

    def _require(self, identifier: int) -> Base_pb2.ProtectionZone:
        zone = self._zones.get(identifier)
        if zone is None:
            raise not_found("protection zone", identifier)
        return zone

    # --------------------------------------------------------------- handlers
    def create(self, conn, msg):
        return self.add(msg.parse(Base_pb2.ProtectionZone), self.core.sessions.require(conn))

    def update(self, conn, msg):
        session = self.core.sessions.require(conn)
        zone = msg.parse(Base_pb2.ProtectionZone)
        with self._lock:
            old = self._require(zone.handle.identifier)
            geometry = zone_geometry(zone)
            stored = Base_pb2.ProtectionZone()
            stored.CopyFrom(zone)
            stored.handle.CopyFrom(old.handle)
            self._zones[old.handle.identifier], self._geometry[old.handle.identifier] = stored, geometry
            self._apply()
        publish_change(self.core, session, UPDATED, protection_zone_handle=stored.handle)

    def read(self, conn, msg):
        with self._lock:
            out = Base_pb2.ProtectionZone()
            out.CopyFrom(self._require(msg.parse(Base_pb2.ProtectionZoneHandle).identifier))
        return out

    def delete(self, conn, msg):
        session = self.core.sessions.require(conn)
        identifier = msg.parse(Base_pb2.ProtectionZoneHandle).identifier
        with self._lock:
            zone = self._require(identifier)
            del self._zones[identifier], self._geometry[identifier]
            self._inside.discard(identifier)
            self._apply()
        publish_change(self.core, session, DELETED, protection_zone_handle=zone.handle)

    def read_all(self, conn, msg):
        with self._lock:
            return Base_pb2.ProtectionZoneList(protection_zones=list(self._zones.values()))

    # ---------------------------------------------------------- notifications
    def _notify(self, zone_id: int, event: str) -> None:
        with self.core.lock:
            tool = tuple(float(v) for v in self.core.arm.tool_pose()[:3])
        log.info("protection zone %d %s, tool at (%.4f, %.4f, %.4f) m", zone_id, event, *tool)
        self.history.append((zone_id, event, tool))
        zone = self._zones.get(zone_id)
        note = Base_pb2.ProtectionZoneNotification(event=Base_pb2.ProtectionZoneEvent.Value(event))
        note.handle.identifier = zone_id
        note.handle.permission = zone.handle.permission if zone is not None else FULL_PERMISSION
        fill_origin(note, self.core, self._motion_session())
        self.core.notifier.publish(ZONE_TOPIC, note)

    def _motion_session(self):
        owner = self.core.motion_owner
        return self.core.sessions.get(owner) if owner is not None else None

    def tick(self) -> None:
        """After each physics batch: REACHED when a motion the arm braked for a zone has come to rest,
        ENTERED / EXITED from the tool position."""
        self._braking.extend(zone_id for zone_id, _ in self.guard.drain())
        if self._braking and not self.core.arm.busy:
            for zone_id in dict.fromkeys(self._braking):
                self._notify(zone_id, "REACHED")
            self._braking.clear()
        zones = self.guard.zones
        if not zones and not self._inside:
            return
        with self.core.lock:
            tool = self.core.arm.tool_pose()[:3]
        inside = {i for i, z in zones.items() if z.inside(tool)[0]}
        with self._lock:
            entered, exited, self._inside = inside - self._inside, self._inside - inside, inside
        for zone_id in sorted(entered):
            self._notify(zone_id, "ENTERED")
        for zone_id in sorted(exited):
            self._notify(zone_id, "EXITED")


def register(table: ServiceTable, core: EmulatorCore) -> ProtectionZones:
    zones = ProtectionZones(core)
    core.protection_zones = zones
    core.clock.on_advance(zones.tick)
    routes = {"CreateProtectionZone": zones.create, "UpdateProtectionZone": zones.update,
              "ReadProtectionZone": zones.read, "DeleteProtectionZone": zones.delete,
              "ReadAllProtectionZones": zones.read_all,
              "OnNotificationProtectionZoneTopic": subscribe_handler(core, ZONE_TOPIC)}
    for name, handler in routes.items():
        table.register(uid(f"Base.{name}"), handler)
    preload(core.config.protection_zones, "protection_zones", Base_pb2.ProtectionZone, zones.add)
    return zones
