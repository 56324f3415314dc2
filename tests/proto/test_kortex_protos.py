"""Our Kortex-compatible .proto files against the layouts decoded from the official client.

The reference is ../shared/reference/kortex/desc_*.txt (or $NEUCF_SHARED): one listing per
official ``*_pb2.py``. Every message and enum we define must match it exactly (package, field
numbers, types, repeated labels, oneofs, enum values). A field the official message has and
ours lacks must be ``reserved`` in ours, so that every omission is deliberate.

If $KORTEX_API_PATH points at the folder holding the official ``kortex_api`` package, the
descriptors and serialised bytes are also compared with it directly, in a subprocess using
protobuf's pure-Python backend (the official _pb2 files are protoc-3.5 era).
"""
from __future__ import annotations

import base64
import csv
import importlib
import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2, json_format

REPO = Path(__file__).resolve().parents[2]

# Our generated modules, by .proto file name.
OUR_FILES = [
    "Common",
    "Session",
    "Base",
    "BaseCyclic",
    "ControlConfig",
    "ProductConfiguration",
    "DeviceManager",
    "DeviceConfig",
    "GripperCyclicMessage",
    "InterconnectCyclicMessage",
]
# Files for which no desc_*.txt listing exists in ../shared (checked by hand-written facts below).
NO_LISTING = {"DeviceConfig"}
# Enums we deliberately define only in part (proto3 enums are open, so other values still parse).
PARTIAL_ENUMS = {"Kinova.Api.Common.CountryCodeIdentifier"}
# Imports we deliberately leave out (none today).
OMITTED_DEPS: dict[str, set[str]] = {}


def _shared_dir() -> Path | None:
    env = os.environ.get("NEUCF_SHARED")
    for candidate in ([Path(env)] if env else []) + [REPO.parent / "shared"]:
        if candidate.is_dir():
            return candidate
    return None


def _kortex_ref() -> Path:
    shared = _shared_dir()
    if shared is None or not (shared / "reference" / "kortex").is_dir():
        pytest.skip("../shared/reference/kortex is not present")
    return shared / "reference" / "kortex"


def _module(name: str):
    return importlib.import_module(f"neucf_hw.pb.{name}_pb2")


def _file_proto(name: str) -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto()
    _module(name).DESCRIPTOR.CopyToProto(fdp)
    return fdp


# ---------------------------------------------------------------- desc_*.txt parsing

@dataclass
class RefField:
    type: str  # scalar name ("float") or fully qualified type (".Kinova.Api.Base.Pose")
    number: int
    repeated: bool
    oneof: str | None


@dataclass
class RefFile:
    name: str
    package: str
    deps: list[str]
    public: set[str]
    enums: dict[str, list[tuple[str, int]]] = field(default_factory=dict)
    messages: dict[str, dict[str, RefField]] = field(default_factory=dict)


_HEADER = re.compile(r"^// file (\S+) package (\S+) deps \[(.*)\] public \[(.*)\]$")
_ENUM = re.compile(r"^enum (\w+) \{ (.*) \}$")
_MESSAGE = re.compile(r"^message (\w+) \{$")
# oneof members are marked "[oneof name]" or, in some listings, "// oneof name"
_FIELD = re.compile(r"^\s+(repeated )?(\S+) (\w+) = (\d+);(?: \[oneof (\w+)\]|\s+// oneof (\w+))?$")


def parse_listing(path: Path) -> RefFile:
    ref: RefFile | None = None
    current: dict[str, RefField] | None = None
    in_service = False
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        if ref is None:
            m = _HEADER.match(line)
            assert m, f"{path.name}: unexpected first line {line!r}"
            deps = re.findall(r"'([^']+)'", m.group(3))
            public = {deps[int(i)] for i in re.findall(r"\d+", m.group(4))}
            ref = RefFile(m.group(1), m.group(2), deps, public)
            continue
        if in_service:
            in_service = line != "}"
            continue
        if current is not None:
            if line == "}":
                current = None
                continue
            m = _FIELD.match(line)
            assert m, f"{path.name}: unparsed field line {line!r}"
            current[m.group(3)] = RefField(m.group(2), int(m.group(4)), bool(m.group(1)), m.group(5) or m.group(6))
            continue
        if m := _ENUM.match(line):
            values = []
            for item in m.group(2).split(", "):
                name, _, number = item.partition("=")
                values.append((name, int(number)))
            ref.enums[m.group(1)] = values
        elif m := _MESSAGE.match(line):
            current = ref.messages.setdefault(m.group(1), {})
        elif line.startswith("service "):
            in_service = True
        else:
            raise AssertionError(f"{path.name}: unparsed line {line!r}")
    assert ref is not None, f"{path.name} is empty"
    return ref


def _listing(name: str) -> RefFile:
    path = _kortex_ref() / f"desc_{name}.txt"
    if not path.is_file():
        pytest.skip(f"{path.name} is not present")
    return parse_listing(path)


def _type_of(f: descriptor_pb2.FieldDescriptorProto) -> str:
    if f.type in (f.TYPE_MESSAGE, f.TYPE_ENUM):
        return f.type_name
    return descriptor_pb2.FieldDescriptorProto.Type.Name(f.type)[len("TYPE_"):].lower()


def _our_fields(msg: descriptor_pb2.DescriptorProto) -> dict[str, RefField]:
    out = {}
    for f in msg.field:
        oneof = msg.oneof_decl[f.oneof_index].name if f.HasField("oneof_index") else None
        out[f.name] = RefField(_type_of(f), f.number, f.label == f.LABEL_REPEATED, oneof)
    return out


def _reserved(msg: descriptor_pb2.DescriptorProto) -> set[int]:
    return {n for r in msg.reserved_range for n in range(r.start, r.end)}


LISTED = [n for n in OUR_FILES if n not in NO_LISTING]


# ---------------------------------------------------------------- tests against the listings

def test_listing_parser_reads_known_facts():
    ref = _listing("Session")
    assert ref.package == "Kinova.Api.Session"
    assert ref.public == {"Common.proto"}
    assert ref.messages["CreateSessionInfo"]["session_inactivity_timeout"] == RefField("uint32", 2, False, None)
    base = _listing("Base")
    assert base.messages["Action"]["reach_pose"].oneof == "action_parameters"
    assert base.messages["JointAngles"]["joint_angles"].repeated
    assert ("TRAJECTORY_ERROR_TYPE_ZERO_DISTANCE", 4) in base.enums["TrajectoryErrorType"]


@pytest.mark.parametrize("name", LISTED)
def test_file_package_and_imports(name):
    ref, ours = _listing(name), _file_proto(name)
    assert ours.name == f"{name}.proto"
    assert ours.package == ref.package
    assert ours.syntax == "proto3"
    deps = list(ours.dependency)
    assert set(deps) | OMITTED_DEPS.get(name, set()) == set(ref.deps)
    public = {deps[i] for i in ours.public_dependency}
    assert public == ref.public - OMITTED_DEPS.get(name, set())


@pytest.mark.parametrize("name", LISTED)
def test_messages_match_listing(name):
    ref, ours = _listing(name), _file_proto(name)
    assert ours.message_type, f"{name}.proto defines no messages"
    for msg in ours.message_type:
        assert msg.name in ref.messages, f"{name}: {msg.name} is not an official message"
        assert not msg.nested_type and not msg.enum_type, f"{msg.name}: official types are flat"
        expected, got = ref.messages[msg.name], _our_fields(msg)
        for fname, f in got.items():
            assert fname in expected, f"{msg.name}.{fname} is not an official field"
            assert f == expected[fname], f"{msg.name}.{fname}: ours {f}, official {expected[fname]}"
        reserved = _reserved(msg)
        for fname, f in expected.items():
            if fname not in got:
                assert f.number in reserved, (
                    f"{msg.name}.{fname} (= {f.number}) is missing and not reserved"
                )


@pytest.mark.parametrize("name", LISTED)
def test_enums_match_listing(name):
    ref, ours = _listing(name), _file_proto(name)
    for enum in ours.enum_type:
        assert enum.name in ref.enums, f"{name}: {enum.name} is not an official enum"
        got = [(v.name, v.number) for v in enum.value]
        expected = ref.enums[enum.name]
        if f"{ours.package}.{enum.name}" in PARTIAL_ENUMS:
            assert set(got) <= set(expected), f"{enum.name}: values not in the official enum"
            assert ("UNSPECIFIED_COUNTRY_CODE", 0) in got
        else:
            assert got == expected, f"{enum.name}: ours {got}, official {expected}"


REQUIRED = {
    "Common": ["Empty", "NotificationOptions", "NotificationHandle", "Timestamp", "UserProfileHandle",
               "Connection", "DeviceHandle", "ArmState", "CartesianReferenceFrame", "NotificationType",
               "DeviceTypes", "Permission"],
    "Session": ["CreateSessionInfo", "ConnectionList"],
    "Base": ["ActionHandle", "RequestedActionType", "Action", "ActionList", "ActionNotification",
             "TrajectoryInfo", "ArmStateNotification", "ArmStateInformation", "ServoingModeInformation",
             "ServoingModeNotification", "Pose", "Twist", "TwistCommand", "JointAngle", "JointAngles",
             "JointSpeed", "JointSpeeds", "ConstrainedPose", "ConstrainedJointAngles", "CartesianSpeed",
             "CartesianTrajectoryConstraint", "JointTrajectoryConstraint", "IKData", "ActuatorInformation",
             "JointsLimitationsList", "JointLimitation", "TwistLimitation", "WaypointList", "Waypoint",
             "CartesianWaypoint", "AngularWaypoint", "WaypointValidationReport", "TrajectoryErrorReport",
             "TrajectoryErrorElement", "OperatingModeInformation", "FullUserProfile", "ActionType",
             "ActionEvent", "ServoingMode", "LimitationType", "JointTrajectoryConstraintType",
             "TrajectoryErrorType", "TrajectoryErrorIdentifier", "TrajectoryInfoType", "GripperCommand",
             "GripperRequest", "Gripper", "Finger", "GripperMode", "UserProfile", "UserProfileList", "UserList",
             "UserNotification", "Sequence", "SequenceTask", "SequenceHandle", "SequenceList",
             "SequenceInfoNotification", "EventIdSequenceInfoNotification", "ProtectionZone",
             "ProtectionZoneHandle", "ProtectionZoneList", "ZoneShape", "ShapeType", "Point", "RotationMatrix",
             "ProtectionZoneNotification", "ProtectionZoneEvent", "ConfigurationChangeNotification",
             "ConfigurationNotificationEvent"],
    "BaseCyclic": ["Command", "Feedback", "ActuatorCommand", "ActuatorFeedback", "BaseFeedback",
                   "ActuatorCustomData", "CustomData"],
    "GripperCyclicMessage": ["MessageId", "MotorCommand", "Command", "MotorFeedback", "Feedback", "CustomData"],
    "InterconnectCyclicMessage": ["MessageId", "Command", "Feedback", "CustomData"],
    "ControlConfig": ["KinematicLimits", "KinematicLimitsList", "ControlModeInformation", "ControlMode",
                      "TwistLinearSoftLimit", "TwistAngularSoftLimit", "JointSpeedSoftLimits",
                      "JointAccelerationSoftLimits", "ControlConfigurationNotification",
                      "ControlModeNotification"],
    "ProductConfiguration": ["CompleteProductConfiguration", "ModelId", "ArmLaterality", "BaseType",
                             "EndEffectorType", "VisionModuleType", "InterfaceModuleType", "WristType",
                             "BrakeType"],
    "DeviceManager": ["DeviceHandles"],
    "DeviceConfig": ["DeviceType", "FirmwareVersion", "BootloaderVersion", "ModelNumber", "PartNumber",
                     "PartNumberRevision", "SerialNumber", "MACAddress"],
}


@pytest.mark.parametrize("name", OUR_FILES)
def test_required_subset_is_defined(name):
    ours = _file_proto(name)
    defined = {m.name for m in ours.message_type} | {e.name for e in ours.enum_type}
    missing = [n for n in REQUIRED[name] if n not in defined]
    assert not missing, f"{name}.proto lacks {missing}"


def test_action_oneof_is_complete():
    """Every official Action parameter is present (none needed leaving out)."""
    ref = _listing("Base").messages["Action"]
    ours = _our_fields(next(m for m in _file_proto("Base").message_type if m.name == "Action"))
    assert set(ours) == set(ref)


def test_device_config_identity_messages():
    """DeviceConfig has no listing in ../shared: its facts (decoded from the official client) inline."""
    expected = {
        "DeviceType": ("device_type", ".Kinova.Api.Common.DeviceTypes"),
        "FirmwareVersion": ("firmware_version", "uint32"),
        "BootloaderVersion": ("bootloader_version", "uint32"),
        "ModelNumber": ("model_number", "string"),
        "PartNumber": ("part_number", "string"),
        "SerialNumber": ("serial_number", "string"),
        "MACAddress": ("mac_address", "bytes"),
        "PartNumberRevision": ("part_number_revision", "string"),
    }
    ours = _file_proto("DeviceConfig")
    assert ours.package == "Kinova.Api.DeviceConfig"
    got = {m.name: _our_fields(m) for m in ours.message_type}
    assert set(got) == set(expected)
    for msg, (fname, ftype) in expected.items():
        assert got[msg] == {fname: RefField(ftype, 1, False, None)}, msg


# Service ids (kortex_wire.md 3.2) of the services whose payloads we define.
SERVICES = {"Session": 1, "Base": 2, "BaseCyclic": 3, "DeviceConfig": 9, "ControlConfig": 16,
            "DeviceManager": 23}
# The RPCs the emulator serves / the driver and the official examples call.
RPCS = {
    "Session": ["CreateSession", "CloseSession", "KeepAlive", "GetConnections"],
    "Base": ["CreateUserProfile", "UpdateUserProfile", "ReadUserProfile", "DeleteUserProfile",
             "ReadAllUserProfiles", "ReadAllUsers", "CreateSequence", "UpdateSequence", "ReadSequence",
             "DeleteSequence", "ReadAllSequences", "PlaySequence", "PlayAdvancedSequence", "StopSequence",
             "PauseSequence", "ResumeSequence", "CreateProtectionZone", "UpdateProtectionZone",
             "ReadProtectionZone", "DeleteProtectionZone", "ReadAllProtectionZones",
             "OnNotificationConfigurationChangeTopic", "OnNotificationSequenceInfoTopic",
             "OnNotificationProtectionZoneTopic", "OnNotificationUserTopic", "ReadAction", "ReadAllActions", "ExecuteActionFromReference",
             "ExecuteAction", "StopAction", "Unsubscribe", "OnNotificationActionTopic",
             "OnNotificationRobotEventTopic", "PlayCartesianTrajectory", "Stop",
             "GetMeasuredCartesianPose", "SendTwistCommand", "PlayJointTrajectory",
             "GetMeasuredJointAngles", "SendJointSpeedsCommand", "SendGripperCommand",
             "GetMeasuredGripperMovement", "ApplyEmergencyStop", "ClearFaults", "GetControlMode",
             "GetOperatingMode", "SetServoingMode", "GetServoingMode", "OnNotificationServoingModeTopic",
             "GetActuatorCount", "GetArmState", "OnNotificationArmStateTopic",
             "GetAllJointsSpeedHardLimitation", "GetTwistHardLimitation", "GetProductConfiguration",
             "GetTrajectoryErrorReport", "GetAllJointsSpeedSoftLimitation", "GetTwistSoftLimitation",
             "GetFirmwareBundleVersions", "ExecuteWaypointTrajectory", "ComputeForwardKinematics",
             "ComputeInverseKinematics", "ValidateWaypointList"],
    "BaseCyclic": ["Refresh", "RefreshCommand", "RefreshFeedback", "RefreshCustomData"],
    "DeviceManager": ["ReadAllDevices"],
    "DeviceConfig": ["GetDeviceType", "GetFirmwareVersion", "GetBootloaderVersion", "GetModelNumber",
                     "GetPartNumber", "GetSerialNumber", "GetMACAddress", "GetPartNumberRevision"],
    "ControlConfig": ["GetKinematicHardLimits", "GetKinematicSoftLimits", "GetAllKinematicSoftLimits",
                      "SetTwistLinearSoftLimit", "SetTwistAngularSoftLimit", "SetJointSpeedSoftLimits",
                      "SetJointAccelerationSoftLimits", "GetControlMode",
                      "OnNotificationControlConfigurationTopic", "Unsubscribe",
                      "OnNotificationControlModeTopic"],
}


def _resolve(service: str, type_name: str):
    package, _, msg = type_name.rpartition(".") if "." in type_name else (service, "", type_name)
    return getattr(_module(package), msg)


def test_rpc_payload_types_resolve():
    """Request, response and notification types of every RPC we serve exist in our modules."""
    path = _kortex_ref() / "rpc_table_full.tsv"
    if not path.is_file():
        pytest.skip("rpc_table_full.tsv is not present")
    with path.open() as fh:
        rows = {(r["service"], r["rpc"]): r for r in csv.DictReader(fh, delimiter="\t")}
    for service, rpcs in RPCS.items():
        for rpc in rpcs:
            row = rows[(service, rpc)]
            assert int(row["service_id"]) == SERVICES[service]
            for column in ("request", "response", "notification_payload"):
                if row[column]:
                    cls = _resolve(service, row[column])
                    assert cls.DESCRIPTOR.full_name.endswith(row[column].split(".")[-1])


# ---------------------------------------------------------------- wire bytes

def test_create_session_info_bytes():
    """kortex_wire.md 2.4: the CreateSession payload is 21 bytes."""
    from neucf_hw.pb import Session_pb2

    info = Session_pb2.CreateSessionInfo(username="admin", session_inactivity_timeout=60000,
                                         password="admin", connection_inactivity_timeout=2000)
    data = info.SerializeToString()
    assert len(data) == 21
    assert data == bytes.fromhex("0a0561646d696e" "10e0d403" "1a0561646d696e" "20d00f")


def test_create_session_frame_is_45_bytes():
    from neucf_hw.pb import Frame_pb2, Session_pb2

    payload = Session_pb2.CreateSessionInfo(username="admin", session_inactivity_timeout=60000,
                                            password="admin", connection_inactivity_timeout=2000)
    frame = Frame_pb2.Frame(payload=payload.SerializeToString())
    frame.header.frame_info = 0x11000000
    frame.header.message_info = 0x00000001
    frame.header.service_info = 0x10010001
    frame.header.payload_info = 21
    data = frame.SerializeToString()
    assert len(data) == 45
    assert data.endswith(bytes.fromhex("1215") + payload.SerializeToString())


def test_small_messages_bytes():
    from neucf_hw.pb import Base_pb2, BaseCyclic_pb2, Common_pb2

    assert Common_pb2.NotificationHandle(identifier=7).SerializeToString() == b"\x08\x07"
    # permission (field 3) is fixed32: tag 0x1d then 4 little-endian bytes.
    handle = Base_pb2.ActionHandle(identifier=2, action_type=Base_pb2.REACH_JOINT_ANGLES, permission=7)
    assert handle.SerializeToString() == bytes.fromhex("0802" "1007" "1d07000000")
    note = Base_pb2.ActionNotification(action_event=Base_pb2.ACTION_END, handle=handle,
                                       abort_details=Base_pb2.ROBOT_IN_FAULT)
    assert note.SerializeToString() == bytes.fromhex("0801" "1209" "080210071d07000000" "2816")
    # repeated floats are packed (proto3 default, as in the official files).
    wp = Base_pb2.AngularWaypoint(angles=[1.0, 2.0], duration=5.0)
    assert wp.SerializeToString() == bytes.fromhex("0a08" "0000803f" "00000040" "1d0000a040")
    fb = BaseCyclic_pb2.Feedback(frame_id=0x01020304)
    fb.base.active_state = Common_pb2.ARMSTATE_SERVOING_READY
    assert fb.SerializeToString() == bytes.fromhex("0d04030201" "12021007")
    twist = Base_pb2.TwistCommand(reference_frame=Base_pb2.CARTESIAN_REFERENCE_FRAME_TOOL)
    twist.twist.angular_z = 5.0
    assert twist.SerializeToString() == bytes.fromhex("0802" "1205" "350000a040")


def test_public_imports_reexport_like_the_official_modules():
    """The official examples use Base_pb2.NotificationOptions, Base_pb2.CARTESIAN_REFERENCE_FRAME_TOOL
    and Base_pb2.ProductConfiguration__pb2.MODEL_ID_L31; Base's own names win over imported ones."""
    from neucf_hw.pb import Base_pb2, Common_pb2, Errors_pb2

    assert Base_pb2.NotificationOptions is Common_pb2.NotificationOptions
    assert Base_pb2.CARTESIAN_REFERENCE_FRAME_TOOL == 2
    assert Base_pb2.ProductConfiguration__pb2.MODEL_ID_L31 == 2
    assert Base_pb2.SINGLE_LEVEL_SERVOING == 2  # ServoingMode, not SubErrorCodes (26)
    assert Errors_pb2.SINGLE_LEVEL_SERVOING == 26
    assert Base_pb2.ActionEvent.Name(Base_pb2.ACTION_ABORT) == "ACTION_ABORT"


# ---------------------------------------------------------------- against the official client

_OFFICIAL_SCRIPT = r"""
import base64, importlib, json, sys
from google.protobuf import descriptor_pb2, json_format
names, samples = json.loads(sys.stdin.read())
out = {"files": {}, "bytes": []}
for name in names:
    mod = importlib.import_module("kortex_api.autogen.messages.%s_pb2" % name)
    fdp = descriptor_pb2.FileDescriptorProto()
    mod.DESCRIPTOR.CopyToProto(fdp)
    out["files"][name] = base64.b64encode(fdp.SerializeToString()).decode()
for module, msg, value in samples:
    cls = getattr(importlib.import_module("kortex_api.autogen.messages.%s_pb2" % module), msg)
    obj = json_format.ParseDict(value, cls())
    out["bytes"].append(base64.b64encode(obj.SerializeToString(deterministic=True)).decode())
print(json.dumps(out))
"""

SAMPLES = [
    ("Session", "CreateSessionInfo", {"username": "admin", "password": "admin",
                                      "sessionInactivityTimeout": 60000, "connectionInactivityTimeout": 2000}),
    ("Base", "Action", {"name": "Home", "handle": {"identifier": 2, "actionType": "REACH_JOINT_ANGLES",
                                                   "permission": 7},
                        "reachJointAngles": {"jointAngles": {"jointAngles": [
                            {"jointIdentifier": i, "value": 10.5 * i} for i in range(6)]},
                            "constraint": {"type": "JOINT_CONSTRAINT_DURATION", "value": 3.0}}}),
    ("Base", "Action", {"executeWaypointList": {"duration": 0.0, "useOptimalBlending": True, "waypoints": [
        {"name": "w0", "cartesianWaypoint": {"pose": {"x": 0.439, "y": 0.194, "z": 0.448, "thetaX": 90.6},
                                             "referenceFrame": "CARTESIAN_REFERENCE_FRAME_BASE",
                                             "blendingRadius": 0.1}},
        {"name": "w1", "angularWaypoint": {"angles": [0.0, 344.0, 75.0, 360.0, 300.0, 0.0],
                                           "duration": 5.0}}]}}),
    ("Base", "ActionNotification", {"actionEvent": "ACTION_ABORT", "abortDetails": "ROBOT_IN_FAULT",
                                    "handle": {"identifier": 1001}, "timestamp": {"sec": 5, "usec": 7},
                                    "trajectoryInfo": [{"trajectoryInfoType": "WAYPOINT_REACHED",
                                                        "waypointIndex": 2}]}),
    ("Base", "TwistCommand", {"referenceFrame": "CARTESIAN_REFERENCE_FRAME_TOOL",
                              "twist": {"linearY": 0.03, "angularZ": 5.0}}),
    ("Base", "JointSpeeds", {"jointSpeeds": [{"jointIdentifier": 0, "value": 20.0},
                                             {"jointIdentifier": 3, "value": -20.0}]}),
    ("Base", "WaypointValidationReport", {"trajectoryErrorReport": {"trajectoryErrorElements": [
        {"errorType": "TRAJECTORY_ERROR_TYPE_INVALID_JOINT_SPEED", "errorValue": 1.5, "message": "x",
         "waypointIndex": 1}]}}),
    ("Base", "IKData", {"cartesianPose": {"x": 0.3, "z": 0.2, "thetaZ": 90.0},
                        "guess": {"jointAngles": [{"value": -1.0}, {"value": 359.0}]}}),
    ("ProductConfiguration", "CompleteProductConfiguration", {
        "kin": "L31", "model": "MODEL_ID_L31", "countryCode": {"identifier": "CANADA_CA"},
        "degreeOfFreedom": 6, "baseType": "BASE_TYPE_L31_FIXED",
        "endEffectorType": "END_EFFECTOR_TYPE_L31_GRIPPER_2F", "interfaceModuleType": "INTERFACE_MODULE_TYPE_L31",
        "armLaterality": "ARM_LATERALITY_NOT_APPLICABLE", "wristType": "WRIST_TYPE_NOT_APPLICABLE",
        "brakeType": "BRAKE_TYPE_NOT_INSTALLED"}),
    ("BaseCyclic", "Feedback", {"frameId": 513, "base": {"activeState": "ARMSTATE_SERVOING_READY",
                                                         "toolPoseX": 0.25, "commandedToolPoseThetaZ": 90.0},
                                "actuators": [{"position": 10.0, "velocity": -1.0, "faultBankA": 4}] * 6}),
    ("BaseCyclic", "Command", {"frameId": 9, "actuators": [{"commandId": 9, "position": 1.0, "flags": 1}] * 6}),
    ("BaseCyclic", "Command", {"frameId": 3, "interconnect": {"commandId": {"identifier": 4}, "gripperCommand": {
        "commandId": {"identifier": 5}, "motorCmd": [{"position": 40.0, "velocity": 20.0, "force": 100.0}]}}}),
    ("BaseCyclic", "Feedback", {"frameId": 7, "interconnect": {"feedbackId": {"identifier": 1}, "voltage": 24.0,
                                                            "gripperFeedback": {"motor": [
                                                                {"motorId": 1, "position": 12.5, "velocity": 3.0,
                                                                 "currentMotor": 0.2}]}}}),
    ("Base", "ProtectionZone", {"handle": {"identifier": 3, "permission": 7}, "name": "z", "isEnabled": True,
                                "shape": {"shapeType": "RECTANGULAR_PRISM", "origin": {"x": 0.75, "z": 0.4},
                                          "orientation": {"row1": {"column1": 1.0}, "row2": {"column2": 1.0},
                                                          "row3": {"column3": 1.0}},
                                          "dimensions": [0.05, 0.3, 0.4], "envelopeThickness": 0.01},
                                "envelopeLimitations": [{"type": "VELOCITY_LIMITATION", "translation": 0.1}]}),
    ("Base", "Sequence", {"handle": {"identifier": 1}, "name": "s", "tasks": [
        {"groupIdentifier": 1, "action": {"name": "d", "delay": {"duration": 2}}},
        {"action": {"sendGripperCommand": {"mode": "GRIPPER_POSITION", "gripper": {"finger": [
            {"fingerIdentifier": 1, "value": 0.5}]}}}}]}),
    ("Base", "SequenceInfoNotification", {"eventIdentifier": "SEQUENCE_TASK_COMPLETED", "taskIndex": 1,
                                          "sequenceHandle": {"identifier": 4}, "abortDetails": "ENTITY_NOT_FOUND"}),
    ("Base", "ConfigurationChangeNotification", {"event": "CONFIGURATION_CREATED",
                                                 "userProfileHandle": {"identifier": 9, "permission": 7},
                                                 "connection": {"connectionIdentifier": 3}}),
    ("Base", "FullUserProfile", {"userProfile": {"username": "jcash", "firstname": "Johnny"}, "password": "pwd"}),
    ("ControlConfig", "KinematicLimits", {"controlMode": "CARTESIAN_WAYPOINT_TRAJECTORY", "twistLinear": 0.25,
                                          "jointSpeedLimits": [60.0] * 6, "jointAccelerationLimits": [80.0] * 6}),
    ("DeviceManager", "DeviceHandles", {"deviceHandle": [{"deviceType": "BASE", "deviceIdentifier": 1},
                                                         {"deviceType": "SMALL_ACTUATOR", "deviceIdentifier": 2,
                                                          "order": 1}]}),
    ("DeviceConfig", "MACAddress", {"macAddress": base64.b64encode(bytes(range(6))).decode()}),
]


@pytest.fixture(scope="module")
def official():
    path = os.environ.get("KORTEX_API_PATH")
    if not path or not (Path(path) / "kortex_api").is_dir():
        pytest.skip("KORTEX_API_PATH (folder holding the official kortex_api package) is not set")
    env = dict(os.environ, PYTHONPATH=path, PROTOCOL_BUFFERS_PYTHON_IMPLEMENTATION="python")
    request = json.dumps([OUR_FILES, SAMPLES])
    proc = subprocess.run([sys.executable, "-W", "ignore", "-c", _OFFICIAL_SCRIPT], input=request,
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def _strip(msg: descriptor_pb2.DescriptorProto) -> None:
    for f in msg.field:
        f.ClearField("json_name")
        f.ClearField("options")


@pytest.mark.official_client
@pytest.mark.parametrize("name", OUR_FILES)
def test_descriptors_match_official_client(official, name):
    theirs = descriptor_pb2.FileDescriptorProto.FromString(base64.b64decode(official["files"][name]))
    ours = _file_proto(name)
    assert ours.package == theirs.package
    their_msgs = {m.name: m for m in theirs.message_type}
    for msg in ours.message_type:
        ref = their_msgs[msg.name]
        ours_fields = {f.name: f for f in msg.field}
        for f in ref.field:
            if f.name not in ours_fields:
                assert f.number in _reserved(msg), f"{msg.name}.{f.name} missing and not reserved"
                continue
            a, b = descriptor_pb2.FieldDescriptorProto(), descriptor_pb2.FieldDescriptorProto()
            a.CopyFrom(ours_fields[f.name]), b.CopyFrom(f)
            for x in (a, b):
                x.ClearField("json_name"), x.ClearField("options")
            assert a == b, f"{msg.name}.{f.name}"
        assert len(ours_fields) <= len(ref.field)
        assert [o.name for o in msg.oneof_decl] == [o.name for o in ref.oneof_decl], msg.name
    their_enums = {e.name: e for e in theirs.enum_type}
    for enum in ours.enum_type:
        got = [(v.name, v.number) for v in enum.value]
        expected = [(v.name, v.number) for v in their_enums[enum.name].value]
        if f"{ours.package}.{enum.name}" in PARTIAL_ENUMS:
            assert set(got) <= set(expected)
        else:
            assert got == expected, enum.name
            assert enum.options.allow_alias == their_enums[enum.name].options.allow_alias


@pytest.mark.official_client
def test_serialised_bytes_match_official_client(official):
    for (module, msg, value), theirs in zip(SAMPLES, official["bytes"], strict=True):
        ours = json_format.ParseDict(value, getattr(_module(module), msg)())
        assert ours.SerializeToString(deterministic=True) == base64.b64decode(theirs), f"{module}.{msg}"
