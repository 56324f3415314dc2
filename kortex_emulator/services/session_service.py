"""Session service: CreateSession, CloseSession, KeepAlive, GetConnections."""
from __future__ import annotations

from neucf_hw.kortex.ids import uid
from neucf_hw.kortex.server import Connection, ServiceTable
from neucf_hw.pb import Common_pb2, Session_pb2

CREATE_SESSION = uid("Session.CreateSession")


def register(table: ServiceTable, core) -> None:
    sessions = core.sessions

    def create(conn: Connection, msg):
        session = sessions.create(conn, msg.parse(Session_pb2.CreateSessionInfo))
        core.run_session_hooks("login", session)
        return Common_pb2.Empty()

    def close(conn: Connection, msg):
        session = sessions.require(conn)
        # conn.state keeps "session_id", so this response still carries it
        sessions.close(session, "closed by the client")
        return Common_pb2.Empty()

    def keep_alive(conn: Connection, msg):
        sessions.require(conn)
        return Common_pb2.Empty()

    def connections(conn: Connection, msg):
        sessions.require(conn)
        out = Session_pb2.ConnectionList()
        for s in sessions.sessions():
            c = out.connection.add()
            c.connection_identifier = s.id
            c.connection_information = f"{s.conn.kind} {s.conn.peer[0]}:{s.conn.peer[1]}"
            c.user_handle.CopyFrom(core.users.handle_of(s.username))
        return out

    table.register(CREATE_SESSION, create)
    table.register(uid("Session.CloseSession"), close)
    table.register(uid("Session.KeepAlive"), keep_alive)
    table.register(uid("Session.GetConnections"), connections)
