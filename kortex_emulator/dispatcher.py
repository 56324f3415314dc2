"""The emulator's dispatcher: session gate, then the service table."""
from __future__ import annotations

from typing import Optional

from neucf_hw.kortex import codec
from neucf_hw.kortex.server import Connection, ServiceTable, TableDispatcher

from .services.session_service import CREATE_SESSION


class EmulatorDispatcher(TableDispatcher):
    def __init__(self, table: ServiceTable, core) -> None:
        super().__init__(table)
        self.core = core

    def session_id_for(self, conn: Connection) -> int:
        return conn.state.get("session_id", 0)

    def dispatch(self, conn: Connection, msg: codec.Message) -> Optional[bytes]:
        if msg.header.uid != CREATE_SESSION:
            self.core.sessions.require(conn)
        return super().dispatch(conn, msg)

    def connection_closed(self, conn: Connection) -> None:
        self.core.sessions.connection_closed(conn)
        self.core.notifier.drop_connection(conn)
