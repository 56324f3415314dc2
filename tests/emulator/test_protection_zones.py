"""Protection zones over the wire (lockstep): CRUD with ConfigurationChange notifications, bad zones
refused without a trace, and enforcement: twists and planned motions aimed into a zone stop at its
boundary (within 5 mm, never faster than 25 cm/s) with ACTION_ABORT and a REACHED notification."""
from __future__ import annotations

import numpy as np
import pytest

from kortex_emulator.emulator import Emulator, loopback_config
from kortex_emulator.robot.zones import Zone, ZoneError, stop_distance
from kortex_emulator.services.protection_zones import zone_geometry
from neucf_hw.kortex.errors import KortexServerError
from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2

from emu_client import Client

START = np.array([0.30, 0.0, 0.10, 180.0, 0.0, 90.0])  # tool down, room around it in every direction
SPEED_LIMIT = 0.25


def prism(centre, size=(0.1, 0.1, 0.1), name="box", enabled=True) -> Base_pb2.ProtectionZone:
    zone = Base_pb2.ProtectionZone(name=name, is_enabled=enabled)
    zone.shape.shape_type = Base_pb2.RECTANGULAR_PRISM
    zone.shape.origin.x, zone.shape.origin.y, zone.shape.origin.z = (float(v) for v in centre)
    zone.shape.orientation.row1.column1 = zone.shape.orientation.row2.column2 = 1.0
    zone.shape.orientation.row3.column3 = 1.0
    zone.shape.dimensions.extend(size)
    return zone


def go_to_start(emu: Emulator, client: Client) -> None:
    with emu.core.lock:
        q = emu.core.arm.inverse_kinematics(START)
    action = Base_pb2.Action()
    for i, a in enumerate(np.mod(q, 360.0)):
        action.reach_joint_angles.joint_angles.joint_angles.add(joint_identifier=i, value=float(a))
    client.call("Base.ExecuteAction", action)
    emu.core.clock.advance(15.0)
    assert np.abs(emu.core.arm.tool_pose()[:3] - START[:3]).max() < 1e-4


def run(emu: Emulator, client: Client, seconds: float, zone: Base_pb2.ProtectionZone) -> tuple[float, bool]:
    """Advance 1 ms at a time: (peak tool speed, whether the tool was ever inside ``zone``)."""
    geometry = zone_geometry(zone)
    peak, inside = 0.0, False
    for _ in range(int(seconds * 1000)):
        emu.core.clock.advance(0.001)
        with emu.core.lock:
            peak = max(peak, float(np.linalg.norm(emu.core.arm.tool_twist()[:3])))
            inside |= bool(geometry.inside(emu.core.arm.tool_pose()[:3])[0])
    client.settle(emu)
    return peak, inside


@pytest.mark.parametrize("direction, speed", [((1, 0, 0), 0.25), ((0, 1, 0), 0.30), ((0, 0, -1), 0.25),
                                              ((0, -1, 0), 0.05), ((0.6, 0.8, 0.0), 0.20)])
def test_twist_into_a_zone_stops_at_its_boundary(emu, client, direction, speed):
    go_to_start(emu, client)
    u = np.array(direction, dtype=float)
    u /= np.linalg.norm(u)
    gap = 0.12  # the zone's face is 12 cm ahead, square to the motion
    across = np.cross([0, 0, 1.0], u) if abs(u[2]) < 0.9 else np.array([1.0, 0, 0])
    across /= np.linalg.norm(across)
    rotation = np.column_stack([u, across, np.cross(u, across)])  # the zone's x axis along the motion
    zone = prism(START[:3] + u * (gap + 0.05))
    for r, row in zip(rotation, (zone.shape.orientation.row1, zone.shape.orientation.row2, zone.shape.orientation.row3)):
        row.column1, row.column2, row.column3 = (float(v) for v in r)
    reached = client.record("OnNotificationProtectionZoneTopic", Base_pb2.ProtectionZoneNotification)
    handle = client.call("Base.CreateProtectionZone", zone, Base_pb2.ProtectionZoneHandle)
    client.subscribe_actions()
    action = Base_pb2.Action(name="twist into the zone")
    action.handle.identifier = 99
    twist = action.send_twist_command
    twist.reference_frame = Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE
    twist.twist.linear_x, twist.twist.linear_y, twist.twist.linear_z = (float(v) for v in u * speed)
    client.call("Base.ExecuteAction", action)
    peak, inside = run(emu, client, gap / min(speed, SPEED_LIMIT) + 1.0, zone)
    travelled = (emu.core.arm.tool_pose()[:3] - START[:3]) @ u
    assert 0.0 <= gap - travelled <= 0.005, f"stopped {1000 * (gap - travelled):.2f} mm before the boundary"
    assert not inside and not emu.core.arm.busy
    assert peak <= SPEED_LIMIT + 1e-6
    abort = client.wait_event({Base_pb2.ACTION_ABORT, Base_pb2.ACTION_END})
    assert abort.action_event == Base_pb2.ACTION_ABORT and abort.handle.identifier == 99
    assert abort.abort_details == Errors_pb2.CONTROL_OUTSIDE_WORKSPACE
    assert [i.trajectory_info_type for i in abort.trajectory_info] == [Base_pb2.ENTERING_PROTECTION_ZONE]
    assert [(n.event, n.handle.identifier) for n in reached] == [(Base_pb2.REACHED, handle.identifier)]


def test_reach_into_a_zone_stops_at_its_boundary_and_a_disabled_zone_does_not(emu, client):
    go_to_start(emu, client)
    zone = prism(START[:3] + np.array([0.10 + 0.05, 0.0, 0.0]))
    handle = client.call("Base.CreateProtectionZone", zone, Base_pb2.ProtectionZoneHandle)
    client.subscribe_actions()
    target = Base_pb2.Action(name="reach through")
    target.handle.identifier = 7
    p = target.reach_pose.target_pose
    p.x, p.y, p.z, p.theta_x, p.theta_y, p.theta_z = START[0] + 0.2, START[1], START[2], *START[3:]
    client.call("Base.ExecuteAction", target)
    peak, inside = run(emu, client, 3.0, zone)
    stop_gap = START[0] + 0.10 - emu.core.arm.tool_pose()[0]
    assert 0.0 <= stop_gap <= 0.005 and not inside and peak <= SPEED_LIMIT + 1e-6, stop_gap
    assert client.wait_event({Base_pb2.ACTION_START}).handle.identifier == 7
    assert client.wait_event({Base_pb2.ACTION_ABORT, Base_pb2.ACTION_END}).action_event == Base_pb2.ACTION_ABORT
    zone.handle.CopyFrom(handle)
    zone.is_enabled = False  # a disabled zone is stored but not enforced
    client.call("Base.UpdateProtectionZone", zone)
    client.call("Base.ExecuteAction", target)
    run(emu, client, 3.0, zone)
    assert emu.core.arm.tool_pose()[0] == pytest.approx(START[0] + 0.2, abs=1e-4)
    assert client.wait_event({Base_pb2.ACTION_END}).handle.identifier == 7


def test_zone_crud_and_configuration_change_notifications(emu, client):
    changes = client.record("OnNotificationConfigurationChangeTopic", Base_pb2.ConfigurationChangeNotification)
    assert len(client.call("Base.ReadAllProtectionZones", None, Base_pb2.ProtectionZoneList).protection_zones) == 0
    a = client.call("Base.CreateProtectionZone", prism((0.5, 0.3, 0.2), name="a"), Base_pb2.ProtectionZoneHandle)
    b = client.call("Base.CreateProtectionZone", prism((0.5, -0.3, 0.2), name="b"), Base_pb2.ProtectionZoneHandle)
    assert (a.identifier, b.identifier) == (1, 2) and a.permission == 7
    read = client.call("Base.ReadProtectionZone", a, Base_pb2.ProtectionZone)
    assert read.name == "a" and list(read.shape.dimensions) == pytest.approx([0.1, 0.1, 0.1])
    assert read.handle.identifier == a.identifier
    read.name = "a2"
    read.shape.dimensions[0] = 0.2
    client.call("Base.UpdateProtectionZone", read)
    again = client.call("Base.ReadProtectionZone", a, Base_pb2.ProtectionZone)
    assert again.name == "a2" and again.shape.dimensions[0] == pytest.approx(0.2)
    client.call("Base.DeleteProtectionZone", b)
    names = [z.name for z in client.call("Base.ReadAllProtectionZones", None, Base_pb2.ProtectionZoneList).protection_zones]
    assert names == ["a2"]
    with pytest.raises(KortexServerError) as info:
        client.call("Base.ReadProtectionZone", b, Base_pb2.ProtectionZone)
    assert info.value.sub_code == Errors_pb2.ENTITY_NOT_FOUND
    client.settle(emu)
    client.wait_for(lambda: len(changes) == 4)
    assert [(c.event, c.protection_zone_handle.identifier) for c in changes] == [
        (Base_pb2.CONFIGURATION_CREATED, 1), (Base_pb2.CONFIGURATION_CREATED, 2),
        (Base_pb2.CONFIGURATION_UPDATED, 1), (Base_pb2.CONFIGURATION_DELETED, 2)]
    assert all(c.connection.connection_identifier == client.router.session_id for c in changes)


@pytest.mark.parametrize("size", [(0.0, 0.1, 0.1), (0.1, -0.1, 0.1), (0.1, 0.1), (float("nan"), 0.1, 0.1)])
def test_zone_of_zero_or_bad_size_is_refused_and_nothing_changes(emu, client, size):
    changes = client.record("OnNotificationConfigurationChangeTopic", Base_pb2.ConfigurationChangeNotification)
    good = client.call("Base.CreateProtectionZone", prism((0.5, 0.3, 0.2)), Base_pb2.ProtectionZoneHandle)
    before = client.call("Base.ReadAllProtectionZones", None, Base_pb2.ProtectionZoneList)
    guarded = dict(emu.core.arm.zone_guard.zones)
    with pytest.raises(KortexServerError) as info:
        client.call("Base.CreateProtectionZone", prism((0.5, -0.3, 0.2), size=size), Base_pb2.ProtectionZoneHandle)
    assert info.value.sub_code == Errors_pb2.INVALID_PARAM
    bad = prism((0.5, 0.3, 0.2), size=size)
    bad.handle.CopyFrom(good)
    with pytest.raises(KortexServerError) as info:
        client.call("Base.UpdateProtectionZone", bad)
    assert info.value.sub_code == Errors_pb2.INVALID_PARAM
    assert client.call("Base.ReadAllProtectionZones", None, Base_pb2.ProtectionZoneList) == before
    assert emu.core.arm.zone_guard.zones == guarded
    client.settle(emu)
    assert [c.event for c in changes] == [Base_pb2.CONFIGURATION_CREATED]
    with pytest.raises(KortexServerError) as info:  # and an unknown handle
        client.call("Base.DeleteProtectionZone", Base_pb2.ProtectionZoneHandle(identifier=42))
    assert info.value.sub_code == Errors_pb2.ENTITY_NOT_FOUND


def test_tool_inside_a_new_zone_is_reported_and_may_leave(emu, client):
    go_to_start(emu, client)
    notes = client.record("OnNotificationProtectionZoneTopic", Base_pb2.ProtectionZoneNotification)
    client.call("Base.CreateProtectionZone", prism(START[:3], size=(0.06, 0.06, 0.06)), Base_pb2.ProtectionZoneHandle)
    emu.core.clock.advance(0.02)
    twist = Base_pb2.TwistCommand(reference_frame=Common_pb2.CARTESIAN_REFERENCE_FRAME_BASE)
    twist.twist.linear_y = 0.05
    client.call("Base.SendTwistCommand", twist)
    emu.core.clock.advance(1.5)
    client.call("Base.Stop")
    emu.core.clock.advance(0.5)
    client.settle(emu)
    assert [n.event for n in notes] == [Base_pb2.ENTERED, Base_pb2.EXITED]
    assert emu.core.arm.tool_pose()[1] > 0.03


def test_zone_geometry_and_stopping_distance():
    cyl = Zone.make("CYLINDER", (0.0, 0.0, 0.0), np.eye(3), (0.1, 0.4))  # radius, height
    assert cyl.inside(np.array([[0.09, 0.0, 0.19], [0.11, 0.0, 0.0], [0.0, 0.0, 0.21]])).tolist() == [True, False, False]
    assert cyl.entry_distance((0.5, 0.0, 0.0), (-1.0, 0.0, 0.0)) == pytest.approx(0.4)
    assert cyl.entry_distance((0.0, 0.0, 0.5), (0.0, 0.0, -1.0)) == pytest.approx(0.3)
    assert cyl.entry_distance((0.5, 0.0, 0.0), (1.0, 0.0, 0.0)) is None
    ball = Zone.make("SPHERE", (1.0, 0.0, 0.0), np.eye(3), (0.2,))
    assert ball.entry_distance((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)) == pytest.approx(0.8)
    assert ball.entry_distance((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)) is None  # already inside
    for shape, dims in (("SPHERE", (0.0,)), ("CYLINDER", (0.1,)), ("CONE", (0.1,))):
        with pytest.raises(ZoneError):
            Zone.make(shape, (0, 0, 0), np.eye(3), dims)
    with pytest.raises(ZoneError):
        Zone.make("SPHERE", (0, 0, 0), np.diag([1.0, 1.0, -1.0]), (0.1,))  # a reflection
    # 25 cm/s with a = 0.5 m/s^2, j = 5 m/s^3: 0.6 s to stop, 7.5 cm
    assert stop_distance(0.25, 0.5, 5.0) == pytest.approx(0.075)
    assert stop_distance(0.0, 0.5, 5.0) == 0.0


def test_config_preloads_zones_and_refuses_bad_ones():
    zone = {"name": "table edge", "isEnabled": True,
            "shape": {"shapeType": "RECTANGULAR_PRISM", "origin": {"x": 0.6, "y": 0.0, "z": 0.0},
                      "dimensions": [0.1, 1.0, 0.5]}}
    with Emulator(loopback_config(scene_port=None, protection_zones=[zone])) as emu:
        c = Client(emu)
        try:
            zones = c.call("Base.ReadAllProtectionZones", None, Base_pb2.ProtectionZoneList).protection_zones
            assert [(z.name, z.handle.identifier) for z in zones] == [("table edge", 1)]
            assert set(emu.core.arm.zone_guard.zones) == {1}
        finally:
            c.close()
    bad = dict(zone, shape=dict(zone["shape"], dimensions=[0.1, 0.0, 0.5]))
    with pytest.raises(ValueError, match=r"protection_zones\[0\].*positive"):
        Emulator(loopback_config(scene_port=None, protection_zones=[bad]))
    with pytest.raises(ValueError, match=r"protection_zones\[0\]: not a ProtectionZone"):
        Emulator(loopback_config(scene_port=None, protection_zones=[{"shape": {"radius": 2}}]))
