"""The live view in a real headless Chromium (Debian's), driven by Playwright.

A lockstep ``neucf run --view`` (paced to real time): the field plot and the tool move between
two moments, a stop ball placed by a click makes NeuCF stop, removing it by a click lets it go
on, and the page's Stop button leaves the arm at rest, as the driver reports and as the
emulator's clock then confirms. ``neucf view`` (play by hand): a target placed by a click is
reached for, dragging it moves the controller's target, Ctrl-C stops the arm. Screenshots go to
tmp/artefacts/ (or $NEUCF_ARTEFACTS).
"""
from __future__ import annotations

import json
import math
import time
import urllib.request

import pytest

from neucf_hw.scene import SceneClient
from view_rig import ARTEFACTS, REPO, NeucfProcess, browser_skip_reason, launch_chromium

pytestmark = pytest.mark.skipif(browser_skip_reason() is not None, reason=str(browser_skip_reason()))

VIEW = r"view: (http://127\.0\.0\.1:\d+/)"
SCENE = r"view: scene service (127\.0\.0\.1:\d+)"


@pytest.fixture
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch_chromium(p)
        yield b
        b.close()


def _start(tmp_path, argv):
    proc = NeucfProcess(argv, cwd=tmp_path)
    try:
        url = proc.wait_for(VIEW).group(1)
        scene = proc.wait_for(SCENE).group(1)
    except AssertionError:
        proc.close()
        raise
    return proc, url, SceneClient(scene)


def _page(browser, url):
    page = browser.new_page(viewport={"width": 1400, "height": 1500})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.wait_for_function("neucfView.connected && neucfView.hello !== null", timeout=15000)
    return page, errors


def _js(page, expr):
    return page.evaluate(expr)


def _tool(page):
    return _js(page, "neucfView.state && neucfView.state.pos")


def _canvas(page, cid):
    return _js(page, f"document.getElementById('{cid}').toDataURL()")


def _click_table(page, x_cm, y_cm):
    u, v = _js(page, f"neucfView.toPx({x_cm}, {y_cm})")
    page.click("#table-canvas", position={"x": u, "y": v})


def _wait_phase(page, phases, timeout_s):
    names = "[" + ",".join(f"'{p}'" for p in phases) + "]"
    page.wait_for_function(f"neucfView.state && {names}.includes(neucfView.state.phase)", timeout=timeout_s * 1000)
    return _js(page, "neucfView.state")


def _readers(url):
    with urllib.request.urlopen(url + "api/state", timeout=5) as r:
        return json.load(r)["readers"]


def _balls(scene, kind):
    return [b for b in scene.list() if b.kind == kind]


def _eventually(read, ok, timeout_s=5.0):
    """read() until ok(value) (the page's clicks reach the emulator a moment later); the last value."""
    deadline = time.monotonic() + timeout_s
    value = read()
    while not ok(value) and time.monotonic() < deadline:
        time.sleep(0.05)
        value = read()
    return value


def test_run_with_view_in_chromium(browser, tmp_path):
    proc, url, scene = _start(tmp_path, ["run", "--view", "--view-port", "0", "--view-wait", "--setups", "A",
                                         "--no-progress", "--out", str(tmp_path / "out")])
    ARTEFACTS.mkdir(parents=True, exist_ok=True)
    try:
        page, errors = _page(browser, url)
        _wait_phase(page, ["moving"], 30)
        assert _js(page, "neucfView.trial.scenario") == "static_1" and _js(page, "neucfView.trial.controller") == "neucf"
        page.wait_for_function("neucfView.state.speed > 2", timeout=15000)
        # two moments: the field plot, its history and the tool have changed; the tool agrees with the emulator
        tool1, plot1, hist1 = _tool(page), _canvas(page, "field-canvas"), _canvas(page, "history-canvas")
        page.wait_for_function(f"neucfView.state.pos[1] > {tool1[1] + 1.0}", timeout=15000)  # up the table
        tool2, plot2, hist2 = _tool(page), _canvas(page, "field-canvas"), _canvas(page, "history-canvas")
        assert plot1 != plot2 and hist1 != hist2
        assert math.dist(_tool(page), scene.state().tool_cm) < 2.0
        assert _js(page, "neucfView.frames") > 0 and _js(page, "neucfView.history.length") > 20
        page.screenshot(path=str(ARTEFACTS / "view_run_moving.png"), full_page=True)

        # a stop ball placed by a click: the camera sees it and NeuCF brakes to a stop, which ends its run
        page.check("#mode-stop")
        _click_table(page, 44, 22)
        stops = _eventually(lambda: _balls(scene, "stop"), lambda v: len(v) > 0)
        assert len(stops) == 1 and math.dist((stops[0].x_cm, stops[0].y_cm), (44, 22)) < 0.5, stops
        state = _wait_phase(page, ["stopping", "stopped"], 10)
        assert any(b["kind"] == "stop" for b in state["beacons"])
        page.wait_for_function("neucfView.records.length === 1", timeout=30000)
        first = _js(page, "neucfView.records[0]")
        assert first["controller"] == "neucf" and first["stopped"] is True
        assert page.inner_text("#records tbody").count("static_1") == 1

        # the polynomial's run: Stop while it moves, and the arm is at rest through the driver
        page.wait_for_function("neucfView.trial.controller === 'polynomial' && neucfView.state"
                               " && neucfView.state.phase === 'moving' && neucfView.state.speed > 1", timeout=30000)
        page.click("#stop-btn")
        page.wait_for_function("neucfView.run && neucfView.run.state === 'stopped' && neucfView.run.rest",
                               timeout=15000)
        rest = _js(page, "neucfView.run.rest")
        assert rest["at_rest"] and rest["speed_cm_s"] < 0.05, rest
        assert "arm at rest" in page.inner_text("#rest")
        assert page.inner_text("#phase") == "stopped by the user" and float(page.inner_text("#speed")) < 0.05
        assert page.is_disabled("#stop-btn")
        before = scene.state().tool_cm
        after = scene.advance(0.5).tool_cm  # the emulator's clock runs on: nothing moves the arm any more
        assert math.dist(before, after) < 0.02, (before, after)
        assert math.dist(after, rest["position_cm"]) < 0.05
        page.screenshot(path=str(ARTEFACTS / "view_run_stopped.png"), full_page=True)
        assert errors == []
    finally:
        code = proc.interrupt()  # the page stays up after a Stop from the page, until Ctrl-C
        scene.close()
    assert code == 130, "\n".join(proc.stderr)
    assert any("stopped: the arm is at rest" in line for line in proc.stderr)


def test_play_by_hand_in_chromium(browser, tmp_path):
    proc, url, scene = _start(tmp_path, ["view", "--view-port", "0", "--view-wait"])
    try:
        page, errors = _page(browser, url)
        page.wait_for_function("neucfView.trial && neucfView.trial.scenario === 'play'", timeout=20000)
        _wait_phase(page, ["waiting"], 30)
        _click_table(page, 15, 30)  # target mode is the default
        targets = _eventually(lambda: _balls(scene, "target"), lambda v: len(v) > 0)
        assert len(targets) == 1 and targets[0].id >= 101
        _wait_phase(page, ["moving"], 20)
        page.wait_for_function("neucfView.state.target !== null", timeout=5000)
        assert math.dist(_js(page, "neucfView.state.target"), (15, 30)) < 1.0

        # drag it to (38, 30): the scene moves it and the controller's target follows
        page.wait_for_function("neucfView.scene && neucfView.scene.beacons.length === 1")
        (u0, v0), (u1, v1) = _js(page, "neucfView.toPx(15, 30)"), _js(page, "neucfView.toPx(38, 30)")
        box = page.locator("#table-canvas").bounding_box()
        page.mouse.move(box["x"] + u0, box["y"] + v0)
        page.mouse.down()
        page.mouse.move(box["x"] + u1, box["y"] + v1, steps=12)
        page.mouse.up()
        moved = _eventually(scene.list, lambda v: v and math.dist((v[0].x_cm, v[0].y_cm), (38, 30)) < 1.0)
        assert len(moved) == 1 and math.dist((moved[0].x_cm, moved[0].y_cm), (38, 30)) < 1.0, moved
        page.wait_for_function("neucfView.state.target && Math.abs(neucfView.state.target[0] - 38) < 1.5",
                               timeout=15000)

        # a stop ball halts it; clicking the ball away lets it go on
        page.check("#mode-stop")
        _click_table(page, 8, 40)
        stop = _eventually(lambda: _balls(scene, "stop"), lambda v: len(v) > 0)
        assert len(stop) == 1
        _wait_phase(page, ["stopping", "stopped"], 10)
        page.screenshot(path=str(ARTEFACTS / "view_play_stopped.png"), full_page=True)
        page.wait_for_function("neucfView.scene && neucfView.scene.beacons.some(b => b.kind === 'stop')")
        _click_table(page, stop[0].x_cm, stop[0].y_cm)
        assert _eventually(lambda: _balls(scene, "stop"), lambda v: v == []) == []
        _wait_phase(page, ["moving", "reached"], 20)
        assert errors == []
        assert _readers(url) == 1
        page.close()  # a closed tab costs nothing: its reader is gone
        assert _eventually(lambda: _readers(url), lambda n: n == 0) == 0
    finally:
        code = proc.interrupt()  # Ctrl-C: the same stop path as the page's button
        scene.close()
    assert code == 0, "\n".join(proc.stderr)
    assert any("stopped: the arm is at rest" in line for line in proc.stderr), proc.stderr
