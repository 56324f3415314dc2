"""The neucf config file (``./neucf.yaml`` or ``$NEUCF_CONFIG``): its values are checked as it is
read, a file named in ``$NEUCF_CONFIG`` must exist, and either mistake is one line, exit 2."""
from __future__ import annotations

from pathlib import Path

import pytest

from neucf_hw.cli.main import main as neucf
from neucf_hw.settings import SettingsError, config_value, configured_arm_url, load_config

CALIB = Path(__file__).resolve().parents[1] / "calib" / "example.yaml"  # a calibration that reads


@pytest.fixture
def config(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a run that went ahead would write here, not in the repo
    monkeypatch.delenv("NEUCF_ARM_URL", raising=False)
    path = tmp_path / "lab.yaml"
    monkeypatch.setenv("NEUCF_CONFIG", str(path))
    return path


@pytest.mark.parametrize("text, expect", [
    ("camera: 123", "camera must be a frame source URL (e.g. v4l2:///dev/video0) as a string, got 123"),
    ("calib: [1, 2]", "calib must be a calibration file's path (e.g. calib/lab.yaml) as a string, got [1, 2]"),
    ("arm_url: 10", "arm_url must be an arm URL (kortex://USER:PASSWORD@HOST) as a string, got a value of type int"),
])
def test_a_value_of_the_wrong_type_is_refused_naming_the_key_and_the_file(config, text, expect) -> None:
    config.write_text(text + "\n")
    with pytest.raises(SettingsError) as err:
        config_value("camera")  # whichever key is asked for, the whole file is checked
    assert str(err.value) == f"config file {config}: {expect}"


def test_an_arm_url_of_the_wrong_type_never_shows_its_value(config) -> None:
    config.write_text("arm_url: [kortex://admin:s3cret@10.0.0.2]\n")
    with pytest.raises(SettingsError, match="arm_url must be .* got a value of type list") as err:
        configured_arm_url()
    assert "s3cret" not in str(err.value)


def test_a_config_file_named_in_the_environment_must_exist(config, tmp_path, monkeypatch) -> None:
    with pytest.raises(SettingsError, match=f"^NEUCF_CONFIG={config}: no such file"):
        configured_arm_url()
    monkeypatch.setenv("NEUCF_CONFIG", str(tmp_path))
    with pytest.raises(SettingsError, match="not a file"):
        config_value("calib")
    monkeypatch.delenv("NEUCF_CONFIG")  # ./neucf.yaml is optional
    assert load_config() == {} and configured_arm_url() is None
    (tmp_path / "neucf.yaml").write_text("arm_url: kortex://from-file\ncamera: v4l2:///dev/video0\ncalib: ''\n")
    assert load_config() == {"arm_url": "kortex://from-file", "camera": "v4l2:///dev/video0"}


@pytest.mark.parametrize("text, expect", [
    (None, "NEUCF_CONFIG={path}: no such file (fix the path, or unset NEUCF_CONFIG to use ./neucf.yaml)"),
    (f"arm_url: kortex://admin:admin@127.0.0.1:1\ncamera: 123\ncalib: {CALIB}\n",  # was an AttributeError
     "config file {path}: camera must be a frame source URL (e.g. v4l2:///dev/video0) as a string, got 123"),
])
def test_neucf_run_refuses_it_in_one_line_with_exit_2_and_runs_nothing(config, tmp_path, capsys, text, expect) -> None:
    if text is not None:
        config.write_text(text)
    assert neucf(["run", "--no-progress"]) == 2  # not a run on the embedded emulator instead
    assert capsys.readouterr().err == f"neucf: {expect.format(path=config)}\n"
    assert not (tmp_path / "neucf_out").exists()
