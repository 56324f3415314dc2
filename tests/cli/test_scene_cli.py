"""``neucf scene place|move|remove|list`` against the emulator's scene service."""
from __future__ import annotations

import json
import socket

import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.cli.main import main as neucf


@pytest.fixture(scope="module")
def scene():
    with Emulator(loopback_config()) as emu:
        yield f"127.0.0.1:{emu.scene_port}"


def _neucf(capsys, *argv):
    code = neucf(["scene", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_place_list_move_remove(scene, capsys):
    code, out, _ = _neucf(capsys, "place", "target", "27", "35", "--scene", scene)
    assert code == 0 and out.startswith("placed #") and "target at (27.00, 35.00) cm" in out
    ball = int(out.split("#")[1].split()[0])
    assert _neucf(capsys, "place", "stop", "10", "20", "--id", "42", "--scene", scene)[1].startswith("placed #42 stop")
    code, out, _ = _neucf(capsys, "list", "--json", "--scene", scene)
    balls = {b["id"]: b for b in json.loads(out)}
    assert code == 0 and balls[42] == {"id": 42, "kind": "stop", "x_cm": 10.0, "y_cm": 20.0}
    assert balls[ball]["kind"] == "target"
    assert _neucf(capsys, "move", str(ball), "20", "30", "--scene", scene)[1].startswith(f"moved #{ball} target to (20.00, 30.00)")
    assert _neucf(capsys, "remove", "42", "--scene", scene) == (0, "removed #42\n", "")
    code, out, _ = _neucf(capsys, "list", "--scene", scene)
    assert code == 0 and out == f"#{ball} target (20.00, 30.00) cm\n"
    assert _neucf(capsys, "remove", str(ball), "--scene", scene)[0] == 0
    assert _neucf(capsys, "list", "--scene", scene)[1] == "the table is empty\n"


def test_errors_are_one_line_with_the_right_exit_code(scene, capsys):
    code, _, err = _neucf(capsys, "remove", "999", "--scene", scene)
    assert code == 1 and err.strip() == "neucf scene: RemoveBeacon: no beacon 999"
    code, _, err = _neucf(capsys, "place", "target", "80", "10", "--scene", scene)
    assert code == 2 and "off the 52 x 47 cm table" in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as exc:  # not a kind: argparse usage error
        neucf(["scene", "place", "ball", "1", "2", "--scene", scene])
    assert exc.value.code == 2
    capsys.readouterr()


def test_no_scene_service_says_so(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens here once closed
    code, _, err = _neucf(capsys, "list", "--scene", f"127.0.0.1:{port}")
    assert code == 1 and "no scene service answers at" in err and "--scene-port" in err
