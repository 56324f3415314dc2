"""Arm URLs and the layered URL resolution (argument, NEUCF_ARM_URL, config file)."""
from __future__ import annotations

import pytest

from neucf_hw.arm import check_arm_url, open_arm, parse_arm_url, resolve_arm_url
from neucf_hw.arm.url import ArmOptions


def test_full_url() -> None:
    u = parse_arm_url("kortex://alice:s%40cret@192.168.1.10:10005?udp_port=0&watchdog_ms=150&rpc_timeout_s=0.5"
                      "&spin_us=250")
    assert (u.scheme, u.host, u.port, u.username, u.password) == ("kortex", "192.168.1.10", 10005, "alice", "s@cret")
    assert u.options == ArmOptions(udp_port=0, watchdog_ms=150, rpc_timeout_s=0.5, spin_us=250)
    assert "s@cret" not in u.redacted() and "***" in u.redacted()


def test_defaults() -> None:
    u = parse_arm_url("kortex://10.0.0.2")
    assert (u.port, u.username, u.password) == (10000, "admin", "admin")
    assert u.options == ArmOptions()
    assert u.options.udp_port == 10001 and u.options.watchdog_ms == 300


@pytest.mark.parametrize("url, message", [
    ("192.168.1.10", "not of the form"),
    ("kortex://", "no host"),
    ("kortex://h:99999", "invalid port"),
    ("kortex://h/path", "has a path"),
    ("kortex://h?speed=3", "unknown option 'speed'.*known options: accel_limit_cm_s2, connection_timeout_ms"),
    ("kortex://h?retries=two", "retries='two'.*not a valid int"),
    ("kortex://h?rpc_timeout_s=abc", "not a valid float"),
    ("kortex://h?watchdog_ms=10", r"outside \[20, 60000\]"),
    ("kortex://h?udp_port=70000", "outside"),
    ("kortex://h?retries=1&retries=2", "given twice"),
    ("kortex://h?spin_us=20000", r"outside \[0, 10000\]"),
    ("kortex://h:0", "port 0; give the arm's port"),  # not the default port 10000 in silence
    ("kortex://admin:a/b@h", "percent-encoded"),
])
def test_bad_urls_name_the_problem(url: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_arm_url(url)


def test_unknown_scheme() -> None:
    with pytest.raises(ValueError, match="unknown scheme 'serial'; known: kortex://"):
        open_arm("serial://127.0.0.1")
    with pytest.raises(ValueError, match="unknown scheme 'http'") as err:
        check_arm_url("http://admin:secret@127.0.0.1")
    assert "secret" not in str(err.value)


@pytest.mark.parametrize("url", ["kortex://admin:s3cret@h:99999", "kortex://admin:s3cret@h/path",
                                 "kortex://admin:s3cret@h?bogus=1", "kortex://admin:s3cret@h?retries=x",
                                 "kortex://admin:s3cret@h?watchdog_ms=1", "admin:s3cret@h",
                                 "kortex://admin:s3cret/x@h:1", "kortex://admin:s3cret?x@h",
                                 "kortex://admin:s3cret#x@h", "kortex://admin:s@3cret@h/p"])
def test_url_errors_never_echo_the_password(url) -> None:
    with pytest.raises(ValueError) as err:
        check_arm_url(url)
    assert "s3cret" not in str(err.value) and "3cret" not in str(err.value)


def test_resolution_order(tmp_path, monkeypatch) -> None:
    config = tmp_path / "neucf.yaml"
    config.write_text("arm_url: kortex://from-file\n")
    monkeypatch.setenv("NEUCF_CONFIG", str(config))
    monkeypatch.delenv("NEUCF_ARM_URL", raising=False)
    assert resolve_arm_url() == "kortex://from-file"
    monkeypatch.setenv("NEUCF_ARM_URL", "kortex://from-env")
    assert resolve_arm_url() == "kortex://from-env"
    assert resolve_arm_url("kortex://from-arg") == "kortex://from-arg"
    monkeypatch.delenv("NEUCF_ARM_URL")
    config.write_text("camera: v4l2:///dev/video0\n")
    with pytest.raises(ValueError, match="no arm URL"):
        resolve_arm_url()
    config.write_text("other: 1\n")
    with pytest.raises(ValueError, match="unknown key.*'other'.*known: arm_url, camera, calib"):
        resolve_arm_url()
