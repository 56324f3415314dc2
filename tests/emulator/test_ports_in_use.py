"""A port already in use: the emulator and the camera service say which one and start nothing.

gRPC's default SO_REUSEPORT used to let a second emulator share the first one's scene port, the
kernel splitting the scene requests between the two (neucf_hw/grpc_server.py).
"""
from __future__ import annotations

import socket
import subprocess
import sys

import grpc
import pytest

from free_ports import free_port
from kortex_emulator.emulator import Emulator, loopback_config
from neucf_hw.camera.errors import CameraError
from neucf_hw.kortex.server import KortexServer, ServiceTable, TableDispatcher
from neucf_hw.pb import neucf_scene_pb2 as pb, neucf_scene_pb2_grpc as pbg


@pytest.fixture(scope="module")
def first():
    emu = Emulator(loopback_config(lockstep=False)).start()
    yield emu
    emu.stop()


def beacon_ids(scene_port: int) -> list[int]:
    with grpc.insecure_channel(f"127.0.0.1:{scene_port}") as ch:
        return sorted(b.id for b in pbg.SceneStub(ch).GetState(pb.Empty(), timeout=5).beacons)


def test_a_second_emulator_on_the_scene_port_is_refused_and_stops_what_it_started(first) -> None:
    tcp, udp = free_port(), free_port(socket.SOCK_DGRAM)
    second = Emulator(loopback_config(lockstep=False, port=tcp, udp_port=udp, scene_port=first.scene_port))
    with pytest.raises(OSError, match=f"cannot bind the scene service to 127.0.0.1:{first.scene_port}"):
        second.start()
    with socket.create_server(("127.0.0.1", tcp)), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
        u.bind(("127.0.0.1", udp))  # the failed start let go of its Kortex ports
    with grpc.insecure_channel(f"127.0.0.1:{first.scene_port}") as ch:  # the first still serves its scene
        placed = pbg.SceneStub(ch).PlaceBeacon(pb.PlaceBeaconRequest(kind=pb.TARGET, x_cm=10.0, y_cm=20.0), timeout=5)
    assert placed.id in beacon_ids(first.scene_port)


def test_kortex_ports_in_use_are_named_and_nothing_is_left_bound(first) -> None:
    with pytest.raises(OSError, match=f"cannot bind tcp 127.0.0.1:{first.port}: Address already in use"):
        KortexServer(TableDispatcher(ServiceTable()), host="127.0.0.1", tcp_port=first.port, udp_port=0).start()
    tcp = free_port()
    with pytest.raises(OSError, match=f"cannot bind udp 127.0.0.1:{first.udp_port}"):
        KortexServer(TableDispatcher(ServiceTable()), host="127.0.0.1", tcp_port=tcp, udp_port=first.udp_port).start()
    with socket.create_server(("127.0.0.1", tcp)):
        pass  # the TCP socket of the failed start was closed


def test_the_emulator_command_names_the_port_in_use(first) -> None:
    cmd = [sys.executable, "-m", "kortex_emulator", "--port", "0", "--udp-port", "0", "--scene-port",
           str(first.scene_port)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    lines = [ln for ln in done.stderr.splitlines() if "kortex-emulator:" in ln and "INFO" not in ln]
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert lines and f"cannot bind the scene service to 127.0.0.1:{first.scene_port}" in lines[-1]
    assert "pick free ports with --port, --udp-port, --scene-port" in lines[-1]
    # the one line, not gRPC's own as well ("E1225 ... add_port.cc:83] Failed to add port to server")
    assert "add_port" not in done.stderr and done.stderr.splitlines()[-1] == lines[-1], done.stderr


def test_the_camera_service_names_the_port_in_use(first, tmp_path) -> None:
    from neucf_hw.camera.cli import calibrate
    from neucf_hw.camera.service import serve

    calib = tmp_path / "virtual.yaml"
    calibrate(source=f"emulator://127.0.0.1:{first.scene_port}", auto=True, out=calib)
    with pytest.raises(CameraError, match=f"cannot bind the camera service to 127.0.0.1:{first.scene_port}"):
        serve(f"emulator://127.0.0.1:{first.scene_port}", calib, port=first.scene_port)
