"""The view's web app (Starlette's test client, no browser): assets served locally, the token,
same-origin only, the Stop and scene actions, the WebSocket stream, a closed page detaching."""
from __future__ import annotations

import time

import pytest
from starlette.testclient import TestClient

from neucf_hw.scene.client import SceneBall, SceneClientError
from neucf_hw.view.actions import FIRST_VIEW_ID, SceneActions, StopAction
from neucf_hw.view.auth import is_loopback
from neucf_hw.view.hub import Hub
from neucf_hw.view.observer import RunObserver
from neucf_hw.view.server import STATIC_DIR, ViewControls, ViewSettings, create_app

JSON = {"content-type": "application/json"}


class FakeScene:
    def __init__(self):
        self.balls: dict[int, SceneBall] = {}

    def place(self, kind, x, y, beacon_id=0):
        self.balls[beacon_id] = SceneBall(beacon_id, kind, x, y)
        return self.balls[beacon_id]

    def move(self, beacon_id, x, y):
        if beacon_id not in self.balls:
            raise SceneClientError(f"MoveBeacon: no beacon {beacon_id}", "NOT_FOUND")
        self.balls[beacon_id] = SceneBall(beacon_id, self.balls[beacon_id].kind, x, y)
        return self.balls[beacon_id]

    def remove(self, beacon_id):
        if self.balls.pop(beacon_id, None) is None:
            raise SceneClientError(f"RemoveBeacon: no beacon {beacon_id}", "NOT_FOUND")

    def list(self):
        return list(self.balls.values())

    def state(self):
        from neucf_hw.scene.client import SceneSnapshot

        return SceneSnapshot(1.5, True, tuple(self.balls.values()), (26.0, 4.0), (52.0, 47.0))


class FakeArm:
    def __init__(self):
        self.stops = 0

    def stop(self):
        self.stops += 1


@pytest.fixture
def rig():
    hub = Hub()
    observer = RunObserver(hub, trials_total=1)
    observer.status("running")
    interrupts = []
    arm = FakeArm()
    stop = StopAction(arm, observer, interrupt=lambda: interrupts.append(time.monotonic()))
    scene = FakeScene()
    controls = ViewControls(stop=stop, scene=SceneActions(scene), info={"world": "test"})
    settings = ViewSettings(port=0, tick_hz=50, scene_hz=50)
    return hub, observer, arm, interrupts, scene, TestClient(create_app(hub, controls, settings))


def test_every_asset_is_served_locally(rig):
    *_, client = rig
    page = client.get("/")
    assert page.status_code == 200 and 'src="/static/app.js"' in page.text
    for name in ("app.js", "style.css"):
        assert client.get(f"/static/{name}").status_code == 200
    for path in STATIC_DIR.iterdir():  # nothing fetched from elsewhere (labs are offline)
        text = path.read_text()
        assert "http://" not in text and "https://" not in text and "//cdn" not in text, path.name
    assert client.get("/favicon.ico").status_code == 204


def test_stop_stops_the_arm_then_interrupts_the_run_once(rig):
    hub, observer, arm, interrupts, _, client = rig
    r = client.post("/api/stop", headers=JSON, content="{}")
    assert r.status_code == 202 and arm.stops == 1 and len(interrupts) == 1
    assert observer.run_state == "stopping"
    again = client.post("/api/stop", headers=JSON, content="{}")
    assert again.status_code == 202 and arm.stops == 1 and len(interrupts) == 1


def test_stop_is_refused_when_no_run_plays(rig):
    _, observer, arm, interrupts, _, client = rig
    observer.status("over", "the run is over")
    r = client.post("/api/stop", headers=JSON, content="{}")
    assert r.status_code == 409 and "no run is playing" in r.json()["error"]
    assert arm.stops == 0 and interrupts == []


def test_scene_actions_place_move_remove(rig):
    *_, scene, client = rig
    a = client.post("/api/scene/place", headers=JSON, json={"kind": "target", "x_cm": 20, "y_cm": 30}).json()
    b = client.post("/api/scene/place", headers=JSON, json={"kind": "stop", "x_cm": 40, "y_cm": 10}).json()
    assert (a["id"], b["id"]) == (FIRST_VIEW_ID, FIRST_VIEW_ID + 1) and b["kind"] == "stop"
    moved = client.post("/api/scene/move", headers=JSON, json={"id": a["id"], "x_cm": 25, "y_cm": 31}).json()
    assert (moved["x_cm"], moved["y_cm"]) == (25, 31)
    assert client.post("/api/scene/remove", headers=JSON, json={"id": b["id"]}).json()["removed"]
    assert sorted(scene.balls) == [FIRST_VIEW_ID]
    assert client.get("/api/scene/list").json()["beacons"][0]["id"] == FIRST_VIEW_ID


@pytest.mark.parametrize("op, body, status, words", [
    ("place", {"kind": "ball", "x_cm": 1, "y_cm": 1}, 400, "kind must be one of"),
    ("place", {"kind": "target", "x_cm": "a", "y_cm": 1}, 400, "x_cm must be a finite number"),
    ("move", {"id": -3, "x_cm": 1, "y_cm": 1}, 400, "id must be a positive integer"),
    ("remove", {"id": 77}, 404, "no beacon 77"),
    ("spin", {}, 404, "unknown scene action"),
])
def test_scene_actions_refuse_bad_requests(rig, op, body, status, words):
    *_, client = rig
    r = client.post(f"/api/scene/{op}", headers=JSON, json=body)
    assert r.status_code == status and words in r.json()["error"]


def test_actions_need_a_json_body(rig):
    *_, client = rig
    r = client.post("/api/scene/place", headers={"content-type": "text/plain"}, content="kind=target")
    assert r.status_code == 400


def test_cross_origin_posts_and_sockets_are_refused(rig):
    _, _, arm, _, _, client = rig
    evil = {"origin": "http://elsewhere.example", **JSON}
    assert client.post("/api/stop", headers=evil, content="{}").status_code == 403
    assert arm.stops == 0
    with pytest.raises(Exception):
        with client.websocket_connect("/ws", headers={"origin": "http://elsewhere.example"}) as ws:
            ws.receive_json()
    same = {"origin": "http://testserver", **JSON}
    assert client.post("/api/stop", headers=same, content="{}").status_code == 202


def test_websocket_streams_hello_then_ticks_and_detaches_on_close(rig):
    hub, *_, client = rig
    with client.websocket_connect("/ws") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["scene"] and hello["stop"] and hello["table_cm"] == [52.0, 47.0]
        tick = ws.receive_json()
        assert tick["type"] == "tick" and tick["run"]["state"] == "running" and tick["scene"]["ok"]
        assert hub.readers == 1
    deadline = time.monotonic() + 5
    while hub.readers and time.monotonic() < deadline:  # a closed page costs nothing: its reader is gone
        time.sleep(0.01)
    assert hub.readers == 0


def test_token_is_required_when_set_and_kept_in_a_cookie():
    hub = Hub()
    app = create_app(hub, ViewControls(), ViewSettings(port=0, token="s3cret"))
    client = TestClient(app)
    assert client.get("/").status_code == 401
    assert client.get("/static/app.js").status_code == 401
    assert client.get("/?token=wrong").status_code == 401
    ok = client.get("/?token=s3cret")
    assert ok.status_code == 200 and "HttpOnly" in ok.headers["set-cookie"]
    assert client.get("/static/app.js").status_code == 200  # the cookie carries it now
    with client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
    assert TestClient(app).get("/api/state").status_code == 401  # a fresh client has no cookie


def test_serving_off_loopback_needs_a_token():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.20")
    with pytest.raises(ValueError, match="needs a token"):
        ViewSettings(host="0.0.0.0").validate()
    ViewSettings(host="0.0.0.0", token="t").validate()
    with pytest.raises(ValueError, match="tick_hz"):
        ViewSettings(tick_hz=0).validate()


def test_a_view_port_in_use_is_one_clear_error_and_the_server_starts_on_a_free_one(caplog) -> None:
    import socket

    from neucf_hw.view.server import ViewServer

    app = create_app(Hub(), ViewControls(), ViewSettings(port=0))
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        with pytest.raises(OSError, match=rf"cannot serve the view on 127.0.0.1:{port}: Address already in use "
                                          r"\(choose another with --view-port, or 0 for any free port\)$"):
            ViewServer(app, ViewSettings(port=port)).start()
    assert not [r for r in caplog.records if r.name.startswith("uvicorn")]  # said once, by us
    with ViewServer(app, ViewSettings(port=0)) as server:
        assert server.port > 0 and server.url == f"http://127.0.0.1:{server.port}/"
