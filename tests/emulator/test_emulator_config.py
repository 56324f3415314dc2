"""The emulator's settings are checked, type and range, against one table, wherever they come
from (a file, the command line, code): a bad one is one line naming the file and the setting,
exit 2, no traceback."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import pytest

from kortex_emulator import cli
from kortex_emulator.config import (CAMERA_FIELDS, FIELDS, MARKER_FIELDS, SECTIONS, CameraConfig, EmulatorConfig,
                                    MarkerConfig)
from kortex_emulator.emulator import Emulator, loopback_config

REPO = Path(__file__).resolve().parents[2]

BAD_FILES = [  # (file text, what the message must name)
    ("speed_limit: fast", "speed_limit 'fast'"),
    ("port: abc", "port 'abc'"),
    ("gripper_position: abc", "gripper_position 'abc'"),
    ("marker: {diameter_cm: abc}", "marker.diameter_cm 'abc'"),
    ("credentials: [a, b]", "credentials must be a mapping"),
    ("host: 123", "host 123"),
    ("seed: abc", "seed 'abc'"),
    ("camera: {width: -5}", "camera.width -5"),
    ("physics_dt: .nan", "physics_dt nan"),
    ("camera: {fps: 0}", "camera.fps 0"),
    ("camera: {height_above_table_m: .nan}", "camera.height_above_table_m nan"),
    ("camera: {noise_sigma: -1}", "camera.noise_sigma -1"),
    ("camera: {tilt_deg: 80}", "camera.tilt_deg 80"),
    ("camera: 123", "camera must be a mapping"),
    ('host: ""', "host ''"),
    ("lockstep: maybe", "lockstep 'maybe'"),
    ("udp_port: 70000", "udp_port 70000"),
    ("plane_z_m: 5", "plane_z_m 5"),
]


@pytest.mark.parametrize("text, names", BAD_FILES, ids=[t for t, _ in BAD_FILES])
def test_a_bad_setting_in_a_file_is_one_line_naming_the_file_and_the_setting(tmp_path, text, names) -> None:
    path = tmp_path / "emu.yaml"
    path.write_text(text + "\n")
    with pytest.raises(ValueError) as err:
        EmulatorConfig.from_file(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and names in message and "\n" not in message, message


def test_the_command_line_refuses_it_with_exit_2_and_no_traceback(tmp_path, capsys) -> None:
    path = tmp_path / "emu.yaml"
    for text, names in (("camera: {width: -5}", "camera.width -5"), ("credentials: [a, b]", "credentials"),
                        ("speed_limit: fast", "speed_limit 'fast'")):
        path.write_text(text + "\n")
        assert cli.main(["--config", str(path), "--port", "0", "--udp-port", "0", "--no-scene"]) == 2
        err = capsys.readouterr().err
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith(f"kortex-emulator: {path}: ") and names in lines[0], err


def test_a_password_is_never_shown(tmp_path) -> None:
    path = tmp_path / "emu.yaml"
    path.write_text("credentials: {admin: 12345678}\n")  # a number, not a string: refused
    with pytest.raises(ValueError, match="quote a password of digits") as err:
        EmulatorConfig.from_file(path)
    assert "12345678" not in str(err.value)


def test_an_empty_host_is_refused_the_default_is_loopback_and_every_interface_must_be_asked_for() -> None:
    assert EmulatorConfig().host == "127.0.0.1"
    with pytest.raises(ValueError, match="command line: host '' .*0.0.0.0: every interface"):
        cli.config_from_args(cli.build_parser().parse_args(["--host", ""]))
    assert cli.config_from_args(cli.build_parser().parse_args(["--host", "0.0.0.0"])).host == "0.0.0.0"


def test_a_value_error_as_the_emulator_starts_is_bad_input_in_one_line(monkeypatch, capsys) -> None:
    def refuse(self):  # as start() does when a part refuses to start: what had started is stopped
        self.core.stop()
        raise ValueError("image size must be positive, got -5x1080")

    monkeypatch.setattr(Emulator, "start", refuse)
    monkeypatch.setattr(cli, "settle_gc", lambda: None)  # not in the test process: no gc.freeze,
    monkeypatch.setattr(cli.signal, "signal", lambda *args: None)  # nor its Ctrl-C handler
    assert cli.main(["--port", "0", "--udp-port", "0", "--no-scene"]) == 2
    assert capsys.readouterr().err == "kortex-emulator: cannot start: image size must be positive, got -5x1080\n"


def test_every_setting_has_one_rule() -> None:
    assert set(FIELDS) | set(SECTIONS) == {f.name for f in fields(EmulatorConfig)}
    assert not set(FIELDS) & set(SECTIONS)
    assert set(CAMERA_FIELDS) == {f.name for f in fields(CameraConfig)}
    assert set(MARKER_FIELDS) == {f.name for f in fields(MarkerConfig)}


def test_code_gets_the_same_checks_and_the_usual_configs_pass() -> None:
    for bad, names in ((dict(port="10000"), "port '10000'"), (dict(camera=CameraConfig(fps=0)), "camera.fps 0"),
                       (dict(marker=MarkerConfig(bgr=(0, 0, 256))), "marker.bgr"),
                       (dict(camera={"width": 10}), "camera must be a CameraConfig")):
        with pytest.raises(ValueError, match=f"^config: {names}"):
            EmulatorConfig(**bad).validate()
        with pytest.raises(ValueError, match=names):
            Emulator(loopback_config(**bad))
    EmulatorConfig().validate()
    loopback_config(camera=CameraConfig(width=960, height=540, fps=15.0), marker=MarkerConfig(enabled=True),
                    plane_z_m=0.0, udp_port=None, scene_port=None).validate()


def test_the_example_configs_load() -> None:
    for path in (REPO / "examples" / "emulator_misplaced_table.yaml",
                 REPO / "kortex_emulator" / "examples" / "lab_setup.yaml"):
        EmulatorConfig.from_file(path)
