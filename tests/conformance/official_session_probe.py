"""Session round trip with the official client, printed as one JSON line (run by the conformance test).

    OFFICIAL_PYTHON official_session_probe.py PORT

Runs under the official client's Python, so it imports nothing from this repo. Steps: CreateSession
(admin/admin), Base.GetArmState, Session.GetConnections, 0.8 s idle so that the client's keep-alive
thread runs (each KeepAlive is counted), CloseSession; then CreateSession with a wrong password and
with an unknown user, recording the KServerException codes.
"""
import json
import sys
import time
from concurrent.futures import TimeoutError as FutureTimeout

from kortex_api.Exceptions.KServerException import KServerException
from kortex_api.RouterClient import RouterClient
from kortex_api.SessionManager import SessionManager
from kortex_api.TCPTransport import TCPTransport
from kortex_api.autogen.client_stubs.BaseClientRpc import BaseClient
from kortex_api.autogen.messages import Common_pb2, Session_pb2


def session_info(user: str, password: str) -> Session_pb2.CreateSessionInfo:
    info = Session_pb2.CreateSessionInfo()
    info.username, info.password = user, password
    info.session_inactivity_timeout = 10000
    info.connection_inactivity_timeout = 2000
    return info


def connect(port: int):
    transport = TCPTransport()
    router = RouterClient(transport, lambda exc: print(f"router error: {exc}", file=sys.stderr))
    transport.connect("127.0.0.1", port)
    return transport, router


def good_session(port: int) -> dict:
    transport, router = connect(port)
    manager = SessionManager(router)
    counts = {"ok": 0, "timeout": 0}
    keep_alive = manager.KeepAlive

    def counted(*args, **kwargs):
        try:
            result = keep_alive(*args, **kwargs)
        except FutureTimeout:
            counts["timeout"] += 1
            raise
        counts["ok"] += 1
        return result

    manager.KeepAlive = counted  # the keep-alive thread calls self.parent.KeepAlive
    manager.CreateSession(session_info("admin", "admin"))
    state = BaseClient(router).GetArmState()
    connections = manager.GetConnections()
    time.sleep(0.8)
    manager.CloseSession()
    transport.disconnect()
    return {
        "arm_state": Common_pb2.ArmState.Name(state.active_state),
        "connections": len(connections.connection),
        "keep_alive_ok": counts["ok"],
        "keep_alive_timeout": counts["timeout"],
    }


def bad_session(port: int, user: str, password: str) -> dict:
    transport, router = connect(port)
    try:
        SessionManager(router).CreateSession(session_info(user, password))
    except KServerException as exc:
        return {"raised": "KServerException", "code": exc.get_error_code(), "sub_code": exc.get_error_sub_code()}
    except Exception as exc:  # reported, so the test can say what came instead
        return {"raised": type(exc).__name__, "message": str(exc)}
    finally:
        transport.disconnect()
    return {"raised": None}


def main() -> None:
    port = int(sys.argv[1])
    out = {
        "good": good_session(port),
        "wrong_password": bad_session(port, "admin", "not-the-password"),
        "unknown_user": bad_session(port, "nobody", "admin"),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
