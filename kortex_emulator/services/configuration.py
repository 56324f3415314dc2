"""What the configuration services share: the ConfigurationChange topic, subscription handlers, and
the handle/permission conventions of stored entities (protection zones, sequences, user profiles).

The arm publishes a ``ConfigurationChangeNotification`` to every subscriber of
``Base.OnNotificationConfigurationChangeTopic`` whenever a stored entity is created, updated or
deleted, naming the entity's handle, the user who changed it and that user's connection.
"""
from __future__ import annotations

import logging
from typing import Callable, Optional

from google.protobuf import json_format
from google.protobuf.message import Message as PbMessage

from neucf_hw.kortex.errors import KortexError
from neucf_hw.kortex.ids import uid
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2

from ..core import EmulatorCore
from ..sessions import Session

log = logging.getLogger(__name__)

CONFIG_TOPIC = uid("Base.OnNotificationConfigurationChangeTopic")
#: Permission of entities created over the API: read, update and delete (Common.Permission bits).
FULL_PERMISSION = Common_pb2.READ_PERMISSION | Common_pb2.UPDATE_PERMISSION | Common_pb2.DELETE_PERMISSION
CREATED = Base_pb2.CONFIGURATION_CREATED
UPDATED = Base_pb2.CONFIGURATION_UPDATED
DELETED = Base_pb2.CONFIGURATION_DELETED


def not_found(what: str, identifier: int) -> KortexError:
    return KortexError(f"no {what} with identifier {identifier}", Errors_pb2.ERROR_DEVICE, Errors_pb2.ENTITY_NOT_FOUND)


def subscribe_handler(core: EmulatorCore, topic_uid: int):
    """An ``OnNotification...Topic`` handler: subscribe the connection, answer the handle."""
    def handler(conn, msg):
        core.sessions.require(conn)
        msg.parse(Common_pb2.NotificationOptions)
        return Common_pb2.NotificationHandle(identifier=core.notifier.subscribe(conn, topic_uid))

    return handler


def fill_origin(note: PbMessage, core: EmulatorCore, session: Optional[Session]) -> None:
    """Timestamp, user handle and connection of a notification caused by ``session``."""
    note.timestamp.sec, note.timestamp.usec = core.timestamp()
    if session is None:
        return
    users = getattr(core, "users", None)
    if users is not None and session.username in users:
        note.user_handle.CopyFrom(users.handle_of(session.username))
    note.connection.user_handle.CopyFrom(note.user_handle)
    note.connection.connection_identifier = session.id
    note.connection.connection_information = f"{session.conn.kind} {session.conn.peer[0]}:{session.conn.peer[1]}"


def publish_change(core: EmulatorCore, session: Optional[Session], event: int, **handle: PbMessage) -> None:
    """One ConfigurationChangeNotification; ``handle`` is the one oneof member, e.g.
    ``protection_zone_handle=...``."""
    note = Base_pb2.ConfigurationChangeNotification(event=event)
    fill_origin(note, core, session)
    (field, value), = handle.items()
    getattr(note, field).CopyFrom(value)
    core.notifier.publish(CONFIG_TOPIC, note)


def preload(entries: list, section: str, message_type, add: Callable[[PbMessage], object]) -> None:
    """Store ``entries`` (protobuf JSON, as in an emulator config file) with ``add``; the first bad
    entry raises ValueError naming the config section and the problem."""
    for i, data in enumerate(entries):
        try:
            add(json_format.ParseDict(data, message_type()))
            log.info("preloaded %s[%d]", section, i)
        except json_format.ParseError as exc:
            raise ValueError(f"{section}[{i}]: not a {message_type.DESCRIPTOR.name}: {exc}") from None
        except KortexError as exc:
            raise ValueError(f"{section}[{i}]: {exc.message} ({exc.sub_code_name})") from None


def register(table, core: EmulatorCore) -> None:
    table.register(CONFIG_TOPIC, subscribe_handler(core, CONFIG_TOPIC))
